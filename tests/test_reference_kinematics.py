"""Float64 reference kinematics: FK, J_p, IK, DLS against independent computations."""

from __future__ import annotations

import numpy as np
import pytest

from host.reference.kinematics import (
    SERIES_THETA,
    chain,
    dls_pinv,
    inverse_kinematics,
    inverse_kinematics_position,
    jacobian,
    position,
    rotation,
    tip_position,
    wrap_angle,
)

L = 0.205


def random_q(rng: np.random.Generator, count: int) -> np.ndarray:
    """Full-range configurations, a quarter of them with |k| tiny or exactly 0."""
    k = rng.uniform(-12.0, 12.0, count)
    k[: count // 8] = 0.0
    k[count // 8: count // 4] = rng.uniform(-1e-4, 1e-4, count // 4 - count // 8)
    phi = rng.uniform(-np.pi, np.pi, count)
    s = rng.uniform(0.7 * L, 1.3 * L, count)
    return np.stack([k, phi, s], axis=-1)


def quadrature_position(q: np.ndarray, steps: int = 2000) -> np.ndarray:
    """p = integral_0^s Rz(phi) Rx(k t) e_z dt by the midpoint rule (independent of FK)."""
    k, phi, s = q
    t = (np.arange(steps) + 0.5) * s / steps
    tangent = np.stack([np.zeros_like(t), -np.sin(k * t), np.cos(k * t)], axis=-1)
    local = tangent.sum(axis=0) * s / steps
    c, sn = np.cos(phi), np.sin(phi)
    return np.array([c * local[0] - sn * local[1], sn * local[0] + c * local[1], local[2]])


def test_position_matches_arc_quadrature() -> None:
    rng = np.random.default_rng(1)
    for q in random_q(rng, 200):
        assert np.allclose(position(q), quadrature_position(q), atol=1e-8)


def test_rotation_is_rz_rx_and_orthonormal() -> None:
    q = random_q(np.random.default_rng(2), 10_000)
    r = rotation(q)
    assert np.allclose(r @ np.swapaxes(r, -1, -2), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(r), 1.0)
    # first column [cos phi, sin phi, 0], last row [0, sin ks, cos ks]
    assert np.allclose(r[:, :, 0], np.stack([np.cos(q[:, 1]), np.sin(q[:, 1]), 0 * q[:, 1]], -1))
    th = q[:, 0] * q[:, 2]
    assert np.allclose(r[:, 2, :], np.stack([0 * th, np.sin(th), np.cos(th)], -1))


def test_straight_limit_and_mirror_convention() -> None:
    assert np.array_equal(position([0.0, 0.7, 0.2]), [0.0, 0.0, 0.2])
    q = np.array([1.3, 0.4, 0.21])
    mirrored = position(q * [-1.0, -1.0, 1.0])
    assert np.allclose(mirrored, position(q) * [1.0, -1.0, 1.0])  # DESIGN.md's check


def test_series_branch_is_continuous() -> None:
    s = 0.2
    for side in (-1.0, 1.0):
        k_in = side * (SERIES_THETA * (1 - 1e-9)) / s
        k_out = side * (SERIES_THETA * (1 + 1e-9)) / s
        for phi in (0.0, 1.1, -2.5):
            assert np.allclose(position([k_in, phi, s]), position([k_out, phi, s]), atol=1e-13)
            assert np.allclose(jacobian([k_in, phi, s]), jacobian([k_out, phi, s]), atol=1e-10)


def test_jacobian_matches_central_differences() -> None:
    q = random_q(np.random.default_rng(3), 10_000)
    jac = jacobian(q)
    h = 1e-6
    fd = np.stack([(position(q + h * e) - position(q - h * e)) / (2 * h) for e in np.eye(3)], -1)
    rel = np.linalg.norm(jac - fd, axis=(1, 2)) / np.linalg.norm(fd, axis=(1, 2))
    assert rel.max() < 1e-6
    straight = jacobian([0.0, 0.3, 0.2])
    assert np.array_equal(straight[:, 1], [0.0, 0.0, 0.0])  # d p / d phi = 0 at k = 0
    assert np.linalg.matrix_rank(straight) == 2


def test_pose_ik_round_trip_including_k_zero() -> None:
    q = random_q(np.random.default_rng(4), 10_000)
    q = q[np.abs(q[:, 0] * q[:, 2]) < 3.0]  # |k s| < pi: one-to-one
    back = inverse_kinematics(position(q), rotation(q))
    assert np.allclose(back[:, [0, 2]], q[:, [0, 2]], atol=1e-9)
    assert np.allclose(wrap_angle(back[:, 1] - q[:, 1]), 0.0, atol=1e-9)  # also at k = 0


def test_position_ik_branch_and_straight_hint() -> None:
    q = random_q(np.random.default_rng(5), 10_000)
    q = q[np.abs(q[:, 0] * q[:, 2]) > 1e-3]
    back = inverse_kinematics_position(position(q), q[:, 1])
    assert np.allclose(back[:, [0, 2]], q[:, [0, 2]], atol=1e-8)
    assert np.allclose(wrap_angle(back[:, 1] - q[:, 1]), 0.0, atol=1e-7)
    # the other branch (-k, phi + pi) has the same position: the hint selects it
    flipped = inverse_kinematics_position(position(q), q[:, 1] + np.pi)
    assert np.allclose(flipped[:, 0], -q[:, 0], atol=1e-8)
    # straight: phi is whatever the hint says, k = 0, s = length
    straight = inverse_kinematics_position([0.0, 0.0, 0.2], 0.8)
    assert np.allclose(straight, [0.0, 0.8, 0.2])


def test_ik_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="p"):
        inverse_kinematics([np.nan, 0.0, 0.2], np.eye(3))
    with pytest.raises(ValueError, match="rot"):
        inverse_kinematics([0.0, 0.0, 0.2], np.eye(2))
    with pytest.raises(ValueError, match="damping"):
        dls_pinv(np.eye(3), 0.0)


def test_dls_bounded_at_rank_two() -> None:
    jac = jacobian([0.0, 0.0, 0.2])
    for lam in (1e-3, 1e-2, 0.1):
        pinv = dls_pinv(jac, lam)
        assert np.all(np.isfinite(pinv))
        assert np.linalg.norm(pinv, 2) <= 1.0 / (2.0 * lam) + 1e-9
    well = jacobian([2.0, 0.5, 0.2])
    assert np.allclose(dls_pinv(well, 1e-8) @ well, np.eye(3), atol=1e-6)


def test_chain_reaches_the_papers_check_configurations() -> None:
    consensus = np.tile([1.052, 0.250, 0.205], (3, 1))
    bipartite = np.array([[3.0, 0.2, 0.205], [-3.0, -0.2, 0.205], [3.0, 0.2, 0.205]])
    target = np.array([0.0723, -0.175, 0.574])
    assert np.linalg.norm(tip_position(consensus) - target) < 1e-3
    assert np.linalg.norm(tip_position(bipartite) - target) < 1.5e-3
    origins, rots = chain(consensus)
    assert origins.shape == (4, 3) and rots.shape == (4, 3, 3)
    assert np.allclose(origins[1], position(consensus[0]))
