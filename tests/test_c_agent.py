"""The C kinematic agent (firmware/c/agent.c) against the Python firmware (firmware/agent.py,
issue 15): every public function and agent_step, its return value and EVERY state field
afterwards, bit for bit.

* Edge cases always: k = 0, the box's limits and beyond, saturated rates and velocities, phi
  wrapping at +-pi, stale neighbours, a leader with a stale tracker or target, arms of 1, 2
  and 64 modules, both laws, every strategy and graph.
* Random inputs, ``SAMPLES`` per function and domain (``SOFTARM_C_SAMPLES=100000`` for 10^5):
  the firmware's domain (the node's inputs: every N 1..64, 2..16 frequent, every index with
  the leader frequent, both laws, plan on and off, every strategy and graph and a few unknown
  codes, q in and at the box, neighbour and reference tips of such q, targets within reach,
  tracker rotations of unit quaternions, fresh and stale data) and the whole int32 range
  (every state input any int32, the config's gains any int32 within agent.h's
  preconditions). The planner costs 540 family evaluations per call (about 50-300 ms in
  CPython), so plan_leader has ``PLAN_SAMPLES`` calls per domain and the other functions run
  it in at most ``PLAN_SAMPLES // 6`` of their samples; Formation leaders (their family model
  costs about 0.15 ms per module in CPython) and the other leaders are drawn on arms of mostly
  2..8 modules (2..5 in the whole-range domain; one in forty beyond 16). The functions of one
  role (GROUPS) share each random case, each on its own copy of the state.
* Trajectories: hundreds of consecutive agent_step calls of every module of a kinematic arm
  (each module's measured q is its last command, its tip cc_tip of it, the tracker's tip and
  orientation the chain of the modules), for every strategy x graph x law, the planner
  (plan=1, N >= 10), N = 1, 2 and 64 and a strategy switch: the C and the Python states equal
  after every step, and the Formation warm start / planner phases all visited (armed,
  running, done, re-armed by a new target).
* The static wide helpers white-box against Python's unbounded ints, and the same checksum
  as the Python over the stream of tests/c/sanitize_agent.c run under AddressSanitizer and
  UBSan.

Where the C firmware cannot be built (no compiler, no cffi) the tests skip with the reason;
under CI=true they fail instead.
"""

from __future__ import annotations

import math
import os
import random
from functools import cache
from pathlib import Path

import c_checks
import pytest
from c_checks import angle, any_i32, build_white_box, q24, run_driver

from firmware import agent as ag
from firmware import cc_kinematics as ck
from firmware import family_jacobian as fj
from firmware import fixmath as fm
from firmware import linalg3 as la
from firmware import params
from firmware.commands import (
    GRAPH_ALL_TO_ALL,
    GRAPH_LEADER_STAR,
    GRAPH_PATH,
    LAW_DEFAULT,
    STRATEGY_BIPARTITE,
    STRATEGY_CONSENSUS,
    STRATEGY_FORMATION,
)
from hil_sim import cfirmware

