"""The C gravity-compensated step (firmware/c/gravity_control.c) against the Python firmware
(firmware/gravity_control.py, issue 18): grav_step, gravity_state_reset and chamber_pressures
(the Python's _chamber_pressures, shared with dyn_step) bit for bit, every state field after
every call.

* The firmware domain: GravityConfig with the default gains and varied ones (rates, gains,
  cutoffs, the swing damping, integral limits); strains of configurations in the default box
  (|k| <= 8 1/m, s in [0.7 L, 1.3 L]) for the reference and the measurement (equal, near or
  unrelated); the IMU's and the planned gravity of norm ~9.81 m/s^2 (the same, tilted a
  little, or unrelated); G as firmware/gravity_load.py makes it for random arms of 1..16
  modules, or drawn within +-20 kg m; states as the step leaves them.
* The whole int32 range: every config field, state field and input any int32.
* Trajectories: consecutive steps on an evolving state (the measurement following the
  pressures through a first-order plant), the states equal after every step.
* Edges: chambers saturated high and low (the integral frozen), a zero period, the cross
  product and the G g sum at the int32 extremes, and the two documented differences
  (gravity_control.h: saturated_steps sticks at INT32_MAX; integral_limit_q30 = INT32_MIN
  stores INT32_MAX where the Python stores 2^31), each checked against the Python with that
  saturation.
* The same checksum as the Python over the stream of tests/c/sanitize_gravity_control.c run
  under AddressSanitizer and UBSan (every int64 product and shift checked).

SOFTARM_C_SAMPLES scales the random cases (10^4 per domain by default).
"""

from __future__ import annotations

import math
import os
import random
from functools import cache
from pathlib import Path

import pytest
from c_checks import Stream, angle, any_i32, q24, run_driver

from firmware import dynamic_control as dc
from firmware import fixmath as fm
from firmware import gravity_load as gl
from firmware import params
from firmware.gravity_control import GravityConfig, GravityState, grav_step
from hil_sim import cfirmware

SAMPLES = int(os.environ.get("SOFTARM_C_SAMPLES", "10000"))
TRAJECTORY_STEPS = 2000
I32_MIN = fm.INT32_MIN
I32_MAX = fm.INT32_MAX
LENGTH = params.MODULE_LENGTH_M
CONFIG_FIELDS = GravityConfig.__slots__
STATE_FIELDS = GravityState.__slots__
CONFIG_ARRAYS = ("kp_q12", "kd_q12", "ki_q12", "integral_limit_q30")
STATE_ARRAYS = ("integral_q30", "deriv_q24", "prev_u_q24", "tilt_rate_q24", "prev_tilt_q24",
                "tilt_q24", "pressure_kpa_q16", "load_q12")
CHAMBER_FIELDS = ("p_min_q16", "p_max_q16", "p_bias_q16", "a_inv_f_q16", "a_inv_my1_q16",
                  "a_inv_my23_q16", "a_inv_mx_q16")
G_DOWN = (0, 0, -q24(params.GRAVITY_M_S2))


# --- both sides -------------------------------------------------------------------------------

def raw_config(values: dict) -> GravityConfig:
    """A GravityConfig holding the given integers as they are (no conversion, no checks)."""
    cfg = GravityConfig.__new__(GravityConfig)
    for name in CONFIG_FIELDS:
        setattr(cfg, name, list(values[name]) if name in CONFIG_ARRAYS else values[name])
    return cfg


def config_values(cfg: GravityConfig) -> dict:
    return {n: getattr(cfg, n) for n in CONFIG_FIELDS}


def make_state(values: dict) -> GravityState:
    st = GravityState()
    for name in STATE_FIELDS:
        setattr(st, name, list(values[name]) if name in STATE_ARRAYS else values[name])
    return st


def state_values(st: GravityState) -> dict:
    return {n: tuple(getattr(st, n)) if n in STATE_ARRAYS else getattr(st, n)
            for n in STATE_FIELDS}


class CSide:
    """grav_step on cdata built from the Python objects."""

    def __init__(self, core) -> None:
        self.lib, self.ffi = core

    def config(self, cfg: GravityConfig):
        c = self.ffi.new("struct gravity_config *")
        cfirmware.copy_to_c(self.ffi, c, cfg)
        return c

    def state(self, st: GravityState):
        c = self.ffi.new("struct gravity_state *")
        cfirmware.copy_to_c(self.ffi, c, st)
        return c

    def array(self, values):
        return self.ffi.new("int32_t[]", list(values))


