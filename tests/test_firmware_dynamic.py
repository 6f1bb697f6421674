"""Decentralized dynamic controller (14): feed-forward, chamber matrix, limits, anti-windup."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware import params
from firmware.dynamic_control import DynamicConfig, DynamicState, cc_strain_q24, dyn_step

Q24 = float(1 << 24)
Q16 = float(1 << 16)
Q12 = float(1 << 12)
EI = params.YOUNG_MODULUS_PA * params.section_inertia_m4()
EA = params.YOUNG_MODULUS_PA * params.section_area_m2()


def chamber_loads(pressures_kpa: np.ndarray) -> np.ndarray:
    """(M_x, M_y, F) of firmware/params.py's chamber formulas, float, for checking A^-1."""
    dp = pressures_kpa * 1e3 - params.P_BIAS_PA
    th = np.asarray(params.CHAMBER_ANGLES_RAD)
    ac, rc = params.CHAMBER_AREA_M2, params.CHAMBER_RADIUS_M
    return np.array([ac * rc * np.sum(dp * np.sin(th)), -ac * rc * np.sum(dp * np.cos(th)),
                     ac * np.sum(dp)])


def run(cfg: DynamicConfig, u_ref, u_meas, g=(0.0, 0.0, 0.0), steps=1, st=None):
    st = st or DynamicState()
    ref = [round(v * Q24) for v in u_ref]
    meas = [round(v * Q24) for v in u_meas]
    grav = [round(v * Q24) for v in g]
    for _ in range(steps):
        dyn_step(cfg, st, ref, meas, grav)
    return st


def test_straight_reference_without_gravity_keeps_bias_pressure():
    st = run(DynamicConfig(modules=3, index=2), (0, 0, 0), (0, 0, 0), steps=5)
    bias = params.P_BIAS_PA / 1e3
    assert [p / Q16 for p in st.pressure_kpa_q16] == pytest.approx([bias] * 3, abs=1e-3)


@pytest.mark.parametrize("phi", [0.0, 0.7, -2.0, math.pi])
def test_chamber_pressures_realise_the_commanded_moment(phi: float):
    k = 2.5
    u = (k * math.cos(phi), k * math.sin(phi), 0.05)
    st = run(DynamicConfig(modules=3, index=3), u, u)  # no error: pure feed-forward K(q_bar)
    loads = chamber_loads(np.array(st.pressure_kpa_q16) / Q16)
    assert loads[:2] == pytest.approx([EI * u[0], EI * u[1]], abs=2e-3)
    assert loads[2] == pytest.approx(EA * u[2], rel=1e-4)
    assert np.array(st.load_q12) / Q12 == pytest.approx(loads, rel=1e-4, abs=2e-3)


def test_self_weight_compensation_hanging_and_horizontal():
    g = params.GRAVITY_M_S2
    mass = params.DENSITY_KG_M3 * params.section_area_m2() * params.MODULE_LENGTH_M
    hanging = run(DynamicConfig(modules=1, index=1), (0, 0, 0), (0, 0, 0), g=(0, 0, g))
    assert hanging.load_q12[2] / Q12 == pytest.approx(-mass * g / 2, rel=1e-3)  # holds tension
    sideways = run(DynamicConfig(modules=1, index=1), (0, 0, 0), (0, 0, 0), g=(0, -g, 0))
    expected = -mass * g * params.MODULE_LENGTH_M / 6  # average self-weight moment
    assert sideways.load_q12[0] / Q12 == pytest.approx(expected, rel=1e-3)


def test_no_singularity_at_zero_curvature_for_any_phi():
    out = [0, 0, 0]
    for phi in np.linspace(-math.pi, math.pi, 37):
        cc_strain_q24(0, round(phi * Q24), round(0.205 * Q24), round(Q24 / 0.205), out)
        assert out[:2] == [0, 0]
        st = run(DynamicConfig(modules=4, index=1), np.array(out) / Q24, (0, 0, 0), steps=3)
        assert all(0 <= p <= params.P_MAX_PA / 1e3 * Q16 for p in st.pressure_kpa_q16)


