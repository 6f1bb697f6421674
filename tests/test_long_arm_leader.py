"""The leader's long-arm options (issue 18): AgentConfig plan_s_per_module (the planned
leader's minimum-jerk phase 1) and tip_bias_tau_s (the leader's loop on its model's tip plus
the low-passed miss of the tracker against the chain of the broadcast plans), and the node's
plan_chain_tip. docs/dynamic_control.md, "Long arms: the leader's loop", derives them.
"""

from __future__ import annotations

import numpy as np
import pytest

from firmware import agent as ag
from firmware.commands import STRATEGY_BIPARTITE, STRATEGY_CONSENSUS
from firmware.fixmath import Q24_ONE
from firmware.gravity_load import GravityLoadState, plan_chain_tip
from firmware.node import (
    GRAVITY_AGENT_DEFAULTS,
    GRAVITY_LONG_ARM_DEFAULTS,
    LONG_ARM_N,
    NodeConfig,
)
from host.reference.kinematics import chain_frames, kinematics, position, rot_z
from host.reference.laws import family_jacobian_flange

Q24 = float(Q24_ONE)


def _q24(values) -> list[int]:
    return [round(float(v) * Q24) for v in np.ravel(values)]


def _flange_chain_tip(qs: np.ndarray) -> np.ndarray:
    """The float chain of modules qs (N, 3) at their flanges (each tip frame R(q) Rz(-phi))."""
    p, r, _ = kinematics(qs)
    return chain_frames(p, r @ rot_z(-qs[:, 1]))[0][-1]


@pytest.mark.parametrize("n", [1, 8, 16])
@pytest.mark.parametrize("strategy", ["consensus", "bipartite"])
def test_plan_chain_tip_is_the_float_flange_family_tip(n: int, strategy: str):
    """The tips of the family's modules, chained: family_jacobian_flange's tip within 10 um
    (a twelfth of the tracker's 122 um LSB; Q24 tips, Q30 rotations: 4.7 um at 16)."""
    q = np.array([0.45, -0.7, 0.21])
    sig = np.where((strategy == "bipartite") & ((n - 1 - np.arange(n)) % 2 == 1), -1.0, 1.0)
    qs = np.stack([sig * q[0], sig * q[1], np.full(n, q[2])], axis=-1)
    out = [0, 0, 0]
    plan_chain_tip(_q24(position(qs)), n, GravityLoadState(), out)
    _, tip = family_jacobian_flange(q, n, strategy)
    assert np.max(np.abs(np.array(out) / Q24 - tip)) < 1e-5


def test_plan_chain_tip_of_any_shape_is_the_float_chain():
    """Twelve different modules (bends up to 1 1/m, any plane, 0.9-1.1 L): within 10 um."""
    rng = np.random.default_rng(18)
    qs = np.stack([rng.uniform(0.0, 1.0, 12), rng.uniform(-np.pi, np.pi, 12),
                   rng.uniform(0.185, 0.225, 12)], axis=-1)
    out = [0, 0, 0]
    plan_chain_tip(_q24(position(qs)), 12, GravityLoadState(), out)
    assert np.max(np.abs(np.array(out) / Q24 - _flange_chain_tip(qs))) < 1e-5


def _planned_leader(n: int, **options) -> tuple[ag.AgentConfig, ag.AgentState]:
    """A planned Consensus leader of n flange-chained modules, straight, a target ahead,
    its tracker on the model's tip (the arm follows the family exactly)."""
    cfg = ag.FlangeAgentConfig(modules=n, index=n, plan=True, **options)
    st = ag.AgentState(n)
    st.strategy = STRATEGY_CONSENSUS
    st.q_cmd = [_q24([1e-4])[0], 0, _q24([0.205])[0]]
    _, target = family_jacobian_flange(np.array([0.3, 0.4, 0.205]), n, "consensus")
    st.target = _q24(target)
    st.target_fresh = 1
    st.tip_fresh = 1
    return cfg, st