@pytest.fixture(scope="module")
def side(core):
    return CSide(core)


def step_mismatch(side: CSide, case: tuple) -> list[str]:
    """The differences of the states after one step from the same config, state and inputs."""
    cfg, values, u_ref, u_meas, g_imu, g_plan, gmat = case
    cst = side.state(make_state(values))
    side.lib.grav_step(side.config(cfg), cst, side.array(u_ref), side.array(u_meas),
                       side.array(g_imu), side.array(g_plan), side.array(gmat))
    st = make_state(values)
    grav_step(cfg, st, list(u_ref), list(u_meas), list(g_imu), list(g_plan), list(gmat))
    return cfirmware.differences(side.ffi, cst, st)


# --- the firmware domain -----------------------------------------------------------------------

def random_config(r: random.Random) -> GravityConfig:
    if r.random() < 0.4:
        return GravityConfig()
    return GravityConfig(
        rate_hz=r.choice((1000.0, 1000.0, 500.0, 2000.0, 250.0)),
        kp_scale=r.uniform(0.02, 1.0), kd_s=r.uniform(0.0, 0.05),
        kd_axial_s=r.uniform(0.0, 0.01), ki_per_s=r.choice((0.0, r.uniform(0.0, 1.0))),
        derivative_cutoff_hz=r.uniform(5.0, 200.0), kd_sky_s=r.uniform(0.0, 0.3),
        sky_cutoff_hz=r.uniform(0.5, 20.0), sky_own=r.choice((0.0, r.uniform(0.0, 2.0))),
        integral_limit_nm=r.uniform(0.5, 50.0), integral_limit_n=r.uniform(50.0, 5000.0))


@cache
def config_pool() -> tuple[GravityConfig, ...]:
    r = random.Random("gravity configs/18")
    return tuple(random_config(r) for _ in range(200))


@cache
def gmat_pool() -> tuple[tuple[int, ...], ...]:
    """G of random arms of 1..16 modules, every index, from the Python feed-forward."""
    r = random.Random("gravity G/18")
    out = []
    for _ in range(60):
        n = r.randint(1, 16)
        cfg = gl.GravityLoadConfig(modules=n, index=r.randint(1, n))
        tips = []
        for _ in range(n):
            k, phi, s = r.uniform(0.0, 6.0), r.uniform(-math.pi, math.pi), LENGTH
            t = k * s
            ch = s * (1.0 - math.cos(t)) / t if t > 0 else 0.0
            tips += [q24(math.sin(phi) * ch), q24(-math.cos(phi) * ch),
                     q24(s * math.sin(t) / t if t > 0 else s)]
        st = gl.GravityLoadState()
        gl.gravity_feedforward(cfg, st, tips, list(box_strain(r)), list(G_DOWN))
        out.append(tuple(st.gmat_q16))
    return tuple(out)


def box_strain(r: random.Random) -> tuple[int, int, int]:
    k = 0 if r.random() < 0.1 else q24(r.uniform(-8.0, 8.0))
    out3 = [0, 0, 0]
    dc.cc_strain_q24(k, angle(r), q24(r.uniform(0.7, 1.3) * LENGTH),
                     q24(1.0 / LENGTH), out3)
    return tuple(out3)


def measured(r: random.Random, ref: tuple) -> tuple:
    u = r.random()
    if u < 0.15:
        return ref
    if u < 0.7:
        scale = r.choice((16, 1 << 10, 1 << 16, 1 << 20))
        return tuple(v + r.randint(-scale, scale) for v in ref)
    return box_strain(r)


def gravity(r: random.Random) -> tuple[int, int, int]:
    g = params.GRAVITY_M_S2 * r.uniform(0.98, 1.02)
    v = [r.gauss(0.0, 1.0) for _ in range(3)]
    norm = math.sqrt(sum(x * x for x in v)) or 1.0
    return tuple(q24(g * x / norm) for x in v)


def tilted(r: random.Random, g: tuple) -> tuple:
    """g itself, g tilted by up to ~0.05 rad, or another direction."""
    u = r.random()
    if u < 0.2:
        return g
    if u < 0.8:
        return tuple(v + q24(r.uniform(-0.5, 0.5)) for v in g)
    return gravity(r)


