"""SE(3) tools for the plant, batched over leading axes (float64, numpy only).

Twist order INSIDE host/plant is [w; v] (angular first, as in SoRoSim): a twist or strain
xi = [w_x, w_y, w_z, v_x, v_y, v_z] with w [rad/m or rad/s] and v [1 or m/s]. (DESIGN.md's
[v; w] order belongs to the firmware's eq. (1); no plant interface exposes twists.)

- ``exp_se3``: closed-form exponential with a series branch for |w| < SMALL_ANGLE.
- ``dexp_se3``: tangent operator T(Omega) = sum_k (-1)^k ad^k / (k+1)! such that for
  E = exp(Omega(t)) the body velocity is E^-1 dE/dt = T(Omega) dOmega/dt; closed form
  I + c1 ad + c2 ad^2 + c3 ad^3 + c4 ad^4 (Hermite interpolation on the spectrum {0, +-i th}),
  series coefficients for th < SMALL_ANGLE; optionally also its exact time derivative.
- ``adjoint``/``adjoint_inv``: Ad_g and Ad_g^-1 (6x6) of g = (R, p).
- ``ad_apply``: ad_a b (the Lie bracket) for vectors, without building matrices.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

#: below this rotation angle [rad] the series branches are used (truncation < 1e-13)
SMALL_ANGLE: float = 0.05


def _skew_map() -> F64:
    """Constant (3, 9) map: w @ map = skew(w) flattened."""
    m = np.zeros((3, 3, 3))
    for i, j, k in ((0, 2, 1), (1, 0, 2), (2, 1, 0)):  # skew[j, k] = w_i, skew[k, j] = -w_i
        m[i, j, k] = 1.0
        m[i, k, j] = -1.0
    return m.reshape(3, 9)


def _ad_map() -> F64:
    """Constant (6, 36) map: xi @ map = ad_xi flattened."""
    sk = _skew_map().reshape(3, 3, 3)
    m = np.zeros((6, 6, 6))
    m[:3, :3, :3] = sk
    m[:3, 3:, 3:] = sk
    m[3:, 3:, :3] = sk
    return m.reshape(6, 36)


_SKEW = _skew_map()
_AD = _ad_map()


def skew(w: F64) -> F64:
    """Skew matrices (..., 3, 3) of vectors w (..., 3): skew(w) @ x = w x x."""
    return (w @ _SKEW).reshape(w.shape[:-1] + (3, 3))


def _angle(w: F64) -> tuple[F64, F64, F64]:
    """(theta, theta^2, safe theta) with safe theta = 1 where the series branch applies."""
    th2 = np.einsum("...i,...i->...", w, w)
    th = np.sqrt(th2)
    small = th < SMALL_ANGLE
    return th, th2, np.where(small, 1.0, th)


def exp_se3(omega: F64) -> tuple[F64, F64]:
    """Exponential of twists omega (..., 6) = [th; rho] -> (R (..., 3, 3), p (..., 3)).

    R = I + A W + B W^2, p = rho + B (th x rho) + C th x (th x rho), W = skew(th),
    A = sin t / t, B = (1 - cos t) / t^2, C = (t - sin t) / t^3, t = |th| (series if t small).
    """
    w = omega[..., :3]
    rho = omega[..., 3:]
    th, th2, ts = _angle(w)
    small = th < SMALL_ANGLE
    s, c = np.sin(ts), np.cos(ts)
    a = np.where(small, 1.0 - th2 / 6.0 + th2 * th2 / 120.0, s / ts)
    b = np.where(small, 0.5 - th2 / 24.0 + th2 * th2 / 720.0, (1.0 - c) / (ts * ts))
    cc = np.where(small, 1.0 / 6.0 - th2 / 120.0 + th2 * th2 / 5040.0, (ts - s) / ts**3)
    wm = skew(w)
    rot = (
        np.eye(3)
        + a[..., None, None] * wm
        + b[..., None, None]
        * (w[..., :, None] * w[..., None, :] - th2[..., None, None] * np.eye(3))
    )
    wr = cross(w, rho)
    p = rho + b[..., None] * wr + cc[..., None] * cross(w, wr)
    return rot, p


def ad_matrix(xi: F64) -> F64:
    """ad_xi (..., 6, 6) = [[skew(w), 0], [skew(v), skew(w)]]."""
    return (xi @ _AD).reshape(xi.shape[:-1] + (6, 6))


_I1 = np.array([1, 2, 0])
_I2 = np.array([2, 0, 1])


def cross(a: F64, b: F64) -> F64:
    """a x b for vectors (..., 3) (np.cross without its per-call overhead)."""
    return a[..., _I1] * b[..., _I2] - a[..., _I2] * b[..., _I1]


def matvec(m: F64, x: F64) -> F64:
    """Batched m @ x: (..., r, c) x (..., c) -> (..., r)."""
    return (m @ x[..., None])[..., 0]


def ad_apply(a: F64, b: F64) -> F64:
    """ad_a b = [w_a x w_b; v_a x w_b + w_a x v_b] for twists (..., 6)."""
    return matvec(ad_matrix(a), b)


def dexp_coefficients(th: F64, th2: F64, ts: F64) -> tuple[F64, ...]:
    """c1..c4 of T = I + sum c_i ad^i and d_i = (dc_i/dt) / t, t = |th| (series if t small).

    c1 = -(4 - 4 cos t - t sin t) / (2 t^2), c2 = (4 t - 5 sin t + t cos t) / (2 t^3),
    c3 = -(2 - 2 cos t - t sin t) / (2 t^4), c4 = (2 t - 3 sin t + t cos t) / (2 t^5).
    """
    small = th < SMALL_ANGLE
    s, c = np.sin(ts), np.cos(ts)
    t2 = ts * ts
    n1 = 4.0 - 4.0 * c - ts * s
    n2 = 4.0 * ts - 5.0 * s + ts * c
    n3 = 2.0 - 2.0 * c - ts * s
    n4 = 2.0 * ts - 3.0 * s + ts * c
    t4 = t2 * t2
    c1 = np.where(small, -0.5 + th2 * th2 / 720.0, -n1 / (2.0 * t2))
    c2 = np.where(small, 1.0 / 6.0 - th2 * th2 / 5040.0, n2 / (2.0 * t2 * ts))
    c3 = np.where(small, -1.0 / 24.0 + th2 / 360.0 - th2 * th2 / 13440.0, -n3 / (2.0 * t4))
    c4 = np.where(small, 1.0 / 120.0 - th2 / 2520.0 + th2 * th2 / 120960.0, n4 / (2.0 * t4 * ts))
    # derivatives: n1' = 3 sin t - t cos t, n2' = n1, n3' = sin t - t cos t, n4' = n3
    d1 = np.where(small, th2 / 180.0, -(ts * (3.0 * s - ts * c) - 2.0 * n1) / (2.0 * t4))
    d2 = np.where(small, -th2 / 1260.0, (ts * n1 - 3.0 * n2) / (2.0 * t4 * ts))
    d3 = np.where(
        small, 1.0 / 180.0 - th2 / 3360.0, -(ts * (s - ts * c) - 4.0 * n3) / (2.0 * t4 * t2)
    )
    d4 = np.where(small, -1.0 / 1260.0 + th2 / 30240.0, (ts * n3 - 5.0 * n4) / (2.0 * t4 * t2 * ts))
    return c1, c2, c3, c4, d1, d2, d3, d4


def dexp_se3(omega: F64, omega_dot: F64 | None = None) -> tuple[F64, F64, F64 | None]:
    """Tangent operator T(omega) = sum_k (-1)^k ad^k / (k+1)! (..., 6, 6) in closed form.

    Returns (T, ad_omega, rate) with rate = (d/dt T(omega)) omega_dot (..., 6) when omega_dot
    is given (None otherwise): exact, from the derivatives of the closed-form coefficients,
    rate = sum_i (d_i th . th_dot) ad^i omega_dot
         + sum_i c_i sum_j ad^j ad_(omega_dot) ad^(i-1-j) omega_dot.
    """
    th, th2, ts = _angle(omega[..., :3])
    c1, c2, c3, c4, d1, d2, d3, d4 = dexp_coefficients(th, th2, ts)
    x1 = ad_matrix(omega)
    x2 = x1 @ x1
    x3 = x2 @ x1
    x4 = x2 @ x2
    t = (
        np.eye(6)
        + c1[..., None, None] * x1
        + c2[..., None, None] * x2
        + c3[..., None, None] * x3
        + c4[..., None, None] * x4
    )
    if omega_dot is None:
        return t, x1, None
    y = ad_matrix(omega_dot)
    u1 = matvec(x1, omega_dot)
    u2 = matvec(x2, omega_dot)
    u3 = matvec(x3, omega_dot)
    u4 = matvec(x4, omega_dot)
    yu1 = matvec(y, u1)
    yu2 = matvec(y, u2)
    xyu1 = matvec(x1, yu1)
    tdot = np.einsum("...i,...i->...", omega[..., :3], omega_dot[..., :3])[..., None]
    rate = tdot * (
        d1[..., None] * u1 + d2[..., None] * u2 + d3[..., None] * u3 + d4[..., None] * u4
    )
    rate = rate + c2[..., None] * yu1 + c3[..., None] * (xyu1 + yu2)
    rate = rate + c4[..., None] * (matvec(x1, xyu1) + matvec(x1, yu2) + matvec(y, u3))
    return t, x1, rate


def adjoint(rot: F64, p: F64) -> F64:
    """Ad_g (..., 6, 6) = [[R, 0], [skew(p) R, R]] of g = (R, p)."""
    out = np.zeros(rot.shape[:-2] + (6, 6))
    out[..., :3, :3] = rot
    out[..., 3:, 3:] = rot
    out[..., 3:, :3] = skew(p) @ rot
    return out


def adjoint_inv(rot: F64, p: F64) -> F64:
    """Ad_(g^-1) (..., 6, 6) = [[R^T, 0], [-R^T skew(p), R^T]] of g = (R, p)."""
    rt = np.swapaxes(rot, -1, -2)
    out = np.zeros(rot.shape[:-2] + (6, 6))
    out[..., :3, :3] = rt
    out[..., 3:, 3:] = rt
    out[..., 3:, :3] = -rt @ skew(p)
    return out


def homogeneous(rot: F64, p: F64) -> F64:
    """4x4 homogeneous matrices (..., 4, 4) of (R, p)."""
    out = np.zeros(rot.shape[:-2] + (4, 4))
    out[..., :3, :3] = rot
    out[..., :3, 3] = p
    out[..., 3, 3] = 1.0
    return out


def prefix_products(mats: F64) -> F64:
    """Inclusive prefix products m_0, m_0 m_1, ... along axis 0 (log-depth scan)."""
    out = mats.copy()
    d = 1
    n = out.shape[0]
    while d < n:
        nxt = out.copy()
        nxt[d:] = out[:-d] @ out[d:]
        out = nxt
        d *= 2
    return out
