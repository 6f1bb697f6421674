"""The pressures that hold a static shape, the seeded generator of targets that the plant
holds within the pressure limits (host/plant/feasibility.py, the long-arm issue), and the
pressure-checked Formation references through a given target (the hot-plug issue 19)."""

from __future__ import annotations

import numpy as np
import pytest

from firmware.params import P_MAX_PA, P_MIN_PA
from hil_sim.summary import shape_residual
from host.plant.feasibility import (
    MARGIN_PA,
    feasible_formations,
    feasible_targets,
    holding_pressures,
)
from host.plant.plant import Plant, PlantConfig
from host.reference.kinematics import position, tip_position
from host.reference.shapes import (
    convention_from_flange,
    flange_arc_through_target,
    flange_tip_position,
    formation_for_target,
)


def test_the_holding_pressures_make_the_shape_the_plants_static_equilibrium() -> None:
    plant = Plant(PlantConfig(n_modules=4))
    cc = np.array([[0.9, 0.4, 0.21], [-0.5, 1.0, 0.2], [0.7, -0.3, 0.215], [0.3, 2.0, 0.2]])
    pressures, q = holding_pressures(plant, cc)
    actuated = np.flatnonzero(np.any(plant.actuation_map != 0.0, axis=1))
    np.testing.assert_allclose(q[actuated], plant.q_from_cc(cc)[actuated], atol=1e-15)
    equilibrium = plant.static_equilibrium(pressures, q0=np.zeros(plant.model.n))
    np.testing.assert_allclose(equilibrium, q, rtol=1e-5, atol=1e-8)
    assert np.ptp(pressures) > 1e6  # the shape needs real work of the chambers


def test_the_generator_is_seeded_keeps_only_held_shapes_and_counts_the_dropped() -> None:
    kept, dropped = feasible_targets(4, "formation", 4, seed=3)
    again, dropped_again = feasible_targets(4, "formation", 4, seed=3)
    assert dropped == dropped_again
    for a, b in zip(kept, again, strict=True):
        np.testing.assert_array_equal(a.cc, b.cc)
    for t in kept:
        assert P_MIN_PA + MARGIN_PA <= t.pressures_pa.min()
        assert t.pressures_pa.max() <= P_MAX_PA - MARGIN_PA
        np.testing.assert_allclose(t.target, tip_position(t.cc), atol=1e-15)
    strict, strict_dropped = feasible_targets(4, "formation", 2, seed=3, margin_pa=2.0e6)
    assert strict_dropped > 0  # a tighter margin drops shapes the default keeps
    for t in strict:
        assert 2.0e6 <= t.pressures_pa.min() and t.pressures_pa.max() <= P_MAX_PA - 2.0e6


@pytest.mark.parametrize("strategy", ["consensus", "bipartite"])
def test_the_family_shapes_are_the_strategys(strategy: str) -> None:
    (t,), _ = feasible_targets(5, strategy, 1, seed=7)
    signs = np.ones(5) if strategy == "consensus" else np.array([1, -1, 1, -1, 1.0])
    np.testing.assert_allclose(t.cc[:, :2], signs[..., None] * t.cc[-1, :2], atol=1e-15)
    np.testing.assert_allclose(t.cc[:, 2], t.cc[-1, 2])
    bend = abs(t.cc[0, 0] * t.cc[0, 2]) * 5
    assert 0.3 <= bend <= 1.2


def test_flange_frame_bipartite_targets_are_bipartite_shapes_of_the_arm() -> None:
    """frames="flange": the same draws, each a Bipartite shape in the modules' flange frames
    (shape residual 0 there, where the convention-frame draw's is tens of mm), the target its
    flange chain's tip, held within the margin."""
    (t,), _ = feasible_targets(6, "bipartite", 1, seed=18, frames="flange")
    (c,), _ = feasible_targets(6, "bipartite", 1, seed=18)
    flange = t.cc.copy()
    flange[:, 1] = np.cumsum(t.cc[:, 1])  # convention_from_flange inverted
    signs = np.array([-1, 1, -1, 1, -1, 1.0])
    np.testing.assert_allclose(flange[:, :2], signs[..., None] * flange[-1, :2], atol=1e-12)
    np.testing.assert_allclose(abs(flange[-1]), abs(c.cc[-1]), atol=1e-12)  # the same draw
    np.testing.assert_allclose(t.target, flange_tip_position(flange), atol=1e-12)
    conv = c.cc.copy()
    conv[:, 1] = np.cumsum(c.cc[:, 1])
    assert shape_residual("bipartite", flange, None) < 1e-12
    assert shape_residual("bipartite", conv, None) > 0.01
    assert P_MIN_PA + MARGIN_PA <= t.pressures_pa.min()
    assert t.pressures_pa.max() <= P_MAX_PA - MARGIN_PA


