"""Float64 reference of the gravity-compensated decentralized dynamic controller (issue 18).

Per module i (1-based, base i = 1), in its strain coordinates u = (kappa_x, kappa_y, eps)
(kappa = k (cos phi, sin phi) [1/m] in the module's own base flange frame, eps = s / L - 1):

    load_i = K(u_bar) + G_i g_b + K_P e - K_D d(u)/dt + K_I int(e) dt,   e = u_bar - u
    p_i    = P_BIAS + A^-1 load_i    (clamped to [P_MIN, P_MAX])

K(u_bar) = (EI kappa_bar, EA eps_bar) as in eq. (14). G_i (3 x 3) [kg m and kg] maps the
gravity vector g_b [m/s^2] that module i's base IMU measures in its base frame to the
chamber load (M_x, M_y, F) [N m, N m, N] that holds the weight of modules i..N at the
planned configurations: module i's own q_bar and, for the distal modules, the configurations
reconstructed from the local tips they broadcast (every module hears every tip frame). It
is the virtual-work projection of gravity on the degree-0 bending and stretch coordinates
w = (kappa s / L, eps) of the plant (host/plant: the chambers' wrench enters there as
L (M, F)):

    W_i(w) = m c(w) + M_d p(w) + R(w) h_d          [kg m], in {S_i-1}
    load_g = -(1 / L) dW_i/dw^T g_b  =  G_i g_b

with m the module's mass, c the centroid of its own arc, p and R its tip position and flange
rotation, M_d the mass of modules i+1..N and h_d their first moment of mass in {S_i}
(:func:`distal_moments`, a recursion from the tip). G_i depends only on planned quantities,
which change once per kinematic period: it is computed there (O(N - i)); the 1 kHz step does
one 3 x 3 product. The gains are uniform along the arm (no Gamma_i = N - i scaling): the
feed-forward carries the distal weight, so the integral only removes the residual of the
constant-curvature model (docs/dynamic_control.md, "Gravity-compensated law").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from firmware import params

F64 = NDArray[np.float64]

#: below this |theta| = |kappa| s [rad] the series branch of the arc functions is used
SERIES_THETA: float = 1e-3


def _arc_functions(theta: F64) -> tuple[F64, F64, F64]:
    """(a, b, c) = (sin t / t, (1 - cos t) / t^2, (t - sin t) / t^3), finite at t = 0."""
    small = np.abs(theta) < SERIES_THETA
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    a = np.where(small, 1.0 - t2 / 6.0, np.sin(t) / t)
    b = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(t)) / (t * t))
    c = np.where(small, 1.0 / 6.0 - t2 / 120.0, (t - np.sin(t)) / (t * t * t))
    return a, b, c


def strain_geometry(u: ArrayLike, length: float = params.MODULE_LENGTH_M
                    ) -> tuple[F64, F64, F64]:
    """Tip rotation R (..., 3, 3), tip position p (..., 3) [m] and centroid c (..., 3) [m] of
    modules at strains u (..., 3) = (kappa_x [1/m], kappa_y [1/m], eps), in the base flange
    frame: R = exp(s [kappa, 0]^) (the flange rotation Rz(phi) Rx(k s) Rz(-phi)), p = eq. (1),
    c = the mean of eq. (1) over the arc (mass uniform along it)."""
    ua = np.asarray(u, dtype=np.float64)
    s = length * (1.0 + ua[..., 2])
    wx = ua[..., 0] * s
    wy = ua[..., 1] * s
    theta = np.hypot(wx, wy)
    a, b, c = _arc_functions(theta)
    rot = np.empty(ua.shape[:-1] + (3, 3))
    # Rodrigues with omega = (wx, wy, 0): R = I + a [w]^ + b [w]^2
    rot[..., 0, 0] = 1.0 - b * wy * wy
    rot[..., 0, 1] = b * wx * wy
    rot[..., 0, 2] = a * wy
    rot[..., 1, 0] = b * wx * wy
    rot[..., 1, 1] = 1.0 - b * wx * wx
    rot[..., 1, 2] = -a * wx
    rot[..., 2, 0] = -a * wy
    rot[..., 2, 1] = a * wx
    rot[..., 2, 2] = 1.0 - b * theta * theta
    pos = np.stack([wy * s * b, -wx * s * b, s * a], axis=-1)
    cen = np.stack([wy * s * c, -wx * s * c, s * b], axis=-1)
    return rot, pos, cen


def strain_from_q(q: ArrayLike, length: float = params.MODULE_LENGTH_M) -> F64:
    """u = (k cos phi, k sin phi, s / L - 1) of configurations q (..., 3) = [k, phi, s]."""
    qa = np.asarray(q, dtype=np.float64)
    return np.stack([qa[..., 0] * np.cos(qa[..., 1]), qa[..., 0] * np.sin(qa[..., 1]),
                     qa[..., 2] / length - 1.0], axis=-1)


def strain_from_tip(p: ArrayLike, length: float = params.MODULE_LENGTH_M) -> F64:
    """u (..., 3) of constant-curvature modules from their local tip positions p (..., 3) [m]
    (the broadcast ModuleTip frames): bend theta = 2 atan2(|p_xy|, p_z), s from the chord
    |p| = s sin(theta/2) / (theta/2), kappa along (-p_y, p_x). Unique for |k s| < 2 pi."""
    pa = np.asarray(p, dtype=np.float64)
    radial = np.hypot(pa[..., 0], pa[..., 1])
    theta = 2.0 * np.arctan2(radial, pa[..., 2])
    half = theta / 2.0
    small = np.abs(half) < SERIES_THETA
    hs = np.where(small, 1.0, half)
    ratio = np.where(small, 1.0 - half * half / 6.0, np.sin(hs) / hs)
    s = np.linalg.norm(pa, axis=-1) / ratio
    kabs = theta / s
    safe = np.where(radial > 0.0, radial, 1.0)
    kx = np.where(radial > 0.0, -pa[..., 1] / safe * kabs, 0.0)
    ky = np.where(radial > 0.0, pa[..., 0] / safe * kabs, 0.0)
    return np.stack([kx, ky, s / length - 1.0], axis=-1)


def module_mass(length: float = params.MODULE_LENGTH_M,
                diameter: float = params.MODULE_DIAMETER_M,
                density: float = params.DENSITY_KG_M3) -> float:
    """Mass of one module [kg] (solid section; stretching conserves it)."""
    return density * params.section_area_m2(diameter) * length


def distal_moments(u: ArrayLike, mass: float, length: float = params.MODULE_LENGTH_M
                   ) -> tuple[F64, F64]:
    """First moments of mass H (N+1, 3) [kg m] and masses M (N+1,) [kg] of the chains
    j..N (0-based row j: modules j+1..N, 1-based) about and in the base frame of module j + 1,
    from the modules' strains u (N, 3); row N is the empty chain (0).

        H_j = m c(u_j) + M_{j+1} p(u_j) + R(u_j) H_{j+1},   M_j = M_{j+1} + m

    Module i needs row i (the chain beyond it), computed from the tips it hears."""
    ua = np.asarray(u, dtype=np.float64)
    n = ua.shape[0]
    rot, pos, cen = strain_geometry(ua, length)
    h = np.zeros((n + 1, 3))
    m = np.zeros(n + 1)
    for j in range(n - 1, -1, -1):
        h[j] = mass * cen[j] + m[j + 1] * pos[j] + rot[j] @ h[j + 1]
        m[j] = m[j + 1] + mass
    return h, m


def _arc_slopes(theta: F64) -> tuple[F64, F64, F64]:
    """(a'/t, b'/t, c'/t) of ``_arc_functions``' a, b, c: the derivatives divided by theta,
    finite at t = 0 (series below SERIES_THETA)."""
    small = np.abs(theta) < SERIES_THETA
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    sn, cs = np.sin(t), np.cos(t)
    da = np.where(small, -1.0 / 3.0 + t2 / 30.0, (t * cs - sn) / t**3)
    db = np.where(small, -1.0 / 12.0 + t2 / 180.0, (t * sn - 2.0 * (1.0 - cs)) / t**4)
    dc = np.where(small, -1.0 / 60.0 + t2 / 1260.0, ((1.0 - cs) * t - 3.0 * (t - sn)) / t**5)
    return da, db, dc


def _skew(v: F64) -> F64:
    """[v]^ (..., 3, 3) of vectors v (..., 3)."""
    out = np.zeros(v.shape + (3,))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def gravity_matrix(u: ArrayLike, h_d: ArrayLike, m_d: ArrayLike, mass: float,
                   length: float = params.MODULE_LENGTH_M) -> F64:
    """G (..., 3, 3): load (M_x, M_y, F) [N m, N m, N] = G g_b holds the weight of a module at
    strain u (..., 3) and of the chain beyond it (first moment h_d (..., 3) [kg m] in its tip
    frame, mass m_d (...,) [kg]) against the gravity g_b [m/s^2] in its base frame.

    G = -(1 / L) dW/dw^T with W = m c + m_d p + R h_d and w = (kappa s / L, eps), in closed
    form: the rotation vector omega = s (kappa, 0) = L (w_x, w_y, 0) does not depend on eps,
    p = s P(omega) and c = s C(omega) with P = (omega_y b, -omega_x b, a) and C = (omega_y c,
    -omega_x c, b) (``_arc_functions`` of theta = |omega|), R = I + a [omega]^ + b [omega]^2,
    so that row j < 2 of G is -(m s dC/domega_j + m_d s dP/domega_j + dR/domega_j h_d) and
    row 2 is -(m C + m_d P); d f(theta)/domega_j = (f'/theta) omega_j (``_arc_slopes``)."""
    ua = np.asarray(u, dtype=np.float64)
    hd = np.asarray(h_d, dtype=np.float64)
    md = np.asarray(m_d, dtype=np.float64)
    s = length * (1.0 + ua[..., 2])
    ox, oy = ua[..., 0] * s, ua[..., 1] * s
    theta = np.hypot(ox, oy)
    fa, fb, fc = _arc_functions(theta)
    da, db, dc = _arc_slopes(theta)
    omega = np.stack([ox, oy, np.zeros_like(ox)], axis=-1)
    wx = _skew(omega)
    wx2 = wx @ wx
    out = np.empty(ua.shape[:-1] + (3, 3))
    zero = np.zeros_like(ox)
    for j, (oj, e_j) in enumerate(((ox, np.array([1.0, 0.0, 0.0])),
                                   (oy, np.array([0.0, 1.0, 0.0])))):
        ej = _skew(np.broadcast_to(e_j, omega.shape))
        a_j, b_j, c_j = da * oj, db * oj, dc * oj  # d a, b, c / d omega_j
        # d(omega_y f)/domega_j, d(-omega_x f)/domega_j for f = b (P) and f = c (C)
        dp = np.stack([oy * b_j + (fb if j == 1 else zero),
                       -ox * b_j - (fb if j == 0 else zero), a_j], axis=-1)
        dcen = np.stack([oy * c_j + (fc if j == 1 else zero),
                         -ox * c_j - (fc if j == 0 else zero), b_j], axis=-1)
        drot = (a_j[..., None, None] * wx + fa[..., None, None] * ej
                + b_j[..., None, None] * wx2 + fb[..., None, None] * (ej @ wx + wx @ ej))
        out[..., j, :] = -(mass * s[..., None] * dcen + md[..., None] * s[..., None] * dp
                           + np.einsum("...ij,...j->...i", drot, hd))
    p_unit = np.stack([oy * fb, -ox * fb, fa], axis=-1)
    c_unit = np.stack([oy * fc, -ox * fc, fb], axis=-1)
    out[..., 2, :] = -(mass * c_unit + md[..., None] * p_unit)
    return out


@dataclass(frozen=True)
class GravityLawConfig:
    """Gains of the gravity-compensated law, relative to the stiffness, the same at every
    module: K_P = kp_scale diag(EI, EI, EA), K_D = diag(kd_s EI, kd_s EI, kd_axial_s EA)
    [s] on the measured strain rate (filtered at derivative_cutoff_hz [Hz]), K_I = ki_per_s
    diag(EI, EI, EA) [1/s] (every module, the leader too); the integral load is bounded by
    integral_limit_nm [N m] (bending) and integral_limit_n [N] (axial). Swing damping
    (``skyhook``): c_i = kd_sky_s EI (N - i + 1)^sky_power [N m^2 s] on the rate of the
    tilt of the module's base frame away from its plan (from the IMU), plus sky_own times
    its own bend error L (kappa - kappa_bar) (1: the passive skyhook on the tip frame's
    tilt; 0, the default: the base frame's only), filtered at sky_cutoff_hz [Hz].
    bench/delay_margin.py chose the defaults (docs/dynamic_control.md)."""

    kp_scale: float = 0.2
    kd_s: float = 0.02
    kd_axial_s: float = 0.002
    ki_per_s: float = 0.03
    derivative_cutoff_hz: float = 50.0
    kd_sky_s: float = 0.1
    sky_cutoff_hz: float = 2.0
    sky_power: float = 0.0
    sky_own: float = 0.0
    integral_limit_nm: float = 20.0
    integral_limit_n: float = 2000.0

    def __post_init__(self) -> None:
        for name in ("kp_scale", "derivative_cutoff_hz", "sky_cutoff_hz", "integral_limit_nm",
                     "integral_limit_n"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ValueError(f"GravityLawConfig.{name}: must be finite and > 0, got {value!r}")
        for name in ("kd_s", "kd_axial_s", "ki_per_s", "kd_sky_s", "sky_power", "sky_own"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                raise ValueError(
                    f"GravityLawConfig.{name}: must be finite and >= 0, got {value!r}")

    def gains(self, rate_hz: float) -> tuple[F64, F64, F64, float]:
        """(K_P (3,), K_D (3,), K_I (3,), derivative filter alpha) at the control rate [Hz]."""
        ei = params.YOUNG_MODULUS_PA * params.section_inertia_m4()
        ea = params.YOUNG_MODULUS_PA * params.section_area_m2()
        stiff = np.array([ei, ei, ea])
        kp = self.kp_scale * stiff
        kd = np.array([self.kd_s * ei, self.kd_s * ei, self.kd_axial_s * ea])
        ki = self.ki_per_s * stiff
        alpha = 1.0 - math.exp(-2.0 * math.pi * self.derivative_cutoff_hz / rate_hz)
        return kp, kd, ki, alpha

    def skyhook(self, modules: int, index: int, rate_hz: float) -> tuple[float, float]:
        """(c_i [N m^2 s], filter alpha) of module index (1-based) of ``modules``: the bending
        load -c_i d(theta)/dt / L on the tilt rate of the module's tip frame, c_i =
        kd_sky_s EI (N - i + 1)^sky_power (non-increasing towards the tip, which keeps the
        chain of skyhook torques passive), filtered at sky_cutoff_hz."""
        ei = params.YOUNG_MODULUS_PA * params.section_inertia_m4()
        alpha = 1.0 - math.exp(-2.0 * math.pi * self.sky_cutoff_hz / rate_hz)
        return self.kd_sky_s * ei * float(modules - index + 1) ** self.sky_power, alpha


def chamber_inverse() -> F64:
    """A^-1 (3, 3) [Pa per N m, N m, N]: chamber dp from the load (M_x, M_y, F)."""
    th = np.asarray(params.CHAMBER_ANGLES_RAD)
    ac, rc = params.CHAMBER_AREA_M2, params.CHAMBER_RADIUS_M
    a = np.stack([ac * rc * np.sin(th), -ac * rc * np.cos(th), np.full(3, ac)])
    return np.linalg.inv(a)


class GravityLaw:
    """The law for all N modules at once (each row uses only its module's inputs and G_i).

    step(u_ref, u_meas, g_b, gmat) -> absolute chamber pressures (N, 3) [Pa]; the state (the
    integral of e [s], the filtered derivative [1/s], the previous sample) is per module, as
    firmware.dynamic_control keeps it; anti-windup as there: a module's integral is frozen
    in a step where any of its chambers saturates, and clamped to the load limits."""

    def __init__(self, n: int, cfg: GravityLawConfig, rate_hz: float = 1000.0) -> None:
        if not isinstance(n, int) or n < 1:
            raise ValueError(f"n: must be an integer >= 1, got {n!r}")
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ValueError(f"rate_hz: must be finite and > 0, got {rate_hz!r}")
        self.n = n
        self.cfg = cfg
        self.dt = 1.0 / rate_hz
        self.kp, self.kd, self.ki, self.alpha = cfg.gains(rate_hz)
        ei = params.YOUNG_MODULUS_PA * params.section_inertia_m4()
        ea = params.YOUNG_MODULUS_PA * params.section_area_m2()
        self.stiff = np.array([ei, ei, ea])
        limits = np.array([cfg.integral_limit_nm, cfg.integral_limit_nm, cfg.integral_limit_n])
        self.int_limit = np.where(self.ki > 0.0, limits / np.where(self.ki > 0, self.ki, 1.0),
                                  0.0)
        self.a_inv = chamber_inverse()
        sky = [cfg.skyhook(n, i + 1, rate_hz) for i in range(n)]
        self.c_sky = np.array([c for c, _ in sky])[:, None]
        self.alpha_sky = sky[0][1]
        self.integral = np.zeros((n, 3))
        self.deriv = np.zeros((n, 3))
        self.prev = np.zeros((n, 3))
        self.tilt_rate = np.zeros((n, 2))
        self.tilt_prev = np.zeros((n, 2))
        self.primed = False
        self.saturated_steps = np.zeros(n, dtype=np.int64)

    def reset(self) -> None:
        """Clear the integrators and the derivative history."""
        self.integral[:] = 0.0
        self.deriv[:] = 0.0
        self.tilt_rate[:] = 0.0
        self.primed = False

    def step(self, u_ref: F64, u_meas: F64, g_b: F64, gmat: F64, g_imu: F64) -> F64:
        """One control period -> absolute chamber pressures (N, 3) [Pa].

        u_ref, u_meas (N, 3): planned and measured strains; g_b (N, 3) [m/s^2]: the planned
        gravity in each base frame (the feed-forward's); gmat (N, 3, 3): G_i; g_imu (N, 3)
        [m/s^2]: what the base IMUs measure now.

        Skyhook damping: theta (N, 2) [rad] is the tilt of the module's tip frame away from
        its plan, to first order: the base frame's tilt from the IMU, (g x g_imu) / |g|^2
        with g = g_b the planned gravity, plus the own bend L (kappa - kappa_bar) rotated to
        the rotation vector's axes ((kappa_x, kappa_y) is the rotation axis). Its filtered
        rate (sky_cutoff_hz) gives the bending load -c_i dtheta/dt / L: damping of the
        arm's swing that does not resist the planned motion."""
        gg = np.sum(g_b * g_b, axis=1, keepdims=True)
        tilt = -np.cross(g_b, g_imu)[:, :2] / gg + self.cfg.sky_own * params.MODULE_LENGTH_M * (
            u_meas[:, :2] - u_ref[:, :2])
        if self.primed:
            raw = (u_meas - self.prev) / self.dt
            self.deriv += self.alpha * (raw - self.deriv)
            self.tilt_rate += self.alpha_sky * ((tilt - self.tilt_prev) / self.dt
                                                - self.tilt_rate)
        self.prev = u_meas.copy()
        self.tilt_prev = tilt
        self.primed = True
        err = u_ref - u_meas
        load = (self.stiff * u_ref + np.einsum("nij,nj->ni", gmat, g_b) + self.kp * err
                - self.kd * self.deriv + self.ki * self.integral)
        load[:, :2] -= self.c_sky / params.MODULE_LENGTH_M * self.tilt_rate
        p = params.P_BIAS_PA + load @ self.a_inv.T
        p_clamped = np.minimum(np.maximum(p, params.P_MIN_PA), params.P_MAX_PA)
        sat = np.any(p_clamped != p, axis=1)
        self.saturated_steps += sat
        grow = ~sat[:, None] & (self.ki > 0.0)
        self.integral = np.where(grow, np.clip(self.integral + err * self.dt, -self.int_limit,
                                               self.int_limit), self.integral)
        return p_clamped