def domain_state(r: random.Random, cfg: GravityConfig) -> dict:
    lim = cfg.integral_limit_q30
    return {
        "integral_q30": tuple(r.choice((x, -x)) if r.random() < 0.1 else r.randint(-x, x)
                              for x in lim),
        "deriv_q24": tuple(q24(r.uniform(-1.0, 1.0) * r.choice((0.01, 1.0, 20.0)))
                           for _ in range(3)),
        "prev_u_q24": box_strain(r),
        "tilt_rate_q24": tuple(q24(r.uniform(-0.5, 0.5)) for _ in range(2)),
        "prev_tilt_q24": tuple(q24(r.uniform(-0.1, 0.1)) for _ in range(2)),
        "tilt_q24": tuple(any_i32(r) for _ in range(2)),
        "primed": r.randint(0, 1),
        "pressure_kpa_q16": tuple(r.randint(cfg.p_min_q16, cfg.p_max_q16) for _ in range(3)),
        "load_q12": tuple(any_i32(r) for _ in range(3)),
        "saturated_steps": r.choice((0, r.randint(0, 100), r.randint(0, 1 << 20))),
    }


def domain_case(r: random.Random) -> tuple:
    cfg = r.choice(config_pool())
    ref = box_strain(r)
    g_plan = gravity(r)
    gmat = r.choice(gmat_pool()) if r.random() < 0.5 else \
        tuple(r.randint(-20 << 16, 20 << 16) for _ in range(9))
    return (cfg, domain_state(r, cfg), ref, measured(r, ref), tilted(r, g_plan), g_plan, gmat)


# --- the whole int32 range ---------------------------------------------------------------------

def triple(r: random.Random, n: int = 3) -> tuple:
    return tuple(any_i32(r) for _ in range(n))


def wide_case(r: random.Random) -> tuple:
    """Every field any int32 but the two documented values (integral_limit_q30 = INT32_MIN,
    saturated_steps = INT32_MAX)."""
    cfg = raw_config({n: tuple(max(v, I32_MIN + 1) for v in triple(r)) if
                      n == "integral_limit_q30" else triple(r) if n in CONFIG_ARRAYS
                      else any_i32(r) for n in CONFIG_FIELDS})
    state = {n: triple(r, 2 if "tilt" in n else 3) if n in STATE_ARRAYS else any_i32(r)
             for n in STATE_FIELDS}
    state["saturated_steps"] = min(state["saturated_steps"], I32_MAX - 1)
    return (cfg, state, triple(r), triple(r), triple(r), triple(r), triple(r, 9))


# --- the tests ----------------------------------------------------------------------------------

@pytest.mark.parametrize("draw", [domain_case, wide_case], ids=["firmware", "int32"])
def test_grav_step_is_bit_exact(side, draw):
    r = random.Random(f"grav step {draw.__name__}/18")
    bad = []
    for _ in range(SAMPLES):
        case = draw(r)
        diff = step_mismatch(side, case)
        if diff:
            bad.append(diff[:3])
    assert bad == []


def test_the_firmware_domain_reaches_the_branches():
    """Saturated and unsaturated steps, primed and unprimed, integrals that move."""
    r = random.Random("grav step domain_case/18")
    seen = {"saturated": 0, "free": 0, "unprimed": 0, "integrated": 0}
    for _ in range(2000):
        cfg, values, u_ref, u_meas, g_imu, g_plan, gmat = domain_case(r)
        st = make_state(values)
        grav_step(cfg, st, list(u_ref), list(u_meas), list(g_imu), list(g_plan), list(gmat))
        seen["saturated" if st.saturated_steps > values["saturated_steps"] else "free"] += 1
        seen["unprimed"] += values["primed"] == 0
        seen["integrated"] += tuple(st.integral_q30) != values["integral_q30"]
    assert min(seen.values()) >= 100, seen


def zero_state() -> dict:
    return state_values(GravityState())


