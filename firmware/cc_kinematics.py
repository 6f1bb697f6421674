"""Constant-curvature kinematics of ONE module in fixed point (eq. (1), DESIGN.md convention).

Configuration q = [k, phi, s]: signed curvature k [1/m], bending-plane angle phi [rad], arc
length s [m], all Q24. With theta = k s (Q24 rad), c = cos(phi), sn = sin(phi):

    R(q) = Rz(phi) Rx(theta)
    p(q) = s * [sn f1(theta), -c f1(theta), f2(theta)]
    f1(t) = (1 - cos t) / t,   f2(t) = sin t / t

Nothing divides by k: p uses s * f(theta), and f1, f2 and their derivatives f1', f2' use a
Taylor series for |theta| < 0.5 rad (truncation < 3e-11) and a division by theta (>= 0.5 rad)
otherwise. Position Jacobian J_p = dp/dq (columns dk, dphi, ds):

    dp/dk   = s^2 [sn f1', -c f1', f2']
    dp/dphi = s   [c f1,    sn f1,  0 ]
    dp/ds   =     [sn sin(theta), -c sin(theta), cos(theta)]

so J_p = Rz(phi) B with B = [[0, s f1, 0], [-s^2 f1', 0, -sin], [s^2 f2', 0, cos]]: phi is decoupled
from (k, s). The damped least-squares solution (J^T J + Lambda)^-1 J^T v with a diagonal
damping Lambda (lambda^2 I is the classic J^T (J J^T + lambda^2 I)^-1) is invariant under the
rotation Rz(phi), so it splits into a scalar DLS for phi (b = s f1 is 0 at the straight
configuration, where phi_dot is then exactly 0: bounded) and a 2x2 DLS for (k, s) whose
determinant -s^2 (1 - cos theta) / theta^2 never vanishes for |theta| < 2 pi. This is the same
operator as the 3x3 DLS, computed without an ill-conditioned 3x3 solve.

Formats: inputs/outputs Q24 unless named _q30 (Q30). Outputs go into caller-preallocated lists.
"""

from __future__ import annotations

from firmware.fixmath import (
    PI_Q24,
    Q30_ONE,
    atan2_q24,
    div_q,
    div_wide_q,
    isqrt_u64,
    q24_cos_q30,
    q24_sin_q30,
    sat32,
    wrap_angle_q24,
)

SERIES_LIMIT_Q24: int = 8388608  # |theta| < 0.5 rad uses the Taylor series
STRAIGHT_SIN_Q30: int = 107374  # |sin theta| < 1e-4: bending plane taken from the hint
_R = 536870912  # rounding constant for >> 30

# Series coefficients in Q30 (see the module docstring).
_F1 = (536870912, -44739243, 1491308, -26631, 296)  # f1 / t
_F2 = (1073741824, -178956971, 8947849, -213044, 2959)  # f2
_F1P = (536870912, -134217728, 7456540, -186414, 2663)  # f1'
_F2P = (-357913941, 35791394, -1278264, 23672, -269)  # f2' / t

IK_OK: int = 0
IK_STRAIGHT: int = 1  # phi taken from the hint (bending plane undefined)


def _poly4_q30(c: tuple[int, int, int, int, int], u: int) -> int:
    """c0 + c1 u + c2 u^2 + c3 u^3 + c4 u^4 in Q30 (Horner), u in Q30."""
    t = c[4]
    t = c[3] + ((u * t + _R) >> 30)
    t = c[2] + ((u * t + _R) >> 30)
    t = c[1] + ((u * t + _R) >> 30)
    return c[0] + ((u * t + _R) >> 30)


def cc_f1_q30(theta: int, sin_q30: int, cos_q30: int) -> int:
    """f1(theta) = (1 - cos theta) / theta in Q30; theta Q24, its sin/cos Q30."""
    if -SERIES_LIMIT_Q24 < theta < SERIES_LIMIT_Q24:
        t = theta << 6
        return (t * _poly4_q30(_F1, (t * t + _R) >> 30) + _R) >> 30
    return div_q(Q30_ONE - cos_q30, theta, 24)


