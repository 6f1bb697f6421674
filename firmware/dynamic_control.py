"""Decentralized dynamic controller of one module, eq. (14), in fixed point (1 kHz default).

    tau = A^-1 [ K(q_bar) + G(q_bar) + K_P e + K_D e_dot + Gamma K_I int(e) dt ]

written in the module's singularity-free strain coordinates u = (kappa_x, kappa_y, eps):
kappa = k (cos phi, sin phi) [1/m] (the bending-moment direction of DESIGN.md's R = Rz(phi)
Rx(k s)) and eps = s / L - 1 the axial strain. In these coordinates the three chambers'
actuation matrix is CONSTANT and invertible (firmware/params.py):

    [M_x, M_y, F] = A dp,  A = A_c [[r sin th_j], [-r cos th_j], [1]],  th = 0, 120, 240 deg

so nothing is singular at k = 0, where phi is undefined. K(q_bar) = (EI kappa_bar, EA eps_bar)
is the elastic load to hold the reference strain; G(q_bar) compensates the module's own weight
to first order in the curvature, from the gravity vector g_b measured by the base IMU in the
module's base frame (centroid p_com = (s^2 kappa_y / 6, -s^2 kappa_x / 6, s / 2)):

    M_g = m s^2 / (6 L) (g_y, -g_x),   F_g = -m g_z / 2

The loads of the distal modules are not modelled (decentralized): the integral rejects them,
scaled by Gamma_i = N - i (largest at the base, which carries the most). The derivative acts on
the measured strain (no kick on reference steps) through a first-order filter; the bending
K_D grows with Gamma_i too, to damp the arm's first mode where the integral undamps it, while
K_P and K_D stay low enough for a delay margin of 6-14 ms (docs/dynamic_control.md). Anti-windup:
the integrator is frozen while any chamber is saturated in the direction the integral pushes,
and clamped to +-integral_limit. The output is absolute chamber pressure, clamped to
[P_MIN, P_MAX].

Formats: strains Q24 (kappa [1/m], eps [1]); loads M [N m] and F [N] Q12; pressures kPa Q16;
gains Q12 (N m^2 or N per unit strain; K_D in N m^2 s; K_I in N m^2 / s); A^-1 entries Q16
(kPa per N or N m); g_b Q24 [m/s^2].
"""

from __future__ import annotations

import math
from typing import Protocol

from firmware import params
from firmware.fixmath import (
    clamp,
    div_q,
    q8_from_float,
    q12_from_float,
    q16_from_float,
    q24_cos_q30,
    q24_from_float,
    q24_sin_q30,
    sat32,
)

_R30 = 536870912
_R24 = 8388608
_R12 = 2048
_R36 = 34359738368
#: default integral rate of the base module, Gamma_1 K_I / (EI or EA) = (N - 1) K_I [1/s]
KI_BASE_PER_S = 0.8


