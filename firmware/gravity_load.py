"""The kinematic-period part of the gravity-compensated law (issue 18), in fixed point.

Module i turns the local tips that every module broadcasts (ModuleTip frames, p_j in {S_j-1})
into the inputs of firmware/gravity_control.grav_step, once per kinematic period, O(N):

- the first moment of mass of modules i+1..N in its tip frame {S_i}, by the recursion from
  the tip H_j = m c_j + M_j+1 p_j + R_j H_j+1 (c_j the centroid of module j's arc, R_j its
  flange rotation, both from p_j alone: a constant-curvature module's configuration follows
  from its tip position), and their mass M = (N - i) m;
- the gravity in its base frame along the planned chain, g_plan = R_i-1^T ... R_1^T g0;
- G_i = -(1/L) dW/dw^T, W = m c + M p + R H, at its own planned strain u_bar, in closed form
  (host/reference/dynamics.py's gravity_matrix, the float reference of all of this).

Formats: tips, lengths Q24 [m]; strains Q24; angles Q24 [rad]; rotations, unit vectors and
the dimensionless arc functions Q30; masses Q24 [kg]; first moments Q24 [kg m]; gravity Q24
[m/s^2]; G Q16 [kg m, kg] (row-major). Nothing allocates or uses floats after init.
"""

from __future__ import annotations

from firmware import params
from firmware.fixmath import (
    atan2_q24,
    div_q,
    isqrt_u64,
    q24_from_float,
    q24_sin_cos_q30,
    sat32,
)

_ONE30 = 1 << 30
_R23 = 4194304
_R24 = 8388608
_R29 = 536870912
#: below this theta [rad, Q24] the arc functions and their slopes are Taylor series
_SERIES_Q24 = 4194304  # 0.25 rad
# series coefficients (Q30), in powers of t^2 (host/reference/dynamics.py's closed forms)
_A = (1073741824, -178956971, 8947849, -213044)  # sin t / t
_B = (536870912, -44739243, 1491308, -26631)  # (1 - cos t) / t^2
_C = (178956971, -8947849, 213044, -2959)  # (t - sin t) / t^3
_DA = (-357913941, 35791394, -1278264, 23672)  # (a' / t)
_DB = (-89478485, 5965232, -159783, 2367)  # (b' / t)
_DC = (-17895697, 852176, -17754, 215)  # (c' / t)


class GravityLoadConfig:
    """Integer constants of the feed-forward: module count and index (1-based), the module's
    mass m [Q24 kg] and length L [Q24 m] (every module is the same)."""

    __slots__ = ("modules", "index", "mass_q24", "length_q24")

    def __init__(self, *, modules: int, index: int) -> None:
        if isinstance(modules, bool) or not isinstance(modules, int) or modules < 1:
            raise ValueError(f"gravity_load.modules: must be an integer >= 1, got {modules!r}")
        if isinstance(index, bool) or not isinstance(index, int) or not 1 <= index <= modules:
            raise ValueError(f"gravity_load.index: must be an integer in 1..{modules}, "
                             f"got {index!r}")
        mass = params.DENSITY_KG_M3 * params.section_area_m2() * params.MODULE_LENGTH_M
        self.modules = modules
        self.index = index
        self.mass_q24 = q24_from_float(mass, "gravity_load.mass")
        self.length_q24 = q24_from_float(params.MODULE_LENGTH_M, "gravity_load.length")


class GravityLoadState:
    """Preallocated scratch and outputs (int32 fields)."""

    __slots__ = ("arc_q30", "sc_q30", "rot_q30", "cen_q24", "h_q24", "tmp_q24", "wxh_q24",
                 "g_plan_q24", "gmat_q16")

    def __init__(self) -> None:
        self.arc_q30 = [0] * 6  # a, b, c, a'/t, b'/t, c'/t
        self.sc_q30 = [0, 0]  # sin, cos
        self.rot_q30 = [0] * 9  # a module's flange rotation, row-major
        self.cen_q24 = [0, 0, 0]  # its centroid
        self.h_q24 = [0, 0, 0]  # first moment of the distal chain
        self.tmp_q24 = [0, 0, 0]
        self.wxh_q24 = [0, 0, 0]
        self.g_plan_q24 = [0, 0, 0]  # output: planned gravity in the base frame
        self.gmat_q16 = [0] * 9  # output: G_i, row-major


