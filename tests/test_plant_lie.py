"""SE(3) tools and the Legendre basis: closed forms vs series and finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest

from host.plant import lie
from host.plant.basis import StrainBasis, legendre, legendre_integral


def _expm(a: np.ndarray, terms: int = 40) -> np.ndarray:
    out = np.eye(a.shape[0])
    term = np.eye(a.shape[0])
    for k in range(1, terms):
        term = term @ a / k
        out = out + term
    return out


def _hat(xi: np.ndarray) -> np.ndarray:
    out = np.zeros((4, 4))
    out[:3, :3] = lie.skew(xi[:3])
    out[:3, 3] = xi[3:]
    return out


def _dexp_series(om: np.ndarray) -> np.ndarray:
    x = lie.ad_matrix(om)
    return sum(np.linalg.matrix_power(x, k) * (-1) ** k / math.factorial(k + 1) for k in range(30))


@pytest.mark.parametrize("angle", [0.0, 1e-7, 1e-3, 0.7, 2.49, 2.51, 3.1])
def test_exp_matches_matrix_exponential_both_branches(angle: float) -> None:
    rng = np.random.default_rng(1)
    axis = rng.normal(size=3)
    om = np.concatenate([axis / np.linalg.norm(axis) * angle, rng.normal(size=3)])
    rot, p = lie.exp_se3(om)
    ref = _expm(_hat(om))
    assert np.allclose(rot, ref[:3, :3], atol=1e-13)
    assert np.allclose(p, ref[:3, 3], atol=1e-13)


@pytest.mark.parametrize("angle", [0.0, 1e-5, 0.03, 0.6, 2.0, 2.49, 2.51, 3.0])
def test_dexp_closed_form_equals_series_and_body_velocity(angle: float) -> None:
    rng = np.random.default_rng(2)
    axis = rng.normal(size=3)
    om = np.concatenate([axis / np.linalg.norm(axis) * angle, rng.normal(size=3)])
    t, _, _ = lie.dexp_se3(om)
    assert np.allclose(t, _dexp_series(om), atol=1e-12)
    # E^-1 dE/dt = T dOmega/dt (finite difference of the exponential)
    dom = rng.normal(size=6)
    eps = 1e-6
    r0, p0 = lie.exp_se3(om)
    r1, p1 = lie.exp_se3(om + eps * dom)
    r2, p2 = lie.exp_se3(om - eps * dom)
    w = r0.T @ (r1 - r2) / (2 * eps)
    body = np.concatenate([[w[2, 1], w[0, 2], w[1, 0]], r0.T @ (p1 - p2) / (2 * eps)])
    assert np.allclose(body, t @ dom, atol=1e-7)


@pytest.mark.parametrize("angle", [0.0, 0.02, 0.4, 1.5, 2.49, 2.51, 3.0])
def test_dexp_rate_equals_finite_difference(angle: float) -> None:
    rng = np.random.default_rng(3)
    axis = rng.normal(size=3)
    om = np.concatenate([axis / np.linalg.norm(axis) * angle, rng.normal(size=3) * 0.3])
    dom = rng.normal(size=6)
    eps = 1e-6
    fd = (lie.dexp_se3(om + eps * dom)[0] - lie.dexp_se3(om - eps * dom)[0]) / (2 * eps) @ dom
    _, _, rate = lie.dexp_se3(om, dom)
    assert rate is not None
    assert np.allclose(rate, fd, atol=1e-7)


def test_adjoint_inverse_and_prefix_products() -> None:
    rng = np.random.default_rng(4)
    oms = rng.normal(size=(7, 6))
    r, p = lie.exp_se3(oms)
    assert np.allclose(lie.adjoint(r, p) @ lie.adjoint_inv(r, p), np.eye(6), atol=1e-12)
    g = lie.homogeneous(r, p)
    pref = lie.prefix_products(g)
    ref = np.eye(4)
    for i in range(7):
        ref = ref @ g[i]
        assert np.allclose(pref[i], ref, atol=1e-12)


def test_legendre_integral_and_basis_layout() -> None:
    x = np.linspace(-1.0, 1.0, 2001)
    vals = legendre(x, 4)
    num = np.concatenate(
        [[np.zeros(5)], np.cumsum((vals[1:] + vals[:-1]) / 2 * np.diff(x)[:, None], axis=0)]
    )
    assert np.allclose(legendre_integral(x, 4), num, atol=1e-5)
    basis = StrainBasis({"bend": 1, "stretch": 0})
    assert basis.size == 5
    assert basis.index(5, 0) == 4 and basis.index(1, 1) == 3
    phi = basis.matrix(np.array([0.0, 0.205]), 0.205)
    assert np.allclose(phi[0, 0, :2], [1.0, -1.0]) and np.allclose(phi[1, 0, :2], [1.0, 1.0])
    with pytest.raises(ValueError, match="unknown strain group"):
        StrainBasis({"twist": 1})
    with pytest.raises(ValueError, match="at least one"):
        StrainBasis({"bend": -1})


def test_series_and_closed_coefficients_agree() -> None:
    t = np.linspace(1.0, lie.SERIES_LIMIT - 1e-9, 50)  # closed forms cancel below 1 rad
    w = np.stack([t, np.zeros_like(t), np.zeros_like(t)], axis=-1)
    _, series = lie.coefficients(w)
    assert np.allclose(series, lie._closed_coefficients(t), rtol=1e-9, atol=1e-13)
