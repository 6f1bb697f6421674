"""The C fixed-point primitives (firmware/c/fixmath.c) against the Python firmware (issue 15):
bit-exact on the edge cases and on 10^4 random inputs per function
(``SOFTARM_C_SAMPLES=100000 python3 -m pytest tests/test_c_fixmath.py`` for 10^5), clean under
the strict warning set, and every tests/c/sanitize_*.c driver clean under AddressSanitizer
and UBSan.

Where the C firmware cannot be built (no compiler, no cffi) the tests skip with the reason;
under CI=true they fail instead, so a landing never passes without the C core.
"""

from __future__ import annotations

import os
import random
import subprocess
from pathlib import Path

import pytest
from c_checks import compiler, run_driver

from firmware import fixmath as fm
from hil_sim import cfirmware

ROOT = Path(__file__).resolve().parents[1]
#: random inputs per function (SOFTARM_C_SAMPLES overrides: 100000 for the long check)
SAMPLES = int(os.environ.get("SOFTARM_C_SAMPLES", "10000"))
STRICT = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wconversion", "-Wshadow")
I32 = (0, 1, -1, 2, -2, fm.INT32_MAX, fm.INT32_MIN, fm.INT32_MAX - 1, fm.INT32_MIN + 1,
       fm.Q24_ONE, -fm.Q24_ONE, fm.Q30_ONE, -fm.Q30_ONE, fm.PI_Q24, -fm.PI_Q24,
       fm.HALF_PI_Q24, -fm.HALF_PI_Q24, fm.PI_Q24 // 4, -fm.PI_Q24 // 4)


@pytest.fixture(scope="module")
def lib(core):
    """The C firmware's functions."""
    return core[0]


def i32(rng: random.Random) -> int:
    """An int32, a quarter of them small (near the formats' units)."""
    if rng.random() < 0.25:
        return rng.randint(-(1 << 26), 1 << 26)
    return rng.randint(fm.INT32_MIN, fm.INT32_MAX)


def i62(rng: random.Random) -> int:
    return rng.randint(-(1 << 61), (1 << 61) - 1)


#: isqrt_u64's edges: 2^k - 1, 2^k, 2^k + 1 and r^2 - 1, r^2, r^2 + 1 for roots r at the
#: digit loops' boundaries (a root of 1, 16, 17, 30, 31 and 32 bits) and 2^32 - 1
SQRT_EDGES = sorted({v for v in [(1 << k) + d for k in range(65) for d in (-1, 0, 1)]
                     + [r * r + d for r in (1, 2, 3, (1 << 15) - 1, 1 << 15, (1 << 16) - 1,
                                            1 << 16, (1 << 29) + 1, (1 << 30) - 1, 1 << 30,
                                            (1 << 31) - 1, 1 << 31, 3037000499, 3037000500,
                                            (1 << 32) - 1) for d in (-1, 0, 1)]
                     if 0 <= v < (1 << 64)})


#: name -> (input generator, edge inputs); every input is a tuple of the C arguments
CASES = {
    "sat32": (lambda r: (i62(r),), [(v,) for v in (*I32, 1 << 31, -(1 << 31) - 1, 1 << 61)]),
    "add_sat": (lambda r: (i32(r), i32(r)), [(a, b) for a in I32[:8] for b in I32[:8]]),
    "sub_sat": (lambda r: (i32(r), i32(r)), [(a, b) for a in I32[:8] for b in I32[:8]]),
    "neg_sat": (lambda r: (i32(r),), [(v,) for v in I32]),
    "abs_sat": (lambda r: (i32(r),), [(v,) for v in I32]),
    "clamp": (lambda r: (i32(r), *sorted((i32(r), i32(r)))),
              [(v, -5, 5) for v in I32] + [(v, v, v) for v in I32]),
    "shr_round": (lambda r: (i62(r), r.randint(1, 60)), [(v, n) for v in I32 for n in (1, 30)]),
    "shr_round_sat": (lambda r: (i62(r), r.randint(1, 60)),
                      [(v, n) for v in I32 for n in (1, 24)]),
    "shl_sat": (lambda r: (i32(r), r.randint(0, 40)),
                [(v, n) for v in I32 for n in (0, 1, 31, 32)]),
    "mul_q": (lambda r: (i32(r), i32(r), r.randint(1, 62)),
              [(a, b, 30) for a in I32[:8] for b in I32[:8]]),
    "q24_mul": (lambda r: (i32(r), i32(r)), [(a, b) for a in I32 for b in I32]),
    "q30_mul": (lambda r: (i32(r), i32(r)), [(a, b) for a in I32 for b in I32]),
    "div_q": (lambda r: (i32(r), i32(r), r.randint(0, 32)),
              [(a, b, n) for a in I32[:8] for b in I32[:8] for n in (0, 24, 32)]),
    "div_wide_q": (lambda r: (i62(r), i62(r) >> r.randint(0, 60), r.randint(0, 31)),
                   [(a, b, 24) for a in I32[:8] for b in I32[:8]]
                   + [(1 << 62, 3, 31), (-(1 << 62), 1, 0), (5, (1 << 62) + 1, 31)]),
    "q24_div": (lambda r: (i32(r), i32(r)), [(a, b) for a in I32 for b in I32]),
    "isqrt_u64": (lambda r: (r.randint(0, (1 << r.randint(1, 64)) - 1),),
                  [(v,) for v in (0, 1, 2, 3, 4, (1 << 64) - 1, (1 << 32) ** 2 - 1,
                                  (1 << 63), 10**18)]
                  + [(v,) for v in SQRT_EDGES]),
    "q24_sqrt": (lambda r: (i32(r),), [(v,) for v in I32]),
    "q30_sqrt": (lambda r: (i32(r),), [(v,) for v in I32]),
    "q24_sin_q30": (lambda r: (i32(r),), [(v,) for v in I32]),
    "q24_cos_q30": (lambda r: (i32(r),), [(v,) for v in I32]),
    "atan2_q29": (lambda r: (i62(r) >> r.randint(0, 60), i62(r) >> r.randint(0, 60)),
                  [(a, b) for a in I32 for b in I32]),
    "atan2_q24": (lambda r: (i32(r), i32(r)), [(a, b) for a in I32 for b in I32]),
    "q30_hypot": (lambda r: (i32(r), i32(r)), [(a, b) for a in I32 for b in I32]),
    "wrap_angle_q24": (lambda r: (i32(r),), [(v,) for v in I32]),
}


def mismatches(lib, name: str, samples: int, seed: int = 15) -> list[tuple]:
    """Inputs (the edge cases, then ``samples`` random ones) where C and Python differ."""
    generate, edges = CASES[name]
    rng = random.Random(f"{name}/{seed}")
    c_fn, py_fn = getattr(lib, name), getattr(fm, name)
    bad = []
    for args in [*edges, *(generate(rng) for _ in range(samples))]:
        if c_fn(*args) != py_fn(*args):
            bad.append(args)
    return bad


@pytest.mark.parametrize("name", sorted(CASES))
def test_c_primitive_is_bit_exact_with_the_python(lib, name: str):
    bad = mismatches(lib, name, SAMPLES)
    assert bad == [], f"{name}: {len(bad)} mismatches, e.g. {bad[:3]}"


def test_sin_and_cos_in_one_call_are_the_two_functions(lib):
    import cffi

    ffi = cffi.FFI()
    s, c = ffi.new("int32_t *"), ffi.new("int32_t *")
    pair = [0, 0]
    rng = random.Random(7)
    for angle in [*I32, *(i32(rng) for _ in range(SAMPLES))]:
        lib.q24_sin_cos_q30(angle, s, c)
        fm.q24_sin_cos_q30(angle, pair)
        assert [s[0], c[0]] == pair == [fm.q24_sin_q30(angle), fm.q24_cos_q30(angle)], angle


def test_the_32x32_products_are_exact(lib):
    """mul_i32_halves (Cortex-M0+'s product from 16-bit halves, no Python twin: Python's a * b
    is the reference) and mul_i32 (the target's choice) on the edges and random int32s."""
    rng = random.Random(32)
    edges = [*I32, 1 << 16, -(1 << 16), (1 << 16) - 1, -(1 << 16) + 1, 1 << 15, -(1 << 15)]
    pairs = [(a, b) for a in edges for b in edges]
    pairs += [(i32(rng), i32(rng)) for _ in range(SAMPLES)]
    bad = [(a, b) for a, b in pairs
           if not lib.mul_i32_halves(a, b) == lib.mul_i32(a, b) == a * b]
    assert bad == [], bad[:3]


def test_the_64_by_32_bit_divisions_are_exact(lib):
    """div_u64_u32_steps (Cortex-M0+'s shift-and-subtract division, no Python twin: Python's
    min(num // den, 2^32 - 1) is the reference) and div_sat_u64_u32 (the target's choice,
    with a sign and saturated to int32 as the Python's sat32(+-q)), 0 < den <= 2^31: the
    edges of its 16-, 8- and 4-bit skips and of the quotient's 2^32, and random pairs whose
    quotients have any bit length."""
    rng = random.Random(64)
    dens = [1, 2, 3, 15, 16, 17, 255, 256, 257, 0xFFFF, 1 << 16, (1 << 16) + 1, (1 << 24) - 1,
            1 << 24, fm.INT32_MAX, 1 << 31, 16777]
    cases = []
    for d in dens:
        for num in (0, 1, d - 1, d, d + 1, (1 << 32) - 1, 1 << 32, d * (1 << 32) - 1,
                    d * (1 << 32), (1 << 64) - 1, *((d >> k) << (32 + k) for k in (4, 8, 16)),
                    *(((d >> k) << (32 + k)) - 1 for k in (4, 8, 16))):
            if 0 <= num < (1 << 64):
                cases.append((num, d))
    for _ in range(SAMPLES):
        d = rng.randint(1, 1 << rng.randint(0, 31))
        q = rng.randint(0, 1 << rng.randint(0, 33))
        cases.append((min(q * d + rng.randint(0, d - 1), (1 << 64) - 1), d))
        cases.append((rng.randint(0, (1 << 64) - 1) >> rng.randint(0, 63), d))
    bad = [(num, d) for num, d in cases
           if lib.div_u64_u32_steps(num, d) != min(num // d, (1 << 32) - 1)
           or lib.div_sat_u64_u32(num, d, 0) != fm.sat32(num // d)
           or lib.div_sat_u64_u32(num, d, 1) != fm.sat32(-(num // d))]
    assert bad == [], bad[:3]


def test_the_check_sees_a_difference(lib, monkeypatch):
    """The comparison is not vacuous: a Python primitive off by one LSB is caught."""
    monkeypatch.setattr(fm, "q24_mul", lambda a, b: fm.sat32(((a * b + 8388608) >> 24) + 1))
    assert mismatches(lib, "q24_mul", 100)


def test_c_sources_are_clean_under_the_strict_warnings(tmp_path: Path):
    """Every source, with the include paths of the host extension's build (the firmware's
    folder, then the simulator port's)."""
    gcc = compiler()
    include = [f"-I{cfirmware.C_DIR}", f"-I{cfirmware.PORT_DIR}"]
    for source in cfirmware.sources():
        proc = subprocess.run([gcc, *STRICT, "-O2", *include, "-c", str(source), "-o",
                               str(tmp_path / f"{source.stem}.o")],
                              capture_output=True, text=True, check=False)
        assert proc.returncode == 0 and proc.stderr == "", proc.stderr


DRIVERS = sorted((ROOT / "tests" / "c").glob("sanitize_*.c"))


@pytest.mark.parametrize("driver", DRIVERS, ids=[d.stem for d in DRIVERS])
def test_c_core_runs_clean_under_address_and_undefined_sanitizers(driver: Path,
                                                                   tmp_path: Path):
    assert run_driver(driver.stem, tmp_path).strip().isdigit()
