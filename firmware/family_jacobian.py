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

from firmware.cc_kinematics import (
    cc_dls_solve_q24,
    cc_ik_position_q24,
    cc_jacobian_q24,
    cc_rotation_q30,
    cc_tip_q24,
)
from firmware.fixmath import sat32
from firmware.linalg3 import mat3_mul_q30_qn, mat3_vec_q30_q24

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


# The recursion's shared steps (_family_members, _family_module_rows, _family_result) are
# private to the family models: this module's and firmware/flange_family.py's; the C twin
# (firmware/c/family_jacobian.c) writes them inline.

#: the phi column's extra term w of _family_module_rows for DESIGN.md's chain (none)
_NO_TERM = (0, 0, 0)


def _family_members(k: int, phi: int, s: int, sc: FamilyScratch) -> None:
    """The two members' tips, rotations and Jacobians (q and its mirror [-k, -phi, s]) into
    sc.p2, sc.r2, sc.j2 (Q24, Q30, Q24), and the recursion's start t = 0, D = 0."""
    cc_tip_q24(k, phi, s, sc.p2[0])
    cc_rotation_q30(k, phi, s, sc.r2[0])
    cc_jacobian_q24(k, phi, s, sc.j2[0])
    cc_tip_q24(-k, -phi, s, sc.p2[1])
    cc_rotation_q30(-k, -phi, s, sc.r2[1])
    cc_jacobian_q24(-k, -phi, s, sc.j2[1])
    d = sc.d
    i = 0
    while i < 9:
        d[i] = 0
        i += 1
    sc.t[0] = 0
    sc.t[1] = 0
    sc.t[2] = 0


def _family_module_rows(sc: FamilyScratch, member: int, s: int, km: int,
                       w: list[int] | tuple[int, int, int]) -> None:
    """One module of the backward recursion, after its products (sc.rt = R t, sc.rxt =
    R (x cross t), sc.d_next = R D): D <- (J_p,m + [s R (x cross t), z cross (R t) - w,
    k_m R (x cross t)]) S_m + R D, then t <- p_m + R t (Q24). w is what the phi column takes
    off beyond z cross (R t): nothing on DESIGN.md's chain (_NO_TERM), R (z cross t') at the
    flanges (firmware/flange_family.py; w may be sc.t, read before t is replaced)."""
    jp = sc.j2[member]
    p = sc.p2[member]
    d = sc.d
    t = sc.t
    row = 0
    while row < 3:
        rxt = sc.rxt[row]
        col0 = jp[3 * row] + ((s * rxt + _R24) >> 24)
        if row == 0:
            col1 = jp[1] - sc.rt[1] - w[0]
        elif row == 1:
            col1 = jp[4] + sc.rt[0] - w[1]
        else:
            col1 = jp[7] - w[2]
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


def _family_result(sc: FamilyScratch, out9: list[int], tip3: list[int]) -> None:
    """The recursion's D -> out9 and t -> tip3 (Q24)."""
    i = 0
    while i < 9:
        out9[i] = sc.d[i]
        i += 1
    tip3[0] = sc.t[0]
    tip3[1] = sc.t[1]
    tip3[2] = sc.t[2]


def family_jacobian_q24(
    k: int, phi: int, s: int, modules: int, alternating: int, sc: FamilyScratch,
    out9: list[int], tip3: list[int],
) -> None:
    """World tip Jacobian of the family arm -> out9 (row-major, Q24) and its tip -> tip3 (Q24).

    alternating = 1 for Bipartite Consensus (mirrored members at odd distance), 0 otherwise.
    """
    _family_members(k, phi, s, sc)
    t = sc.t
    dist = 0
    while dist < modules:
        member = 1 if (alternating and (dist & 1)) else 0
        r = sc.r2[member]
        mat3_vec_q30_q24(r, t, sc.rt)  # R t
        sc.tmp3[0] = 0
        sc.tmp3[1] = -t[2]
        sc.tmp3[2] = t[1]
        mat3_vec_q30_q24(r, sc.tmp3, sc.rxt)  # R (x cross t)
        mat3_mul_q30_qn(r, sc.d, sc.d_next)  # R D
        _family_module_rows(sc, member, s, -k if member else k, _NO_TERM)
        dist += 1
    _family_result(sc, out9, tip3)


class FormationScratch:
    """Preallocated work space of formation_family_jacobian_q24 for up to `modules` modules."""

    __slots__ = ("p_n", "j_n", "p_f", "q_f", "r_f", "t", "rt", "rxt", "d", "d_next", "unit",
                 "x", "tmp3", "free", "q_h")

    def __init__(self, modules: int) -> None:
        self.p_n = [0, 0, 0]
        self.j_n = [0] * 9
        self.p_f = [0, 0, 0]
        self.q_f = [0, 0, 0]
        self.r_f = [0] * 9
        self.t = [0, 0, 0]
        self.rt = [0, 0, 0]
        self.rxt = [0, 0, 0]
        self.d = [0] * 9
        self.d_next = [0] * 9
        self.unit = [0, 0, 0]
        self.x = [0, 0, 0]
        self.tmp3 = [0, 0, 0]
        self.free = [1, 1, 1]
        self.q_h = [0, 0, 0]