def _phase1_path(cfg: ag.AgentConfig, st: ag.AgentState, periods: int,
                 push_at: int = -1) -> tuple[list[list[int]], list[list[int]]]:
    """(q_N, q_dot) after each of ``periods`` leader steps (planned feedback: q_meas = q_cmd;
    the tracker on the model's tip at q_N); at period push_at q_N is pushed 0.05 rad in phi."""
    qs, rates = [], []
    tip = [0, 0, 0]
    for t in range(periods):
        if t == push_at:
            st.q_cmd[1] += _q24([0.05])[0]
        st.q_meas = list(st.q_cmd)
        ag.flange_family_jacobian_q24(*st.q_meas, cfg.modules, 0, st.family, [0] * 9, tip)
        st.tip = list(tip)
        ag.agent_step(cfg, st)
        qs.append(list(st.q_cmd))
        rates.append(list(st.q_dot))
    return qs, rates


def test_the_min_jerk_phase_1_starts_at_rest_and_follows_the_path():
    """Twelve modules, 0.75 s per module (T = 9 s): the first rate is 0 (no step), q_N stays
    on q_0 + (q* - q_0) s(u) within 2.5e-4 rad in phi (the rate is the path's at the period's
    start: half a period's motion, 4e-4 rad here, minus what the feedback takes), the top
    rate is 30/16 (q* - q_0) / T, and phase 1 ends at q* after the path; without the option
    the first rate is K (q* - q_0)."""
    cfg, st = _planned_leader(12, plan_s_per_module=0.75)
    assert cfg.plan_steps == 900
    qs, rates = _phase1_path(cfg, st, 1000)
    q0 = np.array(st.q_start) / Q24
    dq = np.array(st.q_star) / Q24 - q0
    assert abs(dq[1]) > 0.3
    assert max(abs(v) for v in rates[0]) <= 1
    u = (np.arange(1, 901)) / 900.0
    path = q0[1] + dq[1] * (10 * u**3 - 15 * u**4 + 6 * u**5)
    phi = np.array([q[1] for q in qs[:900]]) / Q24
    assert np.max(np.abs(phi - path)) < 2.5e-4
    top = max(abs(r[1]) for r in rates) / Q24
    assert top == pytest.approx(30 / 16 * abs(dq[1]) / 9.0, rel=2e-3)
    assert st.warm == 0
    assert np.max(np.abs(np.array(qs[-1]) / Q24 - np.array(st.q_star) / Q24)) < 1e-3
    old_cfg, old = _planned_leader(12)
    _, old_rates = _phase1_path(old_cfg, old, 1)
    assert abs(old_rates[0][1] / Q24 - (old.q_star[1] - old.q_start[1]) / Q24) < 1e-3


def test_a_leader_pushed_off_the_min_jerk_path_comes_back_to_it():
    """q_N pushed 0.05 rad off the path half way: the feedback K (q_ref - q_N) (K = 1/s)
    brings it back within 1 % of the push in 5 s, before the path ends."""
    cfg, st = _planned_leader(12, plan_s_per_module=0.75)
    qs, _ = _phase1_path(cfg, st, 950, push_at=400)
    q0 = st.q_start[1] / Q24
    dq = (st.q_star[1] - st.q_start[1]) / Q24
    u = 900 / 900.0
    at_900 = qs[899][1] / Q24
    assert abs(at_900 - (q0 + dq * (10 * u**3 - 15 * u**4 + 6 * u**5))) < 5e-4
    u = 420 / 900.0
    off_early = abs(qs[419][1] / Q24 - (q0 + dq * (10 * u**3 - 15 * u**4 + 6 * u**5)))
    assert off_early > 0.03  # the push is there at first


def test_the_tip_bias_is_a_critically_damped_low_pass_held_while_stale():
    """A constant 10 mm miss: b rises monotonically (no overshoot) to within 1 % of it in 7 tau
    (critically damped: 1 - (1 + t/tau) e^(-t/tau)); a stale tracker holds it."""
    cfg = ag.AgentConfig(modules=4, index=4, tip_bias_tau_s=0.5)
    st = ag.AgentState(4)
    st.tip = [_q24([0.01])[0], 0, 0]
    st.plan_tip = [0, 0, 0]
    st.tip_fresh = st.plan_tip_fresh = 1
    history = []
    for _ in range(350):
        ag.update_tip_bias(cfg, st)
        history.append(st.bias[0] / Q24)
    lsb = 1.0 / Q24
    assert all(b1 >= b0 - 2 * lsb for b0, b1 in zip(history, history[1:], strict=False))
    assert max(history) <= 0.01 + 4 * lsb
    t = 0.5  # one tau = 50 periods
    assert history[49] == pytest.approx(0.01 * (1 - (1 + t / 0.5) * np.exp(-t / 0.5)), rel=0.03)
    assert history[-1] == pytest.approx(0.01, rel=0.01)
    held = list(st.bias)
    st.tip_fresh = 0
    ag.update_tip_bias(cfg, st)
    assert st.bias == held