def test_the_edge_cases_are_bit_exact(side):
    cfg = GravityConfig()
    straight = (0, 0, 0)
    bent = (q24(4.0), q24(-3.0), q24(0.1))
    primed = dict(zero_state(), primed=1, prev_u_q24=(q24(1.0), 0, 0))
    big = (1 << 20,) * 9
    extreme_g = (I32_MIN, I32_MIN, I32_MIN)
    cases = {
        "first step": (cfg, zero_state(), bent, straight, G_DOWN, G_DOWN, big),
        "saturated high": (cfg, primed, (q24(8.0), 0, q24(0.3)), straight, G_DOWN, G_DOWN,
                           (I32_MAX,) * 9),
        "saturated low": (cfg, primed, (q24(-8.0), 0, q24(-0.3)), straight, G_DOWN, G_DOWN,
                          (I32_MIN,) * 9),
        "zero period": (raw_config(dict(config_values(cfg), dt_q24=0)), primed, bent,
                        straight, G_DOWN, G_DOWN, big),
        "extreme gravity": (cfg, primed, bent, bent, extreme_g, (I32_MAX, I32_MIN, I32_MAX),
                            big),
        "extreme G g": (cfg, primed, bent, bent, G_DOWN, extreme_g, (I32_MIN,) * 9),
        "extreme strains": (cfg, primed, (I32_MAX, I32_MIN, I32_MAX),
                            (I32_MIN, I32_MAX, I32_MIN), G_DOWN, G_DOWN, big),
    }
    for label, case in cases.items():
        assert step_mismatch(side, case) == [], label
    # the saturated cases are what they say: a chamber at its limit, the integral frozen
    for label in ("saturated high", "saturated low"):
        c, values, u_ref, u_meas, g_imu, g_plan, gmat = cases[label]
        st = make_state(values)
        grav_step(c, st, list(u_ref), list(u_meas), list(g_imu), list(g_plan), list(gmat))
        assert st.saturated_steps == 1 and st.integral_q30 == [0, 0, 0], label


def test_saturated_steps_sticks_at_int32_max(side):
    cfg = GravityConfig()
    values = dict(zero_state(), saturated_steps=I32_MAX)
    case = (cfg, values, (q24(8.0), 0, q24(0.3)), (0, 0, 0), G_DOWN, G_DOWN, (I32_MAX,) * 9)
    cst = side.state(make_state(values))
    side.lib.grav_step(side.config(cfg), cst, *(side.array(v) for v in case[2:]))
    st = make_state(values)
    grav_step(cfg, st, *(list(v) for v in case[2:]))
    assert st.saturated_steps == I32_MAX + 1  # the Python counts on
    assert cst.saturated_steps == I32_MAX
    st.saturated_steps = I32_MAX
    assert cfirmware.differences(side.ffi, cst, st) == []


def test_an_integral_limit_of_int32_min_saturates(side):
    cfg = raw_config(dict(config_values(GravityConfig()),
                          integral_limit_q30=(I32_MIN, I32_MIN, I32_MIN)))
    case = ((0, 0, 0), (0, 0, 0), G_DOWN, G_DOWN, (0,) * 9)
    cst = side.state(GravityState())
    side.lib.grav_step(side.config(cfg), cst, *(side.array(v) for v in case))
    st = GravityState()
    grav_step(cfg, st, *(list(v) for v in case))
    assert st.integral_q30 == [1 << 31] * 3  # the Python's clamp stores -limit
    assert list(cst.integral_q30) == [I32_MAX] * 3
    st.integral_q30 = [I32_MAX] * 3
    assert cfirmware.differences(side.ffi, cst, st) == []


def test_chamber_pressures_is_the_pythons(side):
    """chamber_pressures on any int32 loads and constants, and the domain's."""
    r = random.Random("chambers/18")
    cfg = GravityConfig()
    bad = []
    for k in range(SAMPLES):
        consts = [getattr(cfg, n) for n in CHAMBER_FIELDS] if k % 2 else triple(r, 7)
        load = triple(r) if k % 4 < 2 else tuple(r.randint(-(50 << 12), 50 << 12)
                                                 for _ in range(3))
        holder = raw_config(dict(config_values(cfg), **dict(zip(CHAMBER_FIELDS, consts,
                                                                  strict=True))))
        st = GravityState()
        st.load_q12 = list(load)
        want = dc._chamber_pressures(holder, st)
        out = side.ffi.new("int32_t[3]")
        got = side.lib.chamber_pressures(side.array(load), out, *consts)
        if (got, list(out)) != (want, st.pressure_kpa_q16):
            bad.append((load, consts))
    assert bad == []


def test_reset_is_the_pythons(side):
    r = random.Random("reset/18")
    for _ in range(200):
        values = wide_case(r)[1]
        cst = side.state(make_state(values))
        side.lib.gravity_state_reset(cst)
        st = make_state(values)
        st.reset()
        assert cfirmware.differences(side.ffi, cst, st) == []


