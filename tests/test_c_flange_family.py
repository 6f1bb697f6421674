"""The C flange-chained family model (firmware/c/flange_family.c) against the Python firmware
(firmware/flange_family.py, issue 18): flange_family_jacobian_q24 bit for bit, every output
element, on edge cases, on 10^4 random inputs from the domain the leader's _family_model
calls it with (FlangeAgentConfig: its own q in either law's box, arms of 1..64 modules,
Consensus and Bipartite) and 10^4 from the whole int32 range (``SOFTARM_C_SAMPLES``
overrides), and the agent's flange flag: a FlangeAgentConfig leader's C agent_step is the
Python's, and a planned Bipartite one's plan_leader (its nearest-branch choice) too.

As family_jacobian.c, the C takes its scratch as a struct family_scratch (fresh for each call:
nothing in it is read before it is written) and saturates the mirrored member (-k, -phi, s) at
k or phi = INT32_MIN, where the Python hands 2^31 to cc_kinematics (checked against the Python
with that saturation).

Where the C firmware cannot be built the tests skip with the reason; under CI=true they fail.
"""

from __future__ import annotations

import os
import random

import pytest
from c_checks import any_i32, count_mismatches, random_cases
from test_c_family_jacobian import ARMS, K_EDGE, PHI_EDGE, S_EDGE, arm, configuration, not_min

from firmware import fixmath as fm
from firmware import flange_family as ff
from firmware.agent import AgentState, FlangeAgentConfig, agent_step
from firmware.family_jacobian import FamilyScratch
from hil_sim import cfirmware

SAMPLES = int(os.environ.get("SOFTARM_C_SAMPLES", "10000"))
I32_MIN = fm.INT32_MIN
N_MAX = 64
SENTINEL = 0x5A5A5A5A


def call_py(inputs: tuple) -> tuple:
    """(return value, out9, tip3) of the Python function."""
    out9, tip3 = [SENTINEL] * 9, [SENTINEL] * 3
    ret = ff.flange_family_jacobian_q24(*inputs, FamilyScratch(), out9, tip3)
    return ret, out9, tip3


def call_c(core, inputs: tuple) -> tuple:
    """The same of the C function (None for its void return)."""
    lib, ffi = core
    out9 = ffi.new("int32_t[9]", [SENTINEL] * 9)
    tip3 = ffi.new("int32_t[3]", [SENTINEL] * 3)
    ret = lib.flange_family_jacobian_q24(*inputs, ffi.new("struct family_scratch *"), out9, tip3)
    return ret, list(out9), list(tip3)


def mismatches(core, cases) -> tuple[int, list[tuple]]:
    return count_mismatches(lambda inputs: call_c(core, inputs), call_py, cases)


def wide(r: random.Random) -> tuple:
    """Any int32 q (k, phi not INT32_MIN), alternating any int32; Bipartite arms of -2..64
    modules (the recursion's length), Consensus any int32 N (its closed form is O(1))."""
    alternating = any_i32(r) if r.random() < 0.5 else r.randint(0, 1)
    modules = r.randint(-2, N_MAX) if alternating else any_i32(r)
    return not_min(r), not_min(r), any_i32(r), modules, alternating


DOMAIN = {"flange": lambda r: (*configuration(r), arm(r), r.randint(0, 1)), "wide": wide}
EDGES = [(k, phi, s, n, a) for k in K_EDGE for phi in PHI_EDGE for s in S_EDGE for n in ARMS
         for a in (0, 1)] + [(k, 0, s, n, 0) for k in K_EDGE[:4] for s in S_EDGE
                             for n in (fm.INT32_MAX, I32_MIN, 1 << 20)]


def test_c_is_bit_exact_on_the_edge_cases(core):
    count, bad = mismatches(core, EDGES)
    assert bad == [], f"{len(bad)} of {count} differ, e.g. {bad[:3]}"


@pytest.mark.parametrize("domain", sorted(DOMAIN))
def test_c_is_bit_exact_on_random_inputs(core, domain: str):
    count, bad = mismatches(core, random_cases(DOMAIN, domain, SAMPLES))
    assert bad == [], f"{domain}: {len(bad)} of {count} differ, e.g. {bad[:3]}"


