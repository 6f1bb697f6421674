"""The C command guard (firmware/c/command_guard.c) against the Python firmware (issue 15):
confirm_raw, matches_adopted, adopt_pending, drop_pending, dist3_q24 and
target_plausible_q24 bit for bit (the return value and every state element), on scripted
frame sequences with the expected outcome written out, on edge cases, on 10^4 random inputs
from the domain firmware/node.py feeds and 10^4 from the whole int32 range
(``SOFTARM_C_SAMPLES=100000`` for 10^5 each); long random frame sequences on one evolving
state per side; the static 128-bit square root and GUARD_STATE_LEN white-box; and the same
checksum as the Python over the stream of tests/c/sanitize_command_guard.c run under
AddressSanitizer and UBSan.

The domain: HostTarget and FormationRef_i frames (Crc, Counter, then three 17-bit signed raw
positions: the guard reads raw[2:5]), guard states whose adopted and pending values equal
the frame's, differ from it in one value, or are unrelated; targets of such frames in Q24
(raw << 11, |p| <= 8 m) against the node's reach N s_max (either law: the paper law's N s_max
passes int32) and its step bound TARGET_STEP_MAX times the unseen frames.

Where the C firmware cannot be built (no compiler, no cffi) the tests skip with the reason;
under CI=true they fail instead.
"""

from __future__ import annotations

import inspect
import math
import os
import random
from functools import cache
from pathlib import Path

import c_checks
import pytest
from c_checks import any_i32, build_white_box, count_mismatches, random_cases, run_driver

from firmware import command_guard as cg
from firmware import fixmath as fm
from firmware.node import NodeConfig

ROOT = Path(__file__).resolve().parents[1]
#: random inputs per function and domain (SOFTARM_C_SAMPLES overrides: 100000 for the long check)
SAMPLES = int(os.environ.get("SOFTARM_C_SAMPLES", "10000"))
#: rounds of the sanitizer driver's stream checked against the Python
STREAM_ROUNDS = max(2000, SAMPLES)
I32_MIN = fm.INT32_MIN
I32_MAX = fm.INT32_MAX
I64_MIN = -(1 << 63)
I64_MAX = (1 << 63) - 1
RAW_MIN = -(1 << 16)  # the 17-bit signed positions of HostTarget and FormationRef_i
RAW_MAX = (1 << 16) - 1
SHIFT = 11  # HostTarget: 2^-13 m raw -> Q24
N_MAX = 64
GUARD = ("confirm_raw", "matches_adopted", "adopt_pending", "drop_pending")
NAMES = GUARD + ("dist3_q24", "target_plausible_q24")


# --- both sides ----------------------------------------------------------------------------

def call_py(name: str, inputs: tuple) -> tuple:
    """(return value, the state after the call) of the Python function; the vector functions
    return (value,)."""
    fn = getattr(cg, name)
    if name in ("confirm_raw", "matches_adopted"):
        raw, first, n, state = inputs
        st = list(state)
        return fn(list(raw), first, n, st), tuple(st)
    if name in ("adopt_pending", "drop_pending"):
        state, n = inputs
        st = list(state)
        return fn(st, n), tuple(st)
    if name == "dist3_q24":
        return (fn(list(inputs[0]), list(inputs[1])),)
    target, reach, previous, had, step = inputs
    return (fn(list(target), reach, list(previous), had, step),)


def call_c(core, name: str, inputs: tuple) -> tuple:
    """The same for the C function (a void function's None included)."""
    lib, ffi = core
    fn = getattr(lib, name)

    def arr(values):
        return ffi.new("int32_t[]", list(values) or [0])

    if name in ("confirm_raw", "matches_adopted"):
        raw, first, n, state = inputs
        st = arr(state)
        ret = fn(arr(raw), first, n, st)
        return ret, tuple(st[0:len(state)])
    if name in ("adopt_pending", "drop_pending"):
        state, n = inputs
        st = arr(state)
        ret = fn(st, n)
        return ret, tuple(st[0:len(state)])
    if name == "dist3_q24":
        return (fn(arr(inputs[0]), arr(inputs[1])),)
    target, reach, previous, had, step = inputs
    return (fn(arr(target), reach, arr(previous), had, step),)


# --- inputs of the node's domain -------------------------------------------------------------

