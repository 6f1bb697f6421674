"""Static accuracy of the plant: clamped cantilever, chamber actuation, hanging arm."""

from __future__ import annotations

import numpy as np
import pytest

from firmware import params
from host.plant import ChamberParams, Plant, PlantConfig, RodParams, fit_cc
from host.reference import kinematics as reference

CANTILEVER_MM = 85.08  # nonlinear extensible-shearable rod, DESIGN.md "Plant references"
BIAS = params.P_BIAS_PA
HORIZONTAL_G = (params.GRAVITY_M_S2, 0.0, 0.0)  # base z axis horizontal, gravity along x
NO_G = (0.0, 0.0, 0.0)


def cantilever_deflection_mm(orders: dict[str, int] | None = None, n_gauss: int = 2) -> float:
    """Static self-weight tip deflection [mm] of the horizontal 3-module clamped cantilever."""
    cfg = PlantConfig(n_modules=3, rod=RodParams(gravity_m_s2=HORIZONTAL_G), n_gauss=n_gauss)
    if orders is not None:
        cfg = PlantConfig(
            n_modules=3, rod=RodParams(gravity_m_s2=HORIZONTAL_G), orders=orders, n_gauss=n_gauss
        )
    plant = Plant(cfg)
    plant.reset(pressures_Pa=np.full((3, 3), BIAS), equilibrium=True)
    return float(plant.ground_truth().frame_pos[-1, 0] * 1e3)


def test_cantilever_default_within_2_percent() -> None:
    rod = RodParams()
    assert rod.shear_modulus_pa == pytest.approx(rod.young_pa / 3.0)  # nu = 0.5: G = E / 3
    defl = cantilever_deflection_mm()
    assert abs(defl - CANTILEVER_MM) / CANTILEVER_MM < 0.02


def test_cantilever_converges_with_basis_order() -> None:
    """Order 0 is ~4 % low; order >= 1 with shear converges on the shearable reference."""
    err = {}
    for order in (0, 1, 2, 3):
        orders = {"bend": order, "stretch": order, "shear": order, "torsion": 0}
        err[order] = abs(cantilever_deflection_mm(orders, n_gauss=order + 2) - CANTILEVER_MM)
    assert err[0] > 0.03 * CANTILEVER_MM
    assert err[1] < err[0] and err[2] < 0.001 * CANTILEVER_MM and err[3] < 0.001 * CANTILEVER_MM


def test_linear_limit_is_euler_bernoulli() -> None:
    """At 1e-4 g the response is linear: order-2 bending (exact here) gives w L^4 / (8 E I)."""
    g = (1e-4 * params.GRAVITY_M_S2, 0.0, 0.0)
    plant = Plant(PlantConfig(n_modules=3, rod=RodParams(gravity_m_s2=g), orders={"bend": 2}))
    plant.reset(equilibrium=True)
    rod = plant.model.rod
    w = rod.density_kg_m3 * rod.area_m2 * g[0]
    eb = w * (3 * rod.length_m) ** 4 / (8 * rod.young_pa * rod.inertia_m4)
    assert plant.ground_truth().frame_pos[-1, 0] == pytest.approx(eb, rel=1e-6)


def _one_module(orders: dict[str, int] | None = None) -> Plant:
    cfg = PlantConfig(n_modules=1, rod=RodParams(gravity_m_s2=NO_G))
    if orders is not None:
        cfg = PlantConfig(n_modules=1, rod=RodParams(gravity_m_s2=NO_G), orders=orders)
    return Plant(cfg)


def test_equal_pressures_give_pure_stretch() -> None:
    plant = _one_module()
    dp = 5.0e5
    p = np.full((1, 3), BIAS + dp)
    plant.reset(pressures_Pa=p, equilibrium=True)
    rod = plant.model.rod
    strain = 3 * params.CHAMBER_AREA_M2 * dp / (rod.young_pa * rod.area_m2)
    gt = plant.ground_truth()
    assert np.allclose(gt.frame_pos[-1], [0.0, 0.0, rod.length_m * (1 + strain)], atol=1e-12)
    assert np.allclose(gt.frame_rot[-1], np.eye(3), atol=1e-12)
    # dynamically too: the valves fill, the module stretches and stays straight
    plant.reset()
    for _ in range(300):
        readings = plant.step(p)
    assert np.allclose(readings.module_pos[0, :2], 0.0, atol=1e-12)
    assert readings.module_pos[0, 2] == pytest.approx(rod.length_m * (1 + strain), rel=1e-4)