def test_the_biased_leader_ignores_the_tracker_and_uses_its_model():
    """With tip_bias_tau_s the leader's E is tip_model + bias - target: a tracker 0.3 m off
    changes nothing, a bias equal to it gives the unbiased leader's rates."""
    cfg = ag.FlangeAgentConfig(modules=6, index=6, tip_bias_tau_s=2.0)
    plain = ag.FlangeAgentConfig(modules=6, index=6)
    st = ag.AgentState(6)
    st.q_meas = _q24([0.4, 0.3, 0.205])
    st.target = _q24([0.2, -0.1, 1.1])
    st.tip = _q24([0.5, 0.1, 0.9])
    ag.leader_rates(cfg, st)
    biased = list(st.q_dot_lead)
    st.tip = _q24([0.0, 0.0, 0.0])
    ag.leader_rates(cfg, st)
    assert st.q_dot_lead == biased
    st.bias = [_q24([0.01])[0], 0, -_q24([0.004])[0]]
    ag.leader_rates(cfg, st)
    with_bias = list(st.q_dot_lead)
    st.tip = [st.tip_model[c] + st.bias[c] for c in range(3)]
    ag.leader_rates(plain, st)
    assert with_bias == st.q_dot_lead


def test_the_gravity_law_brings_the_long_arm_options():
    """The gravity law: the IK followers at any N, the min-jerk path and the tip bias from
    LONG_ARM_N modules on; eq. (14): none; an [agent] setting overrides them."""
    cfg = NodeConfig(modules=12, index=12, dynamic_law="gravity")
    assert cfg.agent.plan_steps == round(GRAVITY_LONG_ARM_DEFAULTS["plan_s_per_module"] * 12 * 100)
    assert cfg.agent.bias_w_q24 == round(Q24 / GRAVITY_LONG_ARM_DEFAULTS["tip_bias_tau_s"])
    assert cfg.agent.follower_ik == 1
    short = NodeConfig(modules=LONG_ARM_N - 1, index=LONG_ARM_N - 1, dynamic_law="gravity")
    assert short.agent.bias_w_q24 == 0 and short.agent.plan_steps == 0
    assert short.agent.follower_ik == GRAVITY_AGENT_DEFAULTS["follower_ik"] == 1
    own = NodeConfig(modules=4, index=4, dynamic_law="gravity", agent={"tip_bias_tau_s": 3.0})
    assert own.agent.bias_w_q24 == round(Q24 / 3.0)
    eq14 = NodeConfig(modules=12, index=12)
    assert eq14.agent.plan_steps == 0 and eq14.agent.bias_w_q24 == 0
    assert eq14.agent.follower_ik == 0


@pytest.mark.parametrize(("options", "named"), [
    ({"agent": {"tip_bias_tau_s": 2.0}}, "tip_bias_tau_s: needs dynamic_law 'gravity'"),
    ({"dynamic_law": "gravity", "agent": {"tip_bias_tau_s": 0.05}}, "tip_bias_tau_s: must be 0"),
    ({"dynamic_law": "gravity", "agent": {"tip_bias_tau_s": -1.0}}, "tip_bias_tau_s"),
    ({"dynamic_law": "gravity", "agent": {"plan_s_per_module": float("nan")}},
     "plan_s_per_module"),
    ({"agent": {"plan_s_per_module": True}}, "plan_s_per_module"),
])
def test_bad_long_arm_options_are_named(options: dict, named: str):
    with pytest.raises(ValueError, match=named):
        NodeConfig(modules=12, index=12, **options)


def _follower(follower_ik: bool, k: float) -> tuple[ag.AgentConfig, ag.AgentState]:
    """Follower 3 of a 6-module Consensus arm on the leader star, bent k [1/m] at phi = 0,
    its leader's tip the same bend at phi = 0.6 rad (flange frames, coupling 2/s)."""
    cfg = ag.FlangeAgentConfig(modules=6, index=3, coupling=2.0, follower_ik=follower_ik)
    st = ag.AgentState(6)
    st.strategy = STRATEGY_CONSENSUS
    st.q_cmd = _q24([k, 0.0, 0.205])
    st.nbr_p[15:18] = _q24(position(np.array([[k, 0.6, 0.205]]))[0])
    st.nbr_fresh[5] = 1
    return cfg, st


