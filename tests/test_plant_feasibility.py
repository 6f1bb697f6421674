"""The pressures that hold a static shape, and the seeded generator of targets that the plant
holds within the pressure limits (host/plant/feasibility.py, the long-arm issue)."""

from __future__ import annotations

import numpy as np
import pytest

from firmware.params import P_MAX_PA, P_MIN_PA
from host.plant.feasibility import MARGIN_PA, feasible_targets, holding_pressures
from host.plant.plant import Plant, PlantConfig
from host.reference.kinematics import tip_position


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


def test_impossible_requests_are_named() -> None:
    with pytest.raises(ValueError, match="0 of 1 feasible consensus shapes of 3 modules in 20"):
        feasible_targets(3, "consensus", 1, seed=1, margin_pa=3.99e6, max_draws=20)
    with pytest.raises(ValueError, match="strategy: must be consensus, bipartite or formation"):
        feasible_targets(3, "helix", 1, seed=1)