class DynamicConfig:
    """Integer configuration of the dynamic controller, converted and checked at init."""

    __slots__ = (
        "inv_length_q24", "length_q24", "ei_q12", "ea_q12", "kp_q12", "kd_q12", "gamma_ki_q8",
        "gamma", "dt_q24", "deriv_alpha_q24", "integral_limit_q30", "mgs_6l_q24",
        "mg_half_q24", "p_min_q16", "p_max_q16", "p_bias_q16", "a_inv_f_q16",
        "a_inv_my1_q16", "a_inv_my23_q16", "a_inv_mx_q16",
    )

    def __init__(
        self,
        *,
        modules: int,
        index: int,
        rate_hz: float = 1000.0,
        length_m: float = params.MODULE_LENGTH_M,
        diameter_m: float = params.MODULE_DIAMETER_M,
        young_pa: float = params.YOUNG_MODULUS_PA,
        density: float = params.DENSITY_KG_M3,
        kp_scale: float = 0.2,
        kd_scale_s: float = 0.005,
        kd_gamma_s: float = 0.012,
        ki_scale_per_s: float | None = None,
        kd_axial_s: float = 0.002,
        derivative_cutoff_hz: float = 50.0,
        integral_limit_nm: float = 20.0,
        integral_limit_n: float = 2000.0,
    ) -> None:
        """Gains are given relative to the stiffness (the paper: 'the same order of magnitude
        as the stiffness matrix'): K_P = kp_scale diag(EI, EI, EA), K_D = diag(kd_b EI, kd_b EI,
        kd_axial_s EA) with kd_b = kd_scale_s + Gamma kd_gamma_s [s], K_I = ki_scale_per_s
        diag(EI, EI, EA), Gamma = N - index. ki_scale_per_s None (default) sets K_I to
        KI_BASE_PER_S / (N - 1), so that the base's integral rate Gamma_1 K_I / EI is 0.8/s
        whatever N: the base's integral is the one whose phase lag undamps the arm's first
        bending mode, and the bending damping grows with Gamma to cancel it. K_P and K_D are
        low so that the loop gain through the valves is below 1 above ~10 Hz: a delay margin
        of 6-14 ms (docs/dynamic_control.md, bench/delay_margin.py). The integral term
        Gamma K_I int(e) is bounded by integral_limit_nm (bending) and integral_limit_n
        (axial). index is 1-based (1 = base)."""
        _check_positive_int("modules", modules)
        if not isinstance(index, int) or not 1 <= index <= modules:
            raise ValueError(f"index: must be an integer in 1..modules={modules}, got {index!r}")
        for name, value in (
            ("rate_hz", rate_hz), ("length_m", length_m), ("diameter_m", diameter_m),
            ("young_pa", young_pa), ("density", density), ("kp_scale", kp_scale),
            ("derivative_cutoff_hz", derivative_cutoff_hz),
            ("integral_limit_nm", integral_limit_nm), ("integral_limit_n", integral_limit_n),
        ):
            _check_positive("dynamic." + name, value)
        if ki_scale_per_s is None:
            ki_scale_per_s = KI_BASE_PER_S / max(1, modules - 1)
        for name, value in (("kd_scale_s", kd_scale_s), ("kd_gamma_s", kd_gamma_s),
                            ("ki_scale_per_s", ki_scale_per_s), ("kd_axial_s", kd_axial_s)):
            if not math.isfinite(value) or value < 0.0:
                raise ValueError(f"dynamic.{name}: must be finite and >= 0, got {value!r}")
        area = math.pi * diameter_m**2 / 4.0
        inertia = math.pi * diameter_m**4 / 64.0
        ei = young_pa * inertia
        ea = young_pa * area
        mass = density * area * length_m
        dt = 1.0 / rate_hz
        self.length_q24 = q24_from_float(length_m, "dynamic.length_m")
        self.inv_length_q24 = q24_from_float(1.0 / length_m, "dynamic.length_m")
        self.ei_q12 = q12_from_float(ei, "dynamic.EI")
        self.ea_q12 = q12_from_float(ea, "dynamic.EA")
        # Gains per axis (kappa_x, kappa_y, eps), N m^2 (bending) and N (axial).
        self.kp_q12 = [q12_from_float(kp_scale * g, "dynamic.kp_scale") for g in (ei, ei, ea)]
        self.gamma = modules - index
        kd_bend = (kd_scale_s + self.gamma * kd_gamma_s) * ei
        self.kd_q12 = [q12_from_float(kd_bend, "dynamic.kd_scale_s"),
                       q12_from_float(kd_bend, "dynamic.kd_scale_s"),
                       q12_from_float(kd_axial_s * ea, "dynamic.kd_axial_s")]
        self.gamma_ki_q8 = [
            q8_from_float(self.gamma * ki_scale_per_s * g, "dynamic.ki_scale_per_s")
            for g in (ei, ei, ea)
        ]
        self.dt_q24 = q24_from_float(dt, "dynamic.rate_hz")
        alpha = 1.0 - math.exp(-2.0 * math.pi * derivative_cutoff_hz * dt)
        self.deriv_alpha_q24 = q24_from_float(alpha, "dynamic.derivative_cutoff_hz")
        # Bound on int(e) dt (Q30, < 2) so that Gamma K_I int(e) stays within the limits.
        self.integral_limit_q30 = [
            _integral_bound_q30(limit, self.gamma * ki_scale_per_s * g)
            for limit, g in (
                (integral_limit_nm, ei), (integral_limit_nm, ei), (integral_limit_n, ea)
            )
        ]
        # Self-weight compensation coefficients (G): m / (6 L) [kg/m] and m / 2 [kg].
        self.mgs_6l_q24 = q24_from_float(mass / (6.0 * length_m), "dynamic.mass")
        self.mg_half_q24 = q24_from_float(mass / 2.0, "dynamic.mass")
        kpa = 1.0e-3
        self.p_min_q16 = q16_from_float(params.P_MIN_PA * kpa, "P_MIN")
        self.p_max_q16 = q16_from_float(params.P_MAX_PA * kpa, "P_MAX")
        self.p_bias_q16 = q16_from_float(params.P_BIAS_PA * kpa, "P_BIAS")
        ac = params.CHAMBER_AREA_M2
        rc = params.CHAMBER_RADIUS_M
        # A^-1 for chambers at 0/120/240 deg (kPa per N or per N m), see module docstring.
        self.a_inv_f_q16 = q16_from_float(kpa / (3.0 * ac), "chamber area")
        self.a_inv_my1_q16 = q16_from_float(-2.0 * kpa / (3.0 * ac * rc), "chamber radius")
        self.a_inv_my23_q16 = q16_from_float(kpa / (3.0 * ac * rc), "chamber radius")
        self.a_inv_mx_q16 = q16_from_float(kpa / (math.sqrt(3.0) * ac * rc), "chamber radius")


