"""The C dynamic controller (firmware/c/dynamic_control.c) against the Python firmware
(issue 15): cc_strain_q24, dyn_step, dynamic_state_reset and the static write_pressure bit
for bit, every output element and every state field, on edge cases, on 10^4 random inputs
from the domain firmware/node.py feeds and 10^4 from the whole int32 range
(``SOFTARM_C_SAMPLES=100000`` for 10^5 each); whole trajectories of consecutive steps on an
evolving state (the measurement following the pressures through a first-order plant) with
the states equal after every step; the exact wide helpers white-box; and the same checksum
as the Python over the stream of tests/c/sanitize_dynamic_control.c run under
AddressSanitizer and UBSan.

The domain: DynamicConfig for arms of 1..64 modules and every index, the default gains and
varied ones (rates, gains, cutoffs, limits, module geometry); strains of configurations in the
default law's box (|k| <= 8 1/m, s in [0.7 L, 1.3 L]) for the reference and the measurement
(equal, near or unrelated); gravity vectors of norm ~9.81 m/s^2 in any direction; states as
the controller leaves them (integrals within their limits, pressures within theirs).

Two documented differences (dynamic_control.h), where the Python leaves int32 and the C
field cannot: saturated_steps sticks at INT32_MAX, and integral_limit_q30 = INT32_MIN, where
the Python's clamp stores 2^31 and the C INT32_MAX. Both are checked against the Python with
that saturation; the whole-range inputs skip those two values otherwise.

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
from c_checks import Stream, angle, any_i32, build_white_box, q24, run_driver

from firmware import dynamic_control as dc
from firmware import fixmath as fm
from firmware import params
from firmware.dynamic_control import DynamicConfig, DynamicState
from hil_sim import cfirmware

ROOT = Path(__file__).resolve().parents[1]
#: random inputs per function and domain (SOFTARM_C_SAMPLES overrides: 100000 for the long check)
SAMPLES = int(os.environ.get("SOFTARM_C_SAMPLES", "10000"))
#: rounds of the sanitizer driver's stream checked against the Python
STREAM_ROUNDS = max(1000, SAMPLES // 5)
#: consecutive steps of each trajectory
TRAJECTORY_STEPS = 3000
I32_MIN = fm.INT32_MIN
I32_MAX = fm.INT32_MAX
Q24 = fm.Q24_ONE
LENGTH = params.MODULE_LENGTH_M
N_MAX = 64
SENTINEL = 0x5A5A5A5A
CONFIG_FIELDS = DynamicConfig.__slots__
STATE_FIELDS = DynamicState.__slots__
#: the config's and the state's array fields (three entries each)
CONFIG_ARRAYS = ("kp_q12", "kd_q12", "gamma_ki_q8", "integral_limit_q30")
STATE_ARRAYS = ("integral_q30", "deriv_q24", "prev_u_q24", "pressure_kpa_q16", "load_q12")
NAMES = ("cc_strain_q24", "dyn_step", "dynamic_state_reset")


# --- both sides ----------------------------------------------------------------------------

def raw_config(values: dict) -> DynamicConfig:
    """A DynamicConfig holding the given integers as they are (no conversion, no checks)."""
    cfg = DynamicConfig.__new__(DynamicConfig)
    for name in CONFIG_FIELDS:
        value = values[name]
        setattr(cfg, name, list(value) if name in CONFIG_ARRAYS else value)
    return cfg


def config_values(cfg: DynamicConfig) -> tuple:
    return tuple(tuple(getattr(cfg, n)) if n in CONFIG_ARRAYS else getattr(cfg, n)
                 for n in CONFIG_FIELDS)


def make_state(values: tuple) -> DynamicState:
    """A DynamicState holding ``values`` (the fields in __slots__ order)."""
    st = DynamicState()
    for name, value in zip(STATE_FIELDS, values, strict=True):
        setattr(st, name, list(value) if name in STATE_ARRAYS else value)
    return st


def state_values(st: DynamicState) -> tuple:
    return tuple(tuple(getattr(st, n)) if n in STATE_ARRAYS else getattr(st, n)
                 for n in STATE_FIELDS)


class CSide:
    """The C functions on cdata built from the Python objects (configs cached by value)."""

    def __init__(self, core) -> None:
        self.lib, self.ffi = core
        self.configs: dict[tuple, object] = {}

    def config(self, cfg: DynamicConfig):
        key = config_values(cfg)
        c = self.configs.get(key)
        if c is None:
            c = self.ffi.new("struct dynamic_config *")
            cfirmware.copy_to_c(self.ffi, c, cfg)
            if len(self.configs) < 4096:
                self.configs[key] = c
        return c

    def state(self, values: tuple):
        c = self.ffi.new("struct dynamic_state *")
        cfirmware.copy_to_c(self.ffi, c, make_state(values))
        return c

    def read(self, cstate) -> tuple:
        st = DynamicState()
        cfirmware.copy_from_c(self.ffi, cstate, st)
        return state_values(st)

    def array(self, values) -> object:
        return self.ffi.new("int32_t[]", list(values))


def call_py(name: str, inputs: tuple) -> tuple:
    """The Python function's outputs: the out array, or the state after the call."""
    if name == "cc_strain_q24":
        out3 = [SENTINEL] * 3
        dc.cc_strain_q24(*inputs, out3)
        return tuple(out3)
    if name == "dyn_step":
        cfg, state, u_ref, u_meas, g = inputs
        st = make_state(state)
        dc.dyn_step(cfg, st, list(u_ref), list(u_meas), list(g))
        return state_values(st)
    st = make_state(inputs[0])
    st.reset()
    return state_values(st)


