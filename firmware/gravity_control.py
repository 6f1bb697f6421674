"""The 1 kHz step of the gravity-compensated dynamic controller (issue 18), in fixed point.

The float64 reference is host/reference/dynamics.py (GravityLaw), the derivation
docs/dynamic_control.md ("Long arms"). Per module, in strain coordinates u = (kappa_x,
kappa_y, eps) of its flange frame:

    load = K(u_bar) + G g_plan + K_P e - K_D du/dt + K_I int(e) dt - (c / L) dtheta/dt
    p    = P_BIAS + A^-1 load,   clamped to [P_MIN, P_MAX]

G (3 x 3) and g_plan (the gravity in the module's base frame along the planned chain) are
inputs: they depend only on the plans and are computed once per kinematic period (that O(N)
part is not ported yet; docs/dynamic_control.md, "Porting"). theta is the tilt of the base
frame away from the plan, -(g_plan x g_imu) / |g|^2 (|g_plan| = |g|, a rotated gravity),
plus sky_own L (kappa - kappa_bar); its rate is first-order filtered. Gains are the same at
every module (no Gamma_i); every module integrates, the leader too. Anti-windup as eq. (14)'s
dyn_step: the integral is frozen in a step where a chamber saturates, and clamped.

Formats: strains Q24; loads Q12 [N m, N m, N]; K_P, K_D Q12 [N m^2 or N per unit strain,
K_D times s]; K_I Q12 [per s]; G Q16 [kg m, kg]; gravity Q24 [m/s^2]; 1 / |g|^2 Q30
[s^4/m^2]; c / L Q12 [N m s]; sky_own L Q24 [m]; pressures kPa Q16; the integral Q30
[strain s]; filter coefficients Q24. Nothing here allocates or uses floats in the step.
"""

from __future__ import annotations

import math

from firmware import params
from firmware.dynamic_control import DynamicConfig, _chamber_pressures
from firmware.fixmath import clamp, div_q, q12_from_float, q24_from_float, q30_from_float, sat32

_R24 = 8388608
_R27 = 134217728
_R29 = 536870912


