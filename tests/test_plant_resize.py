"""Modules bolted onto or taken off the tip of a running plant (Plant.resized, issue 19): the
arm that stays keeps its state exactly, an added module starts straight at the old tip's pose
and velocity, and the plant steps on."""

from __future__ import annotations

import numpy as np
import pytest

from host.plant.plant import Plant, PlantConfig
from host.plant.sensors import ChannelSpec, SensorConfig


def _bent(n: int, kernel: str = "numpy", sensors: SensorConfig | None = None) -> Plant:
    """A hanging plant of n modules, 0.3 s into a bending command (moving)."""
    plant = Plant(PlantConfig(n_modules=n, kernel=kernel,
                              sensors=sensors if sensors is not None else SensorConfig()))
    plant.reset(equilibrium=True)
    cmd = np.full((n, 3), 3.0e5)
    cmd[:, 0] = 9.0e5
    for _ in range(300):
        plant.step(cmd)
    return plant


def _tip_velocity(plant: Plant, module: int) -> np.ndarray:
    """Velocity [m/s] of module ``module``'s (1-based) tip, by a finite difference of the
    frames along the strain rates."""
    h = 1e-7
    pos0 = plant.integrator.frames_at(plant.q, plant.v).pos[plant.model.tip_nodes[module - 1]]
    q1 = plant.q + h * plant.v
    pos1 = plant.integrator.frames_at(q1, plant.v).pos[plant.model.tip_nodes[module - 1]]
    return (pos1 - pos0) / h


@pytest.mark.parametrize("kernel", ["numpy", "c"])
def test_an_added_module_starts_straight_at_the_old_tips_pose_and_velocity(kernel: str) -> None:
    old = _bent(3, kernel)
    before = old.ground_truth()
    assert np.linalg.norm(_tip_velocity(old, 3)) > 0.05  # the tip is moving
    new, readings = old.resized(4)
    after = new.ground_truth()
    np.testing.assert_allclose(after.frame_pos[:4], before.frame_pos, atol=1e-12)
    np.testing.assert_allclose(after.frame_rot[:4], before.frame_rot, atol=1e-12)
    length = new.model.rod.length_m
    np.testing.assert_allclose(after.frame_pos[4],
                               before.frame_pos[3] + before.frame_rot[3] @ [0, 0, length],
                               atol=1e-12)
    np.testing.assert_allclose(after.frame_rot[4], before.frame_rot[3], atol=1e-12)
    np.testing.assert_allclose(after.cc[3], [0.0, after.cc[3][1], length], atol=1e-12)
    np.testing.assert_array_equal(new.v[-new.model.nm:], 0.0)
    np.testing.assert_allclose(_tip_velocity(new, 3), _tip_velocity(old, 3), atol=1e-6)
    np.testing.assert_array_equal(new.pressures_Pa[:3], old.pressures_Pa)
    np.testing.assert_array_equal(new.pressures_Pa[3], new.config.chambers.p_bias_pa)
    assert (new.time_s, new.steps, new.kernel) == (old.time_s, old.steps, kernel)
    np.testing.assert_allclose(readings.module_pos[:3], before.rel_pos, atol=1e-12)
    np.testing.assert_allclose(readings.tracker_pos, after.frame_pos[4], atol=1e-12)
    cmd = np.full((4, 3), 3.0e5)
    for _ in range(200):
        new.step(cmd)
    assert new.steps == old.steps + 200 and np.all(np.isfinite(new.q))


def test_taking_the_tip_module_off_keeps_the_rest_of_the_arm_exactly() -> None:
    old = _bent(4)
    before = old.ground_truth()
    new, readings = old.resized(3)
    after = new.ground_truth()
    np.testing.assert_allclose(after.frame_pos, before.frame_pos[:4], atol=1e-12)
    np.testing.assert_allclose(after.cc, before.cc[:3], atol=1e-12)
    np.testing.assert_array_equal(new.q, old.q[:new.model.n])
    np.testing.assert_array_equal(new.v, old.v[:new.model.n])
    np.testing.assert_allclose(readings.tracker_pos, before.frame_pos[3], atol=1e-12)
    np.testing.assert_allclose(new.sensors.frames.psi, old.sensors.frames.psi[:4])


def test_noisy_sensors_go_on_with_their_stream_and_the_kept_modules_biases() -> None:
    noisy = SensorConfig(module=ChannelSpec(bias=1e-3, noise=1e-4),
                         imu=ChannelSpec(bias=0.05), tracker=ChannelSpec(bias=1e-3),
                         tracker_latency_s=0.01)
    old = _bent(3, sensors=noisy)
    new, _ = old.resized(4)
    assert new.rng is old.rng
    for key in ("module_pos", "imu"):
        np.testing.assert_array_equal(new.sensors._bias[key][:3], old.sensors._bias[key])
        assert np.all(new.sensors._bias[key][3] != 0.0)  # the new module's own bias
    np.testing.assert_array_equal(new.sensors._bias["tracker_pos"],
                                  old.sensors._bias["tracker_pos"])
    r = new.step(np.full((4, 3), 3.0e5))  # the held tracker sample until a new one arrives
    assert r.tracker_time_s <= new.time_s


def test_a_bad_module_count_is_named() -> None:
    with pytest.raises(ValueError, match="n_modules must be an integer >= 1, got 0"):
        _bent(2).resized(0)