def raw_values(r: random.Random, n: int = 3) -> tuple[int, ...]:
    """Raw positions of a frame: any 17-bit value, a fifth of them small or at the limits."""
    def one() -> int:
        u = r.random()
        if u < 0.1:
            return r.choice((RAW_MIN, RAW_MAX, 0, 1, -1))
        if u < 0.2:
            return r.randint(-8, 8)
        return r.randint(RAW_MIN, RAW_MAX)
    return tuple(one() for _ in range(n))


def near(r: random.Random, values: tuple[int, ...]) -> tuple[int, ...]:
    """values itself, values with one entry changed (by one LSB or anyhow), or other values."""
    u = r.random()
    if u < 0.4:
        return values
    if u < 0.8 and values:
        k = r.randrange(len(values))
        changed = r.choice((values[k] + 1, values[k] - 1, r.randint(RAW_MIN, RAW_MAX)))
        return values[:k] + (changed,) + values[k + 1:]
    return raw_values(r, len(values))


def frame(r: random.Random, values: tuple[int, ...]) -> tuple[int, ...]:
    """A frame's raw signals: Crc, Counter, the values."""
    return (r.randrange(256), r.randrange(15)) + values


def guard_state(r: random.Random, values: tuple[int, ...], flags=(0, 1)) -> tuple[int, ...]:
    """A guard state around values: adopted and pending each near them (or near each other),
    their flags drawn from ``flags``."""
    adopted = near(r, values)
    pending = near(r, values) if r.random() < 0.7 else near(r, adopted)
    return adopted + (r.choice(flags),) + pending + (r.choice(flags),)


def domain_guard(r: random.Random) -> tuple:
    values = raw_values(r)
    return frame(r, values), 2, 3, guard_state(r, values)


def domain_pending(r: random.Random) -> tuple:
    return guard_state(r, raw_values(r)), 3


@cache
def node_bounds() -> tuple[tuple[int, int], ...]:
    """(reach_q24, target_step_max_q24) of leaders of 1..64 modules under either law."""
    return tuple((c.reach_q24, c.target_step_max_q24) for c in (
        NodeConfig(modules=n, index=n, agent={"law": law})
        for n in (1, 2, 3, 5, 8, 16, 32, 64) for law in ("default", "paper")))


def target_q24(r: random.Random) -> tuple[int, int, int]:
    """A HostTarget's position in Q24 (raw << 11)."""
    return tuple(v << SHIFT for v in raw_values(r))


def near_target(r: random.Random, centre: tuple, radius: int) -> tuple[int, int, int]:
    """A frame's target about radius from centre (a ramp's next step, or a corrupted one)."""
    d = [r.gauss(0.0, 1.0) for _ in range(3)]
    norm = math.sqrt(sum(x * x for x in d)) or 1.0
    scale = radius * r.uniform(0.9, 1.1) / norm
    return tuple(fm.clamp((c + round(x * scale)) >> SHIFT, RAW_MIN, RAW_MAX) << SHIFT
                 for c, x in zip(centre, d, strict=True))


def domain_plausible(r: random.Random) -> tuple:
    reach, step_max = r.choice(node_bounds())
    unseen = r.choice((1, 1, 2, 3, r.randint(1, 20), r.randint(1, 1 << 14)))
    step = step_max * unseen
    previous = target_q24(r)
    u = r.random()
    if u < 0.4:
        target = near_target(r, previous, step)
    elif u < 0.6:
        target = near_target(r, (0, 0, 0), min(reach, 1 << 27))
    else:
        target = target_q24(r)
    return target, reach, previous, r.randint(0, 1), step


def domain_dist(r: random.Random) -> tuple:
    a = target_q24(r)
    return (a, near_target(r, a, r.choice((1 << 10, 1 << 20, 1 << 24)))) \
        if r.random() < 0.5 else (a, target_q24(r))


# --- inputs of the whole int32 range ----------------------------------------------------------

def wide_flag(r: random.Random) -> int:
    return r.choice((0, 1, any_i32(r)))


def wide_guard(r: random.Random) -> tuple:
    """n in 0..16 values at raw[first:first + n] (first 0..4), states of any int32 with
    values copied from the frame or each other (so that the comparisons can match)."""
    n = r.randint(0, 16)
    first = r.randint(0, 4)
    raw = tuple(any_i32(r) for _ in range(first + n))
    values = raw[first:]
    if r.random() < 0.6:
        adopted = near(r, values)
        pending = near(r, values) if r.random() < 0.7 else near(r, adopted)
    else:
        adopted = tuple(any_i32(r) for _ in range(n))
        pending = tuple(any_i32(r) for _ in range(n))
    return raw, first, n, adopted + (wide_flag(r),) + pending + (wide_flag(r),)


