"""The C family Jacobian (firmware/c/family_jacobian.c) against the Python firmware (issue 15):
every function bit for bit, its return value and every output element, on edge cases, on
10^4 random inputs from the domain firmware/agent.py calls it with and 10^4 from the whole
int32 range (``SOFTARM_C_SAMPLES=100000`` for 10^5 each), and the same checksum as the Python
over the stream of tests/c/sanitize_family_jacobian.c run under AddressSanitizer and UBSan.

The domain comes from the leader's _family_model (firmware/agent.py): its own q clamped to the
configuration box of the default law (|k| <= 8 1/m, s in [0.7 L, 1.3 L]) or the paper law's
safety box (|k| <= 100 1/m, s in [1 mm, 100 m]), arms of 1..64 modules, every strategy
(Consensus: alternating 0; Bipartite: 1; Formation: the formation model with the modules'
reference local tips within s_max and the agent's own damping, either law's).

The C takes its scratch as a struct family_scratch / formation_scratch pointer (fresh for
each call here: the functions read none of it before writing it) and p_ref as a pointer to 3
modules int32. One documented difference: the mirrored member (-k, -phi, s) at
k or phi = INT32_MIN, where the Python hands 2^31 to cc_kinematics and the C saturates it
(checked against the Python with that saturation).

Where the C firmware cannot be built (no compiler, no cffi) the tests skip with the reason;
under CI=true they fail instead.
"""

from __future__ import annotations

import math
import os
import random
from pathlib import Path

import pytest
from c_checks import (
    Stream,
    angle,
    any_i32,
    count_mismatches,
    i32_tuple,
    q24,
    random_cases,
    run_driver,
)

from firmware import cc_kinematics as ck
from firmware import family_jacobian as fj
from firmware import fixmath as fm
from firmware import params
from firmware.agent import AgentConfig