def call_c(side: CSide, name: str, inputs: tuple) -> tuple:
    """The same outputs of the C function."""
    if name == "cc_strain_q24":
        out3 = side.array([SENTINEL] * 3)
        side.lib.cc_strain_q24(*inputs, out3)
        return tuple(out3)
    if name == "dyn_step":
        cfg, state, u_ref, u_meas, g = inputs
        st = side.state(state)
        side.lib.dyn_step(side.config(cfg), st, side.array(u_ref), side.array(u_meas),
                          side.array(g))
        return side.read(st)
    st = side.state(inputs[0])
    side.lib.dynamic_state_reset(st)
    return side.read(st)


@pytest.fixture(scope="module")
def side(core):
    return CSide(core)


# --- inputs of the node's domain -------------------------------------------------------------

def arm(r: random.Random) -> int:
    """Modules of the arm, 1..64: short arms, longer ones, the full 64."""
    u = r.random()
    if u < 0.6:
        return r.randint(1, 8)
    if u < 0.85:
        return r.randint(9, 63)
    return N_MAX


def varied_gains(r: random.Random, modules: int) -> dict:
    """DynamicConfig keywords away from the defaults (every one a node may be given)."""
    return {
        "rate_hz": r.choice((1000.0, 1000.0, 500.0, 2000.0, 250.0)),
        "length_m": r.choice((LENGTH, r.uniform(0.1, 0.4))),
        "diameter_m": r.choice((params.MODULE_DIAMETER_M, r.uniform(0.03, 0.1))),
        "kp_scale": r.uniform(0.02, 1.0),
        "kd_scale_s": r.choice((0.0, r.uniform(0.0, 0.02))),
        "kd_gamma_s": r.uniform(0.0, 0.03),
        "ki_scale_per_s": r.choice((None, 0.0, dc.KI_BASE_PER_S * r.uniform(0.1, 3.0)
                                    / max(1, modules - 1))),
        "kd_axial_s": r.uniform(0.0, 0.01),
        "derivative_cutoff_hz": r.uniform(5.0, 200.0),
        "integral_limit_nm": r.uniform(0.5, 50.0),
        "integral_limit_n": r.uniform(50.0, 5000.0),
    }


def random_config(r: random.Random) -> DynamicConfig:
    """A node's DynamicConfig: any arm and index, half of them with the default gains."""
    modules = arm(r)
    u = r.random()
    index = 1 if u < 0.2 else modules if u < 0.4 else r.randint(1, modules)
    if r.random() < 0.5:
        return DynamicConfig(modules=modules, index=index)
    return DynamicConfig(modules=modules, index=index, **varied_gains(r, modules))


@cache
def config_pool() -> tuple[DynamicConfig, ...]:
    r = random.Random("dynamic configs/15")
    return tuple(random_config(r) for _ in range(400))


def box_strain(r: random.Random, cfg: DynamicConfig) -> tuple[int, int, int]:
    """u of a configuration in the default box (|k| <= 8 1/m, s in [0.7 L, 1.3 L]) of the
    config's module, a tenth of them straight, a tenth at the box's corners."""
    length = cfg.length_q24 / Q24
    u = r.random()
    if u < 0.1:
        k = 0
    elif u < 0.2:
        k = r.choice((q24(8.0), -q24(8.0)))
    else:
        k = q24(r.uniform(-8.0, 8.0))
    s = q24(r.choice((0.7, 1.3)) * length) if r.random() < 0.1 else \
        q24(r.uniform(0.7, 1.3) * length)
    out3 = [0, 0, 0]
    dc.cc_strain_q24(k, angle(r), s, cfg.inv_length_q24, out3)
    return tuple(out3)


def measured_strain(r: random.Random, cfg: DynamicConfig, ref: tuple) -> tuple:
    """The measured u: the reference itself (zero error), near it, or another configuration."""
    u = r.random()
    if u < 0.15:
        return ref
    if u < 0.7:
        scale = r.choice((16, 1 << 10, 1 << 16, 1 << 20))
        return tuple(v + r.randint(-scale, scale) for v in ref)
    return box_strain(r, cfg)


def gravity(r: random.Random) -> tuple[int, int, int]:
    """g_b of norm ~9.81 m/s^2 in any direction, a tenth of them straight up or down."""
    g = params.GRAVITY_M_S2 * r.uniform(0.98, 1.02)
    if r.random() < 0.1:
        return (0, 0, q24(r.choice((g, -g))))
    while True:
        v = [r.gauss(0.0, 1.0) for _ in range(3)]
        norm = math.sqrt(sum(x * x for x in v))
        if norm > 1e-6:
            return tuple(q24(g * x / norm) for x in v)


def domain_state(r: random.Random, cfg: DynamicConfig) -> tuple:
    """A state as the controller leaves it for this config."""
    limits = cfg.integral_limit_q30
    integral = tuple(r.choice((lim, -lim)) if r.random() < 0.1 else r.randint(-lim, lim)
                     for lim in limits)
    deriv = tuple(q24(r.uniform(-1.0, 1.0) * r.choice((0.01, 1.0, 20.0))) for _ in range(3))
    pressure = tuple(r.randint(cfg.p_min_q16, cfg.p_max_q16) for _ in range(3))
    load = tuple(any_i32(r) for _ in range(3))
    steps = r.choice((0, 0, r.randint(0, 100), r.randint(0, 1 << 20)))
    return (integral, deriv, box_strain(r, cfg), r.randint(0, 1), pressure, load, steps)