def wide_pending(r: random.Random) -> tuple:
    n = r.randint(0, 16)
    return tuple(any_i32(r) for _ in range(2 * n + 2)), n


def any_i64(r: random.Random) -> int:
    if r.random() < 0.1:
        return r.choice((0, 1, -1, I64_MAX, I64_MIN, 1 << 32, -(1 << 32)))
    return r.randint(I64_MIN, I64_MAX) >> r.randint(0, 63)


def triple(r: random.Random) -> tuple[int, int, int]:
    return (any_i32(r), any_i32(r), any_i32(r))


#: name -> inputs from the node's domain
FIRMWARE = {
    "confirm_raw": domain_guard,
    "matches_adopted": domain_guard,
    "adopt_pending": domain_pending,
    "drop_pending": domain_pending,
    "dist3_q24": domain_dist,
    "target_plausible_q24": domain_plausible,
}

#: name -> inputs from the whole int32 range (int64 bounds)
WIDE = {
    "confirm_raw": wide_guard,
    "matches_adopted": wide_guard,
    "adopt_pending": wide_pending,
    "drop_pending": wide_pending,
    "dist3_q24": lambda r: (triple(r), triple(r)),
    "target_plausible_q24": lambda r: (triple(r), any_i64(r), triple(r), wide_flag(r),
                                       any_i64(r)),
}


# --- edge cases --------------------------------------------------------------------------------

A = (100, -200, 300)
B = (100, -200, 301)  # differs from A in the last value only
C = (-65536, 65535, 0)
EXTREME = (I32_MAX, I32_MAX, I32_MAX)
OPPOSITE = (I32_MIN, I32_MIN, I32_MIN)
PREV = (1 << 22, -(1 << 21), 1 << 20)  # an adopted target well within N = 3's reach


def guard_edges() -> list[tuple]:
    """Every combination of frame, adopted and pending among A, B, C, with the flags 0 / 1,
    for n = 3 at raw[2:5]; n = 0 and n = 1; extreme values."""
    cases = []
    for values in (A, B, C):
        for adopted in (A, B, C):
            for pending in (A, B, C):
                for fa in (0, 1):
                    for fp in (0, 1):
                        cases.append(((7, 3) + values, 2, 3, adopted + (fa,) + pending + (fp,)))
    for fa in (0, 1, -1):
        for fp in (0, 1, I32_MIN):
            cases.append(((1, 2), 0, 0, (fa, fp)))  # n = 0: the flags alone
            for v in (5, 6):
                cases.append(((v,), 0, 1, (5, fa, 6, fp)))
    cases.append((EXTREME, 0, 3, EXTREME + (1,) + OPPOSITE + (1,)))
    cases.append((OPPOSITE, 0, 3, EXTREME + (1,) + OPPOSITE + (1,)))
    return cases


