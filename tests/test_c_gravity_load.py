"""The C gravity feed-forward (firmware/c/gravity_load.c) against the Python firmware
(firmware/gravity_load.py, issue 18): arc_functions_q30, tip_geometry and gravity_feedforward
bit for bit, every field of the state (scratch included) compared after the call.

* The firmware domain: GravityLoadConfig for arms of 1..64 modules and every index; every
  module's broadcast tip from a constant-curvature configuration (|k| <= 8 1/m, any plane,
  s in [0.7 L, 1.3 L], a tenth straight); the own strain in the same box; the base gravity of
  norm ~9.81 m/s^2 in any direction. Every call returns GRAV_LOAD_OK and is bit-exact.
* The whole int32 range: tips, own strain, base gravity, mass and length any int32. Where
  the C returns GRAV_LOAD_OK it is bit-exact; where it returns an error code the test
  recomputes the documented domain (gravity_load.h) with the Python's own arithmetic and
  asserts the code is the one that domain gives (and, for a bad config or strain, that the
  state is untouched). Each code is reached (a far tip's, GRAV_LOAD_BAD_TIP, by the edges).
* Edge cases: the tip on the axis (radial 0), at the base, bent by pi and by 2 pi, the int32
  extremes, a far tip whose bend fixmath's atan2 makes negative (refused); the own bend on
  both sides of the series threshold and of the 4 rad limit; bad module counts and indexes.

The same checksum as the Python over the stream of tests/c/sanitize_gravity_load.c, run under
AddressSanitizer and UBSan (every int64 product and shift checked), closes it.

The arc functions are checked on their whole domain 0 <= theta < 2^27 (8 rad), the tip
geometry on any int32 tip. SOFTARM_C_SAMPLES scales the random cases (10^4 by default; the
feed-forward, O(N) in Python, takes a fifth of that).
"""

from __future__ import annotations

import math
import os
import random
from pathlib import Path

import numpy as np
import pytest
from c_checks import Stream, any_i32, q24, run_driver

from firmware import fixmath as fm
from firmware import frames, params
from firmware import gravity_load as gl
from firmware.gravity_load import GravityLoadConfig, GravityLoadState
from hil_sim import cfirmware
from host.reference.kinematics import position