def test_integral_scaling_is_n_minus_i_and_zero_at_the_leader():
    n = 5
    integrals = []
    for index in range(1, n + 1):
        cfg = DynamicConfig(modules=n, index=index)
        assert cfg.gamma == n - index
        st = run(cfg, (0.1, 0, 0), (0, 0, 0), steps=50)
        integrals.append(st.load_q12[0])
    # every module sees the same error; the integral part grows with Gamma_i = N - i
    assert integrals == sorted(integrals, reverse=True)
    leader = run(DynamicConfig(modules=n, index=n), (0.1, 0, 0), (0, 0, 0), steps=50)
    assert leader.integral_q30 == [0, 0, 0]


def test_bending_damping_grows_with_gamma_like_the_integral():
    n = 5
    kd = [DynamicConfig(modules=n, index=i, kd_scale_s=0.005, kd_gamma_s=0.008).kd_q12
          for i in range(1, n + 1)]
    for index, gains in enumerate(kd, start=1):
        expected = (0.005 + (n - index) * 0.008) * EI
        assert gains[0] / Q12 == pytest.approx(expected, abs=1 / Q12)  # Q12 resolution
        assert gains[1] == gains[0]
        assert gains[2] / Q12 == pytest.approx(0.002 * EA, rel=1e-3)  # axial: no Gamma
    assert [g[0] for g in kd] == sorted((g[0] for g in kd), reverse=True)


@pytest.mark.parametrize("n", [2, 3, 5])
def test_default_integral_rate_of_the_base_is_the_same_for_every_n(n: int):
    base = DynamicConfig(modules=n, index=1)
    assert base.gamma == n - 1
    # Gamma_1 K_I = 0.8/s EI whatever N (K_I = 0.8 / (N - 1))
    assert base.gamma_ki_q8[0] / 2.0**8 == pytest.approx(0.8 * EI, abs=1 / 2.0**8)
    explicit = DynamicConfig(modules=n, index=1, ki_scale_per_s=0.5)
    assert explicit.gamma_ki_q8[0] / 2.0**8 == pytest.approx((n - 1) * 0.5 * EI, abs=1 / 2.0**8)


def test_saturation_clamps_pressures_and_freezes_the_integrator():
    cfg = DynamicConfig(modules=3, index=1)
    st = run(cfg, (50.0, 0, 0), (0, 0, 0), steps=100)  # far beyond the chambers' authority
    p_max = params.P_MAX_PA / 1e3 * Q16
    assert all(params.P_MIN_PA <= p <= p_max for p in st.pressure_kpa_q16)
    assert max(st.pressure_kpa_q16) == p_max
    assert st.saturated_steps == 100
    assert st.integral_q30 == [0, 0, 0]  # anti-windup: nothing accumulated while saturated


def test_integral_is_bounded_by_its_limit():
    cfg = DynamicConfig(modules=3, index=1, integral_limit_nm=1.0)
    st = run(cfg, (0.2, 0, 0), (0, 0, 0), steps=20000)
    i_term = cfg.gamma_ki_q8[0] * st.integral_q30[0] / 2.0**38
    assert i_term == pytest.approx(1.0, rel=1e-3)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"modules": 0, "index": 1}, "modules"),
        ({"modules": 3, "index": 4}, "index"),
        ({"modules": 3, "index": 0}, "index"),
        ({"modules": 3, "index": 1, "length_m": -0.2}, "length_m"),
        ({"modules": 3, "index": 1, "kp_scale": float("nan")}, "kp_scale"),
        ({"modules": 3, "index": 1, "rate_hz": float("inf")}, "rate_hz"),
        ({"modules": 3, "index": 1, "ki_scale_per_s": -1.0}, "ki_scale_per_s"),
        ({"modules": 3, "index": 1, "kd_gamma_s": -0.01}, "kd_gamma_s"),
        ({"modules": 3, "index": 1, "kd_gamma_s": float("nan")}, "kd_gamma_s"),
    ],
)
def test_bad_configuration_names_the_field(kwargs: dict, field: str):
    with pytest.raises(ValueError, match=field):
        DynamicConfig(**kwargs)