ROOT = Path(__file__).resolve().parents[1]
#: random inputs per function and domain (SOFTARM_C_SAMPLES overrides: 100000 for the long check)
SAMPLES = int(os.environ.get("SOFTARM_C_SAMPLES", "10000"))
#: plan_leader calls per domain (each is 540 family evaluations)
PLAN_SAMPLES = max(20, SAMPLES // 200)
#: rounds of the sanitizer driver's stream checked against the Python
STREAM_ROUNDS = max(400, SAMPLES // 25)
I32_MIN = fm.INT32_MIN
I32_MAX = fm.INT32_MAX
Q24 = fm.Q24_ONE
Q30 = fm.Q30_ONE
PI = fm.PI_Q24
LENGTH = params.MODULE_LENGTH_M
N_MAX = 64
STRATEGIES = (STRATEGY_CONSENSUS, STRATEGY_BIPARTITE, STRATEGY_FORMATION)
GRAPHS = (GRAPH_PATH, GRAPH_ALL_TO_ALL, GRAPH_LEADER_STAR)
LAWS = ("default", "paper")
#: the public functions of firmware/agent.py that take (cfg, st, ...)
STATE_FUNCTIONS = ("collaborative_velocity", "leader_rates", "default_rates", "limit_rates",
                   "integrate", "paper_rates", "formation_follower_rates", "plan_leader",
                   "leader_phase1", "agent_step", "update_tip_bias", "consensus_ik_rates")
FUNCTIONS = ("edge_weight_q24", *STATE_FUNCTIONS)
#: the graph walk, compared over its whole domain by test_c_next_neighbour_is_the_python
WALKS = ("next_neighbour",)
WITH_LEADER_FLAG = ("default_rates", "paper_rates")


# --- the two sides --------------------------------------------------------------------------

#: struct agent_state's C-only fields (copy_to_c's aliases: left as they are): the family
#: model's work space, the Python's scratch objects family and formation, and the flange
#: Formation model's (SOFTARM_GRAVITY_LAW builds), the Python's flange_formation
C_ONLY: dict[str, str | None] = {"scratch": None, "flange_formation": None}


class Twin:
    """The C side: the agent's structs field by field (what hil_sim.cfirmware's copy_to_c and
    copy_from_c do, with the field lists read once: test_the_fast_copies_are_copy_to_c
    shows that they agree), and the Python state as the same fields."""

    def __init__(self, core) -> None:
        self.lib, self.ffi = core
        self.cfg_fields = self._fields("struct agent_config")
        self.st_fields = self._fields("struct agent_state")
        #: the bytes of a state but its C-only tail (the scratch: intermediates, not state)
        self.st_bytes = self.ffi.offsetof("struct agent_state", "scratch")

    def _fields(self, name: str) -> list[tuple[str, int]]:
        """(field, array length or 0) in declaration order, the C-only fields left out."""
        return [(f, t.type.length if t.type.kind == "array" else 0)
                for f, t in self.ffi.typeof(name).fields if f not in C_ONLY]

    def config(self, cfg: ag.AgentConfig):
        c = self.ffi.new("struct agent_config *")
        for name, length in self.cfg_fields:
            value = getattr(cfg, name)
            if length:
                getattr(c, name)[0:len(value)] = value
            else:
                setattr(c, name, value)
        return c

    def state(self, st: ag.AgentState):
        c = self.ffi.new("struct agent_state *")
        self.write(c, st, self.st_fields)
        return c

    @staticmethod
    def write(c, st: ag.AgentState, fields) -> None:
        for name, length in fields:
            value = getattr(st, name)
            if length:
                getattr(c, name)[0:len(value)] = value
            else:
                setattr(c, name, value)

    def read(self, c) -> dict:
        """Every field of a C state (arrays in full)."""
        unpack = self.ffi.unpack
        return {name: unpack(getattr(c, name), length) if length else getattr(c, name)
                for name, length in self.st_fields}

    def expected(self, st: ag.AgentState) -> dict:
        """The Python state as the C holds it: arrays padded with the zeros of the C's
        unused slots (which the C must leave untouched)."""
        out = {}
        for name, length in self.st_fields:
            value = getattr(st, name)
            out[name] = list(value) + [0] * (length - len(value)) if length else value
        return out

    def differing(self, c, st: ag.AgentState) -> list[str]:
        """The fields where the C state and the Python state differ. Fast path: the Python
        state copied into a new struct and compared byte for byte (both zero in the unused
        slots and the padding; the C-only scratch left out); field by field only where that
        differs or cannot be copied (a Python value beyond the C field)."""
        try:
            end = self.st_bytes
            if self.ffi.buffer(c)[:end] == self.ffi.buffer(self.state(st))[:end]:
                return []
        except OverflowError:
            pass
        got = self.read(c)
        want = self.expected(st)
        return [name for name in got if got[name] != want[name]] or ["bytes"]


@pytest.fixture(scope="module")
def twin(core) -> Twin:
    return Twin(core)


@cache
def fresh_state(modules: int) -> ag.AgentState:
    """AgentState(modules) (clone it: its scratch objects are shared, which the
    sequential Python functions allow)."""
    return ag.AgentState(modules)


def clone(st: ag.AgentState) -> ag.AgentState:
    """A copy of a Python state (lists copied; the scratch objects shared: scratch)."""
    out = ag.AgentState.__new__(ag.AgentState)
    for name in ag.AgentState.__slots__:
        value = getattr(st, name)
        setattr(out, name, list(value) if isinstance(value, list) else value)
    return out


def extra_args(name: str, case: dict) -> tuple:
    if name in WITH_LEADER_FLAG:
        return (case["leader"],)
    return ()


def run_case(twin: Twin, name: str, case: dict) -> list[str]:
    """Run the C and the Python function on one case; the differing fields ('return' for the
    return value), [] if none."""
    cfg = case["cfg"]
    if name == "edge_weight_q24":
        args = (case["graph"], case["j"])
        got = twin.lib.edge_weight_q24(twin.config(cfg), *args)
        return [] if got == ag.edge_weight_q24(cfg, *args) else ["return"]
    st = case["st"]
    cst = twin.state(st)
    extra = extra_args(name, case)
    if "c_cfg" not in case:
        case["c_cfg"] = twin.config(cfg)
    got = getattr(twin.lib, name)(case["c_cfg"], cst, *extra)
    want = getattr(ag, name)(cfg, st, *extra)
    bad = twin.differing(cst, st)
    if got != want:
        bad.append("return")
    return bad


def summary(case: dict) -> str:
    cfg = case["cfg"]
    st = case.get("st")
    text = f"N={cfg.modules} i={cfg.index} law={cfg.law} plan={cfg.plan}"
    if st is not None:
        text += f" strategy={st.strategy} graph={st.graph}"
    return text


def mismatches(twin: Twin, name: str, cases) -> tuple[int, list[tuple[str, list[str]]]]:
    """(cases compared, (case summary, differing fields) where C and Python differ)."""
    count = 0
    bad = []
    for case in cases:
        count += 1
        fields = run_case(twin, name, case)
        if fields:
            bad.append((summary(case), fields))
    return count, bad


# --- configurations -------------------------------------------------------------------------

#: the long-arm options (AgentConfig plan_s_per_module, tip_bias_tau_s) of NodeConfig's
#: gravity law, in a third of the random configurations
LONG_ARM = {"plan_s_per_module": 0.75, "tip_bias_tau_s": 2.0, "follower_ik": True}


@cache
def default_config(modules: int, index: int, law: str, plan: bool, long_arm: bool = False
                   ) -> ag.AgentConfig:
    return ag.AgentConfig(modules=modules, index=index, law=law, plan=plan,
                          **(LONG_ARM if long_arm else {}))


def arm(r: random.Random, heavy: bool = False, short: int = 8) -> int:
    """Modules of the arm, 1..64, 2..16 frequent; ``heavy`` (a leader, whose Python family
    model costs up to 0.15 ms per module): mostly 2..short, one in forty beyond 16."""
    u = r.random()
    if u < 0.05:
        return 1
    if heavy:
        if u < 0.82:
            return r.randint(2, short)
        if u < 0.975:
            return r.randint(9, 16)
        return r.randint(17, N_MAX) if u < 0.995 else N_MAX
    if u < 0.75:
        return r.randint(2, 16)
    return r.randint(17, N_MAX) if u < 0.96 else N_MAX


def make_config(r: random.Random, modules: int, index: int, law: str, plan: bool
                ) -> ag.AgentConfig:
    """An AgentConfig: the defaults (three in four), or random gains, damping, limits, rate
    and module length as AgentConfig accepts them."""
    long_arm = r.random() < 0.3
    if r.random() < 0.75:
        return default_config(modules, index, law, plan, long_arm)
    length = r.choice((LENGTH, r.uniform(0.1, 0.5)))
    options = {"plan_s_per_module": r.uniform(0.01, 3.0), "tip_bias_tau_s": r.uniform(0.1, 20.0),
               "follower_ik": r.random() < 0.7} if long_arm else {}
    return ag.AgentConfig(
        modules=modules, index=index, law=law, plan=plan, **options,
        rate_hz=r.choice((100.0, r.uniform(25.0, 1000.0))), module_length_m=length,
        coupling=r.uniform(0.2, 40.0), leader_gain=r.uniform(0.1, 8.0),
        damping=r.uniform(1e-3, 0.5), leader_damping=r.uniform(1e-3, 0.5),
        rate_max=tuple(r.uniform(0.05, 30.0) for _ in range(3)), k_max=r.uniform(1.0, 20.0),
        s_min_m=r.uniform(0.5, 0.9) * length, s_max_m=r.uniform(1.1, 1.6) * length)


def wide_config(r: random.Random, cfg: ag.AgentConfig) -> ag.AgentConfig:
    """cfg with its gains, damping, limits and thresholds any int32 within agent.h's
    preconditions (rate_max, plan_step, k_max >= 0; |dt| <= 2^24 / 25; modules and index
    kept)."""
    out = ag.AgentConfig.__new__(ag.AgentConfig)
    for name in ag.AgentConfig.__slots__:
        value = getattr(cfg, name)
        setattr(out, name, list(value) if isinstance(value, list) else value)
    for name in ("coupling_q24", "leader_gain_q24", "leader_lam_sq_q30", "leader_inv_len_q24",
                 "s_min_q24", "s_max_q24", "arm_len_q24", "inv_len_q24", "plan_k0_q24",
                 "module_len_q24"):
        if r.random() < 0.7:
            setattr(out, name, any_i32(r))
    for name in ("damp_own_q30", "leader_col_q24", "leader_out_q24"):
        if r.random() < 0.7:
            setattr(out, name, [any_i32(r) for _ in range(3)])
    if r.random() < 0.7:
        out.rate_max_q24 = [abs(any_i32(r)) >> 1 for _ in range(3)]
    for name in ("k_max_q24", "plan_step_q24"):
        if r.random() < 0.7:
            setattr(out, name, abs(any_i32(r)) >> 1)
    if r.random() < 0.7:
        out.dt_q24 = r.randint(-(Q24 // 25), Q24 // 25) >> r.randint(0, 20)
    if r.random() < 0.5:  # the long-arm options any int32 (a negative plan_steps: off)
        out.plan_steps = r.choice((0, 1, r.randint(0, 5000), any_i32(r)))
        out.plan_inv_t_q24 = any_i32(r)
        out.bias_w_q24 = r.choice((0, any_i32(r)))
        out.bias_w2_q24 = any_i32(r)
        out.follower_ik = r.choice((0, 1, any_i32(r)))
    if r.random() < 0.5:
        out.warm_steps = r.choice((0, 1, r.randint(0, 1000)))
        out.warm_done_sq = any_i32(r) ** 2
        out.warm_settle_sq = any_i32(r) ** 2
    return out


# --- states of the firmware's domain --------------------------------------------------------

def uni(r: random.Random, lo: int, hi: int) -> int:
    """An integer uniform in lo..hi (random.randint's distribution, from one float: the
    states hold dozens of them)."""
    return lo + int(r.random() * (hi - lo + 1))


def box_q(r: random.Random, cfg: ag.AgentConfig) -> list[int]:
    """A measured q: within the config's box (k within 12 1/m, s within 0.6..1.4 L: the
    paper law's safety box is wider than any module bends), k = 0, at the limits, a little
    beyond them (measurement)."""
    kmax, smin, smax, length = cfg.k_max_q24, cfg.s_min_q24, cfg.s_max_q24, cfg.module_len_q24
    klim = min(kmax, q24(12.0))
    u = r.random()
    if u < 0.1:
        k = 0
    elif u < 0.2:
        k = r.choice((kmax, -kmax))
    elif u < 0.25:
        k = r.choice((1, -1)) * (kmax + uni(r, 1, q24(0.5)))
    else:
        k = uni(r, -klim, klim)
    u = r.random()
    if u < 0.1:
        s = r.choice((smin, smax))
    elif u < 0.15:
        s = max(1, r.choice((smin - uni(r, 1, length // 20), smax + uni(r, 1, length // 20))))
    else:
        s = uni(r, max(smin, length * 6 // 10), min(smax, length * 14 // 10))
    return [k, angle(r), s]


@cache
def tip_pool() -> tuple[tuple[int, int, int], ...]:
    """Local tips of module configurations of the default box (neighbours, references)."""
    r = random.Random("tips/15")
    cfg = default_config(2, 1, "default", False)
    out = []
    for _ in range(4096):
        p = [0] * 3
        ck.cc_tip_q24(*box_q(r, cfg), p)
        out.append(tuple(p))
    return tuple(out)


def quaternion_rotation(r: random.Random) -> list[int]:
    """The tracker's rotation: quat_xyz_to_rot_q30 of a random unit quaternion (17-bit)."""
    out9 = [0] * 9
    while True:
        g = [r.gauss(0.0, 1.0) for _ in range(4)]
        norm = math.sqrt(sum(v * v for v in g)) or 1.0
        sign = 1.0 if g[0] >= 0 else -1.0
        xyz = [min(65535, max(-65536, round(sign * v / norm * 65536))) << 14 for v in g[1:]]
        if la.quat_xyz_to_rot_q30(*xyz, out9) == 0:
            return out9


@cache
def rotation_pool() -> tuple[tuple[int, ...], ...]:
    r = random.Random("rotations/15")
    return tuple(tuple(quaternion_rotation(r)) for _ in range(512))


def within(r: random.Random, radius: int) -> list[int]:
    """A point within radius of the base (Q24)."""
    radius = max(radius, 1)
    while True:
        p = [uni(r, -radius, radius) for _ in range(3)]
        if p[0] * p[0] + p[1] * p[1] + p[2] * p[2] <= radius * radius:
            return p


def rates(r: random.Random, cfg: ag.AgentConfig) -> list[int]:
    """q_dot as the laws leave it before the rate limit: mostly within 2x the limits, some
    exactly at them, zero, or saturated."""
    out = []
    for c in range(3):
        limit = cfg.rate_max_q24[c]
        u = r.random()
        if u < 0.1:
            out.append(r.choice((limit, -limit, limit + 1, -limit - 1, 0)))
        elif u < 0.15:
            out.append(r.choice((I32_MAX, I32_MIN, -I32_MAX)))
        else:
            out.append(uni(r, -2 * limit, 2 * limit))
    return out


def fast_i32(r: random.Random) -> int:
    """c_checks.any_i32's distribution (half uniform over int32, half shifted right by
    0..31) from two getrandbits calls: the states hold hundreds of values."""
    v = r.getrandbits(32) - (1 << 31)
    b = r.getrandbits(6)
    return v if b & 32 else v >> (b & 31)


def firmware_state(r: random.Random, cfg: ag.AgentConfig, strategy: int) -> ag.AgentState:
    """A state as the node hands it to the agent (firmware/node.py _gather), the agent's own
    fields as a previous step left them, its scratch fields garbage."""
    n = cfg.modules
    st = clone(fresh_state(n))
    st.strategy = strategy
    st.graph = r.choice(GRAPHS) if r.random() < 0.98 else r.choice((3, 7, 255))
    st.q_meas = box_q(r, cfg)
    if r.random() < 0.4:
        st.q_cmd = list(st.q_meas)
    else:
        st.q_cmd = [st.q_meas[0] + uni(r, -Q24 // 4, Q24 // 4),
                    fm.wrap_angle_q24(st.q_meas[1] + uni(r, -Q24 // 8, Q24 // 8)),
                    st.q_meas[2] + uni(r, -Q24 // 200, Q24 // 200)]
    tips = tip_pool()
    stale = r.choice((0.0, 0.0, 0.0, 0.1, 0.5, 1.0))
    st.nbr_p = [v for p in r.choices(tips, k=n) for v in p]
    st.nbr_fresh = [0 if r.random() < stale else 1 for _ in range(n)]
    st.nbr_fresh[cfg.index - 1] = uni(r, 0, 1)  # the own slot: unused
    if r.random() < 0.3:  # one shape for every module
        st.p_ref = list(tips[r.randrange(len(tips))]) * n
    else:
        st.p_ref = [v for p in r.choices(tips, k=n) for v in p]
    st.p_ref_fresh = [1 if r.random() < 0.95 else 0 for _ in range(n)]
    reach = min(n * cfg.s_max_q24, q24(120.0))
    st.target = within(r, reach * 9 // 10)
    u = r.random()
    if u < 0.3:
        st.tip = [fm.sat32(v + uni(r, -q24(0.003), q24(0.003))) for v in st.target]
    elif u < 0.45 and cfg.is_leader:  # the tracker agreeing with the leader's family model
        ag._family_model(cfg, st, *st.q_meas)
        st.tip = [fm.sat32(v + uni(r, -q24(0.003), q24(0.003))) for v in st.tip_model]
    else:
        st.tip = within(r, reach)
    st.tip_rot = list(rotation_pool()[r.randrange(512)])
    st.tip_fresh = 1 if r.random() < 0.85 else 0
    st.target_fresh = 1 if r.random() < 0.85 else 0
    ck.cc_tip_q24(*st.q_meas, st.p_own)
    st.v = [uni(r, -q24(3.0), q24(3.0)) >> uni(r, 0, 12) for _ in range(3)]
    if r.random() < 0.03:
        st.v = [r.choice((I32_MAX, I32_MIN, 0)) for _ in range(3)]
    st.q_dot = rates(r, cfg)
    st.free = [1, 1, 1] if r.random() < 0.8 else [uni(r, 0, 1) for _ in range(3)]
    st.err = [fast_i32(r) * uni(r, -2, 2) for _ in range(3)]
    junk = garbage_pool()
    for name in GARBAGE:
        setattr(st, name, junk[r.getrandbits(10)][:len(getattr(st, name))])
    if r.random() < 0.5:
        st.q_star = [fm.sat32(v + uni(r, -Q24 // 100, Q24 // 100)) for v in st.q_meas]
    else:
        st.q_star = box_q(r, cfg)
    st.q_rem = [uni(r, -(1 << 23), (1 << 23) - 1) for _ in range(3)]
    st.warm = r.choice((0, 1, 2))
    steps = cfg.warm_steps
    st.warm_count = r.choice((0, uni(r, 0, steps), steps - 1, steps, steps + 1))
    if r.random() < 0.7:
        st.seen = [*st.target, *st.p_ref[3 * n - 3:3 * n], st.strategy]
    else:
        st.seen = [fast_i32(r) for _ in range(7)]
    st.used_neighbours = uni(r, 0, n)
    st.leader_active = uni(r, 0, 1)
    st.saturated = uni(r, 0, 1)
    st.q_start = box_q(r, cfg)
    st.plan_count = r.choice((0, uni(r, 0, cfg.plan_steps), cfg.plan_steps - 1,
                              cfg.plan_steps, cfg.plan_steps + 1))
    st.plan_tip = [fm.sat32(v + uni(r, -Q24 // 20, Q24 // 20)) for v in st.tip]
    st.plan_tip_fresh = 1 if r.random() < 0.85 else 0
    st.bias = [uni(r, -Q24 // 20, Q24 // 20) for _ in range(3)]
    st.bias_rate = [uni(r, -Q24 // 10, Q24 // 10) for _ in range(3)]
    st.ramp_from = [uni(r, -Q24 // 5, Q24 // 5) for _ in range(3)]
    st.ramp_d = [uni(r, -Q24 // 5, Q24 // 5) for _ in range(3)]
    st.ramp_next = r.choice((-1, 0, 1, uni(r, 0, cfg.plan_steps + 1), cfg.plan_steps,
                             cfg.plan_steps + 1))
    return st


@cache
def garbage_pool() -> tuple[list[int], ...]:
    r = random.Random("garbage/15")
    return tuple([fast_i32(r) for _ in range(9)] for _ in range(1024))


#: state fields that every function writes before it reads them (or never reads): garbage
GARBAGE = ("q_dot_lead", "w", "y", "jfam", "jn", "tip_model", "rot_own", "rot_base", "ik_in",
           "ik_out", "q_iter")


def wide_state(r: random.Random, cfg: ag.AgentConfig, strategy: int) -> ag.AgentState:
    """Every state field any int32 (k and phi of q_meas not INT32_MIN: family_jacobian.h's
    documented exception; free 0 or 1; err any 33-bit value), flags any int32 (the per-module
    fresh flags, uint8_t in the C, any byte), the seen values sometimes the current ones."""
    n = cfg.modules
    st = clone(fresh_state(n))
    for name, value in vars_of(st).items():
        if isinstance(value, list):
            setattr(st, name, [fast_i32(r) for _ in value])
        else:
            setattr(st, name, fast_i32(r) if r.random() < 0.5 else r.randint(0, 2))
    st.strategy = strategy if r.random() < 0.9 else fast_i32(r)
    st.graph = r.choice(GRAPHS) if r.random() < 0.9 else fast_i32(r)
    st.q_meas[0] = max(st.q_meas[0], I32_MIN + 1)
    st.q_meas[1] = max(st.q_meas[1], I32_MIN + 1)
    st.free = [r.randint(0, 1) for _ in range(3)]
    st.err = [fast_i32(r) - fast_i32(r) for _ in range(3)]
    for name in ("nbr_fresh", "p_ref_fresh"):
        setattr(st, name, [r.choice((0, 1, fast_i32(r) & 0xFF)) for _ in range(n)])
    if r.random() < 0.5:
        st.seen = [*st.target, *st.p_ref[3 * n - 3:3 * n], st.strategy]
    return st


def vars_of(st: ag.AgentState) -> dict:
    return {name: getattr(st, name) for name in ag.AgentState.__slots__
            if name not in ("family", "formation", "flange_formation")}


class PlannerBudget:
    """How many samples of a test may run the planner (PLAN_SAMPLES // 6: plan_leader's own
    tests and the planned trajectories run it more), one in a hundred samples at most."""

    def __init__(self) -> None:
        self.left = max(3, PLAN_SAMPLES // 6)

    def take(self, r: random.Random) -> bool:
        if self.left > 0 and r.random() < 0.01:
            self.left -= 1
            return True
        return False


def agent_case(r: random.Random, wide: bool, role: str, budget: PlannerBudget | None = None
               ) -> dict:
    """A (config, state) case. role: 'any' module, a 'leader', a 'follower', a
    'formation_follower', or a 'planner' (a planned Consensus/Bipartite leader)."""
    plan_now = role == "planner" or (budget is not None and budget.take(r))
    law = "default" if plan_now or role == "formation_follower" else r.choice(LAWS)
    if plan_now:
        strategy = r.choice((STRATEGY_CONSENSUS, STRATEGY_BIPARTITE))
    elif role == "formation_follower":
        strategy = STRATEGY_FORMATION if r.random() < 0.9 else r.choice(STRATEGIES)
    else:
        strategy = r.choice(STRATEGIES) if r.random() < 0.98 else r.choice((3, 9, 255))
    leader = plan_now or role == "leader" or (role == "any" and r.random() < 0.4)
    if role in ("follower", "formation_follower"):
        leader = False
    if plan_now:
        n = r.randint(1, 12) if r.random() < 0.97 else r.choice((16, N_MAX))
    else:
        n = arm(r, heavy=leader, short=5 if wide else 8)  # the magnitudes matter there
    if not leader and n == 1:
        n = 2
    index = n if leader else r.randint(1, n - 1)
    plan = plan_now or r.random() < 0.3
    cfg = make_config(r, n, index, law, plan)
    if wide:
        cfg = wide_config(r, cfg)
        st = wide_state(r, cfg, strategy)
    else:
        st = firmware_state(r, cfg, strategy)
    if plan_now:  # armed (and for agent_step half the time re-armed by a new target)
        st.tip_fresh = st.target_fresh = 1
        st.warm = 2
        if r.random() < 0.5:
            st.seen[0] = fm.sat32(st.target[0] + 1) if st.target[0] != I32_MAX else 0
    elif cfg.plan and cfg.is_leader and st.strategy != STRATEGY_FORMATION:
        # the planner would run: keep it out (warm not 2, no re-arm)
        st.warm = r.choice((0, 1))
        st.seen = [*st.target, *st.p_ref[3 * n - 3:3 * n], st.strategy]
    return {"cfg": cfg, "st": st, "leader": 1 if cfg.is_leader and r.random() < 0.8 else 0}


def edge_case(r: random.Random, wide: bool) -> dict:
    n = arm(r)
    cfg = default_config(n, r.randint(1, n) if r.random() < 0.7 else n, "default", False)
    if wide:  # any int32 j and graph, and a tenth of the arms any index and size
        cfg = wide_config(r, cfg)
        if r.random() < 0.1:
            cfg.index, cfg.modules = any_i32(r), any_i32(r)
        return {"cfg": cfg, "graph": any_i32(r) if r.random() < 0.3 else r.choice(GRAPHS),
                "j": any_i32(r) if r.random() < 0.3 else r.randint(-1, N_MAX + 1)}
    return {"cfg": cfg, "graph": r.choice(GRAPHS) if r.random() < 0.95 else r.randint(3, 255),
            "j": r.randint(1, n)}


#: the functions that share each random case (each on its own copy of the state), by the
#: role their callers give them (firmware/agent.py agent_step): the generation of a case
#: costs as much as a cheap function, so a role's functions share it
GROUPS = {
    "any": ("collaborative_velocity", "default_rates", "limit_rates", "integrate",
            "paper_rates", "agent_step"),
    "leader": ("leader_rates", "leader_phase1", "update_tip_bias"),
    "formation_follower": ("formation_follower_rates",),
    "follower": ("consensus_ik_rates",),
}


def random_cases(group: str, wide: bool, samples: int | None = None):
    """The random cases of a group ('edge_weight_q24', 'plan_leader' or a GROUPS role)."""
    r = random.Random(f"{group}/{'wide' if wide else 'firmware'}/15")
    if group == "edge_weight_q24":
        return (edge_case(r, wide) for _ in range(samples or SAMPLES))
    if group == "plan_leader":
        count = samples or (PLAN_SAMPLES if not wide else max(10, PLAN_SAMPLES // 2))
        return (agent_case(r, wide, "planner") for _ in range(count))
    budget = PlannerBudget() if group in ("any", "leader") else None
    return (agent_case(r, wide, group, budget) for _ in range(samples or SAMPLES))


def group_mismatches(twin: Twin, group: str, cases) -> tuple[int, list[tuple]]:
    """(cases compared, (function, case summary, differing fields) where C and Python
    differ): each function of the group on its own copy of each case."""
    names = GROUPS.get(group, (group,))
    count = 0
    bad = []
    for case in cases:
        count += 1
        for name in names:
            mine = dict(case, st=clone(case["st"])) if "st" in case else case
            fields = run_case(twin, name, mine)
            case["c_cfg"] = mine.get("c_cfg")
            if fields:
                bad.append((name, summary(case), fields))
    return count, bad


RANDOM_GROUPS = ("edge_weight_q24", *GROUPS, "plan_leader")


# --- edge cases -----------------------------------------------------------------------------

def scenario(modules: int, index: int, law: str = "default", strategy: int = STRATEGY_CONSENSUS,
             graph: int = GRAPH_PATH, plan: bool = False, **fields) -> dict:
    """A hand-made case: an arm of equal modules bent at q (k, phi, s), everything fresh,
    the target a little off the tracker's tip; fields override state fields (after the
    defaults) — 'q_meas' given sets q_cmd and p_own with it."""
    cfg = default_config(modules, index, law, plan)
    st = ag.AgentState(modules)
    st.strategy = strategy
    st.graph = graph
    q = fields.pop("q_meas", [q24(2.0), q24(0.5), q24(LENGTH)])
    st.q_meas = list(q)
    st.q_cmd = list(q)
    p = [0] * 3
    ck.cc_tip_q24(*q, p)
    st.p_own = list(p)
    for j in range(modules):
        st.nbr_p[3 * j:3 * j + 3] = p
        st.nbr_fresh[j] = 1 if j != index - 1 else 0
        st.p_ref[3 * j:3 * j + 3] = p
        st.p_ref_fresh[j] = 1
    tip = [0] * 3
    fj.family_jacobian_q24(*q, modules, 1 if strategy == STRATEGY_BIPARTITE else 0,
                           fj.FamilyScratch(), [0] * 9, tip)
    st.tip = tip
    st.target = [tip[0] + q24(0.01), tip[1] - q24(0.02), tip[2] + q24(0.005)]
    st.tip_fresh = 1
    st.target_fresh = 1
    for name, value in fields.items():
        setattr(st, name, list(value) if isinstance(value, (list, tuple)) else value)
    return {"cfg": cfg, "st": st, "leader": cfg.is_leader}


def edge_scenarios() -> list[dict]:
    k_max = q24(params.K_MAX_PER_M)
    s_min = default_config(2, 2, "default", False).s_min_q24
    s_max = default_config(2, 2, "default", False).s_max_q24
    length = q24(LENGTH)
    out = []
    for modules in (1, 2, 3, 5, N_MAX):
        for index in sorted({1, modules // 2 or 1, modules}):
            for law in LAWS:
                for strategy in STRATEGIES:
                    for graph in GRAPHS:
                        out.append(scenario(modules, index, law, strategy, graph))
    qs = [[0, 0, length], [0, PI, length], [k_max, 0, length], [-k_max, PI, s_max],
          [k_max, -PI + 1, s_min], [k_max + 1, q24(1.0), s_max + 1], [-k_max - 1, 0, s_min - 1],
          [q24(3.0), PI, length], [q24(-3.0), -PI + 1, length], [1, 1, length]]
    for q in qs:
        for strategy in STRATEGIES:
            for index in (1, 3):
                for law in LAWS:
                    out.append(scenario(3, index, law, strategy, GRAPH_PATH, q_meas=q))
                    # pushing out of the box: a target far beyond the bend
                    out.append(scenario(3, index, law, strategy, GRAPH_LEADER_STAR, q_meas=q,
                                        target=[q24(0.5), q24(-0.5), q24(0.1)]))
    for modules in (1, 2, 4, N_MAX):
        i = modules
        for strategy in STRATEGIES:
            base = {"strategy": strategy, "graph": GRAPH_ALL_TO_ALL}
            out += [
                scenario(modules, i, **base, nbr_fresh=[0] * modules),  # every neighbour stale
                scenario(modules, i, **base, tip_fresh=0),  # stale tracker
                scenario(modules, i, **base, target_fresh=0),  # stale target
                scenario(modules, i, **base, tip_fresh=0, target_fresh=0),
                scenario(modules, i, **base, p_ref_fresh=[0] * modules),  # no reference yet
                scenario(modules, max(1, i - 1), **base, nbr_fresh=[0] * modules),
                scenario(modules, i, **base, v=[I32_MAX, I32_MIN, I32_MAX]),
                scenario(modules, i, **base, q_dot=[I32_MAX, I32_MIN, 0]),
                scenario(modules, i, **base, warm=0),
                scenario(modules, i, **base, warm=2, warm_count=5),
                scenario(modules, i, **base, warm=1, warm_count=100),
                scenario(modules, i, **base, free=[0, 1, 0]),
            ]
    for phi, rate in ((PI - 1, q24(5.0)), (PI, 1), (-PI + 1, -q24(5.0)), (-PI + 2, -1),
                      (PI - 10, 1 << 30), (-PI + 10, -(1 << 30)), (PI, 0), (0, I32_MAX),
                      (PI - 1, I32_MAX), (-PI + 1, I32_MIN)):
        for rem in (0, (1 << 23) - 1, -(1 << 23)):
            # phi wrapping at +-pi, the remainder carried
            out.append(scenario(2, 1, q_cmd=[0, phi, length], q_dot=[0, rate, 0],
                                q_rem=[rem, rem, -rem]))
    for rate in ((q24(10.0), q24(10.0), q24(0.2)), (q24(10.0) + 1, 0, 0), (q24(20.0), q24(30.0),
                 q24(0.4)), (0, 0, q24(0.2) + 1), (-q24(40.0), q24(40.0), -q24(0.8)),
                 (I32_MIN, I32_MIN, I32_MIN), (I32_MAX, 0, I32_MIN)):
        out.append(scenario(2, 2, q_dot=list(rate)))  # limits and saturation
    return out


EDGES = edge_scenarios()


# --- the tests ------------------------------------------------------------------------------

def test_every_public_function_of_the_agent_is_covered(core):
    lib, _ = core
    public = sorted(name for name, obj in vars(ag).items() if callable(obj)
                    and getattr(obj, "__module__", "") == ag.__name__
                    and not isinstance(obj, type) and not name.startswith("_"))
    assert public == sorted(FUNCTIONS + WALKS)
    assert all(hasattr(lib, name) for name in FUNCTIONS + WALKS)
    assert (lib.AGENT_N_MAX, lib.AGENT_PLAN_SEEDS, lib.AGENT_PLAN_ITERS) == (
        N_MAX, ag.PLAN_SEEDS, ag.PLAN_ITERS)
    assert lib.AGENT_MODULE_LENGTH_Q24 == fm.q24_from_float(LENGTH, "length")


def test_the_structs_hold_the_python_fields(twin: Twin):
    """struct agent_config has AgentConfig's fields, then its class attribute flange (1 in
    FlangeAgentConfig), struct agent_state AgentState's but the two scratch objects, in the
    Python's order, then the C-only scratch union (the family model's work space, sized for
    both scratch objects); arrays sized for 64 modules."""
    assert [name for name, _ in twin.cfg_fields] == [*ag.AgentConfig.__slots__, "flange"]
    assert [name for name, _ in twin.st_fields] == [
        name for name in ag.AgentState.__slots__
        if name not in ("family", "formation", "flange_formation")]
    assert [name for name, _ in twin.ffi.typeof("struct agent_state").fields][-2:] == list(C_ONLY)
    cfg = ag.AgentConfig(modules=N_MAX, index=N_MAX)
    st = ag.AgentState(N_MAX)
    lengths = dict(twin.cfg_fields) | dict(twin.st_fields)
    for obj in (cfg, st):
        for name in lengths:
            if hasattr(obj, name):
                value = getattr(obj, name)
                assert lengths[name] == (len(value) if isinstance(value, list) else 0), name


def test_the_fast_copies_are_copy_to_c(twin: Twin):
    """Twin's copies give what hil_sim.cfirmware's copy_to_c / copy_from_c give."""
    r = random.Random(1)
    for wide in (False, True):
        for _ in range(50):
            case = agent_case(r, wide, "any")
            cfg, st = case["cfg"], case["st"]
            c_cfg = twin.ffi.new("struct agent_config *")
            cfirmware.copy_to_c(twin.ffi, c_cfg, cfg)
            c_st = twin.ffi.new("struct agent_state *")
            cfirmware.copy_to_c(twin.ffi, c_st, st, C_ONLY)
            assert twin.ffi.buffer(c_cfg)[:] == twin.ffi.buffer(twin.config(cfg))[:]
            assert twin.ffi.buffer(c_st)[:] == twin.ffi.buffer(twin.state(st))[:]
            back = clone(st)
            for name in vars_of(back):
                value = getattr(back, name)
                setattr(back, name, [0] * len(value) if isinstance(value, list) else 0)
            cfirmware.copy_from_c(twin.ffi, c_st, back, C_ONLY)
            assert vars_of(back) == vars_of(st)


@pytest.mark.parametrize("modules", [1, 2, 3, 16, N_MAX])
def test_agent_state_init_is_the_python_state(twin: Twin, modules: int):
    c = twin.ffi.new("struct agent_state *")
    twin.ffi.buffer(c)[:] = b"\xa5" * twin.ffi.sizeof("struct agent_state")
    twin.lib.agent_state_init(c, modules)
    assert twin.differing(c, ag.AgentState(modules)) == []


def neighbour_domain():
    """(cfg, graph) over next_neighbour's domain: every index of small arms and of N_MAX,
    every graph and codes beyond them (an unknown graph acts as the star)."""
    for n in (1, 2, 3, 4, 7, 16, N_MAX):
        for i in range(1, n + 1):
            cfg = default_config(n, i, "default", False)
            for g in (*GRAPHS, 3, 255, -1):
                yield cfg, g


def test_next_neighbour_walks_the_edges_of_edge_weight():
    """The Python's walk visits exactly the modules with a nonzero weight, in order."""
    for cfg, g in neighbour_domain():
        walked = []
        j = ag.next_neighbour(cfg, g, 0)
        while j <= cfg.modules:
            walked.append(j)
            j = ag.next_neighbour(cfg, g, j)
        edges = [j for j in range(1, cfg.modules + 1) if ag.edge_weight_q24(cfg, g, j) != 0]
        assert walked == edges, (cfg.modules, cfg.index, g)


def test_c_next_neighbour_is_the_python(twin: Twin):
    bad = [(cfg.modules, cfg.index, g, j) for cfg, g in neighbour_domain()
           for j in range(cfg.modules + 1)
           if twin.lib.next_neighbour(twin.config(cfg), g, j) != ag.next_neighbour(cfg, g, j)]
    assert bad == []


@pytest.mark.parametrize("name", FUNCTIONS)
def test_c_is_bit_exact_on_the_edge_cases(twin: Twin, name: str):
    if name == "edge_weight_q24":
        cases = [{"cfg": default_config(n, i, "default", False), "graph": g, "j": j}
                 for n in (1, 2, 3, 4, 7, N_MAX) for i in range(1, n + 1)
                 for g in (*GRAPHS, 3, 255, -1) for j in (-1, 0, 1, i - 1, i, i + 1, n, n + 1)]
    elif name == "plan_leader":
        cases = [scenario(n, n, strategy=s, graph=g, plan=True, q_meas=q)
                 for n in (1, 2, 10) for s in (STRATEGY_CONSENSUS, STRATEGY_BIPARTITE)
                 for g in (GRAPH_PATH, GRAPH_LEADER_STAR)
                 for q in ([0, 0, q24(LENGTH)], [q24(8.0), PI, q24(1.3 * LENGTH)])]
        cases.append(scenario(N_MAX, N_MAX, plan=True))
    else:
        cases = [dict(case, st=clone(case["st"])) for case in EDGES]
        if name in ("leader_phase1", "agent_step"):
            planned = [scenario(n, n, strategy=s, graph=GRAPH_PATH, plan=True, warm=w)
                       for n in (1, 10) for s in STRATEGIES for w in (0, 1, 2)]
            cases += planned
    count, bad = mismatches(twin, name, cases)
    assert count > 0 and bad == [], f"{name}: {len(bad)} of {count} differ, e.g. {bad[:3]}"


@pytest.mark.parametrize("group", RANDOM_GROUPS)
def test_c_is_bit_exact_on_the_firmware_domain(twin: Twin, group: str):
    count, bad = group_mismatches(twin, group, random_cases(group, wide=False))
    assert bad == [], f"{group}: {len(bad)} differ in {count} cases, e.g. {bad[:3]}"


@pytest.mark.parametrize("group", RANDOM_GROUPS)
def test_c_is_bit_exact_on_the_whole_int32_range(twin: Twin, group: str):
    count, bad = group_mismatches(twin, group, random_cases(group, wide=True))
    assert bad == [], f"{group}: {len(bad)} differ in {count} cases, e.g. {bad[:3]}"


def test_the_random_domain_reaches_the_branches():
    """The firmware domain's cases reach what the law does at its corners: a frozen
    coordinate (active set), the rate limit, phi wrapped by integrate, the warm start's
    every phase change, the planner, a Formation follower holding (no fresh neighbour) and
    averaging over a non-unit weight sum; the whole-range cases reach the wide forms
    (|tip - target| beyond int32, neighbour sums beyond 32 bits)."""
    seen = set()
    r = random.Random(9)
    for _ in range(3000):
        case = agent_case(r, False, "any")
        cfg, st = case["cfg"], clone(case["st"])
        warm = st.warm
        phi = st.q_cmd[1]
        ag.agent_step(cfg, st)
        if 0 in st.free:
            seen.add("frozen")
        if st.saturated:
            seen.add("saturated")
        if cfg.law == LAW_DEFAULT and cfg.is_leader and st.leader_active:
            seen.add(f"warm {warm}->{st.warm}")
        if abs(st.q_cmd[1] - phi) > PI:
            seen.add("wrapped")
    assert {"frozen", "saturated", "wrapped", "warm 2->1", "warm 1->0", "warm 1->1",
            "warm 0->0", "warm 2->0"} <= seen, seen
    planned = [c for c in random_cases("any", False, 3000)
               if c["cfg"].plan and c["st"].warm == 2 and c["cfg"].is_leader]
    assert planned
    follower = list(random_cases("formation_follower", False, 500))
    holds = sum(c["st"].nbr_fresh.count(1) == 0 for c in follower)
    weights = {sum(ag.edge_weight_q24(c["cfg"], c["st"].graph, j + 1)
                   for j in range(c["cfg"].modules) if c["st"].nbr_fresh[j]) for c in follower}
    assert holds > 0 and {0, Q24} < weights  # and sums of 1/(N - 1) that are not 1
    r = random.Random(10)
    wide = 0
    for _ in range(500):
        case = agent_case(r, True, "leader")
        st = case["st"]
        wide += any(abs(a - b) >= 1 << 31 for a, b in zip(st.tip, st.target, strict=True))
    assert wide > 50
    sums = []
    sat32 = fm.sat32
    with pytest.MonkeyPatch.context() as patch:  # with c = 1 sat32 sees the sum v itself
        patch.setattr(ag, "sat32", lambda x: sums.append(abs(x)) or sat32(x))
        for _ in range(500):
            case = agent_case(r, True, "any")
            cfg = wide_config(r, case["cfg"])
            cfg.coupling_q24 = Q24
            ag.collaborative_velocity(cfg, clone(case["st"]))
    assert sum(x >= 1 << 32 for x in sums) > 10  # the C's wide product c v


def test_integrate_at_slow_rates_is_bit_exact(twin: Twin):
    """agent.h's second phi precondition: periods up to 1 s (|dt| < 2^24) with q_cmd[1]
    within (-pi, pi], any rate and remainder: one wrap keeps phi in int32."""
    r = random.Random(22)
    cases = []
    for rate_hz in (1.001, 1.5, 2.0, 5.0, 10.0, 24.0):
        cfg = ag.AgentConfig(modules=2, index=1, rate_hz=rate_hz)
        assert abs(cfg.dt_q24) < Q24
        for _ in range(300):
            st = clone(fresh_state(2))
            st.q_cmd = [fast_i32(r), r.choice((PI, -PI + 1, angle(r))), fast_i32(r)]
            st.q_dot = [r.choice((I32_MAX, I32_MIN, fast_i32(r))) for _ in range(3)]
            st.q_rem = [fast_i32(r) for _ in range(3)]
            cases.append({"cfg": cfg, "st": st})
    count, bad = mismatches(twin, "integrate", cases)
    assert bad == [], f"{len(bad)} of {count} differ, e.g. {bad[:3]}"


def test_the_family_model_at_int32_min_is_the_python_with_saturated_arguments(
        twin: Twin, monkeypatch):
    """k or phi of a Consensus / Bipartite leader's own q at INT32_MIN: the Python's family
    model hands the mirrored member 2^31 (not an int32); the C saturates it (agent.h,
    family_jacobian.h) and is otherwise the Python bit for bit."""
    r = random.Random(21)
    cases = []
    while len(cases) < 200:
        case = agent_case(r, True, "leader")
        st = case["st"]
        st.strategy = r.choice((STRATEGY_CONSENSUS, STRATEGY_BIPARTITE))
        st.q_meas[r.randint(0, 1)] = I32_MIN
        if r.random() < 0.5:
            st.q_meas[0] = st.q_meas[1] = I32_MIN
        n = case["cfg"].modules
        st.warm = r.choice((0, 1))  # no planner (plan_leader starts from q_meas as well)
        st.seen = [*st.target, *st.p_ref[3 * n - 3:3 * n], st.strategy]
        cases.append(case)
    names = ("leader_rates", "leader_phase1", "default_rates", "agent_step")
    differ = sum(bool(run_case(twin, name, dict(c, st=clone(c["st"])))) for c in cases
                 for name in names)
    assert differ > 0  # the documented difference is real
    for fn in ("cc_tip_q24", "cc_rotation_q30", "cc_jacobian_q24"):
        original = getattr(fj, fn)
        monkeypatch.setattr(fj, fn, lambda k, phi, s, out, f=original: f(
            fm.sat32(k), fm.sat32(phi), s, out))
    bad = [(name, summary(c)) for c in cases for name in names
           if run_case(twin, name, dict(c, st=clone(c["st"])))]
    assert bad == [], f"{len(bad)} differ, e.g. {bad[:3]}"


# --- trajectories ---------------------------------------------------------------------------

#: what the node writes into the agent before each step (firmware/node.py _gather)
INPUTS = ("strategy", "graph", "q_meas", "nbr_p", "nbr_fresh", "p_ref", "p_ref_fresh", "tip",
          "tip_rot", "tip_fresh", "target", "target_fresh", "plan_tip", "plan_tip_fresh")


def chain(qs: list[list[int]]) -> tuple[list[int], list[int]]:
    """World tip (Q24) and orientation (Q30) of modules in series (base at the origin)."""
    rot = [Q30, 0, 0, 0, Q30, 0, 0, 0, Q30]
    pos = [0, 0, 0]
    p = [0] * 3
    rp = [0] * 3
    r9 = [0] * 9
    for q in qs:
        ck.cc_tip_q24(*q, p)
        la.mat3_vec_q30_q24(rot, p, rp)
        pos = [fm.sat32(a + b) for a, b in zip(pos, rp, strict=True)]
        ck.cc_rotation_q30(*q, r9)
        nxt = [0] * 9
        la.mat3_mul_q30_qn(rot, r9, nxt)
        rot = nxt
    return pos, rot


class Arm:
    """A kinematic arm of n modules, each one an agent in Python and in C: a module reaches
    its command in one period (its measured q is its last q_cmd), its local tip is cc_tip of
    it, the tracker sees the chain of the modules. Both sides get the same inputs; their
    states are compared after every step."""

    def __init__(self, twin: Twin, n: int, strategy: int, graph: int, law: str, plan: bool,
                 seed: str, leader_gain: float = 1.0, long_arm: bool = False) -> None:
        self.twin = twin
        self.n = n
        self.strategy = strategy
        self.graph = graph
        self.r = random.Random(seed)
        self.cfgs = [ag.AgentConfig(modules=n, index=i, law=law, plan=plan,
                                    leader_gain=leader_gain, **(LONG_ARM if long_arm else {}))
                     for i in range(1, n + 1)]
        self.c_cfgs = [twin.config(cfg) for cfg in self.cfgs]
        self.inputs = [(name, length) for name, length in twin.st_fields if name in INPUTS]
        self.py = [ag.AgentState(n) for _ in range(n)]
        self.c = []
        for st in self.py:
            c = twin.ffi.new("struct agent_state *")
            twin.lib.agent_state_init(c, n)
            assert twin.differing(c, st) == []
            self.c.append(c)
        cfg = self.cfgs[0]
        start = [q24(self.r.uniform(-1.0, 1.0)), angle(self.r), q24(LENGTH)]
        self.q = [[start[0] + self.r.randint(-Q24 // 10, Q24 // 10), start[1],
                   start[2] + self.r.randint(-Q24 // 500, Q24 // 500)] for _ in range(n)]
        for q, st, c in zip(self.q, self.py, self.c, strict=True):  # resync: q_cmd := q
            st.q_cmd = list(q)
            c.q_cmd[0:3] = q
        shapes = [box_q(self.r, cfg) for _ in range(2)]
        self.refs = []
        for j in range(n):
            p = [0] * 3
            ck.cc_tip_q24(*shapes[j % 2], p)
            self.refs += p
        self.targets = [self.reachable(), self.reachable()]
        self.warm: list[int] = []
        self.stale_tracker: range = range(0)
        self.stale_target: range = range(0)

    def reachable(self) -> list[int]:
        """A target the arm can reach: the tip of the strategy's family at some q."""
        tip = [0] * 3
        n = self.n
        if self.strategy == STRATEGY_FORMATION:
            q = [0] * 3
            ck.cc_ik_position_q24(self.refs[3 * n - 3:], 0, q)
            q = [q[0] + self.r.randint(-Q24 // 2, Q24 // 2), q[1] + self.r.randint(-Q24 // 4,
                 Q24 // 4), q[2]]
            fj.formation_family_jacobian_q24(*q, n, self.refs, self.cfgs[-1].damp_own_q30,
                                             fj.FormationScratch(n), [0] * 9, tip)
        else:
            q = box_q(self.r, self.cfgs[0])
            q[0] = q[0] // 2
            fj.family_jacobian_q24(*q, n, 1 if self.strategy == STRATEGY_BIPARTITE else 0,
                                   fj.FamilyScratch(), [0] * 9, tip)
        return tip

    def step(self, t: int, target: int) -> list[tuple[int, int, list[str]]]:
        """One kinematic period of every module; the (step, module, fields) that differ."""
        n = self.n
        meas = [list(st.q_cmd) for st in self.py]
        tips = []
        for q in meas:
            p = [0] * 3
            ck.cc_tip_q24(*q, p)
            tips += p
        world, rot = chain(meas)
        bad = []
        for i, (cfg, st, c, c_cfg) in enumerate(zip(self.cfgs, self.py, self.c, self.c_cfgs,
                                                     strict=True)):
            st.strategy = self.strategy
            st.graph = self.graph
            st.q_meas = list(meas[i])
            st.nbr_p = list(tips)
            st.nbr_fresh = [0 if j == i or self.r.random() < 0.02 else 1 for j in range(n)]
            st.p_ref = list(self.refs)
            st.p_ref_fresh = [0 if (j == n - 1 and t < 3) else 1 for j in range(n)]
            if cfg.is_leader:
                st.tip = list(world)
                st.tip_rot = list(rot)
                # the plans' chain as the node would give it: the tracker 3 mm off it
                st.plan_tip = [world[0] - Q24 // 333, world[1], world[2] + Q24 // 500]
                st.plan_tip_fresh = 1
                st.tip_fresh = 0 if t in self.stale_tracker else 1
                st.target = list(self.targets[target])
                st.target_fresh = 0 if t in self.stale_target else 1
            self.twin.write(c, st, self.inputs)
            ag.agent_step(cfg, st)
            self.twin.lib.agent_step(c_cfg, c)
            fields = self.twin.differing(c, st)
            if fields:
                bad.append((t, i + 1, fields))
        self.warm.append(self.py[-1].warm)
        return bad

    def run(self, steps: int, switch: dict[int, int] | None = None) -> list[tuple]:
        """steps periods; the second target once the leader's warm start has been done for
        10 periods, or from 75 % of the steps; the tracker stale for 12 periods from 35 %,
        the target for 4 from 45 %; switch: step -> a new strategy."""
        self.stale_tracker = range(steps * 35 // 100, steps * 35 // 100 + 12)
        self.stale_target = range(steps * 45 // 100, steps * 45 // 100 + 4)
        bad = []
        target = 0
        for t in range(steps):
            if switch and t in switch:
                self.strategy = switch[t]
            bad += self.step(t, target)
            if len(bad) > 20:
                break
            if t >= steps * 75 // 100 or self.warm[-10:] == [0] * 10:
                target = 1
        return bad


def phases(warm: list[int]) -> set[str]:
    """What the leader's warm start went through, from its warm after each step: 'armed' (2:
    waiting for its reference), 'running' (1), 'done' (0), 're-armed' (running again after
    done: a re-arm and phase 1 happen in one step)."""
    out = {name for value, name in ((2, "armed"), (1, "running"), (0, "done")) if value in warm}
    if any(a == 0 and b != 0 for a, b in zip(warm, warm[1:], strict=False)):
        out.add("re-armed")
    return out


COMBOS = [(s, g, law) for s in STRATEGIES for g in GRAPHS for law in LAWS]


@pytest.mark.parametrize(("strategy", "graph", "law"), COMBOS,
                         ids=[f"s{s}-g{g}-{law}" for s, g, law in COMBOS])
def test_trajectories_are_bit_exact(twin: Twin, strategy: int, graph: int, law: str):
    n = 3 + (strategy + graph) % 3
    arm_ = Arm(twin, n, strategy, graph, law, False, f"trajectory/{strategy}/{graph}/{law}")
    bad = arm_.run(400 if law == "default" else 250)
    assert bad == [], f"{len(bad)} module steps differ, e.g. {bad[:3]}"
    if law == "default" and strategy == STRATEGY_FORMATION:
        assert phases(arm_.warm) == {"armed", "running", "done", "re-armed"}, arm_.warm


PLANNED = [(10, STRATEGY_CONSENSUS, GRAPH_LEADER_STAR), (12, STRATEGY_BIPARTITE, GRAPH_LEADER_STAR),
           (12, STRATEGY_CONSENSUS, GRAPH_PATH)]


@pytest.mark.parametrize("long_arm", [False, True], ids=["K", "min-jerk+bias"])
@pytest.mark.parametrize(("n", "strategy", "graph"), PLANNED)
def test_planned_trajectories_are_bit_exact(twin: Twin, n: int, strategy: int, graph: int,
                                            long_arm: bool, monkeypatch):
    """The planned leader (K = 5): planned when armed (at the start and for the second
    target), phase 1 runs and ends, then the law; with the long-arm options phase 1 is the
    min-jerk path (0.1 s per module here) and the law runs on the model's tip and the bias."""
    plans = []
    plan = ag.plan_leader
    monkeypatch.setattr(ag, "plan_leader", lambda cfg, st: plans.append(st.warm) or plan(cfg, st))
    monkeypatch.setitem(LONG_ARM, "plan_s_per_module", 0.1)
    arm_ = Arm(twin, n, strategy, graph, "default", True, f"planned/{n}", leader_gain=5.0,
               long_arm=long_arm)
    bad = arm_.run(500)
    assert bad == [], f"{len(bad)} module steps differ, e.g. {bad[:3]}"
    assert phases(arm_.warm) >= {"running", "done", "re-armed"}, arm_.warm
    assert plans == [2, 2]


SIZES = [(1, STRATEGY_CONSENSUS, GRAPH_LEADER_STAR, 150),
         (1, STRATEGY_FORMATION, GRAPH_PATH, 150),
         (2, STRATEGY_FORMATION, GRAPH_ALL_TO_ALL, 250),
         (2, STRATEGY_BIPARTITE, GRAPH_PATH, 200),
         (N_MAX, STRATEGY_FORMATION, GRAPH_ALL_TO_ALL, 30),
         (N_MAX, STRATEGY_CONSENSUS, GRAPH_PATH, 40)]


@pytest.mark.parametrize(("n", "strategy", "graph", "steps"), SIZES)
def test_trajectories_of_1_2_and_64_modules_are_bit_exact(twin: Twin, n: int, strategy: int,
                                                          graph: int, steps: int):
    arm_ = Arm(twin, n, strategy, graph, "default", False, f"size/{n}/{strategy}")
    bad = arm_.run(steps)
    assert bad == [], f"{len(bad)} module steps differ, e.g. {bad[:3]}"


def test_a_strategy_switch_is_bit_exact(twin: Twin):
    """Consensus, then Formation (re-arms the warm start), then Bipartite."""
    arm_ = Arm(twin, 4, STRATEGY_CONSENSUS, GRAPH_PATH, "default", False, "switch")
    bad = arm_.run(400, {150: STRATEGY_FORMATION, 300: STRATEGY_BIPARTITE})
    assert bad == [], f"{len(bad)} module steps differ, e.g. {bad[:3]}"
    assert 2 in arm_.warm[150:152]


# --- the static wide helpers, white-box -----------------------------------------------------

HELPER_CDEF = """
int64_t t_mul_shr(int64_t a, int64_t b, int n);
int32_t t_div_q_i64(int64_t a, int64_t b, int n);
uint64_t t_isqrt_wide(uint64_t hi, uint64_t lo);
void t_sum_sq3(int64_t x, int64_t y, int64_t z, uint64_t *hi, uint64_t *lo);
int32_t t_wrap_angle_i64(int64_t a);
void t_mat3t_vec_q30_wide(const int32_t m9[9], const int64_t v3[3], int32_t out3[3]);
int t_wide_at_most(uint64_t hi, uint64_t lo, int64_t limit);
"""
HELPERS = """
int64_t t_mul_shr(int64_t a, int64_t b, int n) { return mul_shr(a, b, n); }
int32_t t_div_q_i64(int64_t a, int64_t b, int n) { return div_q_i64(a, b, n); }
uint64_t t_isqrt_wide(uint64_t hi, uint64_t lo) { wide_t x; x.hi = hi; x.lo = lo;
                                                 return isqrt_wide(x); }
void t_sum_sq3(int64_t x, int64_t y, int64_t z, uint64_t *hi, uint64_t *lo)
{ wide_t s = sum_sq3(x, y, z); *hi = s.hi; *lo = s.lo; }
int32_t t_wrap_angle_i64(int64_t a) { return wrap_angle_i64(a); }
void t_mat3t_vec_q30_wide(const int32_t m9[9], const int64_t v3[3], int32_t out3[3])
{ mat3t_vec_q30_wide(m9, v3, out3); }
int t_wide_at_most(uint64_t hi, uint64_t lo, int64_t limit)
{ wide_t x; x.hi = hi; x.lo = lo; return wide_at_most(x, limit); }
"""


@pytest.fixture(scope="module")
def helpers(core, tmp_path_factory):
    """agent.c's static wide helpers, callable (one translation unit with them): their
    128-bit paths are beyond what most random cases of the public functions reach."""
    lib, ffi = build_white_box(
        tmp_path_factory, "_softarm_agent_helpers", HELPER_CDEF, ("agent.c",), HELPERS,
        ("fixmath.c", "linalg3.c", "cc_kinematics.c", "family_jacobian.c", "wide.c"))
    return lib, ffi


def any_i64(r: random.Random, bits: int = 63) -> int:
    """An integer of |.| < 2^bits, log-uniform in magnitude, a tenth of them an extreme."""
    top = (1 << bits) - 1
    if r.random() < 0.1:
        return r.choice((0, 1, -1, top, -top, -top - 1 if bits == 63 else -top, 1 << 32))
    return r.randint(-top, top) >> r.randint(0, bits)


def test_the_wide_helpers_are_exact(helpers):
    """Each exact wide form against Python's unbounded ints, on operands of every
    magnitude: products up to 2^126, 128-bit square roots and sums of squares, the 96-bit
    division, 33-bit angles and M^T v with 33-bit v."""
    lib, ffi = helpers
    r = random.Random(15)
    hi, lo = ffi.new("uint64_t *"), ffi.new("uint64_t *")
    m9, v3, out3 = ffi.new("int32_t[9]"), ffi.new("int64_t[3]"), ffi.new("int32_t[3]")
    bad = []
    checked = 0
    for _ in range(SAMPLES):
        a, b = any_i64(r), any_i64(r)
        n = r.randint(1, 63)
        want = (a * b + (1 << (n - 1))) >> n
        if -(1 << 63) <= want < 1 << 63:
            checked += 1
            if lib.t_mul_shr(a, b, n) != want:
                bad.append(("mul_shr", a, b, n))
        m = r.randint(0, 32)
        if lib.t_div_q_i64(a, b, m) != fm.div_q(a, b, m):
            bad.append(("div_q_i64", a, b, m))
        x = r.getrandbits(128) >> r.randint(0, 127)
        if lib.t_isqrt_wide(x >> 64, x & ((1 << 64) - 1)) != fm.isqrt_u64(x):
            bad.append(("isqrt_wide", x))
        xs = [any_i64(r) for _ in range(3)]
        lib.t_sum_sq3(*xs, hi, lo)
        total = sum(v * v for v in xs)
        if (hi[0] << 64) | lo[0] != total:
            bad.append(("sum_sq3", xs))
        limit = any_i64(r) if r.random() < 0.5 else total - r.randint(-1, 1)
        if -(1 << 63) <= limit < 1 << 63 and total < 1 << 128:
            if lib.t_wide_at_most(total >> 64, total & ((1 << 64) - 1), limit) != (
                    total <= limit):
                bad.append(("wide_at_most", total, limit))
        angle_ = any_i64(r, 34)
        if lib.t_wrap_angle_i64(angle_) != fm.wrap_angle_q24(angle_):
            bad.append(("wrap_angle_i64", angle_))
        m = [fast_i32(r) for _ in range(9)]
        v = [any_i64(r, 32) for _ in range(3)]
        m9[0:9] = m
        v3[0:3] = v
        got = [0] * 3
        lib.t_mat3t_vec_q30_wide(m9, v3, out3)
        la.mat3t_vec_q30_q24(m, v, got)
        if list(out3) != got:
            bad.append(("mat3t_vec_q30_wide", m, v))
    assert bad == [], f"{len(bad)} differ, e.g. {bad[:3]}"
    assert checked > SAMPLES // 4


# --- the comparison sees a difference -------------------------------------------------------

def off_by_one(monkeypatch, name: str, index: int | None = None) -> None:
    """Make firmware/agent.py's ``name`` one LSB off: its return value, or its output array's
    element ``index`` (the last argument)."""
    original = getattr(ag, name)

    def patched(*args):
        ret = original(*args)
        if index is None:
            return ret + 1
        args[-1][index] += 1
        return ret

    monkeypatch.setattr(ag, name, patched)


#: function -> (a helper of firmware/agent.py it calls, the output element patched or None)
PATCHES = {
    "edge_weight_q24": ("div_q", None),
    "collaborative_velocity": ("edge_weight_q24", None),
    "leader_rates": ("dls3_solve_q24", 1),
    "default_rates": ("cc_dls_solve_q24", 0),
    "limit_rates": ("abs_sat", None),
    "integrate": ("clamp", None),
    "paper_rates": ("mat3t_vec_q30_q24", 2),
    "formation_follower_rates": ("cc_ik_position_q24", 0),
    "plan_leader": ("dls3_solve_q24", 0),
    "leader_phase1": ("wrap_angle_q24", None),
    "update_tip_bias": ("sat32", None),
    "consensus_ik_rates": ("cc_ik_position_q24", 0),
    "agent_step": ("cc_tip_q24", 2),
}


@pytest.mark.parametrize("name", FUNCTIONS)
def test_the_check_sees_a_difference(twin: Twin, monkeypatch, name: str):
    """The comparison is not vacuous: with a helper of the Python one LSB off, C and Python
    differ on some cases of the function's random domain."""
    helper, index = PATCHES[name]
    off_by_one(monkeypatch, helper, index)
    group = next((g for g, names in GROUPS.items() if name in names), name)
    cases = random_cases(group, False, 6 if name == "plan_leader" else 300)
    assert mismatches(twin, name, cases)[1]


def test_the_trajectory_check_sees_a_difference(twin: Twin, monkeypatch):
    off_by_one(monkeypatch, "cc_tip_q24", 0)
    assert Arm(twin, 3, STRATEGY_CONSENSUS, GRAPH_PATH, "default", False, "off").run(5)


# --- the sanitizer driver's stream ----------------------------------------------------------

class Stream(c_checks.Stream):
    """The pseudo-random stream of tests/c/stream.h (xorshift64) and the draws of
    tests/c/sanitize_agent.c."""

    def positive(self) -> int:
        return self.value() & 0x7FFFFFFF

    def flag(self) -> int:
        return 1 if self.u64() % 4 != 0 else 0

    def draw_config(self) -> ag.AgentConfig:
        cfg = ag.AgentConfig.__new__(ag.AgentConfig)
        wide = self.u64() % 8
        cfg.modules = n = 1 + self.u64() % (64 if wide == 0 else 8)
        role = self.u64() % 3
        cfg.index = n if role == 0 else 1 + self.u64() % n
        cfg.is_leader = 1 if cfg.index == n else 0
        cfg.law = self.u64() % 2
        cfg.dt_q24 = 1 + self.u64() % (Q24 // 25)
        cfg.coupling_q24 = self.value()
        cfg.leader_gain_q24 = self.value()
        cfg.damp_own_q30 = self.values(3)
        cfg.leader_lam_sq_q30 = self.value()
        cfg.leader_col_q24 = self.values(3)
        cfg.leader_out_q24 = self.values(3)
        cfg.leader_inv_len_q24 = self.value()
        cfg.rate_max_q24 = [self.positive() for _ in range(3)]
        cfg.k_max_q24 = self.positive()
        cfg.s_min_q24 = self.value()
        cfg.s_max_q24 = self.value()
        cfg.phi_max_q24 = PI
        cfg.arm_len_q24 = self.value()
        cfg.inv_len_q24 = self.value()
        cfg.warm_steps = self.u64() % 200
        cfg.warm_done_sq = self.value() ** 2
        cfg.warm_settle_sq = self.value() ** 2
        plan = self.u64() % 16
        cfg.plan = 1 if plan == 0 and n <= 4 else 0
        cfg.plan_k0_q24 = self.value()
        cfg.plan_step_q24 = self.positive()
        cfg.module_len_q24 = self.value()
        cfg.plan_steps = self.u64() % 300
        cfg.plan_inv_t_q24 = self.value()
        cfg.bias_w_q24 = 0 if self.u64() % 2 == 0 else self.value()
        cfg.bias_w2_q24 = self.value()
        cfg.follower_ik = self.u64() % 2
        return cfg

    def draw_state(self, cfg: ag.AgentConfig) -> ag.AgentState:
        n = cfg.modules
        st = clone(fresh_state(n))
        st.strategy = self.u64() % 4
        st.graph = self.u64() % 4
        st.q_cmd = self.values(3)
        st.q_meas = [self.not_min(), self.not_min(), self.value()]
        st.nbr_p = self.values(3 * n)
        st.nbr_fresh = [self.flag() for _ in range(n)]
        st.p_ref = self.values(3 * n)
        st.p_ref_fresh = [self.flag() for _ in range(n)]
        st.tip = self.values(3)
        st.tip_rot = self.values(9)
        st.tip_fresh = self.flag()
        st.target = self.values(3)
        st.target_fresh = self.flag()
        st.p_own = self.values(3)
        st.v = self.values(3)
        st.q_dot = self.values(3)
        st.q_dot_lead = self.values(3)
        st.free = [self.u64() & 1 for _ in range(3)]
        st.err = [self.value() - self.value() for _ in range(3)]
        for name in ("w", "y", "jfam", "jn", "tip_model", "rot_own", "rot_base", "ik_in",
                     "ik_out", "q_star", "q_iter", "q_rem"):
            setattr(st, name, self.values(len(getattr(st, name))))
        st.warm = self.u64() % 3
        st.warm_count = self.value()
        if self.u64() % 2 == 0:
            st.seen = [*st.target, *st.p_ref[3 * n - 3:], st.strategy]
        else:
            st.seen = self.values(7)
        st.used_neighbours = self.value()
        st.leader_active = self.value()
        st.saturated = self.value()
        st.q_start = self.values(3)
        st.plan_count = self.value()
        st.plan_tip = self.values(3)
        st.plan_tip_fresh = self.flag()
        st.bias = self.values(3)
        st.bias_rate = self.values(3)
        st.ramp_from = self.values(3)
        st.ramp_d = self.values(3)
        st.ramp_next = self.value()
        return st


def state_sum(st: ag.AgentState) -> int:
    return sum(sum(v) if isinstance(v, list) else v for v in vars_of(st).values())


def stream_checksum(rounds: int) -> int:
    """The driver's checksum computed with the Python firmware."""
    g = Stream()
    total = 0
    calls = {1: "collaborative_velocity", 2: "leader_rates", 4: "limit_rates",
             5: "integrate", 7: "formation_follower_rates", 10: "agent_step"}
    for _ in range(rounds):
        cfg = g.draw_config()
        st = g.draw_state(cfg)
        which = g.u64() % 12
        leader = g.u64() & 1
        if which == 0:
            graph = g.value()
            total += ag.edge_weight_q24(cfg, graph, g.value())
        elif which in calls:
            getattr(ag, calls[which])(cfg, st)
        elif which == 3:
            ag.default_rates(cfg, st, leader)
        elif which == 6:
            ag.paper_rates(cfg, st, leader)
        elif which == 8:
            if cfg.modules <= 4:
                ag.plan_leader(cfg, st)
        elif which == 9:
            total += ag.leader_phase1(cfg, st)
        else:
            st = clone(fresh_state(cfg.modules))
        total += state_sum(st)
        ag.agent_step(cfg, st)
        total += state_sum(st)
    return total & Stream.MASK


def test_the_stream_runs_clean_under_the_sanitizers_with_the_python_checksum(tmp_path: Path):
    out = run_driver("sanitize_agent", tmp_path, str(STREAM_ROUNDS))
    assert int(out) == stream_checksum(STREAM_ROUNDS)