def _series(coef: tuple[int, int, int, int], t2_q30: int) -> int:
    """c0 + c1 t^2 + c2 t^4 + c3 t^6 (Q30) by Horner."""
    v = coef[3]
    v = coef[2] + ((v * t2_q30 + _R29) >> 30)
    v = coef[1] + ((v * t2_q30 + _R29) >> 30)
    return coef[0] + ((v * t2_q30 + _R29) >> 30)


def arc_functions_q30(theta_q24: int, st: GravityLoadState) -> None:
    """st.arc_q30 = (a, b, c, a'/t, b'/t, c'/t) of theta (Q24 rad, >= 0), with a = sin t / t,
    b = (1 - cos t) / t^2, c = (t - sin t) / t^3; st.sc_q30 = (sin t, cos t)."""
    out = st.arc_q30
    q24_sin_cos_q30(theta_q24, st.sc_q30)
    if theta_q24 < _SERIES_Q24:
        t2 = (theta_q24 * theta_q24 + 131072) >> 18  # Q30
        out[0] = _series(_A, t2)
        out[1] = _series(_B, t2)
        out[2] = _series(_C, t2)
        out[3] = _series(_DA, t2)
        out[4] = _series(_DB, t2)
        out[5] = _series(_DC, t2)
        return
    sn = st.sc_q30[0]
    cs = st.sc_q30[1]
    t30 = theta_q24 << 6
    t2 = (theta_q24 * theta_q24 + _R23) >> 24  # Q24
    t3 = (t2 * theta_q24 + _R23) >> 24
    t4 = (t2 * t2 + _R23) >> 24
    t5 = (t4 * theta_q24 + _R23) >> 24
    one_cos = _ONE30 - cs
    t_minus_sin = t30 - sn
    out[0] = div_q(sn, theta_q24, 24)
    out[1] = div_q(one_cos, t2, 24)
    out[2] = div_q(t_minus_sin, t3, 24)
    out[3] = div_q(((t30 * cs + _R29) >> 30) - sn, t3, 24)
    out[4] = div_q(((t30 * sn + _R29) >> 30) - 2 * one_cos, t4, 24)
    out[5] = div_q(((one_cos * t30 + _R29) >> 30) - 3 * t_minus_sin, t5, 24)


def tip_geometry(tips_q24: list[int], j: int, st: GravityLoadState) -> None:
    """Module j's (0-based) flange rotation st.rot_q30 and arc centroid st.cen_q24 from its
    local tip tips_q24[3j:3j+3] alone: bend theta = 2 atan2(|p_xy|, p_z), plane n = (-p_y,
    p_x) / |p_xy|, s from the chord |p| = s sin(theta/2) / (theta/2)."""
    px = tips_q24[3 * j]
    py = tips_q24[3 * j + 1]
    pz = tips_q24[3 * j + 2]
    radial = isqrt_u64(px * px + py * py)
    theta = 2 * atan2_q24(radial, pz)
    arc_functions_q30(theta >> 1, st)
    s = div_q(isqrt_u64(px * px + py * py + pz * pz), st.arc_q30[0], 30)  # Q24
    nx = div_q(-py, radial, 30) if radial > 0 else _ONE30
    ny = div_q(px, radial, 30) if radial > 0 else 0
    arc_functions_q30(theta, st)
    sn = st.sc_q30[0]
    v = _ONE30 - st.sc_q30[1]
    nxy = (nx * ny + _R29) >> 30
    r = st.rot_q30
    r[0] = _ONE30 + ((v * (((nx * nx + _R29) >> 30) - _ONE30) + _R29) >> 30)
    r[1] = (v * nxy + _R29) >> 30
    r[2] = (sn * ny + _R29) >> 30
    r[3] = r[1]
    r[4] = _ONE30 + ((v * (((ny * ny + _R29) >> 30) - _ONE30) + _R29) >> 30)
    r[5] = -((sn * nx + _R29) >> 30)
    r[6] = -r[2]
    r[7] = -r[5]
    r[8] = _ONE30 - v
    st_theta = (s * theta + _R23) >> 24  # s theta, Q24 m rad
    c_fn = st.arc_q30[2]
    st.cen_q24[0] = (((st_theta * ny + _R29) >> 30) * c_fn + _R29) >> 30
    st.cen_q24[1] = -((((st_theta * nx + _R29) >> 30) * c_fn + _R29) >> 30)
    st.cen_q24[2] = (s * st.arc_q30[1] + _R29) >> 30


