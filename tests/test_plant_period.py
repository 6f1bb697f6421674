"""The plant's whole period in C (host/plant/kernel_c/period.py) against the same C kernel
stepped with the numpy actuation and sensors around it: the same readings, the same errors."""

from __future__ import annotations

import numpy as np
import pytest

from host.plant.integrator import DivergenceError
from host.plant.kernel_c.period import applies
from host.plant.plant import Plant, PlantConfig
from host.plant.sensors import ChannelSpec, SensorConfig

#: the module channel sampled at the plant rate: the same readings as every step, but the
#: sensors then run in numpy (the period does not apply)
EVERY_MS = ChannelSpec(rate_hz=1000.0)


def _commands(n: int, k: int) -> np.ndarray:
    """A pressure command (n, 3) [Pa] at step k that bends each module its own way and,
    every 400 steps, asks one chamber beyond the limit (clamped)."""
    phase = np.arange(3 * n).reshape(n, 3)
    cmd = 5.0e5 + 1.0e5 * (phase % 7) + 4.0e5 * np.sin(0.004 * k + phase)
    if k % 400 == 0:
        cmd[k % n, k % 3] = 9.5e6
    return cmd


def _pair(n: int, frames: str) -> tuple[Plant, Plant]:
    """(period plant, reference plant) on the C kernel, both at the hanging equilibrium."""
    fast = Plant(PlantConfig(n_modules=n, kernel="c", sensors=SensorConfig(frames=frames)))
    ref = Plant(PlantConfig(n_modules=n, kernel="c",
                            sensors=SensorConfig(module=EVERY_MS, frames=frames)))
    if fast.kernel != "c":
        pytest.skip("the C plant kernel cannot be built here")
    assert fast._period is not None and ref._period is None
    fast.reset(equilibrium=True)
    ref.reset(equilibrium=True)
    return fast, ref


@pytest.mark.parametrize(("n", "frames"), [(3, "convention"), (5, "convention"),
                                           (3, "material")])
def test_period_readings_equal_the_numpy_sensors_over_two_seconds(n: int, frames: str) -> None:
    fast, ref = _pair(n, frames)
    clamped = 0
    for k in range(2000):
        a, b = fast.step(_commands(n, k)), ref.step(_commands(n, k))
        assert a.time_s == b.time_s and a.clamped == b.clamped
        clamped += a.clamped
        for name in ("module_rot", "module_pos", "imu_gravity", "tracker_rot", "tracker_pos"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-12,
                                       err_msg=f"{name} at step {k}")
        np.testing.assert_array_equal(a.pressures_Pa, b.pressures_Pa)
        assert (a.module_fresh, a.imu_fresh, a.tracker_fresh) == (True, True, True)
        assert a.tracker_time_s == b.tracker_time_s
    assert clamped == 5
    np.testing.assert_allclose(fast.sensors.frames.psi, ref.sensors.frames.psi, atol=1e-12)
    np.testing.assert_allclose(fast.ground_truth().cc, ref.ground_truth().cc, atol=1e-12)
    if frames == "convention":
        assert np.ptp(fast.sensors.frames.psi) > 0.1  # the twists moved: the test saw them


def test_period_applies_only_where_readings_need_nothing_but_the_frames() -> None:
    assert applies(SensorConfig())
    assert applies(SensorConfig(frames="material"))
    assert not applies(SensorConfig.realistic())
    assert not applies(SensorConfig(module=EVERY_MS))
    assert not applies(SensorConfig(imu=ChannelSpec(noise=0.01)))
    assert not applies(SensorConfig(tracker_latency_s=0.01))
    assert Plant(PlantConfig(n_modules=2, kernel="numpy"))._period is None


def _state(plant: Plant) -> tuple:
    return (plant.q.copy(), plant.v.copy(), plant.pressures_Pa.copy(),
            plant.sensors.frames.psi.copy(), plant.time_s, plant.steps)


def _assert_unchanged(plant: Plant, before: tuple) -> None:
    after = _state(plant)
    for x, y in zip(before, after, strict=True):
        np.testing.assert_array_equal(x, y)


def test_a_non_finite_or_misshapen_command_is_named_and_changes_nothing() -> None:
    fast, _ = _pair(3, "convention")
    for k in range(50):
        fast.step(_commands(3, k))
    before = _state(fast)
    bad = _commands(3, 50)
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"pressures_Pa\[2, 1\] is not finite"):
        fast.step(bad)
    _assert_unchanged(fast, before)
    with pytest.raises(ValueError, match=r"must have shape \(3, 3\)"):
        fast.step(np.zeros(3))
    _assert_unchanged(fast, before)
    fast.step(_commands(3, 50))  # and the plant steps on
    assert fast.steps == before[-1] + 1


def test_a_diverging_period_raises_and_leaves_the_state_at_the_last_good_step() -> None:
    fast, _ = _pair(3, "convention")
    for k in range(20):
        fast.step(_commands(3, k))
    before = _state(fast)
    integrator = fast.integrator
    integrator._const["limit"][:] = 1e-6  # the kernel's divergence limit, shrunk in place
    integrator._limit = integrator._const["limit"]
    with pytest.raises(DivergenceError, match="beyond the limit"):
        fast.step(_commands(3, 20))
    _assert_unchanged(fast, before)
