"""The C kinematics (firmware/c/linalg3.c, firmware/c/cc_kinematics.c) against the Python
firmware (issue 15): every ported function bit for bit, its return value and every output
element, on the edge cases and on 10^4 random inputs from the domain the firmware uses and
10^4 from the whole int32 range (``SOFTARM_C_SAMPLES=100000`` for 10^5 each); the static
exact-wide helpers white-box on operands of every magnitude (their guarded paths are beyond
what the public functions can reach); and the same checksum as the Python over the stream of
tests/c/sanitize_kinematics.c run under AddressSanitizer and UBSan.

The firmware's domain comes from the callers: the default law's box (|k| <= 8 1/m, s in
[0.7 L, 1.3 L]) and the paper law's safety box (|k| <= 100 1/m, s in [1 mm, 100 m]: s^2 f1'
passes int64 there), the family model's mirrored members and its arms of 1..64 modules
(firmware/family_jacobian.py, firmware/agent.py), the sensors' 17-bit quaternions and
positions within 2 s_max (firmware/node.py), formation references within s_max.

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

import pytest
from c_checks import (
    Stream,
    angle,
    any_i32,
    build_white_box,
    count_mismatches,
    i32_tuple,
    q24,
    random_cases,
    run_driver,
)

from firmware import cc_kinematics as ck
from firmware import fixmath as fm
from firmware import linalg3 as la
from firmware import params
from firmware.agent import AgentConfig
from firmware.family_jacobian import FamilyScratch, family_jacobian_q24

ROOT = Path(__file__).resolve().parents[1]
#: random inputs per function and domain (SOFTARM_C_SAMPLES overrides: 100000 for the long check)
SAMPLES = int(os.environ.get("SOFTARM_C_SAMPLES", "10000"))
#: rounds of the sanitizer driver's stream checked against the Python
STREAM_ROUNDS = max(1000, SAMPLES // 5)
I32_MIN = fm.INT32_MIN
I32_MAX = fm.INT32_MAX
Q24 = fm.Q24_ONE
Q30 = fm.Q30_ONE
PI = fm.PI_Q24
HALF_PI = fm.HALF_PI_Q24
SERIES = ck.SERIES_LIMIT_Q24
LENGTH = params.MODULE_LENGTH_M
#: what an output array holds before the call (an output the function must not touch stays so)
SENTINEL = 0x5A5A5A5A
#: the array parameters and their lengths; outputs are the ones named out*
ARRAYS = {"m9": 9, "a9": 9, "b9": 9, "jn9": 9, "r9": 9, "out9": 9, "v3": 3, "w3": 3, "p3": 3,
          "damp3_q30": 3, "free3": 3, "out3": 3}
#: every public function defined in the two modules -> its module
MODULES = {name: mod for mod in (la, ck) for name, obj in vars(mod).items()
           if inspect.isfunction(obj) and obj.__module__ == mod.__name__
           and not name.startswith("_")}


# --- calling both sides -------------------------------------------------------------------

def parameters(name: str) -> list[str]:
    return list(inspect.signature(getattr(MODULES[name], name)).parameters)


def call_py(name: str, inputs: tuple) -> tuple:
    """(return value, *output arrays) of the Python function; inputs: its non-output
    arguments in order, arrays as tuples."""
    feed = iter(inputs)
    args: list = []
    for param in parameters(name):
        if param.startswith("out"):
            args.append([SENTINEL] * ARRAYS[param])
        else:
            value = next(feed)
            args.append(list(value) if param in ARRAYS else value)
    ret = getattr(MODULES[name], name)(*args)
    return (ret, *(a for p, a in zip(parameters(name), args, strict=True) if p.startswith("out")))


def call_c(core, name: str, inputs: tuple) -> tuple:
    """The same for the C function."""
    lib, ffi = core
    feed = iter(inputs)
    args: list = []
    for param in parameters(name):
        if param.startswith("out"):
            args.append(ffi.new(f"int32_t[{ARRAYS[param]}]", [SENTINEL] * ARRAYS[param]))
        elif param in ARRAYS:
            args.append(ffi.new(f"int32_t[{ARRAYS[param]}]", list(next(feed))))
        else:
            args.append(next(feed))
    ret = getattr(lib, name)(*args)
    return (ret, *(list(a) for p, a in zip(parameters(name), args, strict=True)
                   if p.startswith("out")))


# --- inputs of the firmware's domain ------------------------------------------------------

def configuration(r: random.Random) -> tuple[int, int, int]:
    """(k, phi, s) Q24 as the laws see it: the default box, the paper law's box, straight,
    the box's limits, the family's mirrored member."""
    u = r.random()
    phi = angle(r)
    if u < 0.4:
        s = q24(r.uniform(0.7, 1.3) * LENGTH)
        k = q24(r.uniform(-8.0, 8.0))
    elif u < 0.6:  # paper law: k in +-100, s in [1 mm, 100 m]
        s = q24(math.exp(r.uniform(math.log(1e-3), math.log(100.0))))
        k = q24(r.uniform(-100.0, 100.0))
    elif u < 0.75:  # straight or nearly
        s = q24(r.uniform(0.7, 1.3) * LENGTH)
        k = r.choice((0, 0, r.randint(-200, 200)))
    else:  # at the limits of the box
        s = r.choice((q24(0.7 * LENGTH), q24(1.3 * LENGTH), q24(1e-3), q24(100.0)))
        k = r.choice((q24(8.0), -q24(8.0), q24(100.0), -q24(100.0), 0))
    if r.random() < 0.2:  # the family's mirror (-k, -phi, s)
        k, phi = -k, -phi
    return k, phi, s


def rotation_q30(r: random.Random) -> tuple[int, ...]:
    """A rotation (Q30) of a module configuration or of a sensor's 17-bit quaternion."""
    out9 = [0] * 9
    if r.random() < 0.5:
        ck.cc_rotation_q30(*configuration(r), out9)
    else:
        while la.quat_xyz_to_rot_q30(*sensor_quaternion(r), out9):
            pass
    return tuple(out9)