def test_impossible_requests_are_named() -> None:
    with pytest.raises(ValueError, match="0 of 1 feasible consensus shapes of 3 modules in 20"):
        feasible_targets(3, "consensus", 1, seed=1, margin_pa=3.99e6, max_draws=20)
    with pytest.raises(ValueError, match="strategy: must be consensus, bipartite or formation"):
        feasible_targets(3, "helix", 1, seed=1)
    with pytest.raises(ValueError, match="frames: must be one of"):
        feasible_targets(3, "bipartite", 1, seed=1, frames="world")
    with pytest.raises(ValueError, match="frames: 'flange' draws Consensus and Bipartite"):
        feasible_targets(3, "formation", 1, seed=1, frames="flange")


#: a target 4 modules reach with a margin of about 2.5 MPa (feasible_formations, seed 2)
TARGET_4 = np.array([0.03, -0.25, 0.74])


def test_the_convention_and_flange_chains_put_the_same_shape_at_the_same_tip() -> None:
    q = np.array([[0.9, 0.4, 0.21], [-0.5, 1.0, 0.2], [0.7, -0.3, 0.215], [0.3, 2.0, 0.2]])
    cc = convention_from_flange(q)
    np.testing.assert_allclose(tip_position(cc), flange_tip_position(q), atol=1e-15)
    np.testing.assert_array_equal(cc[:, [0, 2]], q[:, [0, 2]])
    assert abs(tip_position(q) - flange_tip_position(q)).max() > 0.01  # the chains differ


def test_the_flange_arc_reaches_the_target_and_a_far_target_is_named() -> None:
    k, phi, s = flange_arc_through_target(TARGET_4, 4)
    np.testing.assert_allclose(flange_tip_position(np.tile([k, phi, s], (4, 1))), TARGET_4,
                               atol=1e-9)
    with pytest.raises(ValueError, match=r"target: \[0.0, 0.0, -0.5\] m is on no planar arc"):
        flange_arc_through_target([0.0, 0.0, -0.5], 4)


def test_formation_references_reach_the_target_and_the_plant_holds_them() -> None:
    refs, dropped = feasible_formations(TARGET_4, 4, 3, seed=2)
    again, dropped_again = feasible_formations(TARGET_4, 4, 3, seed=2)
    assert dropped == dropped_again
    plant = Plant(PlantConfig(n_modules=4))
    for ref, twin in zip(refs, again, strict=True):
        np.testing.assert_array_equal(ref.p_ref, twin.p_ref)
        np.testing.assert_allclose(flange_tip_position(ref.q), TARGET_4, atol=1e-9)
        np.testing.assert_array_equal(ref.p_ref, position(ref.q))
        np.testing.assert_array_equal(ref.cc, convention_from_flange(ref.q))
        assert np.ptp(ref.q[:, 0]) > 0.05  # a formation, not the arc of equal modules
        assert ref.margin_pa >= MARGIN_PA
        assert P_MIN_PA + ref.margin_pa <= ref.pressures_pa.min()
        assert ref.pressures_pa.max() <= P_MAX_PA - ref.margin_pa
        # the plant at these pressures settles with its tip at the target (the GVS model's
        # unactuated strains move it by about 1 mm)
        plant.reset(cc=ref.cc, pressures_Pa=ref.pressures_pa, equilibrium=True)
        assert np.linalg.norm(plant.ground_truth().frame_pos[-1] - TARGET_4) < 3e-3
    strict, strict_dropped = feasible_formations(TARGET_4, 4, 2, seed=2, margin_pa=2.5e6)
    assert strict_dropped > 0  # a tighter margin drops references the default keeps
    assert all(ref.margin_pa >= 2.5e6 for ref in strict)


def test_the_geometric_draw_needs_pressures_that_the_checked_draw_keeps_out() -> None:
    # the SoRoSim 5-module target: formation_for_target's reference (geometry only) needs
    # more than P_MAX; feasible_formations' references stay 0.5 MPa inside the limits
    target = np.array([0.011, -0.370, 1.008])
    plant = Plant(PlantConfig(n_modules=5))
    geometric = formation_for_target(target, 5, np.random.default_rng(1))
    assert holding_pressures(plant, geometric.q)[0].max() > P_MAX_PA
    (ref,), _ = feasible_formations(target, 5, 1, seed=1)
    assert ref.margin_pa >= MARGIN_PA


def test_impossible_formation_requests_are_named() -> None:
    with pytest.raises(ValueError, match=r"0 of 1 formation references of 3 modules for target "
                                          r"\[0.03, -0.25, 0.74\] in 20 draws \(20 dropped\)"):
        feasible_formations(TARGET_4, 3, 1, seed=1, max_draws=20)
    with pytest.raises(ValueError, match="config: has 3 modules, the references 4"):
        feasible_formations(TARGET_4, 4, 1, seed=1, config=PlantConfig(n_modules=3))