def domain_step(r: random.Random) -> tuple:
    cfg = r.choice(config_pool())
    ref = box_strain(r, cfg)
    return cfg, domain_state(r, cfg), ref, measured_strain(r, cfg, ref), gravity(r)


def domain_strain(r: random.Random) -> tuple:
    cfg = r.choice(config_pool())
    length = cfg.length_q24 / Q24
    return (q24(r.uniform(-8.0, 8.0)) if r.random() < 0.9 else 0, angle(r),
            q24(r.uniform(0.7, 1.3) * length), cfg.inv_length_q24)


# --- inputs of the whole int32 range ----------------------------------------------------------

def not_min(r: random.Random) -> int:
    return max(any_i32(r), I32_MIN + 1)


def not_max(r: random.Random) -> int:
    return min(any_i32(r), I32_MAX - 1)


def triple(r: random.Random, draw=any_i32) -> tuple[int, int, int]:
    return (draw(r), draw(r), draw(r))


def wide_config(r: random.Random) -> DynamicConfig:
    """Every field any int32 (integral limits other than INT32_MIN, documented)."""
    values = {n: (triple(r, not_min) if n == "integral_limit_q30" else triple(r))
              if n in CONFIG_ARRAYS else any_i32(r) for n in CONFIG_FIELDS}
    return raw_config(values)


def wide_state(r: random.Random) -> tuple:
    """Every field any int32 (saturated_steps other than INT32_MAX, documented)."""
    return (triple(r), triple(r), triple(r), any_i32(r), triple(r), triple(r), not_max(r))


#: name -> inputs from the node's domain
FIRMWARE = {
    "cc_strain_q24": domain_strain,
    "dyn_step": domain_step,
    "dynamic_state_reset": lambda r: (domain_state(r, r.choice(config_pool())),),
}

#: name -> inputs from the whole int32 range
WIDE = {
    "cc_strain_q24": lambda r: triple(r) + (any_i32(r),),
    "dyn_step": lambda r: (wide_config(r), wide_state(r), triple(r), triple(r), triple(r)),
    "dynamic_state_reset": lambda r: (wide_state(r),),
}


# --- edge cases --------------------------------------------------------------------------------

ZERO_STATE = ((0, 0, 0), (0, 0, 0), (0, 0, 0), 0, (0, 0, 0), (0, 0, 0), 0)
G_DOWN = (0, 0, q24(params.GRAVITY_M_S2))
I32_EDGE = (0, 1, -1, I32_MAX, I32_MIN, I32_MAX - 1, I32_MIN + 1, Q24, -Q24)


def with_state(st: tuple, **fields) -> tuple:
    values = dict(zip(STATE_FIELDS, st, strict=True))
    values.update(fields)
    return tuple(values[n] for n in STATE_FIELDS)


def step_edges() -> dict[str, list[tuple]]:
    """Labelled dyn_step inputs; test_the_edge_cases_are_what_they_say checks each label's
    condition on the Python result."""
    base = DynamicConfig(modules=3, index=1)
    tip = DynamicConfig(modules=3, index=3)
    single = DynamicConfig(modules=1, index=1)
    straight = (0, 0, 0)
    ref = (q24(1.0), q24(-0.5), q24(0.02))
    small = tuple(v + 3000 for v in ref)
    edges: dict[str, list[tuple]] = {"zero error": [], "integral at its bound": [],
                                     "saturated high and low": [], "unprimed": [],
                                     "primed": [], "gamma 0": [], "every index": [],
                                     "extremes": []}
    for cfg in (base, tip, single, DynamicConfig(modules=64, index=1)):
        for g in (G_DOWN, (0, 0, 0), (q24(9.81), 0, 0)):
            for u in (straight, ref):
                for primed in (0, 1):
                    edges["zero error"].append((cfg, with_state(ZERO_STATE, primed=primed,
                                                                prev_u_q24=u), u, u, g))
    for sign in (1, -1):
        lim = base.integral_limit_q30
        st = with_state(ZERO_STATE, integral_q30=tuple(sign * v for v in lim), primed=1,
                        prev_u_q24=ref)
        pushed = tuple(v - sign * 3000 for v in ref)  # the error pushes beyond the bound
        edges["integral at its bound"].append((base, st, ref, pushed, G_DOWN))
    for cfg in (base, tip, single):
        for far in (q24(8.0), -q24(8.0)):
            for primed in (0, 1):  # bending only: chambers 2 and 3 at opposite limits
                edges["saturated high and low"].append((cfg, with_state(
                    ZERO_STATE, primed=primed, saturated_steps=7,
                    integral_q30=(1000, -1000, 5)), (far, 0, 0), (-far, 0, 0), G_DOWN))
    for cfg in (base, tip):
        st = with_state(ZERO_STATE, deriv_q24=(q24(0.5), -q24(0.25), 77), prev_u_q24=ref)
        edges["unprimed"].append((cfg, st, ref, small, G_DOWN))
        edges["primed"].append((cfg, with_state(st, primed=1), ref, small, G_DOWN))
        edges["primed"].append((cfg, with_state(st, primed=-5), ref, small, G_DOWN))
    for cfg in (single, tip, DynamicConfig(modules=64, index=64)):
        edges["gamma 0"].append((cfg, with_state(ZERO_STATE, primed=1, prev_u_q24=ref),
                                 ref, small, G_DOWN))
    for modules in (1, 2, 3, 5, 16, 64):
        for index in range(1, modules + 1):
            cfg = DynamicConfig(modules=modules, index=index)
            edges["every index"].append((cfg, with_state(ZERO_STATE, primed=1,
                                                         prev_u_q24=ref), ref, small, G_DOWN))
    wide = {n: ((I32_MAX,) * 3 if n in CONFIG_ARRAYS else I32_MAX) for n in CONFIG_FIELDS}
    for v in I32_EDGE:
        for w in (I32_MAX, I32_MIN, 0):
            cfg = raw_config({**wide, "length_q24": v, "mgs_6l_q24": w, "dt_q24": v,
                              "deriv_alpha_q24": w, "gamma": v})
            st = with_state(ZERO_STATE, primed=1, prev_u_q24=(w, w, w),
                            deriv_q24=(fm.neg_sat(w), v, w), integral_q30=(v, w, v))
            edges["extremes"].append((cfg, st, (v, w, v), (w, v, w), (w, v, v)))
            edges["extremes"].append((cfg, st, (w, v, w), (v, fm.neg_sat(v), 0), (v, w, I32_MIN)))
    return edges