def sensor_quaternion(r: random.Random) -> tuple[int, int, int]:
    """(x, y, z) Q30 of a random unit quaternion quantised as the frames carry it (17 bits,
    2^-16 LSB, w >= 0 implied)."""
    g = [r.gauss(0.0, 1.0) for _ in range(4)]
    norm = math.sqrt(sum(v * v for v in g)) or 1.0
    sign = 1.0 if g[0] >= 0 else -1.0
    return tuple(min(65535, max(-65536, round(sign * v / norm * 65536))) << 14 for v in g[1:])


def vector_q24(r: random.Random, metres: float) -> tuple[int, int, int]:
    """A Q24 vector of components up to +-metres, its scale log-uniform down to 1 um."""
    scale = math.exp(r.uniform(math.log(1e-6), math.log(metres)))
    return tuple(q24(r.uniform(-scale, scale)) for _ in range(3))


def jacobian_q24(r: random.Random) -> tuple[int, ...]:
    out9 = [0] * 9
    ck.cc_jacobian_q24(*configuration(r), out9)
    return tuple(out9)


@cache
def leader_config(modules: int) -> AgentConfig:
    return AgentConfig(modules=modules, index=modules)


def leader_system(r: random.Random) -> tuple:
    """(jn9, lam_sq_q30, w3) of the leader's scaled DLS: the family Jacobian of an arm of
    1..64 modules times the column scaling and the free mask, as firmware/agent.py forms it."""
    modules = r.choice((1, 2, 3, 5, 8, 16, 32, 64))
    cfg = leader_config(modules)
    k, phi, s = configuration(r)
    jfam = [0] * 9
    tip = [0] * 3
    family_jacobian_q24(k, phi, s, modules, r.randint(0, 1), FamilyScratch(), jfam, tip)
    free = [1, 1, 1] if r.random() < 0.7 else [r.randint(0, 1) for _ in range(3)]
    jn = tuple(fm.sat32((jfam[i] * free[i % 3] * cfg.leader_col_q24[i % 3] + 8388608) >> 24)
               for i in range(9))
    target = vector_q24(r, modules * LENGTH * 1.3)
    w = tuple(fm.sat32(((tip[i] - target[i]) * cfg.leader_inv_len_q24 + 8388608) >> 24)
              for i in range(3))
    return jn, cfg.leader_lam_sq_q30, w