def test_the_domain_reaches_both_strategies_and_saturation():
    """Consensus and Bipartite arms of 1 and 64 modules, and outputs at the int32 limits (the
    paper law's 100 m modules, the wide inputs), so the saturations are compared too."""
    r = random.Random(5)
    cases = [DOMAIN["flange"](r) for _ in range(3000)]
    assert {(n, a) for *_, n, a in cases} >= {(1, 0), (1, 1), (N_MAX, 0), (N_MAX, 1)}
    r = random.Random(6)
    saturated = 0
    for _ in range(2000):
        _, out9, tip3 = call_py(DOMAIN["wide"](r))
        saturated += any(v in (I32_MIN, fm.INT32_MAX) for v in out9 + tip3)
    assert saturated > 20


def test_the_mirror_at_int32_min_is_the_python_with_saturated_arguments(core, monkeypatch):
    """k or phi = INT32_MIN: the C evaluates the mirrored member at neg_sat (INT32_MAX) and is
    otherwise the Python bit for bit."""
    import firmware.family_jacobian as fj
    cases = [(k, phi, s, n, 1) for k in (I32_MIN, 0, 1 << 27) for phi in (I32_MIN, 0, fm.PI_Q24)
             for s in S_EDGE for n in (1, 2, 3, 8) if I32_MIN in (k, phi)]
    for fn in ("cc_tip_q24", "cc_rotation_q30", "cc_jacobian_q24"):
        original = getattr(fj, fn)
        monkeypatch.setattr(fj, fn, lambda k, phi, s, out, f=original: f(
            fm.sat32(k), fm.sat32(phi), s, out))
    count, bad = mismatches(core, cases)
    assert count > 50 and bad == [], f"{len(bad)} of {count} differ, e.g. {bad[:3]}"


def test_the_check_sees_a_difference(core, monkeypatch):
    """The comparison is not vacuous: the Python's Rz(-phi) off by one LSB is caught, on
    Bipartite arms of two or more modules."""
    rz = ff._rz_minus

    def off(c, sn, v, k):
        rz(c, sn, v, k)
        v[k] += 1

    monkeypatch.setattr(ff, "_rz_minus", off)
    cases = [(q24k, 1 << 22, 3439329, n, 1) for q24k in (1 << 24, -(1 << 23)) for n in (2, 5)]
    assert len(mismatches(core, cases)[1]) == len(cases)


def agent_pair(core, strategy: int, modules: int, seed: int, flange: int = 1):
    """A FlangeAgentConfig leader's Python state and the C's after the same agent_step from
    the same random inputs (its tracker and target fresh: the leader term runs); ``flange``
    is what the C config's flag is set to."""
    from firmware import commands
    lib, ffi = core
    cfg = FlangeAgentConfig(modules=modules, index=modules, rate_hz=100.0)
    st = AgentState(modules)
    r = random.Random(seed)
    st.strategy = strategy
    st.graph = commands.GRAPH_LEADER_STAR
    st.q_cmd[:] = [fm.q24_from_float(r.uniform(-2.0, 2.0), "k"),
                   fm.q24_from_float(r.uniform(-1.0, 1.0), "phi"),
                   fm.q24_from_float(r.uniform(0.19, 0.22), "s")]
    st.q_meas[:] = st.q_cmd
    st.target[:] = [fm.q24_from_float(r.uniform(-0.3, 0.3), "x"),
                    fm.q24_from_float(r.uniform(-0.3, 0.3), "y"),
                    fm.q24_from_float(0.2 * modules, "z")]
    st.target_fresh = 1
    st.tip[:] = [fm.q24_from_float(r.uniform(-0.2, 0.2), "x"),
                 fm.q24_from_float(r.uniform(-0.2, 0.2), "y"),
                 fm.q24_from_float(0.2 * modules, "z")]
    st.tip_rot[:] = [1 << 30, 0, 0, 0, 1 << 30, 0, 0, 0, 1 << 30]
    st.tip_fresh = 1
    cfg_c = ffi.new("struct agent_config *")
    cfirmware.copy_to_c(ffi, cfg_c, cfg)
    assert cfg_c.flange == 1
    cfg_c.flange = flange
    st_c = ffi.new("struct agent_state *")
    cfirmware.copy_to_c(ffi, st_c, st, {"scratch": None})
    agent_step(cfg, st)
    lib.agent_step(cfg_c, st_c)
    return cfg_c, st, st_c


