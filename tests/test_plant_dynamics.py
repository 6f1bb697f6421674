"""Dynamics of the plant: bending frequency, energy conservation, settling, integrator order."""

from __future__ import annotations

import numpy as np
import pytest

from firmware import params
from host.plant import UPRIGHT, IntegratorParams, Plant, PlantConfig, RodParams

EB_FREQUENCY_HZ = 2.116  # first bending mode of the 3-module cantilever (DESIGN.md)
BIAS = params.P_BIAS_PA
HORIZONTAL_G = (params.GRAVITY_M_S2, 0.0, 0.0)
NO_G = (0.0, 0.0, 0.0)


def _bias(n: int) -> np.ndarray:
    return np.full((n, 3), BIAS)


def _plucked(scale: float) -> tuple[Plant, np.ndarray]:
    """Undamped, weightless cantilever released from its static shape under scale x g sideways."""
    loaded = Plant(PlantConfig(n_modules=3, rod=RodParams(gravity_m_s2=(scale * 9.81, 0.0, 0.0))))
    q0 = loaded.static_equilibrium(_bias(3))
    plant = Plant(PlantConfig(n_modules=3, rod=RodParams(gravity_m_s2=NO_G, damping_pa_s=0.0)))
    plant.reset(q=q0)
    return plant, q0


def test_first_bending_frequency_linearised() -> None:
    plant = Plant(PlantConfig(n_modules=3, rod=RodParams(gravity_m_s2=NO_G)))
    m = plant.model
    mass = m.evaluate(np.zeros(m.n)).mass
    w2 = np.linalg.eigvals(np.linalg.solve(mass, np.diag(m.stiffness))).real
    f = np.sort(np.sqrt(w2)) / (2 * np.pi)
    assert f[0] == pytest.approx(EB_FREQUENCY_HZ, rel=0.03)
    assert f[1] == pytest.approx(f[0], rel=1e-9)  # two bending planes


def test_first_bending_frequency_in_time_domain() -> None:
    plant, _ = _plucked(0.01)  # ~0.85 mm: small amplitude
    xs = []
    for _ in range(2000):  # 2 s at the default step
        xs.append(plant.step(_bias(3)).tracker_pos[0])
    x = np.array(xs)
    t = (np.arange(x.size) + 1) * plant.dt_s
    up = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))
    tc = t[up] - x[up] * plant.dt_s / (x[up + 1] - x[up])  # interpolated upward crossings
    f = (len(tc) - 1) / (tc[-1] - tc[0])
    assert f == pytest.approx(EB_FREQUENCY_HZ, rel=0.03)


def test_energy_conserved_over_10_s_undamped() -> None:
    plant, _ = _plucked(1.0)  # the 85 mm self-weight shape, released without gravity
    e0 = plant.energy().total
    assert plant.energy().kinetic == 0.0 and e0 > 0.3
    worst, kmax = 0.0, 0.0
    for i in range(10000):
        plant.step(_bias(3))
        if i % 50 == 0:
            en = plant.energy()
            worst = max(worst, abs(en.total - e0) / e0)
            kmax = max(kmax, en.kinetic)
    assert plant.time_s == pytest.approx(10.0)
    assert kmax > 0.5 * e0  # it really oscillated
    assert worst < 0.005


def test_energy_with_gravity_conserved_undamped() -> None:
    """Gravity force and potential are consistent: a swinging hanging arm keeps its energy."""
    side = Plant(PlantConfig(n_modules=3, rod=RodParams(gravity_m_s2=(4.0, 0.0, 9.0))))
    plant = Plant(PlantConfig(n_modules=3, rod=RodParams(damping_pa_s=0.0)))
    plant.reset(q=side.static_equilibrium(_bias(3)))  # a smooth bent shape, then hanging
    e0 = plant.energy().total
    worst, kmax = 0.0, 0.0
    for i in range(2000):
        plant.step(_bias(3))
        if i % 20 == 0:
            en = plant.energy()
            worst = max(worst, abs(en.total - e0))
            kmax = max(kmax, en.kinetic)
    assert kmax > 0.02  # [J]: it swings
    assert worst < 0.005 * kmax


def test_hanging_arm_settles() -> None:
    plant = Plant(PlantConfig(n_modules=5))
    rod = plant.model.rod
    total = 5 * rod.length_m
    expected = total + rod.density_kg_m3 * params.GRAVITY_M_S2 * total**2 / (2 * rod.young_pa)
    plant.reset()  # straight at rest length: not yet stretched by its weight
    for _ in range(600):
        r = plant.step(_bias(5))
    assert r.tracker_pos[2] == pytest.approx(expected, abs=2e-6)
    assert np.max(np.abs(plant.v)) < 1e-3
    # released bent, it swings and its mechanical energy only decreases
    plant.reset(cc=np.tile([[1.0, 0.0, 0.205]], (5, 1)))
    last = plant.energy().total
    for _ in range(20):
        for _ in range(50):
            plant.step(_bias(5))
        now = plant.energy().total
        assert now < last
        last = now


def test_upright_arm_is_supported() -> None:
    plant = Plant(PlantConfig(n_modules=3, rod=RodParams(gravity_m_s2=UPRIGHT)))
    plant.reset(equilibrium=True)
    rod = plant.model.rod
    total = 3 * rod.length_m
    expected = total - rod.density_kg_m3 * params.GRAVITY_M_S2 * total**2 / (2 * rod.young_pa)
    assert plant.ground_truth().frame_pos[-1, 2] == pytest.approx(expected, rel=1e-6)
    # a small lean recovers (the arm is below its self-buckling length of ~1.2 m)
    q0 = plant.q.copy()
    q0[plant.model.coordinate(0, 0)] = 0.05
    plant.reset(q=q0)
    for _ in range(1500):
        r = plant.step(_bias(3))
    assert np.hypot(*r.tracker_pos[:2]) < 5e-3


def test_integrator_is_second_order_with_mass_extrapolation() -> None:
    """Tip error after 0.3 s of a damped swing under gravity vs a 0.125 ms reference."""

    def tip(dt: float, extrapolate: bool = True) -> np.ndarray:
        integ = IntegratorParams(dt_s=dt, extrapolate_mass=extrapolate)
        cfg = PlantConfig(n_modules=2, integrator=integ)
        plant = Plant(cfg)
        plant.reset(cc=np.array([[2.0, 0.3, 0.205], [1.0, 0.0, 0.205]]))
        for _ in range(round(0.3 / dt)):
            r = plant.step(_bias(2))
        return r.tracker_pos

    ref = tip(0.125e-3)
    e4, e2 = (np.linalg.norm(tip(dt) - ref) for dt in (4e-3, 2e-3))
    assert e2 < 1e-4
    assert e4 / e2 > 3.5  # 4 for second order
    # the default holds M over the step: first order in M's variation, still small
    assert np.linalg.norm(tip(1e-3, extrapolate=False) - ref) < 3e-5


def test_violent_actuation_stays_bounded_at_1_ms() -> None:
    """8 modules, random full-range pressure steps every 0.25 s, default settings."""
    plant = Plant(PlantConfig(n_modules=8))
    plant.reset()
    rng = np.random.default_rng(0)
    for i in range(1500):
        if i % 250 == 0:
            p = rng.uniform(params.P_MIN_PA, params.P_MAX_PA, (8, 3))
        r = plant.step(p)
    assert np.all(np.isfinite(plant.q)) and np.max(np.abs(plant.q)) < 10.0
    assert np.linalg.norm(r.tracker_pos) < 8 * params.MODULE_LENGTH_M * 1.2