class GravityConfig:
    """Integer configuration of the gravity-compensated step, converted and checked at init
    (the chamber and pressure constants are eq. (14)'s DynamicConfig's)."""

    __slots__ = ("ei_q12", "ea_q12", "kp_q12", "kd_q12", "ki_q12", "deriv_alpha_q24",
                 "sky_alpha_q24", "sky_c_over_l_q12", "sky_own_l_q24", "inv_g2_q30",
                 "dt_q24", "integral_limit_q30", "p_min_q16", "p_max_q16", "p_bias_q16",
                 "a_inv_f_q16", "a_inv_my1_q16", "a_inv_my23_q16", "a_inv_mx_q16")

    def __init__(self, *, rate_hz: float = 1000.0, kp_scale: float = 0.2, kd_s: float = 0.02,
                 kd_axial_s: float = 0.002, ki_per_s: float = 0.03,
                 derivative_cutoff_hz: float = 50.0, kd_sky_s: float = 0.1,
                 sky_cutoff_hz: float = 2.0, sky_own: float = 0.0,
                 integral_limit_nm: float = 20.0, integral_limit_n: float = 2000.0) -> None:
        """Gains relative to the stiffness as host.reference.dynamics.GravityLawConfig's
        (the same defaults; sky_power is not ported: c is the same at every module)."""
        for name, value in (("rate_hz", rate_hz), ("kp_scale", kp_scale),
                            ("derivative_cutoff_hz", derivative_cutoff_hz),
                            ("sky_cutoff_hz", sky_cutoff_hz),
                            ("integral_limit_nm", integral_limit_nm),
                            ("integral_limit_n", integral_limit_n)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                    not math.isfinite(value) or value <= 0.0:
                raise ValueError(f"gravity.{name}: must be finite and > 0, got {value!r}")
        for name, value in (("kd_s", kd_s), ("kd_axial_s", kd_axial_s),
                            ("ki_per_s", ki_per_s), ("kd_sky_s", kd_sky_s),
                            ("sky_own", sky_own)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                    not math.isfinite(value) or value < 0.0:
                raise ValueError(f"gravity.{name}: must be finite and >= 0, got {value!r}")
        base = DynamicConfig(modules=1, index=1, rate_hz=rate_hz)
        ei = params.YOUNG_MODULUS_PA * params.section_inertia_m4()
        ea = params.YOUNG_MODULUS_PA * params.section_area_m2()
        length = params.MODULE_LENGTH_M
        dt = 1.0 / rate_hz
        self.ei_q12 = base.ei_q12
        self.ea_q12 = base.ea_q12
        self.kp_q12 = [q12_from_float(kp_scale * g, "gravity.kp_scale") for g in (ei, ei, ea)]
        self.kd_q12 = [q12_from_float(kd_s * ei, "gravity.kd_s"),
                       q12_from_float(kd_s * ei, "gravity.kd_s"),
                       q12_from_float(kd_axial_s * ea, "gravity.kd_axial_s")]
        self.ki_q12 = [q12_from_float(ki_per_s * g, "gravity.ki_per_s") for g in (ei, ei, ea)]
        self.deriv_alpha_q24 = q24_from_float(
            1.0 - math.exp(-2.0 * math.pi * derivative_cutoff_hz * dt), "gravity.cutoff")
        self.sky_alpha_q24 = q24_from_float(
            1.0 - math.exp(-2.0 * math.pi * sky_cutoff_hz * dt), "gravity.sky_cutoff_hz")
        self.sky_c_over_l_q12 = q12_from_float(kd_sky_s * ei / length, "gravity.kd_sky_s")
        self.sky_own_l_q24 = q24_from_float(sky_own * length, "gravity.sky_own")
        self.inv_g2_q30 = q30_from_float(1.0 / params.GRAVITY_M_S2**2, "gravity")
        self.dt_q24 = base.dt_q24
        self.integral_limit_q30 = [
            0 if ki_per_s == 0.0 else round(min(limit / (ki_per_s * g), 1.99) * (1 << 30))
            for limit, g in ((integral_limit_nm, ei), (integral_limit_nm, ei),
                             (integral_limit_n, ea))
        ]
        self.p_min_q16 = base.p_min_q16
        self.p_max_q16 = base.p_max_q16
        self.p_bias_q16 = base.p_bias_q16
        self.a_inv_f_q16 = base.a_inv_f_q16
        self.a_inv_my1_q16 = base.a_inv_my1_q16
        self.a_inv_my23_q16 = base.a_inv_my23_q16
        self.a_inv_mx_q16 = base.a_inv_mx_q16


class GravityState:
    """Preallocated state of the gravity-compensated step (all int32 fields)."""

    __slots__ = ("integral_q30", "deriv_q24", "prev_u_q24", "tilt_rate_q24", "prev_tilt_q24",
                 "tilt_q24", "primed", "pressure_kpa_q16", "load_q12", "saturated_steps")

    def __init__(self) -> None:
        self.saturated_steps = 0  # steps with at least one chamber at its limit
        self.pressure_kpa_q16 = [0, 0, 0]  # absolute chamber pressures, output
        self.load_q12 = [0, 0, 0]  # commanded (M_x, M_y, F)
        self.integral_q30 = [0, 0, 0]  # int(e) dt per axis, Q30 (strain s)
        self.deriv_q24 = [0, 0, 0]  # filtered d(u_measured)/dt, Q24 per second
        self.prev_u_q24 = [0, 0, 0]
        self.tilt_rate_q24 = [0, 0]  # filtered dtheta/dt, Q24 rad/s
        self.prev_tilt_q24 = [0, 0]
        self.tilt_q24 = [0, 0]  # this step's theta, Q24 rad (scratch)
        self.primed = 0

    def reset(self) -> None:
        """Clear the integrator and the filters' history (restart, stop)."""
        self.primed = 0
        self.tilt_rate_q24[0] = 0
        self.tilt_rate_q24[1] = 0
        i = 0
        while i < 3:
            self.integral_q30[i] = self.deriv_q24[i] = self.prev_u_q24[i] = 0
            i += 1


def grav_step(cfg: GravityConfig, st: GravityState, u_ref_q24: list[int],
              u_meas_q24: list[int], g_imu_q24: list[int], g_plan_q24: list[int],
              gmat_q16: list[int]) -> None:
    """One control period: strains (Q24), the IMU's and the planned gravity (Q24 m/s^2) and
    G (row-major 3 x 3, Q16) -> st.pressure_kpa_q16 (absolute, clamped), st.load_q12."""
    # theta = -(g_plan x g_imu) / |g|^2 + own L (kappa - kappa_bar)  (x, y only), Q24 rad
    gx = g_plan_q24[0]
    gy = g_plan_q24[1]
    gz = g_plan_q24[2]
    cx = (gy * g_imu_q24[2] - gz * g_imu_q24[1] + _R24) >> 24  # Q24 (m/s^2)^2
    cy = (gz * g_imu_q24[0] - gx * g_imu_q24[2] + _R24) >> 24
    st.tilt_q24[0] = sat32(-((cx * cfg.inv_g2_q30 + _R29) >> 30) + (
        (cfg.sky_own_l_q24 * (u_meas_q24[0] - u_ref_q24[0]) + _R24) >> 24))
    st.tilt_q24[1] = sat32(-((cy * cfg.inv_g2_q30 + _R29) >> 30) + (
        (cfg.sky_own_l_q24 * (u_meas_q24[1] - u_ref_q24[1]) + _R24) >> 24))
    i = 0
    while i < 3:
        if st.primed:
            raw = div_q(u_meas_q24[i] - st.prev_u_q24[i], cfg.dt_q24, 24)
            step = (cfg.deriv_alpha_q24 * (raw - st.deriv_q24[i]) + _R24) >> 24
            st.deriv_q24[i] = sat32(st.deriv_q24[i] + step)
        st.prev_u_q24[i] = u_meas_q24[i]
        i += 1
    i = 0
    while i < 2:
        if st.primed:
            raw = div_q(st.tilt_q24[i] - st.prev_tilt_q24[i], cfg.dt_q24, 24)
            step = (cfg.sky_alpha_q24 * (raw - st.tilt_rate_q24[i]) + _R24) >> 24
            st.tilt_rate_q24[i] = sat32(st.tilt_rate_q24[i] + step)
        st.prev_tilt_q24[i] = st.tilt_q24[i]
        i += 1
    st.primed = 1
    # K(u_bar) + G g_plan + PID (P, I on the error, D on the measurement) - swing damping
    i = 0
    while i < 3:
        stiff = cfg.ei_q12 if i < 2 else cfg.ea_q12
        load = (stiff * u_ref_q24[i] + _R24) >> 24
        load += (gmat_q16[3 * i] * gx + gmat_q16[3 * i + 1] * gy + gmat_q16[3 * i + 2] * gz
                 + _R27) >> 28
        err = u_ref_q24[i] - u_meas_q24[i]
        load += (cfg.kp_q12[i] * err + _R24) >> 24
        load -= (cfg.kd_q12[i] * st.deriv_q24[i] + _R24) >> 24
        load += (cfg.ki_q12[i] * st.integral_q30[i] + _R29) >> 30
        if i < 2:
            load -= (cfg.sky_c_over_l_q12 * st.tilt_rate_q24[i] + _R24) >> 24
        st.load_q12[i] = sat32(load)
        i += 1
    saturated = _chamber_pressures(cfg, st)
    if saturated:
        st.saturated_steps += 1
        return
    i = 0
    while i < 3:
        err = u_ref_q24[i] - u_meas_q24[i]
        st.integral_q30[i] = clamp(st.integral_q30[i] + ((err * cfg.dt_q24 + 131072) >> 18),
                                   -cfg.integral_limit_q30[i], cfg.integral_limit_q30[i])
        i += 1