@pytest.mark.parametrize("k", [0.05, 0.5])
def test_the_ik_follower_turns_its_bending_plane_at_the_coupling_rate(k: float):
    """follower_ik: phi 0 -> 0.6 rad within 15 % after 1 s (c = 2/s: e^-2 = 13.5 %) at any
    bend; the DLS follower of step 2 is far slower at the long arm's small bend (k = 0.05)."""
    remaining = {}
    for ik in (True, False):
        cfg, st = _follower(ik, k)
        for _ in range(100):
            st.q_meas = list(st.q_cmd)
            ag.agent_step(cfg, st)
        remaining[ik] = (0.6 - st.q_cmd[1] / Q24) / 0.6
    assert 0.0 < remaining[True] < 0.15
    if k < 0.1:
        assert remaining[False] > 0.9


@pytest.mark.parametrize("flange", [False, True])
def test_the_formation_leader_takes_the_bias_only_with_the_flange_model(flange: bool):
    """A Formation family chained in DESIGN.md's frames is not the chain of the plans: with the
    bias its fixed point would be off, so that leader's E stays tip - target; the flange
    Formation model is that chain, and its leader runs on it with the bias."""
    from firmware.commands import STRATEGY_FORMATION

    cfg = (ag.FlangeAgentConfig if flange else ag.AgentConfig)(modules=4, index=4,
                                                              tip_bias_tau_s=2.0)
    st = ag.AgentState(4)
    st.strategy = STRATEGY_FORMATION
    st.q_meas = _q24([0.4, 0.3, 0.205])
    st.p_ref = _q24(position(np.tile([0.4, 0.3, 0.205], (4, 1))))
    st.target = _q24([0.2, -0.1, 0.8])
    st.bias = _q24([0.05, 0.0, 0.0])
    st.tip = _q24([0.3, 0.0, 0.7])
    ag.leader_rates(cfg, st)
    if flange:
        assert st.err == [st.tip_model[c] + st.bias[c] - st.target[c] for c in range(3)]
    else:
        assert st.err == [st.tip[c] - st.target[c] for c in range(3)]


@pytest.mark.parametrize("strategy", ["consensus", "bipartite"])
def test_the_float_reference_ik_follower_is_the_firmwares(strategy: str):
    """host.reference.laws.ik_follower_rates against agent.consensus_ik_rates: a follower of
    a 5-module path graph and its two neighbours' tips, within 1e-4 of the rates."""
    from firmware.commands import GRAPH_PATH, STRATEGY_BIPARTITE
    from host.reference.laws import LawConfig, ik_follower_rates

    rng = np.random.default_rng(7)
    q = np.stack([rng.uniform(0.05, 0.8, 5), rng.uniform(-2.0, 2.0, 5),
                  rng.uniform(0.19, 0.22, 5)], axis=-1)
    p = position(q)
    ref = ik_follower_rates(LawConfig(strategy=strategy, graph="path", coupling=2.0,
                                      follower_ik=True), q, np.broadcast_to(p, (5, 5, 3)))
    cfg = ag.FlangeAgentConfig(modules=5, index=3, coupling=2.0, follower_ik=True)
    st = ag.AgentState(5)
    st.strategy = STRATEGY_BIPARTITE if strategy == "bipartite" else STRATEGY_CONSENSUS
    st.graph = GRAPH_PATH
    st.q_meas = _q24(q[2])
    st.nbr_p = _q24(p)
    st.nbr_fresh = [1] * 5
    ag.consensus_ik_rates(cfg, st)
    assert np.max(np.abs(np.array(st.q_dot) / Q24 - ref[2])) < 1e-4


def test_the_float_reference_min_jerk_path_is_the_firmwares():
    """laws.min_jerk_leader_rate along the path the firmware's leader takes: 0 at the start,
    the same rate within 1e-4 at a quarter, half and three quarters; None after T."""
    from host.reference.laws import LawConfig, min_jerk_leader_rate

    cfg, st = _planned_leader(12, plan_s_per_module=0.75)
    qs, rates = _phase1_path(cfg, st, 700)
    law = LawConfig(plan_s_per_module=0.75)
    q0 = np.array(st.q_start) / Q24
    q_star = np.array(st.q_star) / Q24
    for k in (0, 225, 450, 675):
        q_n = (np.array(qs[k - 1]) if k else q0 * Q24) / Q24
        ref = min_jerk_leader_rate(law, q_n, q0, q_star, 12, k * 0.01)
        assert np.max(np.abs(np.array(rates[k]) / Q24 - ref)) < 1e-4
    assert min_jerk_leader_rate(law, q_star, q0, q_star, 12, 9.0) is None