def branch_hint_q24(p_ref: list[int], j: int, in3: list[int], out3: list[int]) -> int:
    """Branch hint phi_h (Q24 rad) of module j + 1: phi of IK_pos(p_ref_j) nearest phi = 0.

    p_ref: 3 N Q24 reference local tips; in3, out3: caller's scratch (3 each). Module j + 1
    and the leader's family model both take that module's formation configuration on the
    branch nearest this hint (|phi_h| <= pi/2), so they always agree on its frames.
    """
    in3[0] = p_ref[3 * j]
    in3[1] = p_ref[3 * j + 1]
    in3[2] = p_ref[3 * j + 2]
    cc_ik_position_q24(in3, 0, out3)
    return out3[1]


def formation_family_jacobian_q24(
    k: int, phi: int, s: int, modules: int, p_ref: list[int],
    damp3_q30: list[int], sc: FormationScratch, out9: list[int], tip3: list[int],
) -> None:
    """World tip Jacobian d tip / d q_N of the FORMATION family -> out9 (Q24), tip -> tip3.

    The family is every shape with p_j = p_N - (p_ref_N - p_ref_j) for all modules j (the
    formation holds, the common offset moves with the leader's own tip p_N). The leader
    rebuilds module j (j = N-1 .. 1) by position IK on the branch nearest the module's hint
    (``branch_hint_q24`` of its reference, the rule the module itself follows) and runs the
    backward recursion in the offset c = p_N:

        D <- I + M_j J_p,j^+ + R_j D,   t <- p_j + R_j t     (from D = I, t = p_N)

    with M_j = [s_j R_j (x cross t), z cross (R_j t), k_j R_j (x cross t)] and J_p,j^+ the
    module's damped pseudo-inverse (damp3_q30, the same as the agent's own DLS); finally
    J = D J_p,N(q_N). p_ref: 3 N Q24 reference local tips.
    """
    cc_tip_q24(k, phi, s, sc.p_n)
    cc_jacobian_q24(k, phi, s, sc.j_n)
    leader = 3 * (modules - 1)
    t = sc.t
    d = sc.d
    t[0] = sc.p_n[0]
    t[1] = sc.p_n[1]
    t[2] = sc.p_n[2]
    i = 0
    while i < 9:
        d[i] = (1 << 24) if (i & 3) == 0 else 0
        i += 1
    j = modules - 2
    while j >= 0:
        c = 0
        while c < 3:
            sc.p_f[c] = sat32(sc.p_n[c] - p_ref[leader + c] + p_ref[3 * j + c])
            c += 1
        hint = branch_hint_q24(p_ref, j, sc.tmp3, sc.q_h)
        cc_ik_position_q24(sc.p_f, hint, sc.q_f)
        kj = sc.q_f[0]
        sj = sc.q_f[2]
        cc_tip_q24(kj, sc.q_f[1], sj, sc.p_f)
        cc_rotation_q30(kj, sc.q_f[1], sj, sc.r_f)
        mat3_vec_q30_q24(sc.r_f, t, sc.rt)
        sc.tmp3[0] = 0
        sc.tmp3[1] = -t[2]
        sc.tmp3[2] = t[1]
        mat3_vec_q30_q24(sc.r_f, sc.tmp3, sc.rxt)
        mat3_mul_q30_qn(sc.r_f, d, sc.d_next)  # R_j D
        # column e of M_j J^+ is M_j x with x = J^+ e (half unit vectors keep x in range)
        e = 0
        while e < 3:
            sc.unit[0] = 0
            sc.unit[1] = 0
            sc.unit[2] = 0
            sc.unit[e] = 1 << 23
            cc_dls_solve_q24(kj, sc.q_f[1], sj, damp3_q30, sc.unit, sc.x, sc.free)
            xk = sc.x[0]
            xphi = sc.x[1]
            xs = sc.x[2]
            row = 0
            while row < 3:
                rxt = sc.rxt[row]
                if row == 0:
                    zrt = -sc.rt[1]
                elif row == 1:
                    zrt = sc.rt[0]
                else:
                    zrt = 0
                mx = (((sj * rxt + _R24) >> 24) * xk + zrt * xphi
                      + ((kj * rxt + _R24) >> 24) * xs + 4194304) >> 23  # x 2: half unit
                ident = (1 << 24) if row == e else 0
                d[3 * row + e] = sat32(ident + mx + sc.d_next[3 * row + e])
                row += 1
            e += 1
        t[0] = sat32(sc.p_f[0] + sc.rt[0])
        t[1] = sat32(sc.p_f[1] + sc.rt[1])
        t[2] = sat32(sc.p_f[2] + sc.rt[2])
        j -= 1
    # J = D J_p,N (Q24 x Q24)
    row = 0
    while row < 3:
        a0 = d[3 * row]
        a1 = d[3 * row + 1]
        a2 = d[3 * row + 2]
        c = 0
        while c < 3:
            out9[3 * row + c] = sat32(
                (a0 * sc.j_n[c] + a1 * sc.j_n[3 + c] + a2 * sc.j_n[6 + c] + _R24) >> 24
            )
            c += 1
        row += 1
    tip3[0] = t[0]
    tip3[1] = t[1]
    tip3[2] = t[2]
