"""Plant interface: bad input, clamping, divergence detection, sensors (noise, rate, latency)."""

from __future__ import annotations

import numpy as np
import pytest

from firmware import params
from host.plant import (
    ChannelSpec,
    DivergenceError,
    IntegratorParams,
    Plant,
    PlantConfig,
    RodParams,
    SensorConfig,
)

BIAS = params.P_BIAS_PA


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"length_m": -0.2}, "length_m"),
        ({"young_pa": 0.0}, "young_pa"),
        ({"density_kg_m3": float("nan")}, "density_kg_m3"),
        ({"poisson": 0.7}, "poisson"),
        ({"damping_pa_s": -1.0}, "damping_pa_s"),
        ({"gravity_m_s2": (0.0, float("inf"), 0.0)}, "gravity_m_s2"),
    ],
)
def test_non_physical_parameters_are_rejected(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        RodParams(**kwargs)


def test_bad_configuration_is_rejected() -> None:
    with pytest.raises(ValueError, match="n_modules"):
        Plant(PlantConfig(n_modules=0))
    with pytest.raises(ValueError, match="dt_s"):
        IntegratorParams(dt_s=0.0)
    with pytest.raises(ValueError, match="rate_hz"):
        ChannelSpec(rate_hz=-1.0)
    with pytest.raises(ValueError, match="frames"):
        SensorConfig(frames="world")


def test_bad_pressures_raise_and_out_of_range_are_clamped() -> None:
    plant = Plant(PlantConfig(n_modules=2))
    plant.reset()
    p = np.full((2, 3), BIAS)
    p[1, 2] = np.nan
    with pytest.raises(ValueError, match=r"pressures_Pa\[1, 2\]"):
        plant.step(p)
    with pytest.raises(ValueError, match="shape"):
        plant.step(np.full((3, 3), BIAS))
    assert plant.steps == 0 and np.all(np.isfinite(plant.q))
    p = np.full((2, 3), BIAS)
    p[0, 0] = 1e9
    p[0, 1] = -5.0
    r = plant.step(p)
    assert r.clamped
    assert np.all(r.pressures_Pa <= params.P_MAX_PA) and np.all(r.pressures_Pa >= params.P_MIN_PA)
    assert not plant.step(np.full((2, 3), BIAS)).clamped


def test_valves_are_first_order() -> None:
    plant = Plant(PlantConfig(n_modules=1))
    plant.reset()
    target = np.full((1, 3), BIAS + 1e6)
    tau = params.VALVE_TIME_CONSTANT_S
    n = round(tau / plant.dt_s)
    for _ in range(n):
        r = plant.step(target)
    assert r.pressures_Pa[0, 0] == pytest.approx(BIAS + 1e6 * (1 - np.exp(-1.0)), rel=1e-9)


def test_divergence_is_detected_and_the_state_kept() -> None:
    plant = Plant(PlantConfig(n_modules=2))
    v = np.zeros(plant.model.n)
    v[plant.model.coordinate(1, 5)] = 1e5  # stretch rate 1e5 /s: far beyond the material
    plant.reset(v=v)
    q_before = plant.q.copy()
    with pytest.raises(DivergenceError, match="diverged at t = 0.000000 s"):
        plant.step(np.full((2, 3), BIAS))
    assert np.array_equal(plant.q, q_before) and plant.steps == 0
    with pytest.raises(ValueError, match="q must be finite"):
        plant.reset(q=np.full(plant.model.n, np.nan))


def test_imu_reads_gravity_in_each_module_base_frame() -> None:
    cc = np.array([[2.0, 0.4, 0.205], [1.0, -0.3, 0.205], [0.5, 0.0, 0.205]])
    plant = Plant(PlantConfig(n_modules=3))
    r = plant.reset(cc=cc)
    gt = plant.ground_truth()
    g = np.array([0.0, 0.0, params.GRAVITY_M_S2])
    for i in range(3):
        assert np.allclose(r.imu_gravity[i], gt.frame_rot[i].T @ g, atol=1e-12)
    assert np.allclose(r.imu_gravity[0], g)
    assert np.allclose(r.tracker_rot, gt.frame_rot[-1]) and np.allclose(
        r.tracker_pos, gt.frame_pos[-1]
    )


def test_sensor_noise_is_seeded_and_quantised() -> None:
    spec = ChannelSpec(noise=1e-3, quantum=1e-4, rot_noise_rad=1e-2)
    cfg = PlantConfig(n_modules=2, sensors=SensorConfig(module=spec), seed=7)
    a = Plant(cfg).reset()
    b = Plant(cfg).reset()
    c = Plant(PlantConfig(n_modules=2, sensors=SensorConfig(module=spec), seed=8)).reset()
    assert np.array_equal(a.module_pos, b.module_pos) and not np.array_equal(
        a.module_pos, c.module_pos
    )
    assert np.allclose(a.module_pos / 1e-4, np.round(a.module_pos / 1e-4), atol=1e-6)
    err = a.module_pos - np.array([0.0, 0.0, params.MODULE_LENGTH_M])
    assert 0 < np.max(np.abs(err)) < 6e-3
    assert not np.allclose(a.module_rot, np.eye(3))


def test_tracker_rate_and_latency() -> None:
    sensors = SensorConfig(tracker=ChannelSpec(rate_hz=100.0), tracker_latency_s=0.02)
    plant = Plant(PlantConfig(n_modules=2, sensors=sensors))
    plant.reset(cc=np.array([[2.0, 0.0, 0.205], [2.0, 0.0, 0.205]]))  # it swings from here
    history = {0: plant.ground_truth().frame_pos[-1]}
    fresh_times = []
    for _ in range(100):
        r = plant.step(np.full((2, 3), BIAS))
        history[plant.steps] = plant.ground_truth().frame_pos[-1]
        if r.tracker_fresh:
            fresh_times.append(r.time_s)
            assert r.time_s - r.tracker_time_s == pytest.approx(0.02)
            assert np.allclose(r.tracker_pos, history[round(r.tracker_time_s / plant.dt_s)])
    assert np.allclose(np.diff(fresh_times), 0.01)
    assert fresh_times[0] == pytest.approx(0.02)


def test_module_sensor_rate_holds_samples() -> None:
    sensors = SensorConfig(module=ChannelSpec(rate_hz=250.0))
    plant = Plant(PlantConfig(n_modules=1, sensors=sensors))
    plant.reset(cc=np.array([[2.0, 0.0, 0.205]]))
    fresh = []
    for _ in range(12):
        fresh.append(plant.step(np.full((1, 3), BIAS)).module_fresh)
    assert fresh == [False, False, False, True] * 3


def test_material_frames_option_and_realistic_preset() -> None:
    cc = np.array([[2.0, 0.7, 0.205]])
    mat = Plant(PlantConfig(n_modules=1, sensors=SensorConfig(frames="material"))).reset(cc=cc)
    conv = Plant(PlantConfig(n_modules=1)).reset(cc=cc)
    rz = np.array([[np.cos(0.7), -np.sin(0.7), 0.0], [np.sin(0.7), np.cos(0.7), 0.0], [0, 0, 1]])
    assert np.allclose(mat.module_rot[0], conv.module_rot[0] @ rz.T, atol=1e-12)  # torsion-free
    assert np.allclose(mat.module_pos, conv.module_pos)
    plant = Plant(PlantConfig(n_modules=3, sensors=SensorConfig.realistic(), seed=3))
    plant.reset()
    fresh = [plant.step(np.full((3, 3), BIAS)).tracker_fresh for _ in range(40)]
    assert sum(fresh) == 4  # samples at 0, 10, 20, 30 ms delivered 10 ms late, up to t = 40 ms