def o1_system(r: random.Random) -> tuple:
    """A column-scaled system of O(1) entries, often rank deficient, any damping."""
    cols = [[q24(r.uniform(-4.0, 4.0)) for _ in range(3)] for _ in range(3)]
    u = r.random()
    if u < 0.2:
        cols[r.randint(0, 2)] = [0, 0, 0]
    elif u < 0.4:
        cols[1] = list(cols[0])
    jn = tuple(cols[c][row] for row in range(3) for c in range(3))
    lam = r.choice((0, 2684355, r.randint(0, Q30), r.randint(1, 1000)))
    return jn, lam, vector_q24(r, 4.0)


def trig_inputs(r: random.Random) -> tuple[int, int, int]:
    """(theta, sin theta, cos theta): theta = k s of a configuration, an IK half angle, or
    near the series limit."""
    u = r.random()
    if u < 0.5:
        k, _, s = configuration(r)
        theta = ck.cc_theta_q24(k, s)
    elif u < 0.8:
        theta = r.randint(-2 * PI, 2 * PI)
    else:
        theta = r.choice((SERIES, -SERIES)) + r.randint(-8, 8)
    return theta, fm.q24_sin_q30(theta), fm.q24_cos_q30(theta)


def dls_inputs(r: random.Random) -> tuple:
    """(k, phi, s, damp3, v3, free3) as the agent's own DLS and the formation model see it."""
    lam2 = r.choice((0.05, r.uniform(1e-3, 1.0))) ** 2
    if r.random() < 0.7:  # the default law: lambda^2 diag(L^4, L^2, 1)
        damp = tuple(round(lam2 * LENGTH ** p * Q30) for p in (4, 2, 0))
    else:  # the paper law: lambda^2 I
        damp = (round(lam2 * Q30),) * 3
    u = r.random()
    if u < 0.6:  # a collaborative velocity c sum(...)
        v = vector_q24(r, 8.0)
    elif u < 0.85:  # the formation model's half unit vectors
        v = [0, 0, 0]
        v[r.randint(0, 2)] = 1 << 23
        v = tuple(v)
    else:
        v = tuple(r.choice((I32_MAX, I32_MIN, 0)) for _ in range(3))
    free = (1, 1, 1) if r.random() < 0.7 else tuple(r.randint(0, 1) for _ in range(3))
    return (*configuration(r), damp, v, free)


def ik_inputs(r: random.Random) -> tuple:
    """(p3, r9, phi_hint) of the node's pose IK: an exact pose of a configuration (hint near
    or opposite its phi), or a sensor sample (17-bit quaternion, |p| <= 2 s_max, p_z > 0)."""
    if r.random() < 0.6:
        k, phi, s = configuration(r)
        p3 = [0] * 3
        r9 = [0] * 9
        ck.cc_tip_q24(k, phi, s, p3)
        ck.cc_rotation_q30(k, phi, s, r9)
        hint = fm.wrap_angle_q24(phi + r.choice((0, PI)) + r.randint(-HALF_PI, HALF_PI))
        return tuple(p3), tuple(r9), hint
    while True:
        p = vector_q24(r, 2 * 1.3 * LENGTH)
        if p[2] > 0:
            break
    return p, rotation_q30(r), angle(r)


def ik_position_inputs(r: random.Random) -> tuple:
    """(p3, phi_hint): a configuration's tip, a formation reference within s_max, or a tip
    on (or within a few LSB of) the axis; hints from a branch hint, 0 or any angle."""
    u = r.random()
    if u < 0.5:
        k, phi, s = configuration(r)
        p3 = [0] * 3
        ck.cc_tip_q24(k, phi, s, p3)
        p = tuple(p3)
    elif u < 0.8:
        p = vector_q24(r, 1.3 * LENGTH)
    else:
        p = (r.randint(-24, 24), r.randint(-24, 24), q24(r.uniform(-0.3, 0.3)))
    return p, r.choice((0, angle(r), r.randint(-HALF_PI, HALF_PI)))


def flags(r: random.Random) -> tuple[int, int, int]:
    return tuple(r.randint(0, 1) for _ in range(3))