def cc_f2_q30(theta: int, sin_q30: int, cos_q30: int) -> int:
    """f2(theta) = sin theta / theta in Q30."""
    if -SERIES_LIMIT_Q24 < theta < SERIES_LIMIT_Q24:
        t = theta << 6
        return _poly4_q30(_F2, (t * t + _R) >> 30)
    return div_q(sin_q30, theta, 24)


def cc_f1p_q30(theta: int, sin_q30: int, f1_q30: int) -> int:
    """f1'(theta) = (sin theta - f1) / theta in Q30."""
    if -SERIES_LIMIT_Q24 < theta < SERIES_LIMIT_Q24:
        t = theta << 6
        return _poly4_q30(_F1P, (t * t + _R) >> 30)
    return div_q(sin_q30 - f1_q30, theta, 24)


def cc_f2p_q30(theta: int, cos_q30: int, f2_q30: int) -> int:
    """f2'(theta) = (cos theta - f2) / theta in Q30."""
    if -SERIES_LIMIT_Q24 < theta < SERIES_LIMIT_Q24:
        t = theta << 6
        return (t * _poly4_q30(_F2P, (t * t + _R) >> 30) + _R) >> 30
    return div_q(cos_q30 - f2_q30, theta, 24)


def cc_theta_q24(k: int, s: int) -> int:
    """Bending angle theta = k s [rad] in Q24 (k Q24 1/m, s Q24 m), saturated."""
    return sat32((k * s + 8388608) >> 24)


def cc_tip_q24(k: int, phi: int, s: int, out3: list[int]) -> None:
    """Tip position p(q) of the module in its base frame -> out3[0:3], Q24 metres."""
    theta = cc_theta_q24(k, s)
    st = q24_sin_q30(theta)
    ct = q24_cos_q30(theta)
    sn = q24_sin_q30(phi)
    c = q24_cos_q30(phi)
    radial = (s * cc_f1_q30(theta, st, ct) + _R) >> 30  # Q24: s f1
    out3[0] = sat32((sn * radial + _R) >> 30)
    out3[1] = sat32(-((c * radial + _R) >> 30))
    out3[2] = sat32((s * cc_f2_q30(theta, st, ct) + _R) >> 30)


def cc_rotation_q30(k: int, phi: int, s: int, out9: list[int]) -> None:
    """Orientation R(q) = Rz(phi) Rx(k s) -> out9 row-major, Q30."""
    theta = cc_theta_q24(k, s)
    st = q24_sin_q30(theta)
    ct = q24_cos_q30(theta)
    sn = q24_sin_q30(phi)
    c = q24_cos_q30(phi)
    out9[0] = c
    out9[1] = -((sn * ct + _R) >> 30)
    out9[2] = (sn * st + _R) >> 30
    out9[3] = sn
    out9[4] = (c * ct + _R) >> 30
    out9[5] = -((c * st + _R) >> 30)
    out9[6] = 0
    out9[7] = st
    out9[8] = ct


def cc_jacobian_q24(k: int, phi: int, s: int, out9: list[int]) -> None:
    """Position Jacobian J_p = dp/d[k, phi, s] -> out9 row-major, Q24 (units m^2, m, 1)."""
    theta = cc_theta_q24(k, s)
    st = q24_sin_q30(theta)
    ct = q24_cos_q30(theta)
    sn = q24_sin_q30(phi)
    c = q24_cos_q30(phi)
    f1 = cc_f1_q30(theta, st, ct)
    f2 = cc_f2_q30(theta, st, ct)
    f1p = cc_f1p_q30(theta, st, f1)
    f2p = cc_f2p_q30(theta, ct, f2)
    s2 = (s * s + 8388608) >> 24  # Q24
    ds2_f1p = (s2 * f1p + _R) >> 30  # Q24
    radial = (s * f1 + _R) >> 30  # Q24: s f1
    out9[0] = sat32((sn * ds2_f1p + _R) >> 30)
    out9[1] = sat32((c * radial + _R) >> 30)
    out9[2] = sat32((sn * st + 34359738368) >> 36)
    out9[3] = sat32(-((c * ds2_f1p + _R) >> 30))
    out9[4] = sat32((sn * radial + _R) >> 30)
    out9[5] = sat32(-((c * st + 34359738368) >> 36))
    out9[6] = sat32((s2 * f2p + _R) >> 30)
    out9[7] = 0
    out9[8] = sat32((ct + 32) >> 6)


