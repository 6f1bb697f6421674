"""Float64 reference of the constant-curvature kinematics (numpy, vectorised).

Written independently of ``firmware/`` so that it can check it. Conventions are DESIGN.md's:
q = [k, phi, s] (signed curvature [1/m], bending-plane angle [rad], arc length [m]),
R(q) = Rz(phi) Rx(k s), p(q) = [sin(phi) u, -cos(phi) u, w] with u = (1 - cos(k s)) / k and
w = sin(k s) / k [m], p expressed in the module's own base frame. Every function accepts arrays
of configurations with shape (..., 3) and works elementwise over the leading axes. Near k s = 0
the divided differences are replaced by their Taylor series, so nothing divides by a small k.

The control laws live in ``host.reference.laws`` and the kinematic closed-loop simulator in
``hil_sim.reference_loop``; this module is only geometry.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]

#: below this |theta| = |k s| [rad] the series branch is used (truncation error < 1e-16 rel.)
SERIES_THETA: float = 1e-2


def _as_q(q: ArrayLike, name: str = "q") -> F64:
    arr = np.asarray(q, dtype=np.float64)
    if arr.shape[-1:] != (3,):
        raise ValueError(f"{name} must have shape (..., 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


def arc_functions(theta: ArrayLike) -> tuple[F64, F64, F64, F64]:
    """Dimensionless arc functions of theta = k s [rad].

    Returns (c0, c1, d0, d1) with c0 = sin(t)/t, c1 = (1 - cos(t))/t, d0 = dc0/dt,
    d1 = dc1/dt, each finite at t = 0 (series branch for |t| < SERIES_THETA).
    """
    t = np.asarray(theta, dtype=np.float64)
    small = np.abs(t) < SERIES_THETA
    ts = np.where(small, 1.0, t)  # safe divisor on the series branch
    t2 = t * t
    c0 = np.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, np.sin(ts) / ts)
    c1 = np.where(small, t / 2.0 - t * t2 / 24.0 + t * t2 * t2 / 720.0, (1.0 - np.cos(ts)) / ts)
    d0 = np.where(
        small, -t / 3.0 + t * t2 / 30.0 - t * t2 * t2 / 840.0,
        (ts * np.cos(ts) - np.sin(ts)) / (ts * ts),
    )
    d1 = np.where(
        small, 0.5 - t2 / 8.0 + t2 * t2 / 144.0,
        (ts * np.sin(ts) - (1.0 - np.cos(ts))) / (ts * ts),
    )
    return c0, c1, d0, d1


def kinematics(q: ArrayLike) -> tuple[F64, F64, F64]:
    """(p, R, J_p) of every module in one pass: shapes (..., 3), (..., 3, 3), (..., 3, 3).

    p [m] and R = Rz(phi) Rx(k s) in the module's base frame; J_p = dp/dq with columns
    d/dk [m^2], d/dphi [m], d/ds [1]. At k = 0 the d/dphi column is zero (rank 2).
    """
    qa = _as_q(q)
    k, phi, s = qa[..., 0], qa[..., 1], qa[..., 2]
    th = k * s
    c0, c1, d0, d1 = arc_functions(th)
    sp, cp, st, ct = np.sin(phi), np.cos(phi), np.sin(th), np.cos(th)
    u = s * c1
    s2 = s * s
    zero = np.zeros_like(u)
    p = np.stack([sp * u, -cp * u, s * c0], axis=-1)
    r = np.stack([np.stack([cp, -sp * ct, sp * st], -1), np.stack([sp, cp * ct, -cp * st], -1),
                  np.stack([zero, st, ct], -1)], -2)
    col_k = np.stack([sp * s2 * d1, -cp * s2 * d1, s2 * d0], axis=-1)
    col_phi = np.stack([cp * u, sp * u, zero], axis=-1)
    col_s = np.stack([sp * st, -cp * st, ct], axis=-1)
    return p, r, np.stack([col_k, col_phi, col_s], axis=-1)


def position(q: ArrayLike) -> F64:
    """Tip position p(q) [m] of each module in its own base frame, shape (..., 3)."""
    qa = _as_q(q)
    k, phi, s = qa[..., 0], qa[..., 1], qa[..., 2]
    c0, c1, _, _ = arc_functions(k * s)
    u = s * c1
    return np.stack([np.sin(phi) * u, -np.cos(phi) * u, s * c0], axis=-1)


def rot_x(a: ArrayLike) -> F64:
    """Rotation matrices about x by angle a [rad], shape (..., 3, 3)."""
    return _planar_rotation(a, 1, 2)


def rot_z(a: ArrayLike) -> F64:
    """Rotation matrices about z by angle a [rad], shape (..., 3, 3)."""
    return _planar_rotation(a, 0, 1)


def _planar_rotation(a: ArrayLike, i: int, j: int) -> F64:
    """Rotations (..., 3, 3) by angle a [rad] in the plane of axes i < j (x -> y for 0, 1)."""
    a = np.asarray(a, dtype=np.float64)
    out = np.zeros(a.shape + (3, 3))
    c, s = np.cos(a), np.sin(a)
    out[..., i, i] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    out[..., j, j] = c
    out[..., 3 - i - j, 3 - i - j] = 1.0
    return out


def rotation(q: ArrayLike) -> F64:
    """Tip orientation R(q) = Rz(phi) Rx(k s) of each module in its base frame, (..., 3, 3)."""
    qa = _as_q(q)
    return rot_z(qa[..., 1]) @ rot_x(qa[..., 0] * qa[..., 2])


def jacobian(q: ArrayLike) -> F64:
    """Position Jacobian J_p = dp/dq [columns d/dk [m^2], d/dphi [m], d/ds [1]], (..., 3, 3).

    At k = 0 the d/dphi column is zero (rank 2); use a damped pseudo-inverse.
    """
    return kinematics(q)[2]


def wrap_angle(a: ArrayLike) -> F64:
    """Wrap angles [rad] to [-pi, pi)."""
    return (np.asarray(a, dtype=np.float64) + np.pi) % (2.0 * np.pi) - np.pi


def _half_chord_factor(half: F64) -> F64:
    """sin(h)/h, with a series branch for small h."""
    small = np.abs(half) < SERIES_THETA
    hs = np.where(small, 1.0, half)
    h2 = half * half
    return np.where(small, 1.0 - h2 / 6.0 + h2 * h2 / 120.0, np.sin(hs) / hs)


def inverse_kinematics(p: ArrayLike, rot: ArrayLike) -> F64:
    """Configuration q from a module's relative tip pose (p [m], R) in its base frame.

    With R = Rz(phi) Rx(theta), R's first column is [cos phi, sin phi, 0] and its last row is
    [0, sin theta, cos theta]: phi and theta come from R alone, so even at k = 0 phi is
    determined (the frame's twist). The arc length comes from the chord: |p| = s sin(t/2)/(t/2).
    Valid for |k s| < pi. Returns shape (..., 3) with phi in [-pi, pi).
    """
    pa = _as_q(p, "p")
    ra = np.asarray(rot, dtype=np.float64)
    if ra.shape[-2:] != (3, 3) or ra.shape[:-2] != pa.shape[:-1]:
        raise ValueError(f"rot must have shape {pa.shape[:-1] + (3, 3)}, got {ra.shape}")
    if not np.all(np.isfinite(ra)):
        raise ValueError("rot must be finite")
    phi = np.arctan2(ra[..., 1, 0], ra[..., 0, 0])
    theta = np.arctan2(ra[..., 2, 1], ra[..., 2, 2])
    chord = np.linalg.norm(pa, axis=-1)
    s = chord / _half_chord_factor(theta / 2.0)
    return np.stack([theta / s, wrap_angle(phi), s], axis=-1)


def inverse_kinematics_position(p: ArrayLike, phi_hint: ArrayLike) -> F64:
    """Configuration q from a module's tip position alone [m].

    A position fixes q only up to (k, phi) ~ (-k, phi + pi), and not phi at all when straight.
    Of the two branches this returns the one whose phi is nearest phi_hint [rad]; at k = 0 it
    returns phi = phi_hint. Valid for |k s| < 2 pi.
    """
    pa = _as_q(p, "p")
    hint = np.broadcast_to(np.asarray(phi_hint, dtype=np.float64), pa.shape[:-1])
    radial = np.hypot(pa[..., 0], pa[..., 1])
    theta = 2.0 * np.arctan2(radial, pa[..., 2])  # |k s| in [0, 2 pi)
    chord = np.linalg.norm(pa, axis=-1)
    s = chord / _half_chord_factor(theta / 2.0)
    kabs = theta / s
    phi0 = np.where(radial > 0.0, np.arctan2(pa[..., 0], -pa[..., 1]), hint)
    flip = np.abs(wrap_angle(phi0 - hint)) > np.pi / 2.0
    k = np.where(flip, -kabs, kabs)
    phi = wrap_angle(np.where(flip, phi0 + np.pi, phi0))
    return np.stack([k, phi, s], axis=-1)


def dls_pinv(jac: ArrayLike, damping: float) -> F64:
    """Damped least-squares pseudo-inverse J^T (J J^T + damping^2 I)^-1, shape (..., n, m).

    Bounded by 1 / (2 damping) in norm, also where J is rank deficient.
    """
    if not damping > 0.0:
        raise ValueError(f"damping must be > 0, got {damping}")
    ja = np.asarray(jac, dtype=np.float64)
    m = ja.shape[-2]
    jt = np.swapaxes(ja, -1, -2)
    return jt @ np.linalg.inv(ja @ jt + damping * damping * np.eye(m))


def chain_frames(p: F64, rot: F64) -> tuple[F64, F64]:
    """World frames from the modules' local tip poses p (N, 3) [m], R (N, 3, 3), base at origin.

    Returns (origins (N+1, 3) [m], rotations (N+1, 3, 3)): entry i is frame {S_i} in {S_0}.
    """
    n = p.shape[0]
    origins = np.zeros((n + 1, 3))
    rots = np.empty((n + 1, 3, 3))
    rots[0] = np.eye(3)
    for i in range(n):
        origins[i + 1] = origins[i] + rots[i] @ p[i]
        rots[i + 1] = rots[i] @ rot[i]
    return origins, rots


def chain(q: ArrayLike) -> tuple[F64, F64]:
    """World frames of an arm of modules q (N, 3) with the base at the world origin.

    Returns (origins (N+1, 3) [m], rotations (N+1, 3, 3)): entry i is frame {S_i} in {S_0}.
    """
    qa = _as_q(q)
    if qa.ndim != 2:
        raise ValueError(f"q must have shape (N, 3), got {qa.shape}")
    p, r, _ = kinematics(qa)
    return chain_frames(p, r)


def tip_position(q: ArrayLike) -> F64:
    """World tip position [m] of the arm q (N, 3)."""
    return chain(q)[0][-1]