def plausible_edges() -> list[tuple]:
    """Targets at, inside and beyond the reach (along an axis and off it: the floor of the
    square root lets |t| in (reach, reach + 1) pass) and the step bound, had 0 and 1, both
    laws' reach, negative and extreme bounds."""
    reach = node_bounds()[4][0]  # N = 3, default law
    step = node_bounds()[4][1]
    prev = PREV
    cases = []
    for had in (0, 1):
        for t in ((reach, 0, 0), (0, reach + 1, 0), (0, 0, -reach), (0, -reach - 1, 0),
                  (3 * reach // 13, 4 * reach // 13, 12 * reach // 13)):
            cases.append((t, reach, (0, 0, 0), had, I64_MAX))
        for d in (step - 1, step, step + 1):
            for axis in range(3):
                t = tuple(p + (d if k == axis else 0) for k, p in enumerate(prev))
                cases.append((t, reach, prev, had, step))
        # |t - prev|^2 = step^2 + step: floor(sqrt) = step, plausible
        cases.append(((prev[0] + step, prev[1] + math.isqrt(step), prev[2]), reach, prev, had,
                      step))
    for bound in (0, -1, I64_MIN, I64_MAX, (1 << 31), node_bounds()[-1][0]):
        for t in ((0, 0, 0), EXTREME, OPPOSITE, (reach, 0, 0)):
            cases.append((t, bound, OPPOSITE, 1, bound))
            cases.append((t, bound, EXTREME, -5, 0))
    return cases


EDGES = {
    "confirm_raw": guard_edges(),
    "matches_adopted": guard_edges(),
    "adopt_pending": [(st, n) for _, _, n, st in guard_edges()],
    "drop_pending": [(st, n) for _, _, n, st in guard_edges()],
    "dist3_q24": [(a, b) for a in (EXTREME, OPPOSITE, (0, 0, 0), A, (3, 4, 12), (-3, -4, -12))
                  for b in (EXTREME, OPPOSITE, (0, 0, 0), (1, 1, 1))],
    "target_plausible_q24": plausible_edges(),
}


def mismatches(core, name: str, cases) -> tuple[int, list[tuple]]:
    """(inputs compared, the inputs where C and Python differ)."""
    return count_mismatches(lambda inputs: call_c(core, name, inputs),
                            lambda inputs: call_py(name, inputs), cases)


# --- the tests -----------------------------------------------------------------------------------

def test_every_function_of_the_module_is_covered():
    public = sorted(name for name, obj in vars(cg).items() if inspect.isfunction(obj)
                    and obj.__module__ == cg.__name__ and not name.startswith("_"))
    # guard_state is the caller's array in C: GUARD_STATE_LEN, checked white-box below
    assert public == sorted(NAMES + ("guard_state",))
    assert sorted(NAMES) == sorted(FIRMWARE) == sorted(WIDE) == sorted(EDGES)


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


def both(core, name: str, *inputs) -> tuple:
    """The Python's outputs, after checking that the C gives the same."""
    py = call_py(name, inputs)
    assert call_c(core, name, inputs) == py, (name, inputs)
    return py


def test_a_value_is_adopted_after_two_equal_frames_only(core):
    """The scripted sequence: first frame, the same again, adopted; the adopted again; a
    differing frame, another one, the same again, dropped; a pending value forgotten when the
    adopted one comes back."""
    n = 3
    fresh = tuple(cg.guard_state(n))
    st = fresh
    ret, st = both(core, "confirm_raw", (0, 0) + A, 2, n, st)  # first frame: pending
    assert (ret, st) == (0, (0, 0, 0, 0) + A + (1,))
    assert both(core, "matches_adopted", (0, 0) + A, 2, n, st)[0] == 0
    ret, st2 = both(core, "confirm_raw", (9, 1) + A, 2, n, st)  # the same again: confirmed
    assert (ret, st2) == (1, st)
    _, st = both(core, "adopt_pending", st2, n)
    assert st == A + (1,) + A + (0,)
    assert both(core, "matches_adopted", (5, 2) + A, 2, n, st)[0] == 1
    assert both(core, "matches_adopted", (5, 2) + B, 2, n, st)[0] == 0
    ret, st2 = both(core, "confirm_raw", (5, 2) + A, 2, n, st)  # the adopted again: nothing
    assert (ret, st2) == (0, st)
    ret, st = both(core, "confirm_raw", (5, 3) + B, 2, n, st)  # differs in one value: pending
    assert (ret, st) == (0, A + (1,) + B + (1,))
    ret, st = both(core, "confirm_raw", (5, 4) + C, 2, n, st)  # a differing second frame
    assert (ret, st) == (0, A + (1,) + C + (1,))
    ret, st2 = both(core, "confirm_raw", (5, 5) + C, 2, n, st)  # confirmed
    assert (ret, st2) == (1, st)
    _, st = both(core, "drop_pending", st2, n)  # implausible: dropped, A stays
    assert st == A + (1,) + C + (0,)
    ret, st = both(core, "confirm_raw", (5, 6) + C, 2, n, st)  # pending anew, not confirmed
    assert (ret, st) == (0, A + (1,) + C + (1,))
    ret, st = both(core, "confirm_raw", (5, 7) + A, 2, n, st)  # the adopted: pending forgotten
    assert (ret, st) == (0, A + (1,) + C + (0,))
    ret, st = both(core, "confirm_raw", (5, 8) + C, 2, n, st)  # C once more: pending only
    assert (ret, st) == (0, A + (1,) + C + (1,))


def test_target_plausibility_at_and_beyond_the_bounds(core):
    reach, step = node_bounds()[4]
    prev = PREV
    out = [both(core, "target_plausible_q24", t, reach, (0, 0, 0), 1, I64_MAX)[0]
           for t in ((reach, 0, 0), (0, reach + 1, 0), (0, 0, -reach), (0, -reach - 1, 0))]
    assert out == [1, 0, 1, 0]
    out = [both(core, "target_plausible_q24", (prev[0], prev[1] + d, prev[2]), reach, prev,
                had, step)[0] for had in (1, 0) for d in (step - 1, step, step + 1, -step - 1)]
    assert out == [1, 1, 0, 0, 1, 1, 1, 1]
    odd = (prev[0] + step, prev[1] + math.isqrt(step), prev[2])  # |d|^2 = step^2 + step
    assert both(core, "target_plausible_q24", odd, reach, prev, 1, step)[0] == 1
    paper_reach = node_bounds()[-1][0]
    assert paper_reach > I32_MAX  # the paper law's N s_max: no 8 m target is beyond it
    assert both(core, "target_plausible_q24", (RAW_MAX << SHIFT,) * 3, paper_reach, prev, 0,
                0)[0] == 1
    assert both(core, "target_plausible_q24", (RAW_MAX << SHIFT,) * 3, I32_MAX, prev, 0,
                0)[0] == 1


def test_the_random_inputs_reach_the_branches():
    """The domains confirm, drop pending values, start new ones, match and not; targets pass
    and fail on the reach and on the step; the wide distances pass 2^64 in the square."""
    outcomes = set()
    for domain in (FIRMWARE, WIDE):
        for inputs in random_cases(domain, "confirm_raw", 2000):
            ret, after = call_py("confirm_raw", inputs)
            n = inputs[2]
            before = inputs[3]
            outcomes.add(("confirmed",) if ret else ("dropped",) if before[2 * n + 1]
                         and not after[2 * n + 1] else ("pending", after != before))
        outcomes |= {("match", call_py("matches_adopted", x)[0])
                     for x in random_cases(domain, "matches_adopted", 2000)}
    assert outcomes >= {("confirmed",), ("dropped",), ("pending", True), ("pending", False),
                        ("match", 0), ("match", 1)}, outcomes
    reasons = set()
    for target, reach, previous, had, step in random_cases(FIRMWARE, "target_plausible_q24",
                                                           4000):
        far = cg.isqrt_u64(sum(v * v for v in target)) > reach
        jump = had and cg.dist3_q24(target, previous) > step
        reasons.add((far, bool(jump)))
    assert reasons == {(False, False), (False, True), (True, False), (True, True)}
    wide = [sum((x - y) ** 2 for x, y in zip(a, b, strict=True))
            for a, b in random_cases(WIDE, "dist3_q24", 2000)]
    assert any(s >= 1 << 64 for s in wide) and any(s < 1 << 64 for s in wide)


def test_long_frame_sequences_keep_the_states_equal(core):
    """Frames from a few values (so that repeats, confirmations and returns to the adopted
    value are frequent) on one guard state per side, n = 1, 3 and 5; the caller adopts or
    drops each confirmed value and sometimes drops a pending one; the states after every
    frame."""
    lib, ffi = core
    r = random.Random("sequence/15")
    for n in (1, 3, 5):
        alphabet = [raw_values(r, n) for _ in range(3)]
        alphabet += [near(r, v) for v in alphabet]
        py = cg.guard_state(n)
        c = ffi.new("int32_t[]", 2 * n + 2)
        confirmed = adopted = 0
        for step in range(max(2000, SAMPLES // 5)):
            raw = frame(r, r.choice(alphabet))
            craw = ffi.new("int32_t[]", list(raw))
            assert lib.matches_adopted(craw, 2, n, c) == cg.matches_adopted(list(raw), 2, n, py)
            ret = cg.confirm_raw(list(raw), 2, n, py)
            assert lib.confirm_raw(craw, 2, n, c) == ret, (n, step)
            if ret:
                confirmed += 1
                if r.random() < 0.6:
                    adopted += 1
                    cg.adopt_pending(py, n)
                    lib.adopt_pending(c, n)
                else:
                    cg.drop_pending(py, n)
                    lib.drop_pending(c, n)
            elif r.random() < 0.02:
                cg.drop_pending(py, n)
                lib.drop_pending(c, n)
            assert list(c) == py, (n, step)
        assert confirmed > 100 and adopted > 50


def test_the_check_sees_a_difference(core, monkeypatch):
    """The comparisons are not vacuous: a Python piece off by one LSB is caught."""
    isqrt = cg.isqrt_u64
    monkeypatch.setattr(cg, "isqrt_u64", lambda x: isqrt(x) + 1)
    assert mismatches(core, "dist3_q24", random_cases(FIRMWARE, "dist3_q24", 50))[1]
    assert mismatches(core, "target_plausible_q24", EDGES["target_plausible_q24"])[1]
    monkeypatch.setattr(cg, "isqrt_u64", isqrt)
    for name in GUARD:
        original = getattr(cg, name)

        def off(*args, f=original):
            ret = f(*args)
            state = args[-1] if isinstance(args[-1], list) else args[0]
            state[0] += 1
            return ret

        monkeypatch.setattr(cg, name, off)
        assert mismatches(core, name, random_cases(FIRMWARE, name, 50))[1], name
        monkeypatch.setattr(cg, name, original)


# --- the static helpers, white-box ------------------------------------------------------------

HELPER_CDEF = """
uint64_t t_isqrt_u128(uint64_t hi, uint64_t lo);
int32_t t_guard_state_len(int32_t n);
"""

HELPERS = """
uint64_t t_isqrt_u128(uint64_t hi, uint64_t lo)
{
    wide_t x;
    x.hi = hi;
    x.lo = lo;
    return isqrt_wide(x);
}
int32_t t_guard_state_len(int32_t n) { return GUARD_STATE_LEN(n); }
"""


@pytest.fixture(scope="module")
def helpers(core, tmp_path_factory):
    """command_guard.c's static helpers and the state length macro, callable."""
    lib, ffi = build_white_box(
        tmp_path_factory, "_softarm_guard_helpers", HELPER_CDEF, ("command_guard.c",), HELPERS,
        ("fixmath.c", "wide.c"))
    return lib


def test_the_state_length_is_guard_states(helpers):
    assert [helpers.t_guard_state_len(n) for n in range(N_MAX + 1)] == \
        [len(cg.guard_state(n)) for n in range(N_MAX + 1)]


def test_the_128_bit_square_root_is_the_pythons(helpers):
    """dist3_q24's root (wide.c's isqrt_wide) against the Python's isqrt_u64 (exact for any
    int) below 3 2^64 (what three squares of int32 differences reach): random values, perfect
    squares and their neighbours, the limits."""
    r = random.Random(21)
    limit = 3 * ((1 << 32) - 1) ** 2
    values = [0, 1, (1 << 64) - 1, 1 << 64, limit, (1 << 66) - 1]
    for _ in range(SAMPLES):
        if r.random() < 0.5:
            values.append(r.randint(0, limit) >> r.choice((0, 0, r.randint(0, 66))))
        else:
            root = r.randint(0, math.isqrt(limit))
            values.append(max(0, root * root + r.choice((-1, 0, 1))))
    bad = [v for v in values if helpers.t_isqrt_u128(v >> 64, v & ((1 << 64) - 1))
           != cg.isqrt_u64(v)]
    assert bad == [], f"{len(bad)} differ, e.g. {bad[:3]}"
    assert sum(v >= 1 << 64 for v in values) > SAMPLES // 10


# --- the sanitizer driver's stream ------------------------------------------------------------

class Stream(c_checks.Stream):
    """The pseudo-random stream of tests/c/stream.h (xorshift64)."""

    def i64(self) -> int:
        v = self.u64() >> (1 + self.u64() % 63)
        return -v if self.u64() & 1 else v


def stream_checksum(rounds: int) -> int:
    """The driver's checksum computed with the Python firmware."""
    g = Stream()
    total = 0
    states = [cg.guard_state(n) for n in range(9)]
    raw = [0] * 11
    for _ in range(rounds):
        n = g.u64() % 9
        first = g.u64() % 3
        for i in range(first + n):
            raw[i] = g.u64() % 3 - 1 if g.u64() % 4 else g.value()
        st = states[n]
        total += cg.matches_adopted(raw, first, n, st)
        ret = cg.confirm_raw(raw, first, n, st)
        total += ret
        if ret:
            if g.u64() % 2:
                cg.adopt_pending(st, n)
            else:
                cg.drop_pending(st, n)
        elif g.u64() % 16 == 0:
            cg.drop_pending(st, n)
        total += sum(st)
        a, b = g.values(3), g.values(3)
        total += cg.dist3_q24(a, b)
        reach = g.i64()
        had = g.value()
        step = g.i64()
        total += cg.target_plausible_q24(a, reach, b, had, step)
    return total & Stream.MASK


def test_the_stream_runs_clean_under_the_sanitizers_with_the_python_checksum(tmp_path: Path):
    out = run_driver("sanitize_command_guard", tmp_path, str(STREAM_ROUNDS))
    assert int(out) == stream_checksum(STREAM_ROUNDS)