def cc_dls_solve_q24(k: int, phi: int, s: int, damp3_q30: list[int], v3: list[int],
                     out3: list[int], free3: list[int]) -> None:
    """Damped least squares q_dot = (J_p^T J_p + Lambda)^-1 J_p^T v -> out3 (Q24).

    free3: 1 per coordinate (k, phi, s) that may move, 0 to freeze it (its Jacobian column
    is taken as zero and its rate is 0: the active set of the laws at a box limit).

    v3: a tip velocity in the module's base frame [m/s] Q24. damp3_q30: the diagonal damping
    Lambda = diag(d_k [m^4], d_phi [m^2], d_s [1]) in Q30. With Lambda = lambda^2 I this is the
    classic J^T (J J^T + lambda^2 I)^-1; a column-scaled (dimensionless) DLS with columns
    scaled by D is Lambda = lambda^2 D^-2. s must be > 0 (the node keeps s >= s_min).
    Bounded everywhere: at the straight configuration phi_dot = 0 and (k_dot, s_dot) solve a
    well-conditioned 2x2.
    """
    theta = cc_theta_q24(k, s)
    st = q24_sin_q30(theta)
    ct = q24_cos_q30(theta)
    sn = q24_sin_q30(phi)
    c = q24_cos_q30(phi)
    f1 = cc_f1_q30(theta, st, ct)
    f2 = cc_f2_q30(theta, st, ct)
    f1p = cc_f1p_q30(theta, st, f1) * free3[0]
    f2p = cc_f2p_q30(theta, ct, f2) * free3[0]
    st_col = st * free3[2]
    ct_col = ct * free3[2]
    # v' = Rz(-phi) v (Q24)
    vx = (c * v3[0] + sn * v3[1] + _R) >> 30
    vy = (c * v3[1] - sn * v3[0] + _R) >> 30
    vz = v3[2]
    # phi: scalar DLS phi_dot = b v'x / (b^2 + d_phi), b = s f1 in Q30 (it is ~1e-6 m near
    # the straight start); Q54 numerator over Q60 denominator -> Q24.
    b = ((s * f1 + 8388608) >> 24) * free3[1]
    out3[1] = div_wide_q(b * vx, b * b + (damp3_q30[1] << 30), 30)
    # (k, s): 2x2 DLS on the column-scaled block C~ = [[-f1', -st], [f2', ct]] (Q30),
    # unknowns (s^2 k_dot, s_dot), damping diag(d_k / s^4, d_s).
    s2 = (s * s + 8388608) >> 24
    s4 = (s2 * s2 + 8388608) >> 24
    m11 = ((f1p * f1p + f2p * f2p + _R) >> 30) + div_q(damp3_q30[0], s4, 24)
    m12 = (f1p * st_col + f2p * ct_col + _R) >> 30
    m22 = ((st_col * st_col + ct_col * ct_col + _R) >> 30) + damp3_q30[2]
    r1 = (f2p * vz - f1p * vy + _R) >> 30  # Q24
    r2 = (ct_col * vz - st_col * vy + _R) >> 30  # Q24
    det = (m11 * m22 - m12 * m12 + _R) >> 30  # Q30, > 0.04 for |theta| <= pi
    x1 = div_q((m22 * r1 - m12 * r2 + _R) >> 30, det, 30)  # s^2 k_dot, Q24
    out3[2] = div_q((m11 * r2 - m12 * r1 + _R) >> 30, det, 30)
    out3[0] = div_q(x1, s2, 24)