#: name -> inputs from the firmware's domain
FIRMWARE = {
    "mat3_vec_q30_q24": lambda r: (rotation_q30(r), vector_q24(r, 64 * 1.3 * LENGTH)),
    "mat3t_vec_q30_q24": lambda r: (rotation_q30(r), vector_q24(r, 2 * 64 * 1.3 * LENGTH)),
    "mat3_mul_q30_qn": lambda r: (rotation_q30(r), r.choice(
        (rotation_q30, jacobian_q24, i32_tuple(9)))(r)),
    "dls3_solve_q24": lambda r: (leader_system if r.random() < 0.5 else o1_system)(r),
    "quat_xyz_to_rot_q30": lambda r: r.choice((
        sensor_quaternion,
        lambda g: tuple(g.randint(-65536, 65535) << 14 for _ in range(3)),  # any 17-bit one
        lambda g: tuple(round(v * (1 + g.uniform(-3e-4, 3e-4))) for v in sensor_quaternion(g)),
    ))(r),
    "cc_f1_q30": trig_inputs,
    "cc_f2_q30": trig_inputs,
    "cc_f1p_q30": lambda r: (lambda t, sn, c: (t, sn, ck.cc_f1_q30(t, sn, c)))(*trig_inputs(r)),
    "cc_f2p_q30": lambda r: (lambda t, sn, c: (t, c, ck.cc_f2_q30(t, sn, c)))(*trig_inputs(r)),
    "cc_theta_q24": lambda r: (lambda k, phi, s: (k, s))(*configuration(r)),
    "cc_tip_q24": configuration,
    "cc_rotation_q30": configuration,
    "cc_jacobian_q24": configuration,
    "cc_dls_solve_q24": dls_inputs,
    "cc_ik_q24": ik_inputs,
    "cc_ik_position_q24": ik_position_inputs,
}

#: name -> inputs from the whole int32 range (free3 stays 0/1: flags)
WIDE = {
    "mat3_vec_q30_q24": lambda r: (i32_tuple(9)(r), i32_tuple(3)(r)),
    "mat3t_vec_q30_q24": lambda r: (i32_tuple(9)(r), i32_tuple(3)(r)),
    "mat3_mul_q30_qn": lambda r: (i32_tuple(9)(r), i32_tuple(9)(r)),
    "dls3_solve_q24": lambda r: (i32_tuple(9)(r), any_i32(r), i32_tuple(3)(r)),
    "quat_xyz_to_rot_q30": lambda r: tuple(any_i32(r) >> r.randint(0, 2) for _ in range(3)),
    "cc_f1_q30": i32_tuple(3),
    "cc_f2_q30": i32_tuple(3),
    "cc_f1p_q30": i32_tuple(3),
    "cc_f2p_q30": i32_tuple(3),
    "cc_theta_q24": i32_tuple(2),
    "cc_tip_q24": i32_tuple(3),
    "cc_rotation_q30": i32_tuple(3),
    "cc_jacobian_q24": i32_tuple(3),
    "cc_dls_solve_q24": lambda r: (*i32_tuple(3)(r), i32_tuple(3)(r), i32_tuple(3)(r),
                                   flags(r)),
    "cc_ik_q24": lambda r: (i32_tuple(3)(r), i32_tuple(9)(r), any_i32(r)),
    "cc_ik_position_q24": lambda r: (i32_tuple(3)(r), any_i32(r)),
}


# --- edge cases ---------------------------------------------------------------------------

K_EDGE = (0, 1, -1, q24(8.0), -q24(8.0), q24(100.0), -q24(100.0), Q24, I32_MAX, I32_MIN)
PHI_EDGE = (0, PI, -PI, PI - 1, -PI + 1, HALF_PI, -HALF_PI, 2 * PI, I32_MAX, I32_MIN)
S_EDGE = (0, 1, q24(0.7 * LENGTH), q24(1.3 * LENGTH), q24(1e-3), q24(100.0), SERIES,
          SERIES - 1, -q24(0.2), I32_MAX, I32_MIN)
THETA_EDGE = (0, 1, -1, SERIES - 1, -SERIES + 1, SERIES, -SERIES, PI, -PI, 2 * PI, -2 * PI,
              I32_MAX, I32_MIN)