@pytest.mark.parametrize("modules", [3, 8])
def test_a_flange_leader_steps_as_the_python(core, modules: int):
    """The agent's flange flag: struct agent_config carries FlangeAgentConfig's flange = 1 and
    a leader's C agent_step (Consensus and Bipartite, its family model flange-chained) leaves
    the Python's state, every field."""
    from firmware import commands
    _, ffi = core
    for strategy in (commands.STRATEGY_CONSENSUS, commands.STRATEGY_BIPARTITE):
        for seed in range(3):
            _, st, st_c = agent_pair(core, strategy, modules, seed)
            diffs = cfirmware.differences(ffi, st_c, st, {"scratch": None})
            assert diffs == [], (strategy, seed, diffs[:5])
            # the flag is what selects the model: DESIGN.md's chain plans other rates
            _, st, st_c = agent_pair(core, strategy, modules, seed, flange=0)
            assert cfirmware.differences(ffi, st_c, st, {"scratch": None}), (strategy, seed)


# --- the Formation family chained at the flanges ---------------------------------------------

def formation_case(r: random.Random) -> tuple:
    """A leader's q and N references from the firmware's domain: modules of 1..16 bent up to
    1.5 1/m at any plane, 0.9-1.1 L long, the leader's q near its own reference."""
    from firmware.cc_kinematics import cc_tip_q24

    n = r.randint(1, 16)
    refs = []
    for _ in range(n):
        p = [0, 0, 0]
        cc_tip_q24(fm.q24_from_float(r.uniform(-1.5, 1.5), "k"),
                   fm.q24_from_float(r.uniform(-3.1, 3.1), "phi"),
                   fm.q24_from_float(r.uniform(0.185, 0.225), "s"), p)
        refs += p
    q = (fm.q24_from_float(r.uniform(-1.5, 1.5), "k"), fm.q24_from_float(r.uniform(-3.1, 3.1),
         "phi"), fm.q24_from_float(r.uniform(0.185, 0.225), "s"))
    return (*q, n, refs)


def formation_both(core, case: tuple) -> tuple[int, tuple, tuple]:
    lib, ffi = core
    k, phi, s, n, refs = case
    out9 = ffi.new("int32_t[9]", [SENTINEL] * 9)
    tip3 = ffi.new("int32_t[3]", [SENTINEL] * 3)
    code = lib.flange_formation_family_q24(k, phi, s, n, ffi.new("int32_t[]", refs),
                                           ffi.new("struct flange_formation_scratch *"),
                                           out9, tip3)
    py9, py3 = [SENTINEL] * 9, [SENTINEL] * 3
    ff.flange_formation_family_q24(k, phi, s, n, list(refs), ff.FlangeFormationScratch(n),
                                   py9, py3)
    return code, (list(out9), list(tip3)), (py9, py3)