@pytest.mark.parametrize("chamber", [0, 1, 2])
def test_one_chamber_gives_constant_curvature_moment_over_ei(chamber: int) -> None:
    plant = _one_module()
    dp = 1.0e6
    p = np.full((1, 3), BIAS)
    p[0, chamber] += dp
    plant.reset(pressures_Pa=p, equilibrium=True)
    rod = plant.model.rod
    th = params.CHAMBER_ANGLES_RAD[chamber]
    a, r = params.CHAMBER_AREA_M2, params.CHAMBER_RADIUS_M
    moment = np.array([a * r * dp * np.sin(th), -a * r * dp * np.cos(th)])
    kappa = moment / (rod.young_pa * rod.inertia_m4)  # per reference length
    s = rod.length_m * (1 + a * dp / (rod.young_pa * rod.area_m2))
    gt = plant.ground_truth()
    q = gt.cc[0]
    # curvature x arc length = bend angle = |M| / EI * L; plane of the bend from M's direction
    assert abs(q[0]) * q[2] == pytest.approx(np.linalg.norm(kappa) * rod.length_m, rel=0.01)
    assert q[2] == pytest.approx(s, rel=1e-9)
    rc, pc = reference.rotation(q), reference.position(q)
    assert np.allclose(rc, gt.rel_rot[0], atol=1e-9) and np.allclose(pc, gt.rel_pos[0], atol=1e-9)
    kvec = q[0] * np.array([np.cos(q[1]), np.sin(q[1])])
    assert np.allclose(kvec * s / rod.length_m, kappa, rtol=1e-6, atol=1e-9)
    # the linear-bending coordinate stays 0: curvature is constant along the module
    m = plant.model
    assert abs(plant.q[m.coordinate(0, 0, 1)]) < 1e-9 and abs(plant.q[m.coordinate(0, 1, 1)]) < 1e-9


def test_chamber_wrench_roundtrip_and_design_moments() -> None:
    plant = _one_module()
    act = plant.actuation
    w = np.array([[6.7, -3.0, 150.0]])
    assert np.allclose(act.wrench(act.pressures_for(w)), w)
    # 19 N m (k = 3 1/m) needs 2/3 of the 3000 kPa modulation: inside the limits
    p = act.pressures_for(np.array([[19.1, 0.0, 0.0]]))
    assert np.all(p >= params.P_MIN_PA) and np.all(p <= params.P_MAX_PA)
    with pytest.raises(ValueError, match="area_m2"):
        ChamberParams(area_m2=0.0)


def test_sensor_convention_matches_the_cc_reference_chain() -> None:
    """Relative poses of CC modules are R = Rz(phi) Rx(k s), eq. (1) (host.reference.kinematics)."""
    cc = np.array([[1.05, 0.25, 0.205], [-3.0, -0.2, 0.21], [3.0, 0.2, 0.2], [0.0, 0.0, 0.205]])
    plant = Plant(PlantConfig(n_modules=4))
    readings = plant.reset(cc=cc)
    assert np.allclose(readings.module_rot, reference.rotation(cc), atol=1e-12)
    assert np.allclose(readings.module_pos, reference.position(cc), atol=1e-12)
    origins, _ = reference.chain(cc)
    assert np.allclose(readings.tracker_pos, origins[-1], atol=1e-12)
    hint = cc[:, 1]
    assert np.allclose(fit_cc(readings.module_rot, readings.module_pos, hint), cc, atol=1e-9)


def test_hanging_arm_at_rest_is_straight_at_the_stretched_length() -> None:
    plant = Plant(PlantConfig(n_modules=5))
    plant.reset(equilibrium=True)
    rod = plant.model.rod
    total = 5 * rod.length_m
    expected = total + rod.density_kg_m3 * params.GRAVITY_M_S2 * total**2 / (2 * rod.young_pa)
    gt = plant.ground_truth()
    assert np.allclose(gt.frame_pos[-1, :2], 0.0, atol=1e-12)
    assert gt.frame_pos[-1, 2] == pytest.approx(expected, rel=1e-6)
    assert np.allclose(gt.frame_rot[-1], np.eye(3), atol=1e-12)