def run_trajectory(side: CSide, cfg: GravityConfig, seed: str, steps: int,
                   c_cfg=None) -> int:
    """Steps of both sides from one state, the measurement following the pressures through a
    first-order plant; the first step whose states differ (-1: none)."""
    r = random.Random(seed)
    st = GravityState()
    cst = side.state(st)
    ccfg = side.config(cfg) if c_cfg is None else c_cfg
    gmat = r.choice(gmat_pool())
    g_plan = gravity(r)
    u_ref = box_strain(r)
    u = list(box_strain(r))
    for k in range(steps):
        if k % 500 == 0:
            u_ref = box_strain(r)
        g_imu = tilted(r, g_plan)
        args = (u_ref, tuple(u), g_imu, g_plan, gmat)
        side.lib.grav_step(ccfg, cst, *(side.array(v) for v in args))
        grav_step(cfg, st, *(list(v) for v in args))
        if cfirmware.differences(side.ffi, cst, st):
            return k
        # the strain relaxes towards the one the load holds (EI, EA), tau ~ 50 ms
        target = [st.load_q12[0] * 4096 // max(1, cfg.ei_q12),
                  st.load_q12[1] * 4096 // max(1, cfg.ei_q12),
                  st.load_q12[2] * 4096 // max(1, cfg.ea_q12)]
        u = [v + (t - v) // 50 + r.randint(-64, 64) for v, t in zip(u, target, strict=True)]
    return -1


@pytest.mark.parametrize("label", ["default", "varied 1", "varied 2"])
def test_trajectories_keep_the_states_equal_after_every_step(side, label):
    cfg = GravityConfig() if label == "default" else config_pool()[int(label[-1])]
    assert run_trajectory(side, cfg, f"trajectory {label}/18", TRAJECTORY_STEPS) == -1


def test_the_check_sees_a_difference(side):
    """The C stepping with one LSB more of K_P on kappa_x: the trajectory check fails."""
    cfg = GravityConfig()
    other = raw_config(dict(config_values(cfg),
                            kp_q12=(cfg.kp_q12[0] + 1, cfg.kp_q12[1], cfg.kp_q12[2])))
    assert run_trajectory(side, cfg, "trajectory default/18", TRAJECTORY_STEPS,
                          c_cfg=side.config(other)) >= 0


# --- the sanitizer driver's stream ------------------------------------------------------------

def stream_checksum(rounds: int) -> int:
    """tests/c/sanitize_gravity_control.c's checksum computed with the Python firmware."""
    g = Stream()
    total = 0
    default = GravityConfig()

    def state_sum(st: GravityState) -> int:
        return sum(sum(getattr(st, n)) if n in STATE_ARRAYS else getattr(st, n)
                   for n in STATE_FIELDS)

    for _ in range(rounds):
        if g.u64() % 2 == 0:
            cfg = raw_config({n: ([g.not_min() for _ in range(3)] if n == "integral_limit_q30"
                                  else g.values(3)) if n in CONFIG_ARRAYS else g.value()
                              for n in CONFIG_FIELDS})
        else:
            cfg = default
        st = GravityState()
        for name in STATE_FIELDS[:-1]:
            if name in STATE_ARRAYS:
                setattr(st, name, g.values(len(getattr(st, name))))
            else:
                setattr(st, name, g.value())
        st.saturated_steps = g.value() >> 1
        for _ in range(4):
            args = [g.values(3) for _ in range(4)] + [g.values(9)]
            grav_step(cfg, st, *args)
            total += state_sum(st)
        load = g.values(3)
        holder = raw_config(dict(config_values(default),
                                 **dict(zip(CHAMBER_FIELDS, g.values(7), strict=True))))
        out = GravityState()
        out.load_q12 = load
        total += dc._chamber_pressures(holder, out) + sum(out.pressure_kpa_q16)
        st.reset()
        total += state_sum(st)
    return total & Stream.MASK


def test_the_stream_runs_clean_under_the_sanitizers_with_the_python_checksum(tmp_path: Path):
    rounds = max(1000, SAMPLES // 5)
    out = run_driver("sanitize_gravity_control", tmp_path, str(rounds))
    assert int(out) == stream_checksum(rounds)
