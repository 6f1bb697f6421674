"""Kinematic closed loop of N firmware agents (ideal communication, straight start).

The bars of issue 2: tip error < 0.5 mm for the paper's targets and for random reachable
non-planar targets of each strategy's family, N = 2..8; final shapes have their property;
the fixed-point loop agrees with the float64 reference loop (hil_sim/reference_loop.py)
within 0.2 mm.
"""

from __future__ import annotations

import numpy as np
import pytest

from firmware.commands import STRATEGY_NAMES
from hil_sim.kinematic_loop import run_kinematic
from hil_sim.reference_loop import simulate_kinematic
from host.reference.kinematics import position
from host.reference.shapes import PAPER_TARGETS, formation_for_target, random_case

STRATEGIES = STRATEGY_NAMES
DURATION_S = 40.0
STOP_M = 5e-5  # stop once the error stayed below 50 um for 1 s


def check_shape(strategy: str, q: np.ndarray, p_ref: np.ndarray | None) -> None:
    """Assert the final shape property of the strategy."""
    if strategy == "consensus":
        scale = np.abs(q).max(axis=0)
        assert np.all(np.abs(q - q[-1]) <= 1e-3 * scale + 1e-9), q
    elif strategy == "bipartite":
        mirrored = q[1:] * np.array([-1.0, -1.0, 1.0])
        scale = np.abs(q).max(axis=0)
        assert np.all(np.abs(mirrored - q[:-1]) <= 1e-3 * scale + 1e-9), q
    else:
        p = position(q)
        rel = p[:, None, :] - p[None, :, :]
        rel_ref = p_ref[:, None, :] - p_ref[None, :, :]
        assert np.abs(rel - rel_ref).max() < 0.5e-3


CASES = [(n, s) for n in (2, 3, 4, 5, 6, 8) for s in STRATEGIES]


@pytest.mark.parametrize(("n", "strategy"), CASES)
def test_random_non_planar_targets_are_reached_with_the_family_shape(n: int, strategy: str):
    rng = np.random.default_rng(100 * n + STRATEGIES.index(strategy))
    case = random_case(n, strategy, rng)
    assert np.abs(case.q[:, 1]).max() >= 0.2  # non-planar
    run = run_kinematic(n, strategy, case.target, p_ref=case.p_ref, duration_s=DURATION_S,
                        stop_error_m=STOP_M)
    print(f"N={n} {strategy}: {run.final_error * 1e3:.3f} mm, 1 mm at {run.time_to(1e-3):.2f} s")
    assert run.final_error < 0.5e-3
    check_shape(strategy, run.q, case.p_ref)


@pytest.mark.parametrize("strategy", STRATEGIES)
@pytest.mark.parametrize("n", sorted(PAPER_TARGETS))
def test_paper_targets_are_reached(n: int, strategy: str):
    target = np.array(PAPER_TARGETS[n])
    p_ref = None
    if strategy == "formation":
        p_ref = formation_for_target(target, n, np.random.default_rng(n)).p_ref
    run = run_kinematic(n, strategy, target, p_ref=p_ref, duration_s=DURATION_S,
                        stop_error_m=STOP_M)
    paper = run_kinematic(n, strategy, target, p_ref=p_ref, law="paper", duration_s=DURATION_S)
    print(f"paper target N={n} {strategy}: default 1 mm at {run.time_to(1e-3):.2f} s, "
          f"paper's law {paper.time_to(1e-3):.2f} s")
    assert run.final_error < 0.5e-3
    check_shape(strategy, run.q, p_ref)


def test_paper_consensus_reaches_the_papers_configuration():
    run = run_kinematic(3, "consensus", np.array(PAPER_TARGETS[3]), duration_s=DURATION_S,
                        stop_error_m=1e-5)
    assert run.q == pytest.approx(np.tile([1.052, 0.250, 0.205], (3, 1)), abs=2e-3)


def test_papers_law_stalls_on_a_non_planar_five_module_target():
    """The known trap: the law as printed does not reach q_i = [0.5, 0.3, 0.21], N = 5."""
    q = np.tile([0.5, 0.3, 0.21], (5, 1))
    from host.reference.kinematics import tip_position

    target = tip_position(q)
    paper = run_kinematic(5, "consensus", target, law="paper", duration_s=60.0)
    default = run_kinematic(5, "consensus", target, duration_s=DURATION_S, stop_error_m=STOP_M)
    print(f"paper's law after 60 s: {paper.final_error * 1e3:.1f} mm; default "
          f"{default.final_error * 1e3:.3f} mm at {default.t[-1]:.1f} s")
    assert paper.final_error > 0.1  # stalls at decimetres
    assert default.final_error < 0.5e-3


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_fixed_point_loop_agrees_with_the_float_reference(strategy: str):
    n = 4
    case = random_case(n, strategy, np.random.default_rng(7))
    fixed = run_kinematic(n, strategy, case.target, p_ref=case.p_ref, duration_s=15.0)
    floating = simulate_kinematic(n, strategy, case.target, p_ref=case.p_ref, t_max=15.0)
    diff = float(np.linalg.norm(fixed.tip - floating.tip))
    print(f"{strategy}: fixed vs float final tip difference {diff * 1e6:.2f} um")
    assert diff < 0.2e-3
    assert fixed.time_to(1e-3) == pytest.approx(floating.time_to(1e-3), abs=0.05)


