"""3x3 fixed-point linear algebra for the kinematic laws (the arm_mat_* of this project).

Matrices are row-major lists of 9 ints, vectors lists of 3 ints; outputs go into
caller-preallocated lists. Formats are in the names: a Q30 rotation times a Q24 vector gives a
Q24 vector, and so on. Intermediates are int64 in the C port.
"""

from __future__ import annotations

from firmware.fixmath import div_wide_q, q30_sqrt, sat32

_R30 = 536870912
_R24 = 8388608
_R18 = 131072


def mat3_vec_q30_q24(m9: list[int], v3: list[int], out3: list[int]) -> None:
    """out = M v: M Q30 (rotation), v Q24 -> Q24. out3 may not alias v3."""
    out3[0] = sat32((m9[0] * v3[0] + m9[1] * v3[1] + m9[2] * v3[2] + _R30) >> 30)
    out3[1] = sat32((m9[3] * v3[0] + m9[4] * v3[1] + m9[5] * v3[2] + _R30) >> 30)
    out3[2] = sat32((m9[6] * v3[0] + m9[7] * v3[1] + m9[8] * v3[2] + _R30) >> 30)


def mat3t_vec_q30_q24(m9: list[int], v3: list[int], out3: list[int]) -> None:
    """out = M^T v: M Q30 (rotation), v Q24 -> Q24. out3 may not alias v3."""
    out3[0] = sat32((m9[0] * v3[0] + m9[3] * v3[1] + m9[6] * v3[2] + _R30) >> 30)
    out3[1] = sat32((m9[1] * v3[0] + m9[4] * v3[1] + m9[7] * v3[2] + _R30) >> 30)
    out3[2] = sat32((m9[2] * v3[0] + m9[5] * v3[1] + m9[8] * v3[2] + _R30) >> 30)


def mat3_mul_q30_qn(a9: list[int], b9: list[int], out9: list[int]) -> None:
    """out = A B: A Q30 (a rotation), B in any Qn -> Qn (Q24 Jacobians, Q30 rotations).
    out9 may not alias a9 or b9."""
    r = 0
    while r < 3:
        a0 = a9[3 * r]
        a1 = a9[3 * r + 1]
        a2 = a9[3 * r + 2]
        out9[3 * r] = sat32((a0 * b9[0] + a1 * b9[3] + a2 * b9[6] + _R30) >> 30)
        out9[3 * r + 1] = sat32((a0 * b9[1] + a1 * b9[4] + a2 * b9[7] + _R30) >> 30)
        out9[3 * r + 2] = sat32((a0 * b9[2] + a1 * b9[5] + a2 * b9[8] + _R30) >> 30)
        r += 1