#: the sweep's 12-module Bipartite target that missed before the branch choice (generator
#: seed 18): its plan q* = (1.113 1/m, -3.019 rad, 0.214 m) swept phi through pi/2
BIPARTITE_12_TARGET = (-0.4427, -0.2959, 2.4918)


@pytest.mark.parametrize("phi_start", [0.0, 3.0])
def test_a_bipartite_plan_takes_the_branch_nearest_the_own_phi(phi_start: float):
    """The flange-chained Bipartite planner from a straight leader at phi_start: q* within
    pi/2 of phi_start, its model tip on the target (0.1 mm), the other branch (-k, phi + pi)
    the same tip (2 um: one shape), and the float reference's plan the same q* (1e-3)."""
    from hil_sim.reference_loop import plant_law_config
    from host.reference.kinematics import wrap_angle
    from host.reference.laws import plan_leader

    n = 12
    cfg = ag.FlangeAgentConfig(modules=n, index=n, plan=True)
    st = ag.AgentState(n)
    st.strategy = STRATEGY_BIPARTITE
    start = np.array([1e-4, phi_start, 0.205])
    st.q_meas = _q24(start)
    st.target = _q24(BIPARTITE_12_TARGET)
    ag.plan_leader(cfg, st)
    q_star = np.array(st.q_star) / Q24
    assert abs(wrap_angle(q_star[1] - phi_start)) <= np.pi / 2
    tip = [0, 0, 0]
    ag.flange_family_jacobian_q24(*st.q_star, n, 1, st.family, [0] * 9, tip)
    assert np.linalg.norm(np.array(tip) / Q24 - BIPARTITE_12_TARGET) < 1e-4
    other = np.array([-q_star[0], q_star[1] + np.pi, q_star[2]])
    assert np.linalg.norm(family_jacobian_flange(other, n, "bipartite")[1]
                          - family_jacobian_flange(q_star, n, "bipartite")[1]) < 2e-6
    q_float, _ = plan_leader(plant_law_config("bipartite", n), n,
                             np.array(BIPARTITE_12_TARGET), start)
    diff = q_float - q_star
    diff[1] = wrap_angle(diff[1])
    assert np.max(np.abs(diff)) < 1e-3


def _formation_refs(n: int) -> np.ndarray:
    """Formation references (n, 3) [m] of n modules bent 0.3-1.1 1/m in turning planes."""
    i = np.arange(n)
    qs = np.stack([0.3 + 0.8 * (i % 3) / 2, 0.9 * np.sin(i), np.full(n, 0.205)], axis=-1)
    return position(qs)


def _ramped_follower(plan_s_per_module: float) -> tuple[ag.AgentConfig, ag.AgentState]:
    """Follower 5 of a 12-module Formation arm on the leader star (the gravity law's flange
    agent), straight, its straight leader's tip received, the references of _formation_refs."""
    from firmware.commands import STRATEGY_FORMATION

    cfg = ag.FlangeAgentConfig(modules=12, index=5, coupling=2.0,
                               plan_s_per_module=plan_s_per_module)
    st = ag.AgentState(12)
    st.strategy = STRATEGY_FORMATION
    st.p_ref = _q24(_formation_refs(12))
    st.p_ref_fresh = [1] * 12
    st.nbr_p[33:36] = _q24([0.0, 0.0, 0.205])
    st.nbr_fresh[11] = 1
    return cfg, st