def _cross(a: list[int], b: list[int], out: list[int]) -> None:
    """out = a x b, Q24 x Q24 -> Q24 (out must not be a or b)."""
    out[0] = (a[1] * b[2] - a[2] * b[1] + _R23) >> 24
    out[1] = (a[2] * b[0] - a[0] * b[2] + _R23) >> 24
    out[2] = (a[0] * b[1] - a[1] * b[0] + _R23) >> 24


def gravity_feedforward(cfg: GravityLoadConfig, st: GravityLoadState, tips_q24: list[int],
                        u_own_q24: list[int], g0_q24: list[int]) -> None:
    """st.g_plan_q24 and st.gmat_q16 of module cfg.index from every module's broadcast tip
    (tips_q24, 3N, module order; the own entry is not read), its own planned strain
    u_own_q24 and the base gravity g0_q24 in {S_0}."""
    n = cfg.modules
    i = cfg.index - 1
    m = cfg.mass_q24
    h = st.h_q24
    tmp = st.tmp_q24
    h[0] = 0
    h[1] = 0
    h[2] = 0
    mass_d = 0
    j = n - 1
    while j > i:  # distal recursion H = m c + M p + R H
        tip_geometry(tips_q24, j, st)
        r = st.rot_q30
        k = 0
        while k < 3:
            tmp[k] = (r[3 * k] * h[0] + r[3 * k + 1] * h[1] + r[3 * k + 2] * h[2] + _R29) >> 30
            k += 1
        k = 0
        while k < 3:
            h[k] = sat32(tmp[k] + ((m * st.cen_q24[k] + _R23) >> 24)
                         + ((mass_d * tips_q24[3 * j + k] + _R23) >> 24))
            k += 1
        mass_d += m
        j -= 1
    g = st.g_plan_q24
    g[0] = g0_q24[0]
    g[1] = g0_q24[1]
    g[2] = g0_q24[2]
    j = 0
    while j < i:  # planned gravity chain g <- R^T g
        tip_geometry(tips_q24, j, st)
        r = st.rot_q30
        k = 0
        while k < 3:
            tmp[k] = (r[k] * g[0] + r[3 + k] * g[1] + r[6 + k] * g[2] + _R29) >> 30
            k += 1
        g[0] = tmp[0]
        g[1] = tmp[1]
        g[2] = tmp[2]
        j += 1
    _own_rows(cfg, st, u_own_q24, mass_d)


def plan_chain_tip(tips_q24: list[int], modules: int, st: GravityLoadState,
                   out_q24: list[int]) -> None:
    """out_q24 = the tip (Q24 m, in {S_0}) of the arm the broadcast plans describe: every
    module's local tip tips_q24[3j:3j+3] chained at the flanges (tip_geometry's rotation),
    P <- p_j + R_j P from module N down to module 1. O(N), the kinematic period's."""
    out_q24[0] = 0
    out_q24[1] = 0
    out_q24[2] = 0
    tmp = st.tmp_q24
    j = modules - 1
    while j >= 0:
        tip_geometry(tips_q24, j, st)
        r = st.rot_q30
        k = 0
        while k < 3:
            tmp[k] = (r[3 * k] * out_q24[0] + r[3 * k + 1] * out_q24[1]
                      + r[3 * k + 2] * out_q24[2] + _R29) >> 30
            k += 1
        k = 0
        while k < 3:
            out_q24[k] = sat32(tmp[k] + tips_q24[3 * j + k])
            k += 1
        j -= 1