class DynamicState:
    """Preallocated state of the dynamic controller (all int32 fields)."""

    __slots__ = ("integral_q30", "deriv_q24", "prev_u_q24", "primed", "pressure_kpa_q16",
                 "load_q12", "saturated_steps")

    def __init__(self) -> None:
        self.integral_q30 = [0, 0, 0]  # int(e) dt per axis, Q30 (strain s)
        self.deriv_q24 = [0, 0, 0]  # filtered d(u_measured)/dt, Q24 per second
        self.prev_u_q24 = [0, 0, 0]
        self.primed = 0  # 1 once prev_u holds a measurement
        self.pressure_kpa_q16 = [0, 0, 0]  # absolute chamber pressures, output
        self.load_q12 = [0, 0, 0]  # commanded (M_x, M_y, F)
        self.saturated_steps = 0  # steps with at least one chamber at its limit

    def reset(self) -> None:
        """Clear the integrator and the derivative history (restart, stop)."""
        i = 0
        while i < 3:
            self.integral_q30[i] = 0
            self.deriv_q24[i] = 0
            self.prev_u_q24[i] = 0
            i += 1
        self.primed = 0


def cc_strain_q24(k: int, phi: int, s: int, inv_length_q24: int, out3: list[int]) -> None:
    """Strain coordinates u = (k cos phi, k sin phi, s / L - 1) from q (all Q24)."""
    out3[0] = sat32((k * q24_cos_q30(phi) + _R30) >> 30)
    out3[1] = sat32((k * q24_sin_q30(phi) + _R30) >> 30)
    out3[2] = sat32(((s * inv_length_q24 + _R24) >> 24) - (1 << 24))


