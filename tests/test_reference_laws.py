"""Float64 reference laws: family Jacobians, saturation, limits, configuration checks."""

from __future__ import annotations

import numpy as np
import pytest

from host.reference.kinematics import inverse_kinematics_position, position, tip_position
from host.reference.laws import (
    LawConfig,
    adjacency,
    clamp_configuration,
    family_jacobian,
    formation_family_jacobian,
    law_rates,
    saturate_rates,
)
from host.reference.shapes import family_shape


def _fd(fun, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    return np.stack([(fun(q + h * e) - fun(q - h * e)) / (2 * h) for e in np.eye(3)], -1)


@pytest.mark.parametrize("strategy", ["consensus", "bipartite"])
@pytest.mark.parametrize("n", [1, 2, 5, 16])
def test_family_jacobian_matches_differences(strategy: str, n: int) -> None:
    q = np.array([1.3, 0.4, 0.21])
    jac, tip = family_jacobian(q, n, strategy)
    assert np.allclose(tip, tip_position(family_shape(q, n, strategy)), atol=1e-12)
    fd = _fd(lambda x: tip_position(family_shape(x, n, strategy)), q)
    assert np.allclose(jac, fd, atol=1e-8)


def test_formation_family_jacobian_matches_differences() -> None:
    rng = np.random.default_rng(3)
    n = 5
    q_ref = np.stack([rng.uniform(0.5, 3, n) * rng.choice([-1, 1], n), rng.uniform(-1, 1, n),
                      rng.uniform(0.18, 0.25, n)], -1)
    p_ref = position(q_ref)
    z_leader = p_ref[-1] - p_ref

    def tip(q_n: np.ndarray) -> np.ndarray:
        q_f = inverse_kinematics_position(position(q_n) - z_leader[:-1], np.zeros(n - 1))
        return tip_position(np.vstack([q_f, q_n]))

    jac, tip_model = formation_family_jacobian(q_ref[-1], z_leader, 0.205, 1e-9)
    assert np.allclose(tip_model, tip_position(q_ref), atol=1e-12)
    assert np.allclose(jac, _fd(tip, q_ref[-1]), atol=1e-7)
    # z = 0 is the consensus family
    jac0, _ = formation_family_jacobian(q_ref[-1], np.zeros((n, 3)), 0.205, 1e-12)
    assert np.allclose(jac0, family_jacobian(q_ref[-1], n, "consensus")[0], atol=1e-9)


def test_adjacency_graphs() -> None:
    assert np.array_equal(adjacency(3, "path"), [[0, 1, 0], [1, 0, 1], [0, 1, 0]])
    assert np.allclose(adjacency(4, "all").sum(axis=1), 1.0)
    star = adjacency(4, "star")
    assert np.array_equal(star[:, 3], [1, 1, 1, 0]) and star[3].sum() == 0
    with pytest.raises(ValueError, match="graph"):
        adjacency(3, "ring")


def test_saturation_keeps_direction() -> None:
    qdot = np.array([[30.0, 1.0, 0.1], [1.0, 1.0, 0.01]])
    out = saturate_rates(qdot, (10.0, 10.0, 0.2))
    assert np.allclose(out[0], qdot[0] / 3.0) and np.array_equal(out[1], qdot[1])
    assert np.all(np.abs(out) <= [10.0, 10.0, 0.2])


def test_clamp_and_active_set_at_the_s_limit() -> None:
    cfg = LawConfig()
    q = clamp_configuration(cfg, np.array([[20.0, 4.0, 1.0], [-20.0, -4.0, 0.0]]))
    assert np.allclose(q[:, 0], [8.0, -8.0]) and np.allclose(q[:, 2], [cfg.s_max, cfg.s_min])
    assert np.all(np.abs(q[:, 1]) <= np.pi)
    # one module at s_max asked to go further out: s freezes, k and phi still move
    n = 1
    q = np.array([[0.5, 0.2, cfg.s_max]])
    target = tip_position(q) + np.array([0.0, 0.0, 0.05])
    p_rx = position(q)[None]
    qdot = law_rates(cfg, q, p_rx, tip_position(q), np.eye(3), target)
    assert qdot.shape == (n, 3) and qdot[0, 2] == 0.0 and abs(qdot[0, 0]) > 0.0


@pytest.mark.parametrize("field,value", [("coupling", 0.0), ("leader_gain", -1.0),
                                         ("damping", float("nan")), ("s_min", 0.0),
                                         ("strategy", "swarm"), ("law", "magic")])
def test_bad_config_names_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        LawConfig(**{field: value})