SAMPLES = int(os.environ.get("SOFTARM_C_SAMPLES", "10000"))
FF_SAMPLES = max(200, SAMPLES // 5)
I32_MIN = fm.INT32_MIN
I32_MAX = fm.INT32_MAX
LENGTH = params.MODULE_LENGTH_M
SENTINEL = 0x5A5A5A5A
OK, BAD_CONFIG, BAD_STRAIN, BAD_GRAVITY, BAD_TIP = 0, 1, 2, 3, 4
#: a tip whose bend fixmath's atan2 makes negative (|p_z| >= 2^29 shifts p_xy to 0): about -2 pi
FAR_TIP = (1, 2, -1593344613)
STATE_FIELDS = GravityLoadState.__slots__


class CSide:
    """The C functions on cdata built from the Python objects."""

    def __init__(self, core) -> None:
        self.lib, self.ffi = core

    def config(self, cfg: GravityLoadConfig):
        c = self.ffi.new("struct gravity_load_config *")
        cfirmware.copy_to_c(self.ffi, c, cfg)
        return c

    def state(self):
        """A C state whose every field holds SENTINEL (what the call did not write shows)."""
        c = self.ffi.new("struct gravity_load_state *")
        self.ffi.memmove(c, bytes([0x5A]) * self.ffi.sizeof(c[0]), self.ffi.sizeof(c[0]))
        return c

    def array(self, values):
        return self.ffi.new("int32_t[]", list(values))


def sentinel_state() -> GravityLoadState:
    """A Python state holding the C sentinel's values (int32 fields 0x5A5A5A5A, int64 ones
    0x5A5A5A5A5A5A5A5A modulo their width: differences compares modulo the C width)."""
    st = GravityLoadState()
    for name in STATE_FIELDS:
        getattr(st, name)[:] = [0x5A5A5A5A5A5A5A5A] * len(getattr(st, name))
    return st


@pytest.fixture(scope="module")
def side(core):
    return CSide(core)


def raw_config(modules: int, index: int, mass: int, length: int) -> GravityLoadConfig:
    cfg = GravityLoadConfig.__new__(GravityLoadConfig)
    cfg.modules = modules
    cfg.index = index
    cfg.mass_q24 = mass
    cfg.length_q24 = length
    return cfg


def run_both(side: CSide, cfg: GravityLoadConfig, tips, u, g0) -> tuple[int, list[str], object]:
    """(the C's return code, the C-vs-Python state differences, the C state)."""
    cst = side.state()
    rc = side.lib.gravity_feedforward(side.config(cfg), cst, side.array(tips), side.array(u),
                                      side.array(g0))
    st = sentinel_state()
    if rc == OK:
        gl.gravity_feedforward(cfg, st, list(tips), list(u), list(g0))
    return rc, cfirmware.differences(side.ffi, cst, st), cst


# --- the documented domain, in the Python's arithmetic ----------------------------------------

def bend_is_negative(tips, j: int) -> bool:
    """Module j's bend 2 atan2(|p_xy|, p_z) below 0 (gravity_load.h's GRAV_LOAD_BAD_TIP)."""
    px, py, pz = tips[3 * j:3 * j + 3]
    return 2 * fm.atan2_q24(fm.isqrt_u64(px * px + py * py), pz) < 0


def expected_code(cfg: GravityLoadConfig, tips, u, g0) -> int:
    """The code gravity_load.h's domain gives these inputs, in its order of checks."""
    if not 1 <= cfg.index <= cfg.modules <= 64:
        return BAD_CONFIG
    s = cfg.length_q24 + ((cfg.length_q24 * u[2] + 4194304) >> 24)
    if not -(1 << 31) < s < 1 << 31:
        return BAD_STRAIN
    ox = (u[0] * s + 4194304) >> 24
    oy = (u[1] * s + 4194304) >> 24
    if max(abs(ox), abs(oy)) >= 1 << 26:
        return BAD_STRAIN
    if any(bend_is_negative(tips, j) for j in range(cfg.index, cfg.modules)):
        return BAD_TIP
    st = GravityLoadState()
    g = list(g0)
    for j in range(cfg.index - 1):  # the Python's planned-gravity chain, step by step
        if bend_is_negative(tips, j):
            return BAD_TIP
        gl.tip_geometry(list(tips), j, st)
        r = st.rot_q30
        g = [(r[k] * g[0] + r[3 + k] * g[1] + r[6 + k] * g[2] + 536870912) >> 30
             for k in range(3)]
        if any(not I32_MIN <= v <= I32_MAX for v in g):
            return BAD_GRAVITY
    return OK


# --- inputs -----------------------------------------------------------------------------------

def arm(r: random.Random) -> tuple[int, int]:
    modules = r.choice((r.randint(1, 8), r.randint(9, 64), 64))
    u = r.random()
    return modules, 1 if u < 0.2 else modules if u < 0.4 else r.randint(1, modules)


def cc_q(r: random.Random) -> tuple[float, float, float]:
    """(k [1/m], phi [rad], s [m]) in the default box, a tenth straight."""
    k = 0.0 if r.random() < 0.1 else r.uniform(0.0, 8.0)
    return k, r.uniform(-math.pi, math.pi), r.uniform(0.7, 1.3) * LENGTH


def tip_of(q: tuple[float, float, float]) -> list[int]:
    return [q24(float(v)) for v in position(np.array(q))]


def strain_of(q: tuple[float, float, float]) -> list[int]:
    k, phi, s = q
    return [q24(k * math.cos(phi)), q24(k * math.sin(phi)), q24(s / LENGTH - 1.0)]


def gravity(r: random.Random) -> list[int]:
    g = params.GRAVITY_M_S2 * r.uniform(0.98, 1.02)
    if r.random() < 0.1:
        return [0, 0, q24(r.choice((g, -g)))]
    v = [r.gauss(0.0, 1.0) for _ in range(3)]
    norm = math.sqrt(sum(x * x for x in v)) or 1.0
    return [q24(g * x / norm) for x in v]


def domain_case(r: random.Random):
    modules, index = arm(r)
    tips = [v for _ in range(modules) for v in tip_of(cc_q(r))]
    return GravityLoadConfig(modules=modules, index=index), tips, strain_of(cc_q(r)), gravity(r)


def wide_case(r: random.Random):
    """Any int32 tips, strain, gravity, mass and length (a valid module count and index):
    the own strain's magnitude drawn so that every code is reached."""
    modules, index = arm(r)
    cfg = raw_config(modules, index, any_i32(r), any_i32(r))
    tips = [any_i32(r) for _ in range(3 * modules)]
    u = [any_i32(r) >> r.choice((0, 4, 8)) for _ in range(3)]
    return cfg, tips, u, [any_i32(r) for _ in range(3)]


# --- the tests --------------------------------------------------------------------------------

def test_arc_functions_are_bit_exact_on_their_domain(side):
    r = random.Random("arc/18")
    edges = [0, 1, 4194303, 4194304, 4194305, (1 << 27) - 1, fm.PI_Q24, 2 * fm.PI_Q24]
    thetas = edges + [r.choice((r.randint(0, 1 << 22), r.randint(0, (1 << 27) - 1)))
                      for _ in range(SAMPLES)]
    bad = []
    for theta in thetas:
        st = sentinel_state()
        gl.arc_functions_q30(theta, st)
        cst = side.state()
        side.lib.arc_functions_q30(theta, cst)
        if cfirmware.differences(side.ffi, cst, st):
            bad.append(theta)
    assert bad == []


def test_tip_geometry_is_bit_exact_for_any_int32_tip(side):
    r = random.Random("tip/18")
    edges = [(0, 0, 0), (0, 0, 1), (0, 0, -q24(0.2)), (1, 0, 0), (0, -1, 0), (1, 1, -1),
             (I32_MAX, I32_MAX, I32_MAX), (I32_MIN, I32_MIN, I32_MIN), (I32_MIN, 0, 0),
             (0, I32_MIN, 1), (q24(0.1), 0, 0), (0, q24(0.1), -q24(0.01)), FAR_TIP]
    tips = edges + [tuple(tip_of(cc_q(r))) if k % 2 else (any_i32(r), any_i32(r), any_i32(r))
                    for k in range(SAMPLES)]
    bad = []
    refused = 0
    for tip in tips:
        st = sentinel_state()
        cst = side.state()
        rc = side.lib.tip_geometry(side.array(tip), 0, cst)
        if bend_is_negative(tip, 0):  # refused untouched
            refused += 1
        else:
            gl.tip_geometry(list(tip), 0, st)
        diff = cfirmware.differences(side.ffi, cst, st)
        if diff or rc != (BAD_TIP if bend_is_negative(tip, 0) else OK):
            bad.append((tip, rc, diff[:2]))
    assert bad == []
    assert refused >= 1


def test_the_feedforward_is_bit_exact_on_the_firmware_domain(side):
    r = random.Random("ff domain/18")
    bad = []
    for _ in range(FF_SAMPLES):
        cfg, tips, u, g0 = domain_case(r)
        rc, diff, _ = run_both(side, cfg, tips, u, g0)
        if rc != OK or diff:
            bad.append((cfg.modules, cfg.index, rc, diff[:2]))
    assert bad == []


def test_the_feedforward_on_the_whole_int32_range_is_exact_or_names_the_domain(side):
    r = random.Random("ff wide/18")
    codes = {OK: 0, BAD_STRAIN: 0, BAD_GRAVITY: 0}
    bad = []
    for _ in range(FF_SAMPLES):
        cfg, tips, u, g0 = wide_case(r)
        rc, diff, cst = run_both(side, cfg, tips, u, g0)
        want = expected_code(cfg, tips, u, g0)
        codes[rc] = codes.get(rc, 0) + 1
        if rc != want or (rc == OK and diff):
            bad.append((rc, want, diff[:2]))
        if rc == BAD_STRAIN:  # refused before anything is written
            assert cfirmware.differences(side.ffi, cst, sentinel_state()) == []
    assert bad == []
    assert min(codes[OK], codes[BAD_STRAIN], codes[BAD_GRAVITY]) >= FF_SAMPLES // 50, codes


def test_the_edge_cases_are_bit_exact_or_refused_as_documented(side):
    cfg = GravityLoadConfig(modules=4, index=3)
    length = cfg.length_q24
    straight = [0, 0, length]
    # the largest and the smallest curvature whose kappa s stays within 4 rad at s = L
    # (rounded as the Python's ox: (u s + 2^22) >> 24)
    hi = -((-((1 << 50) - (1 << 22))) // length) - 1
    lo = -((((-(1 << 26) + 1) << 24) - (1 << 22)) // -length)
    cases = [
        ([0, 0, 0] * 4, [0, 0, 0], "the tips at their bases"),
        (straight * 4, [0, 0, 0], "straight arm"),
        ([0, q24(0.1), 0] * 4, [0, 0, 0], "every module bent by pi"),
        ([0, 0, -q24(0.05)] * 4, [0, 0, 0], "every module bent by 2 pi"),
        (straight * 4, [hi, 0, 0], "own bend just under 4 rad"),
        (straight * 4, [0, lo, 0], "own bend just over -4 rad, y"),
        (straight * 4, [q24(0.25 / LENGTH) - 1, 0, 0], "own bend under the series threshold"),
        (straight * 4, [q24(0.25 / LENGTH) + 1, 0, 0], "own bend over the series threshold"),
        (straight * 4, [0, 0, I32_MIN], "own arc of -127 L"),
        (straight * 4, [0, 0, I32_MAX], "own arc of 129 L (26 m)"),
    ]
    for tips, u, label in cases:
        rc, diff, _ = run_both(side, cfg, tips, u, [0, 0, -q24(params.GRAVITY_M_S2)])
        assert (rc, diff) == (OK, []), label
    for u in ([hi + 1, 0, 0], [0, lo - 1, 0], [lo - 1, 0, 0]):
        rc, _, cst = run_both(side, cfg, straight * 4, u, [0, 0, 0])
        assert rc == BAD_STRAIN == expected_code(cfg, straight * 4, u, [0, 0, 0]), u
        assert cfirmware.differences(side.ffi, cst, sentinel_state()) == []
    # an own arc of 128 m or more: 129 modules' lengths of 1.5 m
    long = raw_config(4, 3, cfg.mass_q24, q24(1.5))
    rc, _, cst = run_both(side, long, straight * 4, [0, 0, I32_MAX], [0, 0, 0])
    assert rc == BAD_STRAIN == expected_code(long, straight * 4, [0, 0, I32_MAX], [0, 0, 0])
    assert cfirmware.differences(side.ffi, cst, sentinel_state()) == []
    # a far tip (bend made negative by atan2), distal and in the chain
    for j in (0, 3):
        tips = straight * 4
        tips[3 * j:3 * j + 3] = FAR_TIP
        assert expected_code(cfg, tips, [0, 0, 0], [0, 0, 0]) == BAD_TIP
        assert run_both(side, cfg, tips, [0, 0, 0], [0, 0, 0])[0] == BAD_TIP, j
    # the planned gravity chain leaves int32: a module whose tip is one LSB off its base
    tips = [1, 1, -1] * 4
    g0 = [I32_MAX, I32_MAX, I32_MIN]
    assert expected_code(cfg, tips, [0, 0, 0], g0) == BAD_GRAVITY
    assert run_both(side, cfg, tips, [0, 0, 0], g0)[0] == BAD_GRAVITY


def test_the_codes_and_the_module_limit_are_the_headers(side):
    assert (side.lib.GRAV_LOAD_OK, side.lib.GRAV_LOAD_BAD_CONFIG, side.lib.GRAV_LOAD_BAD_STRAIN,
            side.lib.GRAV_LOAD_BAD_GRAVITY, side.lib.GRAV_LOAD_BAD_TIP) == \
        (OK, BAD_CONFIG, BAD_STRAIN, BAD_GRAVITY, BAD_TIP)
    assert side.lib.GRAV_LOAD_MAX_MODULES == frames.MAX_MODULES


@pytest.mark.parametrize("modules, index", [(0, 1), (65, 1), (3, 0), (3, 4), (-1, -1),
                                            (I32_MAX, 1)])
def test_a_bad_module_count_or_index_is_refused_untouched(side, modules, index):
    cfg = raw_config(modules, index, q24(0.3), q24(LENGTH))
    cst = side.state()
    tips = side.array([0, 0, q24(LENGTH)] * 4)
    rc = side.lib.gravity_feedforward(side.config(cfg), cst, tips, side.array([0, 0, 0]),
                                      side.array([0, 0, 0]))
    assert rc == BAD_CONFIG
    assert cfirmware.differences(side.ffi, cst, sentinel_state()) == []


def test_the_check_sees_a_difference(side):
    """One LSB of mass more in the C's config: the comparison reports G and the moment."""
    r = random.Random("ff sensitivity/18")
    cfg = GravityLoadConfig(modules=8, index=2)
    tips = [v for _ in range(8) for v in tip_of(cc_q(r))]
    u = strain_of(cc_q(r))
    g0 = gravity(r)
    heavier = raw_config(8, 2, cfg.mass_q24 + (1 << 10), cfg.length_q24)
    cst = side.state()
    assert side.lib.gravity_feedforward(side.config(heavier), cst, side.array(tips),
                                        side.array(u), side.array(g0)) == OK
    st = sentinel_state()
    gl.gravity_feedforward(cfg, st, tips, u, g0)
    fields = {d.split("[")[0] for d in cfirmware.differences(side.ffi, cst, st)}
    assert {"h_q24", "gmat_q16"} <= fields


# --- the sanitizer driver's stream ------------------------------------------------------------

def stream_checksum(rounds: int) -> int:
    """tests/c/sanitize_gravity_load.c's checksum computed with the Python firmware (the
    return code from the documented domain, as expected_code gives it)."""
    g = Stream()
    total = 0
    for _ in range(rounds):
        st = GravityLoadState()
        gl.arc_functions_q30(g.u64() % (1 << 27), st)
        total += sum(st.arc_q30) + sum(st.sc_q30)
        tip = g.values(3)
        if bend_is_negative(tip, 0):
            total += BAD_TIP
        else:
            gl.tip_geometry(tip, 0, st)
            total += sum(st.arc_q30) + sum(st.sc_q30) + sum(st.rot_q30) + sum(st.cen_q24)
        modules = 1 + g.u64() % 64
        index = 1 + g.u64() % modules
        cfg = raw_config(modules, index, g.value(), g.value())
        tips, u, g0 = g.values(3 * modules), g.values(3), g.values(3)
        rc = expected_code(cfg, tips, u, g0)
        total += rc
        if rc == OK:
            st = GravityLoadState()
            gl.gravity_feedforward(cfg, st, tips, u, g0)
            total += sum(st.h_q24) + sum(st.g_plan_q24) + sum(st.gmat_q16)
    return total & Stream.MASK


def test_the_stream_runs_clean_under_the_sanitizers_with_the_python_checksum(tmp_path: Path):
    rounds = max(500, SAMPLES // 10)
    out = run_driver("sanitize_gravity_load", tmp_path, str(rounds))
    assert int(out) == stream_checksum(rounds)


# --- plan_chain_tip (the leader's chain of the broadcast plans) -------------------------------

def chain_both(side: CSide, tips: list[int]) -> tuple[int, list[int], list[int]]:
    """(the C's code, its tip, the Python's tip) of plan_chain_tip over the 3N tips."""
    out = side.ffi.new("int32_t[3]")
    rc = side.lib.plan_chain_tip(side.array(tips), len(tips) // 3, side.state(), out)
    ref = [0, 0, 0]
    gl.plan_chain_tip(list(tips), len(tips) // 3, GravityLoadState(), ref)
    return rc, list(out), ref


def test_plan_chain_tip_is_bit_exact_on_the_firmware_domain(side):
    """Random arms of 1..64 modules of the firmware's tips: the C's chain tip is the
    Python's, every one (and some are far from the base: the chain was summed)."""
    r = random.Random("chain domain/18")
    bad = []
    far = 0
    for _ in range(FF_SAMPLES):
        modules, _ = arm(r)
        tips = [v for _ in range(modules) for v in tip_of(cc_q(r))]
        rc, got, ref = chain_both(side, tips)
        far += abs(ref[2]) > 8 * q24(LENGTH)
        if rc != OK or got != ref:
            bad.append((modules, rc, got, ref))
    assert bad == []
    assert far > 0


def test_plan_chain_tip_on_any_int32_tip_is_exact_or_refused_as_tip_geometry(side):
    """Any int32 tips: where every module's bend is >= 0 (tip_geometry's domain) the C is the
    Python bit for bit (saturated sums included); otherwise GRAV_LOAD_BAD_TIP."""
    r = random.Random("chain wide/18")
    bad = []
    refused = 0
    for _ in range(FF_SAMPLES):
        modules = r.randint(1, 8)
        tips = [any_i32(r) for _ in range(3 * modules)]
        if r.random() < 0.2:
            tips[0:3] = FAR_TIP
        rc, got, ref = chain_both(side, tips)
        expect = BAD_TIP if any(bend_is_negative(tips, j) for j in range(modules)) else OK
        refused += rc == BAD_TIP
        if rc != expect or (rc == OK and got != ref):
            bad.append((modules, rc, expect))
    assert bad == []
    assert 0 < refused < FF_SAMPLES