EDGE_STEPS = step_edges()
EDGES = {
    "cc_strain_q24": [(k, phi, s, inv) for k in I32_EDGE + (q24(8.0), -q24(8.0))
                      for phi in I32_EDGE + (fm.PI_Q24, -fm.PI_Q24, fm.HALF_PI_Q24)
                      for s in I32_EDGE + (q24(LENGTH),)
                      for inv in (0, q24(1 / LENGTH), I32_MAX, I32_MIN, -1)],
    "dyn_step": [case for cases in EDGE_STEPS.values() for case in cases],
    "dynamic_state_reset": [(ZERO_STATE,), (((I32_MAX,) * 3, (I32_MIN,) * 3, (1, 2, 3), 1,
                                             (4, 5, 6), (7, 8, 9), 10),),
                            (with_state(ZERO_STATE, primed=I32_MIN, saturated_steps=I32_MAX),)],
}


def mismatches(side: CSide, name: str, cases) -> tuple[int, list[tuple]]:
    """(inputs compared, the inputs where C and Python differ)."""
    count = 0
    bad = []
    for inputs in cases:
        count += 1
        if call_c(side, name, inputs) != call_py(name, inputs):
            bad.append(inputs)
    return count, bad


def random_cases(domain: dict, name: str, samples: int):
    r = random.Random(f"{name}/15")
    return (domain[name](r) for _ in range(samples))


# --- the tests -----------------------------------------------------------------------------------

def test_every_function_and_field_is_covered(side):
    """The Python module's step functions are the ones compared, and the C structs have the
    Python's slots, in order (copy_to_c needs the names; the order keeps the driver's
    stream in step with the Python's)."""
    public = sorted(name for name, obj in vars(dc).items() if inspect.isfunction(obj)
                    and obj.__module__ == dc.__name__ and not name.startswith("_"))
    assert public == ["cc_strain_q24", "dyn_step"]
    assert sorted(NAMES) == sorted(FIRMWARE) == sorted(WIDE) == sorted(EDGES)
    ffi = side.ffi
    assert [n for n, _ in ffi.typeof("struct dynamic_config").fields] == list(CONFIG_FIELDS)
    assert [n for n, _ in ffi.typeof("struct dynamic_state").fields] == list(STATE_FIELDS)
    assert side.lib.DYN_AXES == 3


@pytest.mark.parametrize("name", NAMES)
def test_c_is_bit_exact_on_the_edge_cases(side, name: str):
    count, bad = mismatches(side, name, EDGES[name])
    assert bad == [], f"{name}: {len(bad)} of {count} differ, e.g. {bad[:3]}"


@pytest.mark.parametrize("name", NAMES)
def test_c_is_bit_exact_on_the_firmware_domain(side, name: str):
    count, bad = mismatches(side, name, random_cases(FIRMWARE, name, SAMPLES))
    assert bad == [], f"{name}: {len(bad)} of {count} differ, e.g. {bad[:3]}"


@pytest.mark.parametrize("name", NAMES)
def test_c_is_bit_exact_on_the_whole_int32_range(side, name: str):
    count, bad = mismatches(side, name, random_cases(WIDE, name, SAMPLES))
    assert bad == [], f"{name}: {len(bad)} of {count} differ, e.g. {bad[:3]}"


def changed(before: tuple, after: tuple, field: str) -> bool:
    k = STATE_FIELDS.index(field)
    return before[k] != after[k]


def field(values: tuple, name: str):
    return values[STATE_FIELDS.index(name)]