UNIT_EDGE = (0, Q30, -Q30, 1, -1, I32_MAX, I32_MIN)
HINT_EDGE = (0, PI, -PI, PI - 1, -PI + 1, HALF_PI, HALF_PI + 1, -HALF_PI - 1, I32_MAX, I32_MIN)
IDENTITY = (Q30, 0, 0, 0, Q30, 0, 0, 0, Q30)
FLAGS = ((1, 1, 1), (0, 0, 0), (1, 0, 1), (0, 1, 0), (1, 1, 0), (0, 1, 1))


def rotation_of(k: int, phi: int, s: int) -> tuple[int, ...]:
    out9 = [0] * 9
    ck.cc_rotation_q30(k, phi, s, out9)
    return tuple(out9)


def tip_of(k: int, phi: int, s: int) -> tuple[int, ...]:
    out3 = [0] * 3
    ck.cc_tip_q24(k, phi, s, out3)
    return tuple(out3)


def quaternion_boundary() -> list[tuple[int, int, int]]:
    """x around |x|^2 = 1 + 2^-14 in Q30 (the last accepted and the first rejected), alone
    and split over the axes."""
    x = fm.isqrt_u64((Q30 + (1 << 16)) << 30)
    cases = []
    for d in range(-3, 4):
        cases += [(x + d, 0, 0), (0, -(x + d), 0), (0, 0, x + d)]
    y = fm.isqrt_u64(((Q30 + (1 << 16)) << 30) // 3)
    cases += [(y + d, y, -y) for d in range(-3, 4)]
    return cases


def edges() -> dict[str, list[tuple]]:
    kps = [(k, phi, s) for k in K_EDGE for phi in PHI_EDGE for s in S_EDGE]
    kps += [(Q24, phi, s) for phi in (0, PI) for s in (SERIES - 1, SERIES, SERIES + 1)]
    trig = [(t, sn, c) for t in THETA_EDGE for sn in UNIT_EDGE for c in UNIT_EDGE]
    trig += [(t, fm.q24_sin_q30(t), fm.q24_cos_q30(t)) for t in THETA_EDGE]
    vectors = [(0, 0, 0), (Q24, -Q24, Q24), (I32_MAX,) * 3, (I32_MIN,) * 3,
               (I32_MAX, I32_MIN, I32_MAX)]
    matrices = [IDENTITY, (0,) * 9, (I32_MAX,) * 9, (I32_MIN,) * 9, (Q30, I32_MIN) * 4 + (1,),
                rotation_of(q24(8.0), PI, q24(0.2)), rotation_of(q24(3.0), -PI + 1, q24(1.0))]
    jns = [(0,) * 9, tuple(Q24 * (i % 4 == 0) for i in range(9)), (Q24,) * 9,
           (Q24, Q24, 0, Q24, Q24, 0, 0, 0, Q24), (I32_MAX,) * 9, (I32_MIN,) * 9,
           (I32_MAX, I32_MIN, 0) * 3, (I32_MIN, 0, 0, 0, 1, 0, 0, 0, I32_MAX)]
    lams = (0, 1, 2684355, Q30, I32_MAX, I32_MIN, -2684355)
    damps = [(0, 0, 0), (2684355 // 566, 2684355 // 24, 2684355), (I32_MAX,) * 3, (I32_MIN,) * 3]
    small_kps = [(k, phi, s) for k in (0, q24(8.0), -q24(100.0), I32_MIN)
                 for phi in (0, PI, -PI + 1, I32_MAX) for s in S_EDGE[:6] + (I32_MAX,)]
    straight = q24(0.2)
    ik_p = [(0, 0, 0), (0, 0, straight), (0, 0, -straight), (I32_MAX,) * 3, (I32_MIN,) * 3,
            tip_of(q24(8.0), PI, q24(0.2)), tip_of(-q24(15.0), -PI + 1, q24(0.2))]
    sin_edge = ck.STRAIGHT_SIN_Q30
    ik_r = [IDENTITY, (0,) * 9, (Q30, 0, 0, 0, -Q30, 0, 0, 0, -Q30), (I32_MIN,) * 9,
            (I32_MAX,) * 9, (0, 0, sin_edge, 0, 0, 0, 0, 0, Q30),
            (0, 0, sin_edge - 1, 0, 0, 0, 0, 0, Q30), (0, 0, 0, 0, 0, -sin_edge, 0, 0, -Q30),
            rotation_of(q24(8.0), PI, q24(0.2)), rotation_of(q24(15.0), -PI + 1, q24(0.2)),
            rotation_of(q24(15.7), HALF_PI, q24(0.2))]
    axis = [(x, y, z) for x in (0, 11, 12, 15, 16, -16) for y in (0, 11, 12, -1)
            for z in (0, straight, -straight, I32_MIN)]
    axis += [(q24(0.1), 0, 0), (0, -q24(0.1), 0), (0, 0, -1), (I32_MAX,) * 3, (I32_MIN,) * 3,
             (I32_MIN, I32_MIN, 0), tip_of(q24(8.0), PI, q24(0.2))]
    return {
        "mat3_vec_q30_q24": [(m, v) for m in matrices for v in vectors],
        "mat3t_vec_q30_q24": [(m, v) for m in matrices for v in vectors],
        "mat3_mul_q30_qn": [(a, b) for a in matrices for b in matrices + jns],
        "dls3_solve_q24": [(j, lam, w) for j in jns for lam in lams for w in vectors],
        "quat_xyz_to_rot_q30": [(x, y, z) for x in UNIT_EDGE + (Q30 >> 1,)
                                for y in UNIT_EDGE + (Q30 >> 1,) for z in UNIT_EDGE[:3]]
        + quaternion_boundary(),
        "cc_f1_q30": trig,
        "cc_f2_q30": trig,
        "cc_f1p_q30": trig,
        "cc_f2p_q30": trig,
        "cc_theta_q24": [(k, s) for k in K_EDGE for s in S_EDGE],
        "cc_tip_q24": kps,
        "cc_rotation_q30": kps,
        "cc_jacobian_q24": kps,
        "cc_dls_solve_q24": [(*q, d, v, f) for q in small_kps for d in damps
                             for v in [*vectors[:3], (1 << 23, 0, 0)] for f in FLAGS[:4]],
        "cc_ik_q24": [(p, r9, h) for p in ik_p for r9 in ik_r for h in HINT_EDGE],
        "cc_ik_position_q24": [(p, h) for p in axis for h in HINT_EDGE],
    }


EDGES = edges()


def mismatches(core, name: str, cases) -> tuple[int, list[tuple]]:
    """(inputs compared, the inputs where C and Python differ)."""
    return count_mismatches(lambda inputs: call_c(core, name, inputs),
                            lambda inputs: call_py(name, inputs), cases)


def test_every_function_of_the_two_modules_is_covered():
    assert sorted(MODULES) == sorted(FIRMWARE) == sorted(WIDE) == sorted(EDGES)
    assert len(MODULES) == 16


@pytest.mark.parametrize("name", sorted(FIRMWARE))
def test_c_is_bit_exact_on_the_edge_cases(core, name: str):
    count, bad = mismatches(core, name, EDGES[name])
    assert bad == [], f"{name}: {len(bad)} of {count} differ, e.g. {bad[:3]}"


@pytest.mark.parametrize("name", sorted(FIRMWARE))
def test_c_is_bit_exact_on_the_firmware_domain(core, name: str):
    count, bad = mismatches(core, name, random_cases(FIRMWARE, name, SAMPLES))
    assert bad == [], f"{name}: {len(bad)} of {count} differ, e.g. {bad[:3]}"


@pytest.mark.parametrize("name", sorted(WIDE))
def test_c_is_bit_exact_on_the_whole_int32_range(core, name: str):
    count, bad = mismatches(core, name, random_cases(WIDE, name, SAMPLES))
    assert bad == [], f"{name}: {len(bad)} of {count} differ, e.g. {bad[:3]}"


def test_the_random_inputs_reach_the_branches(core):
    """The firmware domain holds straight and bent poses for both IKs, both branches of
    quat_xyz_to_rot_q30, and (the paper law's box) Jacobians whose s^2 f1' passes int64."""
    r = random.Random(3)
    ik = {call_py("cc_ik_q24", ik_inputs(r))[0] for _ in range(2000)}
    ik_pos = {call_py("cc_ik_position_q24", ik_position_inputs(r))[0] for _ in range(2000)}
    quat = {call_py("quat_xyz_to_rot_q30", FIRMWARE["quat_xyz_to_rot_q30"](r))[0]
            for _ in range(2000)}
    assert ik == ik_pos == {ck.IK_OK, ck.IK_STRAIGHT} and quat == {0, 1}
    wide = 0
    for _ in range(2000):
        k, _, s = configuration(r)
        theta = ck.cc_theta_q24(k, s)
        st, ct = fm.q24_sin_q30(theta), fm.q24_cos_q30(theta)
        f1p = ck.cc_f1p_q30(theta, st, ck.cc_f1_q30(theta, st, ct))
        wide += abs(((s * s + 8388608) >> 24) * f1p) >= 1 << 63
    assert wide > 0


def test_the_check_sees_a_difference(core, monkeypatch):
    """The comparison is not vacuous: a Python helper off by one LSB is caught."""
    f2 = ck.cc_f2_q30
    monkeypatch.setattr(ck, "cc_f2_q30", lambda t, sn, c: f2(t, sn, c) + 1)
    assert mismatches(core, "cc_tip_q24", random_cases(FIRMWARE, "cc_tip_q24", 100))[1]
    wide = la.div_wide_q
    monkeypatch.setattr(la, "div_wide_q", lambda n, d, q: wide(n, d, q) + 1)
    assert mismatches(core, "dls3_solve_q24", random_cases(FIRMWARE, "dls3_solve_q24", 100))[1]


# --- the static wide helpers, white-box -------------------------------------------------

#: the static helpers of the two sources, wrapped (in one translation unit with them)
HELPER_CDEF = """
int32_t t_div_q_i64(int64_t a, int64_t b, int n);
int64_t t_mul_shr(int64_t a, int64_t b, int n);
int64_t t_dot2_shr(int64_t a, int64_t b, int64_t c, int64_t d, int n);
int32_t t_div_wide_q30(int64_t a, int64_t b, int64_t c, int64_t d, int64_t e);
int64_t t_dot3_shr(int32_t a0, int32_t b0, int32_t a1, int32_t b1, int32_t a2, int32_t b2, int n);
int64_t t_mul_shr24(int32_t a, int64_t b);
"""
HELPERS = """
int32_t t_div_q_i64(int64_t a, int64_t b, int n) { return div_q_i64(a, b, n); }
int64_t t_mul_shr(int64_t a, int64_t b, int n) { return mul_shr(a, b, n); }
int64_t t_dot2_shr(int64_t a, int64_t b, int64_t c, int64_t d, int n)
{ return dot2_shr(a, b, c, d, n); }
int32_t t_div_wide_q30(int64_t a, int64_t b, int64_t c, int64_t d, int64_t e)
{ return div_wide_q30_wide(wide_mul(a, b), wide_add(wide_mul(c, d), wide_mul(e, Q30_ONE))); }
int64_t t_dot3_shr(int32_t a0, int32_t b0, int32_t a1, int32_t b1, int32_t a2, int32_t b2,
                   int n) { return dot3_shr(a0, b0, a1, b1, a2, b2, n); }
int64_t t_mul_shr24(int32_t a, int64_t b) { return mul_shr24(a, b); }
"""


@pytest.fixture(scope="module")
def helpers(core, tmp_path_factory):
    """The static helpers of cc_kinematics.c and linalg3.c, callable: their wide paths guard
    against intermediates that the configurations the laws reach never produce, so the
    public functions' tests cannot show that those paths are right."""
    lib, ffi = build_white_box(
        tmp_path_factory, "_softarm_kinematics_helpers", HELPER_CDEF,
        ("cc_kinematics.c", "linalg3.c"), HELPERS, ("fixmath.c", "wide.c"))
    return lib


def any_i64(r: random.Random) -> int:
    """An int64 of any magnitude (log-uniform), a tenth of them an extreme."""
    if r.random() < 0.1:
        return r.choice((0, 1, -1, (1 << 63) - 1, -(1 << 63), 1 << 32, -(1 << 62)))
    return r.randint(-(1 << 63), (1 << 63) - 1) >> r.randint(0, 63)


def fits64(v: int) -> bool:
    return -(1 << 63) <= v < 1 << 63


def helper_cases(r: random.Random) -> dict[str, tuple]:
    """One input per helper, and the Python result it must give (None: outside the helper's
    domain, the result would not fit)."""
    a, b, c, d, e = (any_i64(r) for _ in range(5))
    n = r.randint(1, 63)
    m = r.randint(0, 32)
    x = tuple(any_i32(r) for _ in range(6))
    k = r.randint(1, 30)
    w = r.randint(-(1 << 55), 1 << 55) >> r.randint(0, 55)
    mul = (a * b + (1 << (n - 1))) >> n
    dot2 = (a * b + c * d + (1 << (n - 1))) >> n
    return {
        "t_div_q_i64": ((a, b, m), fm.div_q(a, b, m)),
        "t_mul_shr": ((a, b, n), mul if fits64(mul) else None),
        "t_dot2_shr": ((a, b, c, d, n), dot2 if fits64(dot2) else None),
        "t_div_wide_q30": ((a, b, c, d, e), fm.div_wide_q(a * b, c * d + (e << 30), 30)),
        "t_dot3_shr": ((*x, k), (x[0] * x[1] + x[2] * x[3] + x[4] * x[5] + (1 << (k - 1))) >> k),
        "t_mul_shr24": ((x[0], w), (x[0] * w + 8388608) >> 24),
    }


def test_the_wide_helpers_are_exact(helpers):
    """Each exact wide form against the Python's unbounded ints, on operands of every
    magnitude (products up to 2^126): the 96-bit division of div_q_i64, div_wide_q's
    normalisation of a 128-bit denominator, the 128-bit sums of products."""
    r = random.Random(15)
    checked = dict.fromkeys(helper_cases(r), 0)
    bad = []
    for _ in range(SAMPLES):
        for name, (args, want) in helper_cases(r).items():
            if want is not None:
                checked[name] += 1
                if getattr(helpers, name)(*args) != want:
                    bad.append((name, args))
    assert bad == [], f"{len(bad)} differ, e.g. {bad[:3]}"
    assert min(checked.values()) > SAMPLES // 4, checked


# --- the sanitizer driver's stream --------------------------------------------------------

def stream_checksum(rounds: int) -> int:
    """The driver's checksum computed with the Python firmware."""
    g = Stream()
    total = 0
    out3 = [0] * 3
    out9 = [0] * 9
    rot9 = [0] * 9
    for _ in range(rounds):
        m9, b9, v3, w3 = g.values(9), g.values(9), g.values(3), g.values(3)
        la.mat3_vec_q30_q24(m9, v3, out3)
        total += sum(out3)
        la.mat3t_vec_q30_q24(m9, v3, out3)
        total += sum(out3)
        la.mat3_mul_q30_qn(m9, b9, out9)
        total += sum(out9)
        la.dls3_solve_q24(b9, g.value(), w3, out3)
        total += sum(out3)
        x, y, z = g.values(3)
        out9 = [0] * 9
        total += la.quat_xyz_to_rot_q30(x, y, z, out9) + sum(out9)
        theta, sn, cs, f = g.values(4)
        total += ck.cc_f1_q30(theta, sn, cs) + ck.cc_f2_q30(theta, sn, cs)
        total += ck.cc_f1p_q30(theta, sn, f) + ck.cc_f2p_q30(theta, cs, f)
        k, phi, s = g.values(3)
        total += ck.cc_theta_q24(k, s)
        ck.cc_tip_q24(k, phi, s, out3)
        total += sum(out3)
        ck.cc_rotation_q30(k, phi, s, rot9)
        total += sum(rot9)
        ck.cc_jacobian_q24(k, phi, s, out9)
        total += sum(out9)
        damp3 = g.values(3)
        free3 = [g.u64() & 1 for _ in range(3)]
        ck.cc_dls_solve_q24(k, phi, s, damp3, v3, out3, free3)
        total += sum(out3)
        p3 = g.values(3)
        hint = g.value()
        r9 = rot9 if g.u64() & 1 else m9
        total += ck.cc_ik_q24(p3, r9, hint, out3) + sum(out3)
        total += ck.cc_ik_position_q24(p3, hint, out3) + sum(out3)
    return total & Stream.MASK


def test_the_stream_runs_clean_under_the_sanitizers_with_the_python_checksum(tmp_path: Path):
    out = run_driver("sanitize_kinematics", tmp_path, str(STREAM_ROUNDS))
    assert int(out) == stream_checksum(STREAM_ROUNDS)