def dls3_solve_q24(jn9: list[int], lam_sq_q30: int, w3: list[int], out3: list[int]) -> None:
    """y = (Jn^T Jn + lambda^2 I)^-1 Jn^T w -> out3 (Q24), for a general 3x3 Jn (Q24).

    Meant for a column-scaled (dimensionless, O(1) entries) Jacobian. A = Jn^T Jn + lambda^2 I
    is formed in Q30 with int64 entries, normalised by a power of two so every entry fits int32
    (block floating point), factorised as L D L^T (SPD: no pivoting, every pivot d_j >=
    lambda^2), and solved by forward and back substitution. L's entries are Q24 (|l| <=
    sqrt(max a_ii / lambda^2)); z and y are int64 intermediates; out3 saturates at +-128.
    """
    j0 = jn9[0]
    j1 = jn9[1]
    j2 = jn9[2]
    j3 = jn9[3]
    j4 = jn9[4]
    j5 = jn9[5]
    j6 = jn9[6]
    j7 = jn9[7]
    j8 = jn9[8]
    # A in Q30 (Q48 products >> 18), r = Jn^T w in Q24
    a00 = ((j0 * j0 + j3 * j3 + j6 * j6 + _R18) >> 18) + lam_sq_q30
    a11 = ((j1 * j1 + j4 * j4 + j7 * j7 + _R18) >> 18) + lam_sq_q30
    a22 = ((j2 * j2 + j5 * j5 + j8 * j8 + _R18) >> 18) + lam_sq_q30
    a10 = (j0 * j1 + j3 * j4 + j6 * j7 + _R18) >> 18
    a20 = (j0 * j2 + j3 * j5 + j6 * j8 + _R18) >> 18
    a21 = (j1 * j2 + j4 * j5 + j7 * j8 + _R18) >> 18
    r0 = (j0 * w3[0] + j3 * w3[1] + j6 * w3[2] + _R24) >> 24
    r1 = (j1 * w3[0] + j4 * w3[1] + j7 * w3[2] + _R24) >> 24
    r2 = (j2 * w3[0] + j5 * w3[1] + j8 * w3[2] + _R24) >> 24
    # block floating point: A = 2**e A' with max |a'| < 2**30 (the diagonal dominates an SPD A)
    e = 0
    big = a00
    if a11 > big:
        big = a11
    if a22 > big:
        big = a22
    while big >= (1 << 30):
        big >>= 1
        e += 1
    if e > 0:
        half = 1 << (e - 1)
        a00 = (a00 + half) >> e
        a11 = (a11 + half) >> e
        a22 = (a22 + half) >> e
        a10 = (a10 + half) >> e
        a20 = (a20 + half) >> e
        a21 = (a21 + half) >> e
    # L D L^T: pivots Q30, multipliers Q24
    d0 = a00
    l10 = div_wide_q(a10, d0, 24)
    l20 = div_wide_q(a20, d0, 24)
    d1 = a11 - ((l10 * a10 + _R24) >> 24)
    b21 = a21 - ((l20 * a10 + _R24) >> 24)
    l21 = div_wide_q(b21, d1, 24)
    d2 = a22 - ((l20 * a20 + _R24) >> 24) - ((l21 * b21 + _R24) >> 24)
    # forward substitution (Q24), then D^-1 and back substitution; y = y' / 2**e
    z1 = r1 - ((l10 * r0 + _R24) >> 24)
    z2 = r2 - ((l20 * r0 + _R24) >> 24) - ((l21 * z1 + _R24) >> 24)
    y2 = div_wide_q(z2, d2 << e, 30)
    y1 = div_wide_q(z1, d1 << e, 30) - ((l21 * y2 + _R24) >> 24)
    y0 = div_wide_q(r0, d0 << e, 30) - ((l10 * y1 + _R24) >> 24) - ((l20 * y2 + _R24) >> 24)
    out3[0] = sat32(y0)
    out3[1] = sat32(y1)
    out3[2] = sat32(y2)


def quat_xyz_to_rot_q30(x: int, y: int, z: int, out9: list[int]) -> int:
    """Rotation matrix (row-major, Q30) of the unit quaternion (w, x, y, z), w >= 0 implied.

    x, y, z in Q30; w = sqrt(1 - x^2 - y^2 - z^2). Returns 0, or 1 if |(x, y, z)| > 1 by more
    than 2**-14 (not a unit quaternion: out9 is left untouched).
    """
    n2 = (x * x + y * y + z * z + _R30) >> 30  # Q30
    if n2 > (1 << 30) + (1 << 16):
        return 1
    rest = (1 << 30) - n2
    w = q30_sqrt(rest) if rest > 0 else 0
    xx = (x * x + _R30) >> 30
    yy = (y * y + _R30) >> 30
    zz = (z * z + _R30) >> 30
    xy = (x * y + _R30) >> 30
    xz = (x * z + _R30) >> 30
    yz = (y * z + _R30) >> 30
    wx = (w * x + _R30) >> 30
    wy = (w * y + _R30) >> 30
    wz = (w * z + _R30) >> 30
    one = 1 << 30
    out9[0] = sat32(one - 2 * (yy + zz))
    out9[1] = sat32(2 * (xy - wz))
    out9[2] = sat32(2 * (xz + wy))
    out9[3] = sat32(2 * (xy + wz))
    out9[4] = sat32(one - 2 * (xx + zz))
    out9[5] = sat32(2 * (yz - wx))
    out9[6] = sat32(2 * (xz - wy))
    out9[7] = sat32(2 * (yz + wx))
    out9[8] = sat32(one - 2 * (xx + yy))
    return 0
