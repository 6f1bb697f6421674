"""Kinematic closed loop of N firmware agents (ideal communication, straight start).

The bars of issue 2: tip error < 0.5 mm for the paper's targets and for random reachable
non-planar targets of each strategy's family, N = 2..8; final shapes have their property;
the fixed-point loop agrees with the float64 reference loop (host/kinsim.py) within 0.2 mm.
"""

from __future__ import annotations

import numpy as np
import pytest

from hil_sim.kinematic_loop import run_kinematic
from host.kinsim import simulate_kinematic
from host.reference import position
from host.shapes import PAPER_TARGETS, formation_for_target, random_case

STRATEGIES = ("consensus", "bipartite", "formation")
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
    from host.reference import tip_position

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
