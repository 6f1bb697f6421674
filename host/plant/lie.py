"""SE(3) tools for the plant, batched over leading axes (float64, numpy only).

Twist order INSIDE host/plant is [w; v] (angular first, as in SoRoSim): a twist or strain
xi = [w_x, w_y, w_z, v_x, v_y, v_z] with w [rad/m or rad/s] and v [1 or m/s]. (DESIGN.md's
[v; w] order belongs to the firmware's eq. (1); no plant interface exposes twists.)

- ``exp_se3``: closed-form exponential; its coefficient functions use their Taylor series
  (the small-angle branch) below SERIES_LIMIT and the closed forms above (coefficients()).
- ``dexp_se3``: tangent operator T(Omega) = sum_k (-1)^k ad^k / (k+1)! such that for
  E = exp(Omega(t)) the body velocity is E^-1 dE/dt = T(Omega) dOmega/dt; closed form
  I + c1 ad + c2 ad^2 + c3 ad^3 + c4 ad^4 (Hermite interpolation on the spectrum {0, +-i th}),
  same branches; optionally also its exact time derivative.
- ``adjoint``/``adjoint_inv``: Ad_g and Ad_g^-1 (6x6) of g = (R, p).
- ``ad_apply``: ad_a b (the Lie bracket) for vectors, without building matrices.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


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
_EYE6 = np.eye(6)

#: below this rotation angle [rad] all coefficient functions use their Taylor series in t^2
#: (degree SERIES_TERMS - 1: truncation < 1e-20 at the limit); closed forms above it
SERIES_LIMIT: float = 2.5
SERIES_TERMS: int = 17


def _series_table() -> F64:
    """(SERIES_TERMS, 11) Taylor coefficients in u = t^2 of A, B, C (exp) and c1..c4, d1..d4.

    T = sum_m (-1)^m ad^m / (m+1)! is reduced to I, ad, .., ad^4 with the minimal polynomial
    ad^5 = -2 t^2 ad^3 - t^4 ad; d_i = (dc_i/dt) / t = 2 dc_i/du.
    """
    k = SERIES_TERMS
    out = np.zeros((k, 11))
    for j in range(k):
        sign = (-1.0) ** j
        out[j, 0] = sign / math.factorial(2 * j + 1)
        out[j, 1] = sign / math.factorial(2 * j + 2)
        out[j, 2] = sign / math.factorial(2 * j + 3)
    c = np.zeros((5, k + 2))
    cur = np.zeros((5, k + 2))  # ad^m as polynomials in u (rows: I, ad, .., ad^4)
    cur[0, 0] = 1.0
    for m in range(4 * k + 8):
        c += ((-1.0) ** m / math.factorial(m + 1)) * cur
        nxt = np.zeros_like(cur)
        nxt[1:5] = cur[0:4]
        nxt[3, 1:] += -2.0 * cur[4, :-1]
        nxt[1, 2:] += -cur[4, :-2]
        cur = nxt
    out[:, 3:7] = c[1:5, :k].T
    deriv = c[1:5, 1 : k + 1].T * (2.0 * np.arange(1, k + 1))[:, None]
    out[:, 7:11] = deriv
    return out


#: (SERIES_TERMS, 11) Taylor table of coefficients() (also the C kernel's, kernel_c/)
SERIES_TABLE: F64 = _series_table()
_POWERS = np.arange(SERIES_TERMS)


def _closed_coefficients(t: F64) -> F64:
    """(n, 11) closed-form A, B, C, c1..c4, d1..d4 at angles t (n,) >= SERIES_LIMIT."""
    s, c = np.sin(t), np.cos(t)
    t2 = t * t
    t4 = t2 * t2
    n1 = 4.0 - 4.0 * c - t * s
    n2 = 4.0 * t - 5.0 * s + t * c
    n3 = 2.0 - 2.0 * c - t * s
    n4 = 2.0 * t - 3.0 * s + t * c
    return np.stack(
        [
            s / t,
            (1.0 - c) / t2,
            (t - s) / (t2 * t),
            -n1 / (2.0 * t2),
            n2 / (2.0 * t2 * t),
            -n3 / (2.0 * t4),
            n4 / (2.0 * t4 * t),
            -(t * (3.0 * s - t * c) - 2.0 * n1) / (2.0 * t4),
            (t * n1 - 3.0 * n2) / (2.0 * t4 * t),
            -(t * (s - t * c) - 4.0 * n3) / (2.0 * t4 * t2),
            (t * n3 - 5.0 * n4) / (2.0 * t4 * t2 * t),
        ],
        axis=-1,
    )


def coefficients(w: F64) -> tuple[F64, F64]:
    """(t^2 (...,), coefficient table (..., 11)) for rotation vectors w (..., 3).

    Columns: A = sin t / t, B = (1 - cos t) / t^2, C = (t - sin t) / t^3 (exp), c1..c4
    (T = I + sum c_i ad^i), d_i = (dc_i/dt) / t. Series branch (one matrix product) for
    t < SERIES_LIMIT, closed forms above.
    """
    th2 = np.einsum("...i,...i->...", w, w)
    coef = (th2[..., None] ** _POWERS) @ SERIES_TABLE
    big = th2 >= SERIES_LIMIT * SERIES_LIMIT
    if big.any():
        coef[big] = _closed_coefficients(np.sqrt(th2[big]))
    return th2, coef


def skew(w: F64) -> F64:
    """Skew matrices (..., 3, 3) of vectors w (..., 3): skew(w) @ x = w x x."""
    return (w @ _SKEW).reshape(w.shape[:-1] + (3, 3))


def exp_se3(omega: F64, coef: tuple[F64, F64] | None = None) -> tuple[F64, F64]:
    """Exponential of twists omega (..., 6) = [th; rho] -> (R (..., 3, 3), p (..., 3)).

    R = (1 - B t^2) I + A W + B th th^T, p = rho + B (th x rho) + C th x (th x rho),
    W = skew(th), A = sin t / t, B = (1 - cos t) / t^2, C = (t - sin t) / t^3, t = |th|
    (coefficients(): Taylor series below SERIES_LIMIT, closed form above). coef: the result
    of coefficients(omega[..., :3]) if already computed.
    """
    w = omega[..., :3]
    rho = omega[..., 3:]
    th2, cf = coefficients(w) if coef is None else coef
    a, b, cc = cf[..., 0], cf[..., 1], cf[..., 2]
    rot = (w @ _SKEW).reshape(w.shape[:-1] + (3, 3)) * a[..., None, None]
    rot += (b[..., None] * w)[..., :, None] * w[..., None, :]
    diag = 1.0 - b * th2
    rot[..., 0, 0] += diag
    rot[..., 1, 1] += diag
    rot[..., 2, 2] += diag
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
    return a.take(_I1, axis=-1) * b.take(_I2, axis=-1) - a.take(_I2, axis=-1) * b.take(_I1, axis=-1)


def matvec(m: F64, x: F64) -> F64:
    """Batched m @ x: (..., r, c) x (..., c) -> (..., r)."""
    return (m @ x[..., None])[..., 0]


def ad_apply(a: F64, b: F64) -> F64:
    """ad_a b = [w_a x w_b; v_a x w_b + w_a x v_b] for twists (..., 6)."""
    return matvec(ad_matrix(a), b)


def dexp_se3(
    omega: F64, omega_dot: F64 | None = None, coef: tuple[F64, F64] | None = None
) -> tuple[F64, F64, F64 | None]:
    """Tangent operator T(omega) = sum_k (-1)^k ad^k / (k+1)! (..., 6, 6) in closed form.

    T = I + c1 ad + c2 ad^2 + c3 ad^3 + c4 ad^4 with (Hermite interpolation on the spectrum
    {0, +-i t} of ad) c1 = -(4 - 4 cos t - t sin t) / (2 t^2), c2 = (4 t - 5 sin t + t cos t)
    / (2 t^3), c3 = -(2 - 2 cos t - t sin t) / (2 t^4), c4 = (2 t - 3 sin t + t cos t) / (2 t^5)
    (series below SERIES_LIMIT, see coefficients()). Returns (T, ad_omega, rate) with
    rate = (d/dt T(omega)) omega_dot (..., 6) when omega_dot is given (None otherwise), exact:
    rate = sum_i (d_i th . th_dot) ad^i omega_dot
         + sum_i c_i sum_j ad^j ad_(omega_dot) ad^(i-1-j) omega_dot.
    """
    _, cf = coefficients(omega[..., :3]) if coef is None else coef
    x1 = ad_matrix(omega)
    x2 = x1 @ x1
    x3 = x2 @ x1
    x4 = x2 @ x2
    c1, c2, c3, c4 = (cf[..., i, None, None] for i in range(3, 7))
    t = c1 * x1
    t += c2 * x2
    t += c3 * x3
    t += c4 * x4
    t += _EYE6
    if omega_dot is None:
        return t, x1, None
    c = cf[..., 3:7]
    d = cf[..., 7:11]
    y = ad_matrix(omega_dot)
    u = matvec(np.stack([x1, x2, x3, x4], axis=-3), omega_dot[..., None, :])  # (..., 4, 6)
    yu = matvec(y[..., None, :, :], u[..., :2, :])  # Y u1, Y u2
    xyu1 = matvec(x1, yu[..., 0, :])
    tdot = np.einsum("...i,...i->...", omega[..., :3], omega_dot[..., :3])
    rate = np.einsum("...k,...kj->...j", d, u) * tdot[..., None]
    rate += c[..., 1, None] * yu[..., 0, :] + c[..., 2, None] * (xyu1 + yu[..., 1, :])
    rate += c[..., 3, None] * (matvec(x1, xyu1 + yu[..., 1, :]) + matvec(y, u[..., 2, :]))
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