def cc_ik_q24(p3: list[int], r9: list[int], phi_hint: int, out3: list[int]) -> int:
    """Inverse kinematics: relative tip pose (p Q24 m, R row-major Q30) -> q = out3 (Q24).

    theta and the bending plane come from R's third column (sin theta (sn, -c), cos theta),
    s from the chord |p| = s f2(theta / 2). Of the two equivalent representations (k, phi) and
    (-k, phi + pi) the one with phi nearest phi_hint is returned (continuity), phi wrapped to
    (-pi, pi]. Near the straight configuration (|sin theta| < 1e-4) the bending plane is
    undefined: phi = phi_hint and theta is the signed projection onto that plane; returns
    IK_STRAIGHT then, IK_OK otherwise. Valid for |theta| < pi.
    """
    a = r9[2]  # sin(theta) sin(phi)
    b = -r9[5]  # sin(theta) cos(phi)
    cz = r9[8]  # cos(theta)
    sin_abs = isqrt_u64(a * a + b * b)  # Q30
    status = IK_OK
    if sin_abs < STRAIGHT_SIN_Q30:
        phi = wrap_angle_q24(phi_hint)
        proj = (a * q24_sin_q30(phi) + b * q24_cos_q30(phi) + _R) >> 30  # sin(theta) cos(dphi)
        theta = atan2_q24(proj, cz)
        status = IK_STRAIGHT
    else:
        theta = atan2_q24(sin_abs, cz)
        phi = atan2_q24(a, b)
        delta = wrap_angle_q24(phi - phi_hint)
        if delta > (PI_Q24 >> 1) or delta < -(PI_Q24 >> 1):
            phi = wrap_angle_q24(phi + PI_Q24)
            theta = -theta
    half = theta >> 1
    g = cc_f2_q30(half, q24_sin_q30(half), q24_cos_q30(half))  # chord / arc, >= 2/pi
    chord = isqrt_u64(p3[0] * p3[0] + p3[1] * p3[1] + p3[2] * p3[2])  # Q24
    s = div_q(chord, g, 30)
    out3[0] = div_q(theta, s, 24)
    out3[1] = phi
    out3[2] = s
    return status


STRAIGHT_RADIAL_Q24: int = 16  # |p_xy| below ~1 um: the bending plane is taken from the hint


def cc_ik_position_q24(p3: list[int], phi_hint: int, out3: list[int]) -> int:
    """Inverse kinematics from the tip position alone (Q24 m) -> q = out3 (Q24).

    theta = 2 atan2(|p_xy|, p_z) (|k s| < 2 pi), the bending plane from the direction of
    p_xy = s f1 (sin phi, -cos phi), s from the chord. Of (k, phi) and (-k, phi + pi) the branch
    with phi nearest phi_hint is returned; when straight (|p_xy| < 1 um) phi = phi_hint and
    IK_STRAIGHT is returned, else IK_OK.
    """
    radial = isqrt_u64(p3[0] * p3[0] + p3[1] * p3[1])
    theta = atan2_q24(radial, p3[2]) << 1
    status = IK_OK
    if radial < STRAIGHT_RADIAL_Q24:
        phi = wrap_angle_q24(phi_hint)
        status = IK_STRAIGHT
    else:
        phi = atan2_q24(p3[0], -p3[1])
        delta = wrap_angle_q24(phi - phi_hint)
        if delta > (PI_Q24 >> 1) or delta < -(PI_Q24 >> 1):
            phi = wrap_angle_q24(phi + PI_Q24)
            theta = -theta
    half = theta >> 1
    g = cc_f2_q30(half, q24_sin_q30(half), q24_cos_q30(half))
    chord = isqrt_u64(p3[0] * p3[0] + p3[1] * p3[1] + p3[2] * p3[2])
    s = div_q(chord, g, 30)
    out3[0] = div_q(theta, s, 24)
    out3[1] = phi
    out3[2] = s
    return status