def _own_rows(cfg: GravityLoadConfig, st: GravityLoadState, u: list[int], mass_d: int) -> None:
    """G_i from the own planned strain u (Q24), the distal moment st.h_q24 and mass mass_d."""
    m = cfg.mass_q24
    s = cfg.length_q24 + ((cfg.length_q24 * u[2] + _R23) >> 24)  # Q24 m
    ox = (u[0] * s + _R23) >> 24  # rotation vector, Q24 rad
    oy = (u[1] * s + _R23) >> 24
    arc_functions_q30(isqrt_u64(ox * ox + oy * oy), st)
    a = st.arc_q30[0]
    b = st.arc_q30[1]
    c = st.arc_q30[2]
    da = st.arc_q30[3]
    db = st.arc_q30[4]
    dc = st.arc_q30[5]
    gm = st.gmat_q16
    # row 2 (eps): -(m C + M P), C = (oy c, -ox c, b), P = (oy b, -ox b, a); Q24 x Q30 -> Q24
    v0 = (m * ((oy * c + _R23) >> 24) + mass_d * ((oy * b + _R23) >> 24) + _R29) >> 30
    v1 = (m * ((ox * c + _R23) >> 24) + mass_d * ((ox * b + _R23) >> 24) + _R29) >> 30
    v2 = (m * b + mass_d * a + _R29) >> 30
    gm[6] = sat32(-((v0 + 128) >> 8))
    gm[7] = sat32((v1 + 128) >> 8)
    gm[8] = sat32(-((v2 + 128) >> 8))
    h = st.h_q24
    wxh = st.wxh_q24
    tmp = st.tmp_q24
    omega = st.cen_q24  # scratch: (ox, oy, 0)
    omega[0] = ox
    omega[1] = oy
    omega[2] = 0
    _cross(omega, h, wxh)  # omega x H
    row = 0
    while row < 2:
        o_j = ox if row == 0 else oy
        a_j = (da * o_j + _R23) >> 24  # d a / d omega_j, Q30
        b_j = (db * o_j + _R23) >> 24
        c_j = (dc * o_j + _R23) >> 24
        # dP_j, dC_j (Q30): d(oy f)/do_j = oy f_j + [j = 1] f, d(-ox f)/do_j = -ox f_j - [j = 0] f
        dp0 = ((oy * b_j + _R23) >> 24) + (b if row == 1 else 0)
        dp1 = -((ox * b_j + _R23) >> 24) - (b if row == 0 else 0)
        dc0 = ((oy * c_j + _R23) >> 24) + (c if row == 1 else 0)
        dc1 = -((ox * c_j + _R23) >> 24) - (c if row == 0 else 0)
        ms = (m * s + _R23) >> 24  # Q24 kg m
        mds = (mass_d * s + _R23) >> 24
        # dR_j H = a_j (w x H) + a (e_j x H) + b_j (w x (w x H)) + b (e_j x (w x H) + w x (e_j x H))
        _cross(omega, wxh, tmp)  # w x (w x H)
        k = 0
        while k < 3:
            ejh = _e_cross(row, h, k)  # (e_j x H)_k
            ejwh = _e_cross(row, wxh, k)  # (e_j x (w x H))_k
            dcen = dc0 if k == 0 else (dc1 if k == 1 else b_j)
            dpos = dp0 if k == 0 else (dp1 if k == 1 else a_j)
            drh = ((a_j * wxh[k] + a * ejh + b_j * tmp[k] + b * ejwh + _R29) >> 30) + \
                _w_cross_e_cross(row, ox, oy, h, b, k)
            total = ((ms * dcen + mds * dpos + _R29) >> 30) + drh  # Q24 kg m
            gm[3 * row + k] = sat32(-((total + 128) >> 8))
            k += 1
        row += 1


def _e_cross(j: int, v: list[int], k: int) -> int:
    """Component k of e_j x v (j = 0: x, 1: y)."""
    if j == 0:  # e_x x v = (0, -v_z, v_y)
        return 0 if k == 0 else (-v[2] if k == 1 else v[1])
    return v[2] if k == 0 else (0 if k == 1 else -v[0])  # e_y x v = (v_z, 0, -v_x)


def _w_cross_e_cross(j: int, ox: int, oy: int, h: list[int], b: int, k: int) -> int:
    """Component k of b (omega x (e_j x H)), omega = (ox, oy, 0) Q24, b Q30 -> Q24."""
    e0 = _e_cross(j, h, 0)
    e1 = _e_cross(j, h, 1)
    e2 = _e_cross(j, h, 2)
    if k == 0:
        w = oy * e2
    elif k == 1:
        w = -ox * e2
    else:
        w = ox * e1 - oy * e0
    return (((w + _R23) >> 24) * b + _R29) >> 30