def test_the_flange_formation_model_is_bit_exact_on_the_firmware_domain(core):
    """flange_formation_family_q24: tip and Jacobian of the C equal the Python's, every
    element, on random references and leader configurations (SAMPLES // 10 arms)."""
    r = random.Random("flange formation/18")
    bad = []
    for _ in range(max(200, SAMPLES // 10)):
        case = formation_case(r)
        code, got, ref = formation_both(core, case)
        if code != 0 or got != ref:
            bad.append((case[3], code))
    assert bad == []


def test_the_flange_formation_model_is_the_float_reference():
    """Against host.reference.laws.formation_family_jacobian_flange on random references of
    1..16 modules: tip within 10 um (Q24 tips, Q30 rotations along the chain: 3.5 um seen), J
    within 0.5 % of its largest entry (the steps' truncation and the chain's rounding, about
    1 um over twice the 0.24 mm s step: 0.15 % seen)."""
    import numpy as np

    from host.reference.laws import formation_family_jacobian_flange

    r = random.Random("flange formation float/18")
    for _ in range(5):
        k, phi, s, n, refs = formation_case(r)
        pr = np.array(refs, dtype=float).reshape(-1, 3) / (1 << 24)
        q = np.array([k, phi, s], dtype=float) / (1 << 24)
        jac, tip = formation_family_jacobian_flange(q, pr[-1] - pr)
        out9, tip3 = [0] * 9, [0] * 3
        ff.flange_formation_family_q24(k, phi, s, n, refs, ff.FlangeFormationScratch(n), out9,
                                       tip3)
        assert np.max(np.abs(np.array(tip3) / (1 << 24) - tip)) < 1e-5
        assert np.max(np.abs(np.array(out9).reshape(3, 3) / (1 << 24) - jac)) \
            < 5e-3 * np.max(np.abs(jac))


def test_a_flange_formation_leader_steps_as_the_python(core):
    """A FlangeAgentConfig Formation leader's C agent_step (its family model the flange
    chain of its references) leaves the Python's state, every field."""
    from firmware import commands
    lib, ffi = core
    r = random.Random("flange formation leader/18")
    for _ in range(4):
        k, phi, s, n, refs = formation_case(r)
        cfg = FlangeAgentConfig(modules=n, index=n)
        st = AgentState(n)
        st.strategy = commands.STRATEGY_FORMATION
        st.q_cmd[:] = [k, phi, s]
        st.q_meas[:] = st.q_cmd
        st.p_ref[:] = refs
        st.p_ref_fresh[:] = [1] * n
        st.target[:] = [fm.q24_from_float(0.1, "x"), 0, fm.q24_from_float(0.2 * n, "z")]
        st.tip[:] = [0, 0, fm.q24_from_float(0.2 * n, "z")]
        st.target_fresh = st.tip_fresh = 1
        st.warm = 0  # past the warm start: the law's E feedback with the family model
        cfg_c = ffi.new("struct agent_config *")
        cfirmware.copy_to_c(ffi, cfg_c, cfg)
        st_c = ffi.new("struct agent_state *")
        cfirmware.copy_to_c(ffi, st_c, st, {"scratch": None})
        agent_step(cfg, st)
        lib.agent_step(cfg_c, st_c)
        assert cfirmware.differences(ffi, st_c, st, {"scratch": None}) == []



@pytest.mark.parametrize("modules", [10, 12])
def test_a_planned_flange_bipartite_leader_plans_as_the_python(core, modules: int, monkeypatch):
    """plan_leader of a planned (from 10 modules) Bipartite FlangeAgentConfig leader: the C
    state is the Python's, every field, with the own phi in [-pi, pi] and beyond (20 rad:
    int32 values three turns off), on both sides of the nearest-branch choice
    (agent._nearest_branch flips q* in some of the cases and not in others)."""
    import numpy as np

    from firmware import agent as ag
    from firmware import commands
    from host.reference.laws import family_jacobian_flange
    lib, ffi = core
    flips: list[bool] = []
    nearest = ag._nearest_branch

    def spy(st: AgentState) -> None:
        before = list(st.q_star)
        nearest(st)
        flips.append(before != st.q_star)

    monkeypatch.setattr(ag, "_nearest_branch", spy)
    cfg = FlangeAgentConfig(modules=modules, index=modules, rate_hz=100.0, plan=True)
    cfg_c = ffi.new("struct agent_config *")
    cfirmware.copy_to_c(ffi, cfg_c, cfg)
    assert cfg_c.flange == 1 and cfg_c.plan == 1
    # targets: tips of the flange Bipartite family at these leader q [1/m, rad, m]
    shapes = ((0.8, 3.0, 0.205), (0.8, 0.3, 0.21), (-0.6, 2.5, 0.2), (0.5, -2.8, 0.205))
    for (k, phi_t, s), phi in zip(shapes, (0.0, 0.0, 20.0, -2.0), strict=True):
        _, target = family_jacobian_flange(np.array([k, phi_t, s]), modules, "bipartite")
        st = AgentState(modules)
        st.strategy = commands.STRATEGY_BIPARTITE
        st.q_meas[:] = [fm.q24_from_float(1e-4, "k"), fm.q24_from_float(phi, "phi"),
                        fm.q24_from_float(0.205, "s")]
        st.target[:] = [fm.q24_from_float(float(v), "target") for v in target]
        st_c = ffi.new("struct agent_state *")
        cfirmware.copy_to_c(ffi, st_c, st, {"scratch": None})
        ag.plan_leader(cfg, st)
        lib.plan_leader(cfg_c, st_c)
        diffs = cfirmware.differences(ffi, st_c, st, {"scratch": None})
        assert diffs == [], (phi, diffs[:5])
    assert len(flips) == 4 and any(flips) and not all(flips), flips