def test_the_edge_cases_are_what_they_say():
    """Each labelled dyn_step edge reaches its condition in the Python."""
    for cfg, st, ref, meas, g in EDGE_STEPS["zero error"]:
        after = call_py("dyn_step", (cfg, st, ref, meas, g))
        assert field(after, "integral_q30") == field(st, "integral_q30")
        assert field(after, "saturated_steps") == 0
    for cfg, st, ref, meas, g in EDGE_STEPS["integral at its bound"]:
        after = call_py("dyn_step", (cfg, st, ref, meas, g))
        assert field(after, "saturated_steps") == 0
        assert field(after, "integral_q30") == field(st, "integral_q30") != (0, 0, 0)
    for cfg, st, ref, meas, g in EDGE_STEPS["saturated high and low"]:
        after = call_py("dyn_step", (cfg, st, ref, meas, g))
        pressures = field(after, "pressure_kpa_q16")
        assert cfg.p_max_q16 in pressures and cfg.p_min_q16 in pressures
        assert field(after, "saturated_steps") == 8
        assert field(after, "integral_q30") == field(st, "integral_q30")
    for cfg, st, ref, meas, g in EDGE_STEPS["unprimed"]:
        after = call_py("dyn_step", (cfg, st, ref, meas, g))
        assert field(after, "deriv_q24") == field(st, "deriv_q24")
        assert field(after, "primed") == 1 and field(after, "prev_u_q24") == meas
    for cfg, st, ref, meas, g in EDGE_STEPS["primed"]:
        after = call_py("dyn_step", (cfg, st, ref, meas, g))
        assert field(after, "deriv_q24") != field(st, "deriv_q24")
        assert field(after, "primed") == 1
    for cfg, st, ref, meas, g in EDGE_STEPS["gamma 0"]:
        assert cfg.gamma == 0
        after = call_py("dyn_step", (cfg, st, ref, meas, g))
        assert field(after, "saturated_steps") == 0
        assert field(after, "integral_q30") == (0, 0, 0)
    moved = [changed(st, call_py("dyn_step", (cfg, st, ref, meas, g)), "integral_q30")
             for cfg, st, ref, meas, g in EDGE_STEPS["every index"]]
    assert moved == [cfg.gamma > 0 for cfg, *_ in EDGE_STEPS["every index"]]
    # the extremes reach s_ref beyond 2^31 (the 128-bit path) and every saturation
    assert any(abs(cfg.length_q24 + ((cfg.length_q24 * ref[2] + (1 << 23)) >> 24)) >= 1 << 31
               for cfg, _, ref, *_ in EDGE_STEPS["extremes"])


def test_the_domain_reaches_the_branches():
    """The domain's random steps saturate and not, integrate and not, prime and not."""
    r = random.Random(5)
    seen = set()
    for _ in range(2000):
        cfg, st, ref, meas, g = domain_step(r)
        after = call_py("dyn_step", (cfg, st, ref, meas, g))
        seen.add(("saturated", field(after, "saturated_steps") != field(st, "saturated_steps")))
        seen.add(("integrated", changed(st, after, "integral_q30")))
        seen.add(("primed", field(st, "primed")))
        seen.add(("gamma", cfg.gamma > 0))
        seen.add(("zero error", ref == meas))
    assert len(seen) == 10, seen
    gammas = {cfg.gamma for cfg in config_pool()}
    assert {0, 1, N_MAX - 1} <= gammas
    assert {len(cfg.kp_q12) for cfg in config_pool()} == {3}


# --- the documented differences ------------------------------------------------------------

def test_saturated_steps_sticks_at_int32_max(side):
    """The Python's count passes int32 at 2^31 saturated steps; the C's stays at INT32_MAX,
    and is otherwise the Python's."""
    cases = [c for c in EDGE_STEPS["saturated high and low"]]
    for cfg, st, ref, meas, g in cases:
        st = with_state(st, saturated_steps=I32_MAX)
        py = call_py("dyn_step", (cfg, st, ref, meas, g))
        assert field(py, "saturated_steps") == I32_MAX + 1
        want = with_state(py, saturated_steps=I32_MAX)
        assert call_c(side, "dyn_step", (cfg, st, ref, meas, g)) == want


def test_an_integral_limit_of_int32_min_saturates(side):
    """integral_limit_q30 = INT32_MIN: the Python's clamp to [2^31, -2^31] stores 2^31 where
    the integral is below 2^31 (always); the C stores INT32_MAX, and is otherwise the
    Python's (the config makes limits >= 0)."""
    cfg = DynamicConfig(modules=3, index=1)
    values = dict(zip(CONFIG_FIELDS, config_values(cfg), strict=True))
    odd = raw_config({**values, "integral_limit_q30": (I32_MIN, 5, I32_MIN)})
    ref = (q24(1.0), 0, 0)
    for meas in (ref, (q24(1.0) + 100, 3, -4), (0, 0, 0)):
        inputs = (odd, with_state(ZERO_STATE, primed=1), ref, meas, G_DOWN)
        py = call_py("dyn_step", inputs)
        assert field(py, "integral_q30")[0] == 1 << 31
        integral = tuple(fm.sat32(v) for v in field(py, "integral_q30"))
        assert call_c(side, "dyn_step", inputs) == with_state(py, integral_q30=integral)


# --- trajectories ----------------------------------------------------------------------------