@pytest.mark.parametrize("strategy", ["consensus", "bipartite"])
def test_planned_leader_matches_the_float_reference(strategy: str):
    """cfg.plan: the firmware's model-only multi-start solve finds the reference's q*."""
    from dataclasses import replace

    from firmware import agent as ag
    from firmware import commands
    from host.reference.laws import default_config, plan_leader

    n = 12
    case = random_case(n, strategy, np.random.default_rng(1200 + len(strategy)))
    cfg = ag.AgentConfig(modules=n, index=n, plan=True)
    st = ag.AgentState(n)
    st.strategy = commands.STRATEGY_NAMES.index(strategy)
    st.q_meas[:] = [int(round(v * (1 << 24))) for v in (1e-4, 0.0, 0.205)]
    st.target[:] = [int(round(v * (1 << 24))) for v in case.target]
    ag.plan_leader(cfg, st)
    q_fixed = np.array(st.q_star) / float(1 << 24)
    q_float, residual = plan_leader(replace(default_config(strategy), plan=True), n,
                                    case.target, np.array([1e-4, 0.0, 0.205]))
    print(f"{strategy}: firmware q* {np.round(q_fixed, 4)}, float {np.round(q_float, 4)}, "
          f"model residual {residual * 1e3:.3f} mm")
    assert q_fixed == pytest.approx(q_float, abs=2e-3)


def test_formation_followers_and_the_leader_model_take_the_reference_branch():
    """Twins (k, phi) / (-k, phi + pi): both sides use the branch nearest the reference's."""
    from firmware.cc_kinematics import cc_ik_position_q24
    from firmware.family_jacobian import branch_hint_q24
    from host.reference.kinematics import inverse_kinematics_position
    from host.reference.laws import branch_hints

    case = random_case(6, "formation", np.random.default_rng(5))
    p_ref = case.p_ref
    raw = [int(round(v * (1 << 24))) for v in p_ref.ravel()]
    hints = branch_hints(p_ref)
    scratch = [0, 0, 0]
    out = [0, 0, 0]
    for j in range(6):
        assert branch_hint_q24(raw, j, scratch, out) / float(1 << 24) == pytest.approx(
            hints[j], abs=1e-5)
        # a displaced tip keeps the reference's branch, whatever the sign of its k
        p = p_ref[j] + np.array([0.004, -0.003, 0.002])
        q_float = inverse_kinematics_position(p, hints[j])
        cc_ik_position_q24([int(round(v * (1 << 24))) for v in p],
                           int(round(hints[j] * (1 << 24))), out)
        assert np.array(out) / float(1 << 24) == pytest.approx(q_float, abs=1e-4)
        assert abs(q_float[1] - hints[j]) < np.pi / 2


ALLOC_PROBE = r"""
import gc, json, sys
from firmware import agent as ag, commands
Q24 = 1 << 24
def rig(index, strategy, plan):
    cfg = ag.AgentConfig(modules=3, index=index, plan=plan)
    st = ag.AgentState(3)
    st.strategy = strategy
    st.q_meas[:] = [int(0.8 * Q24), int(0.3 * Q24), int(0.21 * Q24)]
    st.q_cmd[:] = st.q_meas
    st.nbr_p[:] = [int(v * Q24) for v in (0.01, -0.02, 0.2, 0.012, -0.018, 0.201,
                                          0.03, -0.01, 0.2)]
    st.nbr_fresh[:] = [1, 1, 1]
    st.p_ref[:] = [int(v * Q24) for v in (0.01, -0.02, 0.2, 0.012, -0.018, 0.201,
                                          -0.05, 0.04, 0.19)]
    st.p_ref_fresh[:] = [1, 1, 1]
    st.tip[:] = [int(0.05 * Q24), int(-0.1 * Q24), int(0.6 * Q24)]
    st.tip_fresh = 1
    st.target[:] = [int(0.07 * Q24), int(-0.17 * Q24), int(0.57 * Q24)]
    st.target_fresh = 1
    return cfg, st
out = []
for index, strategy, plan in ((1, commands.STRATEGY_FORMATION, False),
                              (3, commands.STRATEGY_FORMATION, False),
                              (3, commands.STRATEGY_CONSENSUS, True)):
    cfg, st = rig(index, strategy, plan)
    for _ in range(50):
        ag.agent_step(cfg, st)
    gc.collect(); gc.disable()
    before = sys.getallocatedblocks()
    for n in range(900):
        if n == 450:
            st.target[0] += 1  # re-arm phase 1 (the planner runs again) inside the window
        ag.agent_step(cfg, st)
    out.append([sys.getallocatedblocks() - before, st.warm])
    gc.enable()
print(json.dumps(out))
"""


def test_formation_follower_warm_start_and_planner_steps_allocate_nothing():
    """The new step paths (follower IK, leader phase 1, planner) leave the heap unchanged."""
    import json
    import pathlib
    import subprocess
    import sys

    root = pathlib.Path(__file__).resolve().parents[1]
    run = subprocess.run([sys.executable, "-c", ALLOC_PROBE], capture_output=True, text=True,
                         cwd=root, timeout=300, check=True)
    result = json.loads(run.stdout.strip().splitlines()[-1])
    print(f"allocated-block change, phase-1 state after 900 steps: {result}")
    assert all(abs(delta) <= 2 for delta, _ in result)
    assert result[1][1] == 1 and result[2][1] == 1  # both leaders measured inside phase 1
