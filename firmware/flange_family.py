"""The leader's family model for the physical arm, chained at the modules' flanges.

The pose sensors of the physical arm report each module's flange frame (its tip frame
R_f = R(q) Rz(-phi), untwisted: docs/closed_loop.md, "Frames"), and the modules are chained
there. The family is firmware/family_jacobian.py's (module i = [sigma_i k, sigma_i phi, s]
for the leader's q, sigma alternating for Bipartite Consensus), its float reference
host.reference.laws' ``family_jacobian_flange``:

- Consensus: every R_f is a rotation about the same axis (cos phi, sin phi, 0), so the arm is
  one planar arc of length N s: tip p(k, phi, N s), J = J_p(k, phi, N s) with its s column
  times N (closed form, O(1));
- Bipartite Consensus: family_jacobian.py's backward recursion with R_f (t: tip in the
  member's tip frame, D: its Jacobian, t' = Rz(-phi_m) t):

      D <- (J_p,m + [s R (x cross t'), z cross (R t') - R (z cross t'), k_m R (x cross t')]) S_m
           + R Rz(-phi_m) D,      t <- p_m + R t'

  (R_f t = R t', dR_f/dphi t = z cross (R_f t) - R_f (z cross t), and Rz commutes with
  z cross), O(N) 3 x 3 products in family_jacobian.FamilyScratch's space.

- Formation: module j's local tip is the followers' fixed point p(q) - (p_ref_N - p_ref_j);
  the tip their flange chain (gravity_load.plan_chain_tip: every flange frame from its local
  tip alone, so no branch hint enters), J by central differences in steps of 2^-10 (1/m,
  rad) and 2^-12 m (the quotient a shift), O(N) with seven chains.

agent.FlangeAgentConfig selects this model (the gravity law's); the C twin is
firmware/c/flange_family.c. Formats: q, t, D, p, J_p Q24; R Q30.
"""

from __future__ import annotations

from firmware.cc_kinematics import cc_jacobian_q24, cc_tip_q24
from firmware.family_jacobian import (
    FamilyScratch,
    _family_members,
    _family_module_rows,
    _family_result,
)
from firmware.fixmath import sat32
from firmware.gravity_load import GravityLoadState, plan_chain_tip
from firmware.linalg3 import mat3_mul_q30_qn, mat3_vec_q30_q24

#: the Formation model's central-difference half steps (Q24: 2^-10 1/m, rad; 2^-12 m) and the
#: shifts that divide by twice them into Q24
_FORMATION_STEPS = (1 << 14, 1 << 14, 1 << 12)
_FORMATION_SHIFTS = (9, 9, 11)

_R30 = 536870912


def _rz_minus(c: int, sn: int, v: list[int], k: int) -> None:
    """Column k of the row-major 3 x 3 v <- Rz(-phi) of it, in place (rows 0 and 1 change);
    c, sn = cos phi, sin phi (Q30)."""
    x = v[k]
    y = v[k + 3]
    v[k] = sat32((c * x + sn * y + _R30) >> 30)
    v[k + 3] = sat32((c * y - sn * x + _R30) >> 30)


def flange_family_jacobian_q24(
    k: int, phi: int, s: int, modules: int, alternating: int, sc: FamilyScratch,
    out9: list[int], tip3: list[int],
) -> None:
    """World tip Jacobian of the flange-chained family arm -> out9 (row-major, Q24) and its
    tip -> tip3 (Q24 m); alternating = 1 for Bipartite Consensus. N s < 128 m (Q24)."""
    if not alternating:
        arc = sat32(modules * s)
        cc_tip_q24(k, phi, arc, tip3)
        cc_jacobian_q24(k, phi, arc, out9)
        out9[2] = sat32(modules * out9[2])
        out9[5] = sat32(modules * out9[5])
        out9[8] = sat32(modules * out9[8])
        return
    _family_members(k, phi, s, sc)
    t = sc.t
    d = sc.d
    tmp = sc.tmp3
    dist = 0
    while dist < modules:
        member = dist & 1
        r = sc.r2[member]
        c = r[0]  # cos phi_m (R = Rz(phi) Rx(k s))
        sn = r[3]  # sin phi_m
        x = t[0]
        t[0] = sat32((c * x + sn * t[1] + _R30) >> 30)  # t <- t' = Rz(-phi_m) t
        t[1] = sat32((c * t[1] - sn * x + _R30) >> 30)
        mat3_vec_q30_q24(r, t, sc.rt)  # R t' = R_f t
        tmp[0] = 0
        tmp[1] = -t[2]
        tmp[2] = t[1]
        mat3_vec_q30_q24(r, tmp, sc.rxt)  # R (x cross t')
        tmp[0] = -t[1]
        tmp[1] = t[0]
        tmp[2] = 0
        mat3_vec_q30_q24(r, tmp, t)  # t <- R (z cross t') = R_f (z cross t)
        col = 0
        while col < 3:
            _rz_minus(c, sn, d, col)  # D <- Rz(-phi_m) D, column by column
            col += 1
        mat3_mul_q30_qn(r, d, sc.d_next)  # R_f D
        _family_module_rows(sc, member, s, -k if member else k, t)  # w = R_f (z cross t)
        dist += 1
    _family_result(sc, out9, tip3)


class FlangeFormationScratch:
    """Preallocated work space of flange_formation_family_q24 (sized for N modules): the
    family's local tips (3 N, Q24 m), the leader's own tip, the two chain tips of a
    difference, and plan_chain_tip's scratch."""

    __slots__ = ("tips", "own", "plus", "minus", "load")

    def __init__(self, modules: int) -> None:
        self.tips = [0] * (3 * modules)
        self.own = [0, 0, 0]
        self.plus = [0, 0, 0]
        self.minus = [0, 0, 0]
        self.load = GravityLoadState()


def _formation_chain_tip(k: int, phi: int, s: int, modules: int, p_ref: list[int],
                         sc: FlangeFormationScratch, tip3: list[int]) -> None:
    """tip3 = the flange chain's tip of the Formation family at the leader's q (Q24)."""
    cc_tip_q24(k, phi, s, sc.own)
    lead = 3 * (modules - 1)
    j = 0
    while j < 3 * modules:
        c = j % 3
        sc.tips[j] = sat32(sc.own[c] - (p_ref[lead + c] - p_ref[j]))
        j += 1
    plan_chain_tip(sc.tips, modules, sc.load, tip3)


def flange_formation_family_q24(k: int, phi: int, s: int, modules: int, p_ref: list[int],
                                sc: FlangeFormationScratch, out9: list[int],
                                tip3: list[int]) -> None:
    """World tip of the Formation family chained at the flanges -> tip3 and its Jacobian
    d tip / d q_N -> out9 (row-major), Q24 (module docstring; the float reference is
    host.reference.laws.formation_family_jacobian_flange). p_ref: 3 N Q24 references."""
    _formation_chain_tip(k, phi, s, modules, p_ref, sc, tip3)
    col = 0
    while col < 3:
        step = _FORMATION_STEPS[col]
        shift = _FORMATION_SHIFTS[col]
        _formation_chain_tip(sat32(k + step * (col == 0)), sat32(phi + step * (col == 1)),
                             sat32(s + step * (col == 2)), modules, p_ref, sc, sc.plus)
        _formation_chain_tip(sat32(k - step * (col == 0)), sat32(phi - step * (col == 1)),
                             sat32(s - step * (col == 2)), modules, p_ref, sc, sc.minus)
        row = 0
        while row < 3:
            out9[3 * row + col] = sat32((sc.plus[row] - sc.minus[row]) << shift)
            row += 1
        col += 1