class Plant:
    """A module as a mass on a spring per axis (test code, floats): the strain u follows
    u'' = w^2 (u_load - u) - 2 zeta w u', u_load the strain the chambers' loads, the own
    weight and a constant distal load hold against the stiffness (w = 2 pi 4 Hz, zeta 0.1,
    semi-implicit Euler at the control period); the controller sees u rounded to Q24 with
    sensor noise."""

    def __init__(self, cfg: DynamicConfig, r: random.Random, hz: float = 4.0) -> None:
        self.cfg = cfg
        self.r = r
        self.u = [0.0, 0.0, 0.0]
        self.v = [0.0, 0.0, 0.0]
        self.dt = cfg.dt_q24 / Q24
        self.w = 2.0 * math.pi * hz
        self.ei = cfg.ei_q12 / 4096.0
        self.ea = cfg.ea_q12 / 4096.0
        self.distal = [r.uniform(-2.0, 2.0), r.uniform(-2.0, 2.0), r.uniform(-50.0, 0.0)]

    def step(self, pressure_q16, g_q24) -> list[int]:
        cfg = self.cfg
        ac, rc = params.CHAMBER_AREA_M2, params.CHAMBER_RADIUS_M
        dp = [(p - cfg.p_bias_q16) / 65536.0 * 1e3 for p in pressure_q16]
        loads = [ac * rc * math.sqrt(3.0) / 2.0 * (dp[1] - dp[2]),
                 -ac * rc * (dp[0] - 0.5 * dp[1] - 0.5 * dp[2]), ac * sum(dp)]
        g = [v / Q24 for v in g_q24]
        s = cfg.length_q24 / Q24 * (1.0 + self.u[2])
        w = cfg.mgs_6l_q24 / Q24 * s * s
        weight = [-w * g[1], w * g[0], cfg.mg_half_q24 / Q24 * g[2]]
        stiffness = (self.ei, self.ei, self.ea)
        for i in range(3):
            held = (loads[i] + weight[i] + self.distal[i]) / stiffness[i]
            self.v[i] += self.dt * (self.w * self.w * (held - self.u[i])
                                    - 0.2 * self.w * self.v[i])
            self.u[i] += self.dt * self.v[i]
        return [fm.sat32(round((v + self.r.gauss(0.0, 2e-6)) * Q24)) for v in self.u]


def trajectory_reference(r: random.Random, cfg: DynamicConfig) -> tuple[int, int, int]:
    """A reference the chambers can mostly hold (|k| <= 5 1/m, |eps| <= 0.15), a fifth of
    them anywhere in the box (beyond the pressure limits: saturation)."""
    if r.random() < 0.2:
        return box_strain(r, cfg)
    out3 = [0, 0, 0]
    dc.cc_strain_q24(q24(r.uniform(-5.0, 5.0)), angle(r),
                     q24(r.uniform(0.85, 1.15) * cfg.length_q24 / Q24), cfg.inv_length_q24,
                     out3)
    return tuple(out3)


TRAJECTORY_CONFIGS = {
    "N1": dict(modules=1, index=1),
    "N3 base": dict(modules=3, index=1),
    "N5 middle": dict(modules=5, index=3),
    "N64 base": dict(modules=64, index=1),
    "N64 tip": dict(modules=64, index=64),
    "varied 500 Hz": dict(modules=8, index=2, rate_hz=500.0, kp_scale=0.5, kd_scale_s=0.01,
                          ki_scale_per_s=0.4, derivative_cutoff_hz=20.0,
                          integral_limit_nm=2.0, integral_limit_n=300.0),
}


def run_trajectory(side: CSide, cfg: DynamicConfig, seed: str, steps: int, break_at=None):
    """Python and C side by side on one evolving state each; returns (steps where the states
    differ, what happened: saturated / integrated / reset steps)."""
    r = random.Random(seed)
    plant = Plant(cfg, r)
    py = DynamicState()
    c = side.ffi.new("struct dynamic_state *")
    ccfg = side.config(cfg)
    ref = trajectory_reference(r, cfg)
    g_dir = gravity(r)
    meas = [0, 0, 0]
    bad = []
    seen = {"saturated": 0, "integrated": 0, "reset": 0, "skipped": 0}
    for n in range(steps):
        u = r.random()
        if u < 0.003:  # a new reference: a step
            ref = trajectory_reference(r, cfg)
        elif u < 0.004:  # STOP / restart
            py.reset()
            side.lib.dynamic_state_reset(c)
            seen["reset"] += 1
        if n % 50 == 0:  # the base tilts slowly
            g_dir = tuple(v + r.randint(-(1 << 20), 1 << 20) for v in g_dir)
        if r.random() < 0.02:  # no fresh measurement: the node skips the step
            seen["skipped"] += 1
        else:
            before = list(py.integral_q30)
            saturated = py.saturated_steps
            dc.dyn_step(cfg, py, list(ref), list(meas), list(g_dir))
            side.lib.dyn_step(ccfg, c, side.array(ref), side.array(meas), side.array(g_dir))
            if break_at is not None and n == break_at:
                py.saturated_steps += 1
            seen["saturated"] += py.saturated_steps != saturated
            seen["integrated"] += py.integral_q30 != before
            if side.read(c) != state_values(py):
                bad.append(n)
        meas = plant.step(py.pressure_kpa_q16, g_dir)
    return bad, seen