ROOT = Path(__file__).resolve().parents[1]
#: random inputs per function and domain (SOFTARM_C_SAMPLES overrides: 100000 for the long check)
SAMPLES = int(os.environ.get("SOFTARM_C_SAMPLES", "10000"))
#: rounds of the sanitizer driver's stream checked against the Python
STREAM_ROUNDS = max(500, SAMPLES // 20)
I32_MIN = fm.INT32_MIN
I32_MAX = fm.INT32_MAX
Q24 = fm.Q24_ONE
PI = fm.PI_Q24
HALF_PI = fm.HALF_PI_Q24
LENGTH = params.MODULE_LENGTH_M
N_MAX = 64
#: what an output array holds before the call
SENTINEL = 0x5A5A5A5A
NAMES = ("family_jacobian_q24", "branch_hint_q24", "formation_family_jacobian_q24")


# --- calling both sides -------------------------------------------------------------------

def call_py(name: str, inputs: tuple) -> tuple:
    """(return value, *output arrays) of the Python function on inputs (arrays as tuples)."""
    if name == "family_jacobian_q24":
        k, phi, s, modules, alternating = inputs
        out9, tip3 = [SENTINEL] * 9, [SENTINEL] * 3
        ret = fj.family_jacobian_q24(k, phi, s, modules, alternating, fj.FamilyScratch(),
                                     out9, tip3)
        return ret, out9, tip3
    if name == "branch_hint_q24":
        p_ref, j = inputs
        in3, out3 = [SENTINEL] * 3, [SENTINEL] * 3
        return fj.branch_hint_q24(list(p_ref), j, in3, out3), in3, out3
    k, phi, s, modules, p_ref, damp3 = inputs
    out9, tip3 = [SENTINEL] * 9, [SENTINEL] * 3
    ret = fj.formation_family_jacobian_q24(k, phi, s, modules, list(p_ref), list(damp3),
                                           fj.FormationScratch(max(modules, 1)), out9, tip3)
    return ret, out9, tip3


def call_c(core, name: str, inputs: tuple) -> tuple:
    """The same for the C function."""
    lib, ffi = core

    def new(n: int, values=None):
        return ffi.new(f"int32_t[{n}]", [SENTINEL] * n if values is None else list(values))

    if name == "family_jacobian_q24":
        out9, tip3 = new(9), new(3)
        ret = lib.family_jacobian_q24(*inputs, ffi.new("struct family_scratch *"), out9, tip3)
        return ret, list(out9), list(tip3)
    if name == "branch_hint_q24":
        p_ref, j = inputs
        in3, out3 = new(3), new(3)
        return lib.branch_hint_q24(new(len(p_ref), p_ref), j, in3, out3), list(in3), list(out3)
    k, phi, s, modules, p_ref, damp3 = inputs
    out9, tip3 = new(9), new(3)
    ret = lib.formation_family_jacobian_q24(k, phi, s, modules, new(max(len(p_ref), 1), p_ref),
                                            new(3, damp3), ffi.new("struct formation_scratch *"),
                                            out9, tip3)
    return ret, list(out9), list(tip3)


# --- inputs of the firmware's domain ------------------------------------------------------

def configuration(r: random.Random) -> tuple[int, int, int]:
    """(k, phi, s) Q24 of the leader's q: the default box, the paper law's box, straight, the
    box's limits."""
    u = r.random()
    phi = angle(r)
    if u < 0.45:
        s = q24(r.uniform(0.7, 1.3) * LENGTH)
        k = q24(r.uniform(-8.0, 8.0))
    elif u < 0.65:  # paper law: k in +-100, s in [1 mm, 100 m]
        s = q24(math.exp(r.uniform(math.log(1e-3), math.log(100.0))))
        k = q24(r.uniform(-100.0, 100.0))
    elif u < 0.8:  # straight or nearly
        s = q24(r.uniform(0.7, 1.3) * LENGTH)
        k = r.choice((0, 0, r.randint(-200, 200)))
    else:  # at the limits of the box
        s = r.choice((q24(0.7 * LENGTH), q24(1.3 * LENGTH), q24(1e-3), q24(100.0)))
        k = r.choice((q24(8.0), -q24(8.0), q24(100.0), -q24(100.0), 0))
    return k, phi, s


def arm(r: random.Random) -> int:
    """Modules of the arm, 1..64: mostly short arms (the Python's formation model costs about
    0.15 ms per module), a fifth of them 12..63, one in twenty the full 64."""
    u = r.random()
    if u < 0.75:
        return r.randint(1, 8)
    if u < 0.95:
        return r.choice((12, 16, 24, 32, 48, 63))
    return N_MAX


def reference_tip(r: random.Random) -> tuple[int, int, int]:
    """A module's reference local tip as command_guard adopts it (|p| <= s_max): a
    configuration's tip, any point within s_max, or a point on or near the axis."""
    u = r.random()
    if u < 0.6:
        out3 = [0] * 3
        ck.cc_tip_q24(q24(r.uniform(-8.0, 8.0)), angle(r), q24(r.uniform(0.7, 1.3) * LENGTH),
                      out3)
        return tuple(out3)
    if u < 0.85:
        while True:
            p = tuple(q24(r.uniform(-1.3, 1.3) * LENGTH) for _ in range(3))
            if sum(v * v for v in p) <= q24(1.3 * LENGTH) ** 2:
                return p
    return (r.randint(-24, 24), r.randint(-24, 24), q24(r.uniform(0.7, 1.3) * LENGTH))


def references(r: random.Random, modules: int) -> tuple[int, ...]:
    """p_ref of an arm: 3 modules Q24, all modules in one shape or each its own."""
    if r.random() < 0.3:
        return reference_tip(r) * modules
    return tuple(v for _ in range(modules) for v in reference_tip(r))


def agent_damping(r: random.Random) -> tuple[int, int, int]:
    """The agent's own damping (cfg.damp_own_q30) of the default or the paper law."""
    law = r.choice(("default", "paper"))
    damping = r.choice((0.05, 0.05, r.uniform(1e-3, 1.0)))
    return tuple(AgentConfig(modules=2, index=2, law=law, damping=damping).damp_own_q30)


def not_min(r: random.Random) -> int:
    """An int32 other than INT32_MIN (the mirrored member's documented exception)."""
    return max(any_i32(r), I32_MIN + 1)


def wide_arm(r: random.Random) -> int:
    return r.randint(1, 8) if r.random() < 0.9 else r.choice((0, -1, I32_MIN, 16, N_MAX))


#: name -> inputs from the firmware's domain
FIRMWARE = {
    "family_jacobian_q24": lambda r: (*configuration(r), arm(r), r.randint(0, 1)),
    "branch_hint_q24": lambda r: (lambda n: (references(r, n), r.randrange(n)))(arm(r)),
    "formation_family_jacobian_q24": lambda r: (lambda n: (
        *configuration(r), n, references(r, n), agent_damping(r)))(arm(r)),
}

#: name -> inputs from the whole int32 range (arms of -2^31..64 modules)
WIDE = {
    "family_jacobian_q24": lambda r: (not_min(r), not_min(r), any_i32(r),
                                      r.randint(-2, N_MAX), any_i32(r)),
    "branch_hint_q24": lambda r: (lambda n: (i32_tuple(3 * n)(r), r.randrange(n)))(
        r.randint(1, N_MAX)),
    "formation_family_jacobian_q24": lambda r: (lambda n: (
        *i32_tuple(3)(r), n, i32_tuple(3 * max(n, 0))(r), i32_tuple(3)(r)))(wide_arm(r)),
}


# --- edge cases ---------------------------------------------------------------------------

K_EDGE = (0, 1, -1, q24(8.0), -q24(8.0), q24(100.0), -q24(100.0), I32_MAX, I32_MIN + 1)
PHI_EDGE = (0, PI, -PI + 1, HALF_PI, -HALF_PI, I32_MAX, I32_MIN + 1)
S_EDGE = (0, q24(0.7 * LENGTH), q24(1.3 * LENGTH), q24(1e-3), q24(100.0), -q24(0.2), I32_MAX,
          I32_MIN)
ARMS = (-1, 0, 1, 2, 3, N_MAX)
DAMPS = ((0, 0, 0), (2684355 // 566, 2684355 // 24, 2684355), (2684355,) * 3, (I32_MAX,) * 3,
         (I32_MIN,) * 3)


def edges() -> dict[str, list[tuple]]:
    kps = [(k, phi, s) for k in K_EDGE for phi in PHI_EDGE for s in S_EDGE]
    straight = (0, 0, q24(0.2))
    tips = [(0, 0, 0), straight, (0, 0, -q24(0.2)), (I32_MAX,) * 3, (I32_MIN,) * 3,
            (12, -11, q24(0.2)), (q24(0.2), 0, 0), (0, -q24(0.2), 0), (I32_MIN, I32_MAX, 0)]
    refs = [t * n for t in tips for n in (1, 2, 5)]
    refs += [tuple(v for i in range(5) for v in tips[(i + m) % len(tips)]) for m in range(9)]
    few = [(k, phi, s) for k in (0, q24(8.0), -q24(100.0), I32_MAX)
           for phi in (0, PI, I32_MIN + 1) for s in (q24(0.2), q24(100.0), 0, I32_MAX)]
    return {
        "family_jacobian_q24": [(*q, n, a) for q in kps for n in ARMS for a in (0, 1)]
        + [(*q, 7, a) for q in kps[::7] for a in (2, -1, I32_MIN)],
        "branch_hint_q24": [(p, j) for p in refs for j in range(len(p) // 3)],
        "formation_family_jacobian_q24": [(*q, len(p) // 3, p, d) for q in few
                                          for p in refs[::3] + refs[-9:] for d in DAMPS[:3]]
        + [(*q, n, straight * max(n, 1), d) for q in few[:6] for n in (-1, 0, 1, I32_MIN)
           for d in DAMPS[3:]],
    }


EDGES = edges()


def mismatches(core, name: str, cases) -> tuple[int, list[tuple]]:
    """(inputs compared, the inputs where C and Python differ)."""
    return count_mismatches(lambda inputs: call_c(core, name, inputs),
                            lambda inputs: call_py(name, inputs), cases)


def test_every_function_of_the_module_is_covered():
    public = sorted(name for name, obj in vars(fj).items() if callable(obj)
                    and getattr(obj, "__module__", "") == fj.__name__
                    and not isinstance(obj, type) and not name.startswith("_"))
    assert public == sorted(NAMES) == sorted(FIRMWARE) == sorted(WIDE) == sorted(EDGES)


@pytest.mark.parametrize("name", NAMES)
def test_c_is_bit_exact_on_the_edge_cases(core, name: str):
    count, bad = mismatches(core, name, EDGES[name])
    assert bad == [], f"{name}: {len(bad)} of {count} differ, e.g. {bad[:3]}"


@pytest.mark.parametrize("name", NAMES)
def test_c_is_bit_exact_on_the_firmware_domain(core, name: str):
    count, bad = mismatches(core, name, random_cases(FIRMWARE, name, SAMPLES))
    assert bad == [], f"{name}: {len(bad)} of {count} differ, e.g. {bad[:3]}"


@pytest.mark.parametrize("name", NAMES)
def test_c_is_bit_exact_on_the_whole_int32_range(core, name: str):
    count, bad = mismatches(core, name, random_cases(WIDE, name, SAMPLES))
    assert bad == [], f"{name}: {len(bad)} of {count} differ, e.g. {bad[:3]}"


def test_the_domain_reaches_every_strategy_and_the_wide_forms():
    """The domain holds Consensus and Bipartite arms of 1 and 64 modules, Formation arms of 1
    and 64, a saturated family tip (the paper law's 100 m modules), and a formation model's
    M_j x whose products pass int64 in the wide inputs."""
    r = random.Random(5)
    fam = [FIRMWARE["family_jacobian_q24"](r) for _ in range(3000)]
    assert {(n, a) for *_, n, a in fam} >= {(1, 0), (1, 1), (N_MAX, 0), (N_MAX, 1)}
    saturated = 0
    for inputs in fam:
        if inputs[3] >= 16 and inputs[2] >= q24(50.0):
            saturated += I32_MIN in call_py("family_jacobian_q24", inputs)[2] or \
                I32_MAX in call_py("family_jacobian_q24", inputs)[2]
    assert saturated > 0
    arms = {FIRMWARE["formation_family_jacobian_q24"](r)[3] for _ in range(1000)}
    assert {1, N_MAX} <= arms


def test_the_mirror_at_int32_min_is_the_python_with_saturated_arguments(core, monkeypatch):
    """k or phi = INT32_MIN: the Python's mirrored member (-k, -phi, s) leaves int32; the C
    evaluates it at neg_sat (INT32_MAX) and is otherwise the Python bit for bit (-k in the
    k_m R (x cross t) column stays exact)."""
    cases = [(k, phi, s, n, a) for k in (I32_MIN, 0, q24(8.0)) for phi in (I32_MIN, 0, PI)
             for s in S_EDGE for n in (1, 2, 3, 8) for a in (0, 1) if I32_MIN in (k, phi)]
    for fn in ("cc_tip_q24", "cc_rotation_q30", "cc_jacobian_q24"):
        original = getattr(fj, fn)
        monkeypatch.setattr(fj, fn, lambda k, phi, s, out, f=original: f(
            fm.sat32(k), fm.sat32(phi), s, out))
    count, bad = mismatches(core, "family_jacobian_q24", cases)
    assert count > 100 and bad == [], f"{len(bad)} of {count} differ, e.g. {bad[:3]}"


def test_the_check_sees_a_difference(core, monkeypatch):
    """The comparison is not vacuous: a Python helper off by one LSB is caught."""
    vec = fj.mat3_vec_q30_q24

    def off(m9, v3, out3):
        vec(m9, v3, out3)
        out3[0] += 1

    monkeypatch.setattr(fj, "mat3_vec_q30_q24", off)
    for name in ("family_jacobian_q24", "formation_family_jacobian_q24"):
        assert mismatches(core, name, random_cases(FIRMWARE, name, 50))[1]
    ik = fj.cc_ik_position_q24
    monkeypatch.setattr(fj, "cc_ik_position_q24",
                        lambda p3, hint, out3: ik(p3, hint, out3) + (out3.__setitem__(1, 0)
                                                                     or 0))
    assert mismatches(core, "branch_hint_q24", random_cases(FIRMWARE, "branch_hint_q24", 50))[1]


# --- the sanitizer driver's stream --------------------------------------------------------

def stream_checksum(rounds: int) -> int:
    """The driver's checksum computed with the Python firmware."""
    g = Stream()
    total = 0
    out9 = [0] * 9
    tip3 = [0] * 3
    in3 = [0] * 3
    out3 = [0] * 3
    for _ in range(rounds):
        k = g.not_min()
        phi = g.not_min()
        s = g.value()
        modules = g.u64() % 67 - 2
        alternating = g.value()
        fj.family_jacobian_q24(k, phi, s, modules, alternating, fj.FamilyScratch(), out9, tip3)
        total += sum(out9) + sum(tip3)
        p_ref = g.values(3 * N_MAX)
        j = g.u64() % N_MAX
        total += fj.branch_hint_q24(p_ref, j, in3, out3) + sum(in3) + sum(out3)
        damp3 = g.values(3)
        modules = g.u64() % 18 - 1
        if g.u64() % 8 == 0:
            modules = N_MAX
        fj.formation_family_jacobian_q24(k, phi, s, modules, p_ref, damp3,
                                         fj.FormationScratch(N_MAX), out9, tip3)
        total += sum(out9) + sum(tip3)
    return total & Stream.MASK


def test_the_stream_runs_clean_under_the_sanitizers_with_the_python_checksum(tmp_path: Path):
    out = run_driver("sanitize_family_jacobian", tmp_path, str(STREAM_ROUNDS))
    assert int(out) == stream_checksum(STREAM_ROUNDS)
