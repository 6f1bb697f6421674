"""Kinematic closed loop of the float64 reference: the default law meets the issue's bars.

Representative subset (the full N x strategy sweep is bench/sweep_laws.py). Ideal
communication, straight start, dt = 0.01 s.
"""

from __future__ import annotations

import numpy as np
import pytest

from hil_sim.reference_loop import simulate_kinematic
from host.reference.kinematics import position, wrap_angle
from host.reference.laws import bounds, default_config, family_signs
from host.reference.shapes import PAPER_TARGETS, formation_for_target, random_case

TOL_TIP = 5e-4  # m
T_MAX = 40.0


def assert_shape_property(strategy: str, q: np.ndarray, p_ref: np.ndarray | None) -> None:
    """Consensus: all q_i equal; bipartite: mirrored neighbours; formation: z_ref held."""
    n = q.shape[0]
    if strategy == "formation":
        p = position(q)
        rel = (p[:, None] - p[None]) - (p_ref[:, None] - p_ref[None])
        assert np.abs(rel).max() < 5e-4
        return
    sig = family_signs(n, strategy)
    expect = np.tile(q[-1], (n, 1)) * np.stack([sig, sig, np.ones(n)], -1)
    diff = q - expect
    diff[:, 1] = wrap_angle(diff[:, 1])
    assert np.linalg.norm(diff, axis=1).max() <= 1e-3 * np.linalg.norm(q[-1])


@pytest.mark.parametrize("n", sorted(PAPER_TARGETS))
@pytest.mark.parametrize("strategy", ["consensus", "bipartite", "formation"])
def test_default_law_reaches_the_papers_targets(n: int, strategy: str) -> None:
    target = np.array(PAPER_TARGETS[n])
    p_ref = (formation_for_target(target, n, np.random.default_rng(3)).p_ref
             if strategy == "formation" else None)
    res = simulate_kinematic(n, strategy, target, p_ref=p_ref, t_max=T_MAX, stop_error=1e-5)
    assert res.final_error < TOL_TIP
    assert res.time_to(1e-3) < 20.0
    assert_shape_property(strategy, res.q, p_ref)


@pytest.mark.parametrize("n", [2, 4, 6, 8])
@pytest.mark.parametrize("strategy", ["consensus", "bipartite", "formation"])
def test_default_law_reaches_random_nonplanar_targets(n: int, strategy: str) -> None:
    case = random_case(n, strategy, np.random.default_rng(7 * n))
    assert np.abs(case.q[:, 1]).min() >= 0.2  # non-planar
    res = simulate_kinematic(n, strategy, case.target, p_ref=case.p_ref, t_max=T_MAX,
                             stop_error=1e-5, record_q=True)
    assert res.final_error < TOL_TIP
    assert_shape_property(strategy, res.q, case.p_ref)
    lo, hi = bounds(default_config(strategy))
    assert np.all(res.q_history[..., 0] >= lo[0]) and np.all(res.q_history[..., 0] <= hi[0])
    assert np.all(res.q_history[..., 2] >= lo[2]) and np.all(res.q_history[..., 2] <= hi[2])


def test_default_law_from_exactly_straight() -> None:
    case = random_case(4, "consensus", np.random.default_rng(11))
    res = simulate_kinematic(4, "consensus", case.target, k0=0.0, t_max=T_MAX, stop_error=1e-5)
    assert res.final_error < TOL_TIP


def test_paper_law_reproduces_paper_and_default_is_faster() -> None:
    target = PAPER_TARGETS[3]
    paper = simulate_kinematic(3, "consensus", target, law="paper", t_max=20.0)
    default = simulate_kinematic(3, "consensus", target, t_max=20.0)
    assert 10.0 < paper.time_to(1e-3) < 11.5  # 10.6 s in DESIGN.md's research notes
    assert default.time_to(1e-3) < paper.time_to(1e-3)


def test_paper_law_stalls_on_a_nonplanar_five_module_target() -> None:
    q = np.tile([0.5, 0.3, 0.21], (5, 1))  # the "known trap"
    from host.reference.kinematics import tip_position

    target = tip_position(q)
    paper = simulate_kinematic(5, "consensus", target, law="paper", t_max=60.0)
    assert paper.final_error > 0.1  # stalls at 0.15-0.26 m
    default = simulate_kinematic(5, "consensus", target, t_max=T_MAX, stop_error=1e-5)
    assert default.final_error < TOL_TIP


@pytest.mark.parametrize("strategy", ["consensus", "bipartite", "formation"])
def test_default_law_with_lag_and_loss(strategy: str) -> None:
    """First-order lag of 0.2 s on the achieved q; 30 % i.i.d. loss of neighbour frames."""
    case = random_case(4, strategy, np.random.default_rng(4))
    kw = dict(p_ref=case.p_ref, t_max=T_MAX, stop_error=1e-5)
    lag = simulate_kinematic(4, strategy, case.target, lag_tau=0.2, **kw)
    loss = simulate_kinematic(4, strategy, case.target, loss=0.3, seed=1, **kw)
    assert lag.final_error < TOL_TIP and loss.final_error < TOL_TIP


def test_simulator_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="loss"):
        simulate_kinematic(3, "consensus", [0, 0, 0.6], loss=1.0)
    with pytest.raises(ValueError, match="p_ref"):
        simulate_kinematic(3, "formation", [0, 0, 0.6])
    with pytest.raises(ValueError, match="target"):
        simulate_kinematic(3, "consensus", [0, np.inf, 0.6])
    with pytest.raises(ValueError, match="law"):
        simulate_kinematic(3, "consensus", [0, 0, 0.6], law="fast")


def test_planned_leader_reaches_a_twelve_module_helix() -> None:
    from dataclasses import replace

    case = random_case(12, "consensus", np.random.default_rng(112))
    cfg = replace(default_config("consensus"), plan=True)
    res = simulate_kinematic(12, "consensus", case.target, cfg=cfg, t_max=T_MAX,
                             stop_error=1e-5)
    assert res.final_error < TOL_TIP
    assert_shape_property("consensus", res.q, None)


def test_float_demo_prints_error_and_every_module(capsys: pytest.CaptureFixture[str]) -> None:
    from hil_sim.cli import main

    assert main(["demo", "--reference", "--modules", "3", "--strategy", "consensus",
                 "--duration", "20"]) == 0
    out = capsys.readouterr().out
    assert "float64 reference agents" in out
    err_mm = float(out.split("final tip error ")[1].split(" mm")[0])
    assert err_mm < 0.5 and out.count("  module ") == 3