@pytest.mark.parametrize("label", sorted(TRAJECTORY_CONFIGS))
def test_trajectories_keep_the_states_equal_after_every_step(side, label: str):
    cfg = DynamicConfig(**TRAJECTORY_CONFIGS[label])
    bad, seen = run_trajectory(side, cfg, label, TRAJECTORY_STEPS)
    assert bad == [], f"{label}: the states differ after {len(bad)} steps, first {bad[:5]}"
    assert seen["saturated"] > 0 and seen["reset"] > 0 and seen["skipped"] > 0, seen
    assert (seen["integrated"] > TRAJECTORY_STEPS // 4) == (cfg.gamma > 0), seen


# --- the check can fail ----------------------------------------------------------------------

def test_the_check_sees_a_difference(side, monkeypatch):
    """The comparisons are not vacuous: a Python piece off by one LSB is caught, in single
    steps and in a trajectory."""
    bad = run_trajectory(side, DynamicConfig(modules=3, index=1), "break", 50, 20)[0]
    assert bad[0] == 20 and len(bad) >= 25, bad  # every step after the break (but skipped)
    div = dc.div_q
    monkeypatch.setattr(dc, "div_q", lambda a, b, n: div(a, b, n) + 1)
    assert mismatches(side, "dyn_step", random_cases(FIRMWARE, "dyn_step", 50))[1]
    monkeypatch.setattr(dc, "div_q", div)
    clamp = dc.clamp
    monkeypatch.setattr(dc, "clamp", lambda x, lo, hi: clamp(x, lo, hi) - 1)
    assert mismatches(side, "dyn_step", random_cases(FIRMWARE, "dyn_step", 50))[1]
    monkeypatch.setattr(dc, "clamp", clamp)
    sin = dc.q24_sin_q30
    monkeypatch.setattr(dc, "q24_sin_q30", lambda a: sin(a) + 64)  # 1 LSB of Q24 at k = 4
    assert mismatches(side, "cc_strain_q24", random_cases(FIRMWARE, "cc_strain_q24", 50))[1]
    monkeypatch.setattr(dc.DynamicState, "reset", lambda self: None)
    assert mismatches(side, "dynamic_state_reset",
                      random_cases(WIDE, "dynamic_state_reset", 50))[1]


# --- the static helpers, white-box ------------------------------------------------------------

HELPER_CDEF = """
struct dynamic_config { int32_t inv_length_q24; int32_t length_q24; int32_t ei_q12;
    int32_t ea_q12; int32_t kp_q12[3]; int32_t kd_q12[3]; int32_t gamma_ki_q8[3];
    int32_t gamma; int32_t dt_q24; int32_t deriv_alpha_q24; int32_t integral_limit_q30[3];
    int32_t mgs_6l_q24; int32_t mg_half_q24; int32_t p_min_q16; int32_t p_max_q16;
    int32_t p_bias_q16; int32_t a_inv_f_q16; int32_t a_inv_my1_q16; int32_t a_inv_my23_q16;
    int32_t a_inv_mx_q16; };
struct dynamic_state { int32_t integral_q30[3]; int32_t deriv_q24[3]; int32_t prev_u_q24[3];
    int32_t primed; int32_t pressure_kpa_q16[3]; int32_t load_q12[3];
    int32_t saturated_steps; };
int64_t t_mul_shr(int64_t a, int64_t b, int n);
int32_t t_div_q24_diff(int32_t x, int32_t y, int32_t b);
"""

HELPERS = """
int64_t t_mul_shr(int64_t a, int64_t b, int n) { return mul_shr(a, b, n); }
int32_t t_div_q24_diff(int32_t x, int32_t y, int32_t b) { return div_q24_diff(x, y, b); }
"""


@pytest.fixture(scope="module")
def helpers(core, tmp_path_factory):
    """dynamic_control.c's static helpers, callable (lib, ffi)."""
    lib, ffi = build_white_box(
        tmp_path_factory, "_softarm_dynamic_helpers", HELPER_CDEF, ("dynamic_control.c",), HELPERS,
        ("fixmath.c", "wide.c", "gravity_control.c"))
    return lib, ffi


#: dyn_step's pressures are gravity_control.c's chamber_pressures (the Python's dyn_step
#: calls the shared _chamber_pressures), so its static write_pressure is the one checked,
#: on a dynamic_config's limits and a dynamic_state's pressure
PRESSURE_CDEF = HELPER_CDEF.split("int64_t t_mul_shr")[0] + """
int32_t t_write_pressure(const struct dynamic_config *cfg, struct dynamic_state *st,
                         int chamber, int64_t dp_q16);
"""

PRESSURE_HELPER = """
int32_t t_write_pressure(const struct dynamic_config *cfg, struct dynamic_state *st,
                         int chamber, int64_t dp_q16)
{
    return write_pressure(&st->pressure_kpa_q16[chamber], cfg->p_min_q16, cfg->p_max_q16,
                          cfg->p_bias_q16, dp_q16);
}
"""


@pytest.fixture(scope="module")
def pressure_helper(core, tmp_path_factory):
    """gravity_control.c's static write_pressure (the one dyn_step uses), callable (lib, ffi)."""
    return build_white_box(
        tmp_path_factory, "_softarm_pressure_helper", PRESSURE_CDEF,
        ("dynamic_control.h", "gravity_control.c"), PRESSURE_HELPER, ("fixmath.c", "wide.c"))


def test_write_pressure_is_the_python_at_and_beyond_the_limits(pressure_helper):
    """_write_pressure: p exactly at p_max and p_min is kept, one LSB beyond clamps (return
    1), and any dp of the step's range (|dp| < 2^52) on any config."""
    lib, ffi = pressure_helper
    r = random.Random(11)
    cases = []
    for cfg in (DynamicConfig(modules=3, index=1), *config_pool()[:20]):
        for target in (cfg.p_max_q16, cfg.p_min_q16):
            for off in (-1, 0, 1):
                cases.append((cfg, r.randrange(3), target + off - cfg.p_bias_q16))
    for _ in range(SAMPLES):
        cfg = wide_config(r) if r.random() < 0.5 else r.choice(config_pool())
        dp = r.randint(-(1 << 52), 1 << 52) >> r.randint(0, 52)
        cases.append((cfg, r.randrange(3), dp))
    clamped = {0: 0, 1: 0}
    for cfg, chamber, dp in cases:
        st = DynamicState()
        want = dc._write_pressure(cfg, st, chamber, dp)
        cfg_c = ffi.new("struct dynamic_config *")
        cfirmware.copy_to_c(ffi, cfg_c, cfg)
        st_c = ffi.new("struct dynamic_state *")
        got = lib.t_write_pressure(cfg_c, st_c, chamber, dp)
        back = DynamicState()
        cfirmware.copy_from_c(ffi, st_c, back)
        assert (got, state_values(back)) == (want, state_values(st)), (cfg, chamber, dp)
        clamped[want] += 1
    assert min(clamped.values()) > len(cases) // 10
    bias = DynamicConfig(modules=3, index=1)
    assert dc._write_pressure(bias, DynamicState(), 0, bias.p_max_q16 - bias.p_bias_q16) == 0
    assert dc._write_pressure(bias, DynamicState(), 0, bias.p_min_q16 - bias.p_bias_q16 - 1) == 1


def any_i64(r: random.Random) -> int:
    if r.random() < 0.1:
        return r.choice((0, 1, -1, (1 << 63) - 1, -(1 << 63), 1 << 31, -(1 << 31)))
    return r.randint(-(1 << 63), (1 << 63) - 1) >> r.randint(0, 63)


def test_the_wide_helpers_are_exact(helpers):
    """mul_shr against the Python's unbounded ints (products up to 2^126, its int64 fast
    path at |a|, |b| < 2^31 included) and div_q24_diff against fixmath.div_q on the
    difference of the two int32 it gets."""
    lib, _ = helpers
    r = random.Random(15)
    checked = 0
    bad = []
    for _ in range(SAMPLES):
        a, b, n = any_i64(r), any_i64(r), r.randint(1, 62)
        want = (a * b + (1 << (n - 1))) >> n
        if -(1 << 63) <= want < 1 << 63:
            checked += 1
            if lib.t_mul_shr(a, b, n) != want:
                bad.append(("mul_shr", a, b, n))
        small = (any_i32(r), any_i32(r), r.choice((24, 36)))
        if lib.t_mul_shr(*small) != (small[0] * small[1] + (1 << (small[2] - 1))) >> small[2]:
            bad.append(("mul_shr", *small))
        x, y = (any_i32(r), any_i32(r)) if r.random() < 0.9 else r.choice(
            ((I32_MAX, I32_MIN), (I32_MIN, I32_MAX), (0, 0)))
        b32 = any_i32(r) if r.random() < 0.9 else r.choice((0, 1, -1, I32_MIN))
        if lib.t_div_q24_diff(x, y, b32) != fm.div_q(x - y, b32, 24):
            bad.append(("div_q24_diff", x, y, b32))
    assert bad == [], f"{len(bad)} differ, e.g. {bad[:3]}"
    assert checked > SAMPLES // 4


# --- the sanitizer driver's stream ------------------------------------------------------------

def stream_checksum(rounds: int) -> int:
    """The driver's checksum computed with the Python firmware."""
    g = Stream()
    total = 0
    default = DynamicConfig(modules=3, index=1)
    for _ in range(rounds):
        if g.u64() % 2 == 0:
            cfg = raw_config({n: ([g.not_min() for _ in range(3)] if n == "integral_limit_q30"
                                  else g.values(3)) if n in CONFIG_ARRAYS else g.value()
                              for n in CONFIG_FIELDS})
        else:
            cfg = default
        st = DynamicState()
        st.integral_q30 = g.values(3)
        st.deriv_q24 = g.values(3)
        st.prev_u_q24 = g.values(3)
        st.primed = g.value()
        st.pressure_kpa_q16 = g.values(3)
        st.load_q12 = g.values(3)
        st.saturated_steps = g.value() >> 1
        for _ in range(4):
            u_ref, u_meas, grav = g.values(3), g.values(3), g.values(3)
            dc.dyn_step(cfg, st, u_ref, u_meas, grav)
            total += sum(st.integral_q30) + sum(st.deriv_q24) + sum(st.prev_u_q24) \
                + st.primed + sum(st.pressure_kpa_q16) + sum(st.load_q12) + st.saturated_steps
        out3 = [0, 0, 0]
        k, phi, s, inv = g.values(4)
        dc.cc_strain_q24(k, phi, s, inv, out3)
        total += sum(out3)
        st.reset()
        total += sum(st.integral_q30) + sum(st.deriv_q24) + sum(st.prev_u_q24) + st.primed
    return total & Stream.MASK


def test_the_stream_runs_clean_under_the_sanitizers_with_the_python_checksum(tmp_path: Path):
    out = run_driver("sanitize_dynamic_control", tmp_path, str(STREAM_ROUNDS))
    assert int(out) == stream_checksum(STREAM_ROUNDS)
