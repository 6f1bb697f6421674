"""The leader's model of the whole arm in its strategy's shape family, in fixed point.

The leader knows only its own q = [k, phi, s] and N. Consensus makes every module equal to it,
Bipartite Consensus alternates it with its mirror [-k, -phi, s] (sigma_i = +-1 by the distance
from the leader). The leader maps the world tip error through the Jacobian of THAT arm,
d tip / d q (3x3, world frame {S_0}, base at the origin), instead of its own module's J_p:
the correction then accounts for all N modules following it (docs/control_laws.md).

Backward recursion over the modules from the tip (t: tip position in frame {S_i-1}, D: its
Jacobian), starting from t = 0, D = 0, for each module i (member m = + or -):

    D <- (J_p,m + [s R (x cross t), z cross (R t), k_m R (x cross t)]) S_m + R_m D
    t <- p_m + R_m t

with S_+ = diag(1, 1, 1), S_- = diag(-1, -1, 1) (d q_m / d q of the mirrored member).
Cost O(N) 3x3 products. Formats: q, t, D, p, J_p Q24; R Q30. Scratch is preallocated by the
caller (FamilyScratch).
"""

from __future__ import annotations

from firmware.cc_kinematics import cc_jacobian_q24, cc_rotation_q30, cc_tip_q24
from firmware.fixmath import sat32
from firmware.linalg3 import mat3_mul_q30_q24, mat3_vec_q30_q24

_R24 = 8388608


class FamilyScratch:
    """Preallocated work space of family_jacobian_q24 (the C port's static arrays)."""

    __slots__ = ("p2", "r2", "j2", "t", "rt", "rxt", "d", "d_next", "tmp3")

    def __init__(self) -> None:
        self.p2 = [[0, 0, 0], [0, 0, 0]]  # p of the members + and -
        self.r2 = [[0] * 9, [0] * 9]
        self.j2 = [[0] * 9, [0] * 9]
        self.t = [0, 0, 0]
        self.rt = [0, 0, 0]
        self.rxt = [0, 0, 0]
        self.d = [0] * 9
        self.d_next = [0] * 9
        self.tmp3 = [0, 0, 0]


def family_jacobian_q24(
    k: int, phi: int, s: int, modules: int, alternating: int, sc: FamilyScratch,
    out9: list[int], tip3: list[int],
) -> None:
    """World tip Jacobian of the family arm -> out9 (row-major, Q24) and its tip -> tip3 (Q24).

    alternating = 1 for Bipartite Consensus (mirrored members at odd distance), 0 otherwise.
    """
    cc_tip_q24(k, phi, s, sc.p2[0])
    cc_rotation_q30(k, phi, s, sc.r2[0])
    cc_jacobian_q24(k, phi, s, sc.j2[0])
    cc_tip_q24(-k, -phi, s, sc.p2[1])
    cc_rotation_q30(-k, -phi, s, sc.r2[1])
    cc_jacobian_q24(-k, -phi, s, sc.j2[1])
    t = sc.t
    d = sc.d
    i = 0
    while i < 9:
        d[i] = 0
        i += 1
    t[0] = 0
    t[1] = 0
    t[2] = 0
    dist = 0
    while dist < modules:
        member = 1 if (alternating and (dist & 1)) else 0
        r = sc.r2[member]
        jp = sc.j2[member]
        p = sc.p2[member]
        km = -k if member else k
        mat3_vec_q30_q24(r, t, sc.rt)  # R t
        sc.tmp3[0] = 0
        sc.tmp3[1] = -t[2]
        sc.tmp3[2] = t[1]
        mat3_vec_q30_q24(r, sc.tmp3, sc.rxt)  # R (x cross t)
        mat3_mul_q30_q24(r, d, sc.d_next)  # R D
        row = 0
        while row < 3:
            rxt = sc.rxt[row]
            col0 = jp[3 * row] + ((s * rxt + _R24) >> 24)
            if row == 0:
                col1 = jp[1] - sc.rt[1]
            elif row == 1:
                col1 = jp[4] + sc.rt[0]
            else:
                col1 = jp[7]
            col2 = jp[3 * row + 2] + ((km * rxt + _R24) >> 24)
            if member:
                col0 = -col0
                col1 = -col1
            d[3 * row] = sat32(col0 + sc.d_next[3 * row])
            d[3 * row + 1] = sat32(col1 + sc.d_next[3 * row + 1])
            d[3 * row + 2] = sat32(col2 + sc.d_next[3 * row + 2])
            row += 1
        t[0] = sat32(p[0] + sc.rt[0])
        t[1] = sat32(p[1] + sc.rt[1])
        t[2] = sat32(p[2] + sc.rt[2])
        dist += 1
    i = 0
    while i < 9:
        out9[i] = d[i]
        i += 1
    tip3[0] = t[0]
    tip3[1] = t[1]
    tip3[2] = t[2]