def test_a_formation_follower_ramps_its_offset_along_the_leaders_path():
    """With the min-jerk path (12 modules: T = 9 s) the follower's point p* = p_N + d(u) starts
    at its straight leader's tip (d = 0: no step), is half way at u = 1/2 (s(1/2) = 1/2) and
    has the whole offset d = p_ref_5 - p_ref_12 from T on; a new reference half way ramps on
    from the offset applied, not from 0. Without the path p* jumps to p_N + d at once."""
    refs = _formation_refs(12)
    d = refs[4] - refs[11]
    cfg, st = _ramped_follower(0.75)
    assert cfg.plan_steps == 900
    seen = []
    for _ in range(cfg.plan_steps + 1):
        st.q_meas = list(st.q_cmd)
        ag.agent_step(cfg, st)
        seen.append(np.array(st.ik_in) / Q24 - [0.0, 0.0, 0.205])
    assert np.max(np.abs(seen[0])) < 1e-6
    assert np.max(np.abs(seen[450] - 0.5 * d)) < 2e-6
    assert np.max(np.abs(seen[-1] - d)) < 1e-6
    assert st.ramp_next == 0
    cfg, st = _ramped_follower(0.75)
    for _ in range(450):
        st.q_meas = list(st.q_cmd)
        ag.agent_step(cfg, st)
    before = np.array(st.ramp_d) / Q24
    st.p_ref[12:15] = _q24(refs[4] + [0.01, -0.02, 0.0])
    st.q_meas = list(st.q_cmd)
    ag.agent_step(cfg, st)
    assert st.ramp_next == 2
    assert np.max(np.abs(np.array(st.ramp_d) / Q24 - before)) < 1e-6
    cfg, st = _ramped_follower(0.0)
    st.q_meas = list(st.q_cmd)
    ag.agent_step(cfg, st)
    assert np.max(np.abs(np.array(st.ik_in) / Q24 - [0.0, 0.0, 0.205] - d)) < 1e-6


def test_the_float_reference_ramp_is_the_firmwares():
    """laws.formation_ramp_fraction is agent._min_jerk_frac within 1e-6, 0 at the start, 1
    from T = plan_s_per_module N on and without a path."""
    from host.reference.laws import LawConfig, formation_ramp_fraction

    law = LawConfig(plan_s_per_module=0.75)
    for k in (0, 90, 450, 800, 899):
        u = ag.div_q(k, 900, 24)
        assert abs(formation_ramp_fraction(law, 12, k * 0.01) - ag._min_jerk_frac(u) / Q24) < 1e-6
    assert formation_ramp_fraction(law, 12, 9.0) == 1.0
    assert formation_ramp_fraction(LawConfig(plan_s_per_module=0.0), 12, 0.0) == 1.0


def test_the_flange_formation_leader_plans_its_warm_start_on_the_chain():
    """A flange Formation leader with the min-jerk path solves its model for q* from its own
    reference's configuration: the chain at q* ends within 0.1 mm of the target, while at
    IK_pos(p_ref_N) (the warm start of the other Formation leaders) it ends 30 mm or more
    off; q* is solved once, when armed, and kept along the path."""
    from firmware.commands import STRATEGY_FORMATION

    n = 12
    cfg = ag.FlangeAgentConfig(modules=n, index=n, plan_s_per_module=0.75)
    st = ag.AgentState(n)
    st.strategy = STRATEGY_FORMATION
    st.p_ref = _q24(_formation_refs(n))
    st.p_ref_fresh = [1] * n
    own = [0, 0, 0]
    ag.cc_ik_position_q24(st.p_ref[3 * n - 3:], 0, own)
    jac = [0] * 9
    tip = [0, 0, 0]
    ag.flange_formation_family_q24(*own, n, st.p_ref, st.flange_formation, jac, tip)
    goal = [own[0] + _q24([0.05])[0], own[1] + _q24([0.1])[0], own[2] + _q24([0.003])[0]]
    ag.flange_formation_family_q24(*goal, n, st.p_ref, st.flange_formation, jac, st.target)
    assert np.linalg.norm(np.subtract(tip, st.target) / Q24) > 0.03
    st.target_fresh = 1
    st.tip_fresh = 1
    st.tip = list(tip)
    st.q_cmd = [_q24([1e-4])[0], 0, _q24([0.205])[0]]
    st.q_meas = list(st.q_cmd)
    ag.agent_step(cfg, st)
    planned = list(st.q_star)
    assert planned != own
    ag.flange_formation_family_q24(*planned, n, st.p_ref, st.flange_formation, jac, tip)
    assert np.linalg.norm(np.subtract(tip, st.target) / Q24) < 1e-4
    for _ in range(5):
        st.q_meas = list(st.q_cmd)
        ag.agent_step(cfg, st)
    assert st.q_star == planned