def dyn_step(
    cfg: DynamicConfig,
    st: DynamicState,
    u_ref_q24: list[int],
    u_meas_q24: list[int],
    g_base_q24: list[int],
) -> None:
    """One control period: reference and measured strains, base gravity -> chamber pressures.

    Writes st.pressure_kpa_q16 (absolute, clamped to the limits) and st.load_q12.
    """
    # Derivative of the measurement, first-order filtered (Q24 per second).
    i = 0
    while i < 3:
        if st.primed:
            raw_rate = div_q(u_meas_q24[i] - st.prev_u_q24[i], cfg.dt_q24, 24)
            step = (cfg.deriv_alpha_q24 * (raw_rate - st.deriv_q24[i]) + _R24) >> 24
            st.deriv_q24[i] = sat32(st.deriv_q24[i] + step)
        st.prev_u_q24[i] = u_meas_q24[i]
        i += 1
    st.primed = 1
    # Feed-forward K(q_bar) + G(q_bar) into st.load_q12 (Q12 N m, N m, N).
    s_ref = cfg.length_q24 + ((cfg.length_q24 * u_ref_q24[2] + _R24) >> 24)  # Q24 m
    s2 = (s_ref * s_ref + _R24) >> 24  # Q24 m^2
    g_coef = (cfg.mgs_6l_q24 * s2 + _R24) >> 24  # Q24 kg m
    st.load_q12[0] = ((cfg.ei_q12 * u_ref_q24[0] + _R24) >> 24) + (
        (g_coef * g_base_q24[1] + _R36) >> 36
    )
    st.load_q12[1] = ((cfg.ei_q12 * u_ref_q24[1] + _R24) >> 24) - (
        (g_coef * g_base_q24[0] + _R36) >> 36
    )
    st.load_q12[2] = ((cfg.ea_q12 * u_ref_q24[2] + _R24) >> 24) - (
        (cfg.mg_half_q24 * g_base_q24[2] + _R36) >> 36
    )
    # PID per axis: P and I on the error, D on the measurement.
    i = 0
    while i < 3:
        err = u_ref_q24[i] - u_meas_q24[i]
        p_term = (cfg.kp_q12[i] * err + _R24) >> 24
        d_term = (cfg.kd_q12[i] * st.deriv_q24[i] + _R24) >> 24
        i_term = (cfg.gamma_ki_q8[i] * st.integral_q30[i] + 33554432) >> 26
        st.load_q12[i] = sat32(st.load_q12[i] + p_term - d_term + i_term)
        i += 1
    saturated = _chamber_pressures(cfg, st)
    if saturated:
        st.saturated_steps += 1
    # Integral of the error (Q30 strain s) with conditional anti-windup: frozen while any
    # chamber saturates, and clamped so that Gamma K_I int(e) stays within its limit.
    if cfg.gamma > 0 and not saturated:
        i = 0
        while i < 3:
            err = u_ref_q24[i] - u_meas_q24[i]
            st.integral_q30[i] = clamp(
                st.integral_q30[i] + ((err * cfg.dt_q24 + 131072) >> 18),
                -cfg.integral_limit_q30[i],
                cfg.integral_limit_q30[i],
            )
            i += 1


class ChamberConstants(Protocol):
    """What _chamber_pressures reads of a configuration (DynamicConfig, GravityConfig)."""

    p_min_q16: int
    p_max_q16: int
    p_bias_q16: int
    a_inv_f_q16: int
    a_inv_my1_q16: int
    a_inv_my23_q16: int
    a_inv_mx_q16: int


class ChamberOutput(Protocol):
    """What _chamber_pressures reads and writes of a state (DynamicState, GravityState)."""

    load_q12: list[int]
    pressure_kpa_q16: list[int]


def _chamber_pressures(cfg: ChamberConstants, st: ChamberOutput) -> int:
    """Chamber pressures dp = A^-1 st.load_q12 (kPa Q16), then absolute and clamped into
    st.pressure_kpa_q16; returns 1 if any chamber had to be clamped."""
    mx = st.load_q12[0]
    my = st.load_q12[1]
    fz = st.load_q12[2]
    common = (cfg.a_inv_f_q16 * fz + _R12) >> 12
    bend_y = (cfg.a_inv_my23_q16 * my + _R12) >> 12
    bend_x = (cfg.a_inv_mx_q16 * mx + _R12) >> 12
    dp1 = common + ((cfg.a_inv_my1_q16 * my + _R12) >> 12)
    dp2 = common + bend_y + bend_x
    dp3 = common + bend_y - bend_x
    saturated = _write_pressure(cfg, st, 0, dp1) | _write_pressure(cfg, st, 1, dp2)
    return saturated | _write_pressure(cfg, st, 2, dp3)


def _write_pressure(cfg: ChamberConstants, st: ChamberOutput, chamber: int, dp_q16: int) -> int:
    """Store bias + dp clamped to the limits; returns 1 if it had to clamp."""
    p = cfg.p_bias_q16 + dp_q16
    if p > cfg.p_max_q16:
        st.pressure_kpa_q16[chamber] = cfg.p_max_q16
        return 1
    if p < cfg.p_min_q16:
        st.pressure_kpa_q16[chamber] = cfg.p_min_q16
        return 1
    st.pressure_kpa_q16[chamber] = p
    return 0


def _integral_bound_q30(load_limit: float, gamma_ki: float) -> int:
    """Largest |int(e) dt| (Q30) whose integral load stays within load_limit, capped below 2."""
    if gamma_ki <= 0.0:
        return 0
    return round(min(load_limit / gamma_ki, 1.99) * (1 << 30))


def _check_positive(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name}: expected a number, got {value!r}")
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name}: must be finite and > 0, got {value!r}")


def _check_positive_int(name: str, value: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name}: must be an integer >= 1, got {value!r}")
