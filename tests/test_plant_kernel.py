"""The compiled plant kernel (host/plant/kernel_c/) against the numpy plant, its reference.

Open loop under the same pressure sequence (the bending direction turning ever faster, the
moment and the axial force swelling and shrinking): the tip trajectories of the two kernels stay
within 1e-9 m over 10 simulated s at 1 ms for 3 and 5 modules (measured: 1e-15 m and 4e-14 m;
the numpy reference takes ~17 s per run here). Also: the model evaluation (frames, M, F) at
random states through both branches of the coefficient functions and for other strain bases,
the integrator's options, energy and ground truth, DivergenceError, the kernel's choice and
fallback, the closed loop's plant_kernel, and the C source under the strict warning set.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from hil_sim.closed_loop import ClosedLoop, LoopConfig
from host.plant import DivergenceError, IntegratorParams, Plant, PlantConfig
from host.plant import kernels as kernel_choice
from host.plant.actuation import ChamberActuation
from host.plant.kernel_c import build
from host.plant.kernels import KERNELS

TIP_BOUND_M = 1e-9
DT_S = 1e-3


def c_kernel_or_skip() -> None:
    """Skip where the kernel cannot be built; under CI=true fail instead."""
    try:
        build.load()
    except build.KernelBuildError as exc:
        if os.environ.get("CI") == "true":
            pytest.fail(f"C plant kernel required under CI: {exc}")
        pytest.skip(str(exc))


@pytest.fixture(autouse=True)
def _kernel() -> None:
    c_kernel_or_skip()


def pressure_sequence(n: int, steps: int) -> np.ndarray:
    """(steps, n, 3) chamber pressures [Pa]: bending moments of 2.4-6 N m whose direction turns
    at 0.4 Hz rising by 0.1 Hz/s (module i 1.3 i rad ahead), an axial force of +-40 N."""
    t = np.arange(steps) * DT_S
    angle = 2 * np.pi * (0.4 * t + 0.05 * t * t)[:, None] + 1.3 * np.arange(n)
    moment = 6.0 * (0.6 + 0.4 * np.sin(2 * np.pi * 0.23 * t))[:, None]
    axial = np.broadcast_to(40.0 * np.sin(2 * np.pi * 0.7 * t)[:, None], angle.shape)
    wrench = np.stack([moment * np.cos(angle), moment * np.sin(angle), axial], axis=-1)
    return ChamberActuation(n).pressures_for(wrench)


def plants(config: PlantConfig) -> tuple[Plant, Plant]:
    """The numpy and the C plant of one configuration."""
    c = Plant(dataclasses.replace(config, kernel="c"))
    assert c.kernel == "c"
    return Plant(dataclasses.replace(config, kernel="numpy")), c


def tips(plant: Plant, pressures: np.ndarray) -> np.ndarray:
    """Tracker tip positions (steps, 3) [m] along the sequence from the hanging straight arm."""
    plant.reset()
    return np.array([plant.step(p).tracker_pos for p in pressures])


@pytest.mark.parametrize("n", [3, 5])
def test_tip_trajectory_within_1e_9_m_over_10_s(n: int) -> None:
    pressures = pressure_sequence(n, round(10.0 / DT_S))
    ref, fast = plants(PlantConfig(n_modules=n))
    a, b = tips(ref, pressures), tips(fast, pressures)
    assert np.ptp(a, axis=0).max() > 0.25  # the arm swings, it does not sit still
    assert np.max(np.linalg.norm(a - b, axis=1)) < TIP_BOUND_M
    np.testing.assert_allclose(fast.q, ref.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.v, ref.v, rtol=0, atol=1e-7)


def random_states(plant: Plant, rng: np.random.Generator, curvature: float) -> list:
    """(q, v) pairs: bending coordinates up to +-curvature [1/m], others up to +-0.3."""
    comps = np.tile(plant.model.basis.components(), plant.n_modules)
    scale = np.where(comps < 3, curvature, 0.3)
    return [(rng.uniform(-1, 1, scale.size) * scale, rng.normal(0, 2, scale.size))
            for _ in range(4)]


@pytest.mark.parametrize("orders,n_gauss", [
    ({"bend": 1, "stretch": 0}, 2),
    ({"bend": 2, "stretch": 1, "shear": 1, "torsion": 0}, 3),
    ({"bend": 0}, 1),
])
@pytest.mark.parametrize("curvature", [2.0, 60.0])  # 60 1/m: intervals beyond 2.5 rad
def test_evaluation_equals_numpy(orders: dict, n_gauss: int, curvature: float) -> None:
    ref, fast = plants(PlantConfig(n_modules=4, orders=orders, n_gauss=n_gauss))
    rng = np.random.default_rng(7)
    for q, v in random_states(ref, rng, curvature) + [(np.zeros(ref.model.n),) * 2]:
        want = ref.model.evaluate(q, v)
        got = fast.integrator.dynamics_at(q, v)
        scale = np.abs(want.mass).max()
        np.testing.assert_allclose(got.rot, want.rot, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got.pos, want.pos, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got.mass, want.mass, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(got.force, want.force, rtol=0,
                                   atol=1e-11 * np.abs(want.force).max())
        np.testing.assert_array_equal(got.mass, got.mass.T)


@pytest.mark.parametrize("options", [
    {"evaluate_every": 3},
    {"correctors": 2},
    {"extrapolate_mass": True},
    {"damping_theta": 1.0, "dt_s": 2e-3},
])
def test_integrator_options_equal_numpy(options: dict) -> None:
    integ = IntegratorParams(**options)
    config = PlantConfig(n_modules=3, integrator=integ)
    steps = round(0.5 / integ.dt_s)
    pressures = pressure_sequence(3, steps)
    ref, fast = plants(config)
    a, b = tips(ref, pressures), tips(fast, pressures)
    assert np.max(np.linalg.norm(a - b, axis=1)) < TIP_BOUND_M


def test_energy_ground_truth_and_readings_equal() -> None:
    cc = np.array([[1.5, 0.3, 0.2], [-1.0, 0.5, 0.21], [0.7, -0.2, 0.2]])
    ref, fast = plants(PlantConfig(n_modules=3))
    pressures = pressure_sequence(3, 300)
    for plant in (ref, fast):
        plant.reset(cc=cc, v=np.linspace(-1, 1, plant.model.n))
    e0 = (ref.energy(), fast.energy())  # at the reset state: evaluated on demand
    assert e0[1].total == pytest.approx(e0[0].total, rel=1e-12)
    for p in pressures:
        r_ref, r_fast = ref.step(p), fast.step(p)
    assert r_fast.clamped == r_ref.clamped
    for name in ("module_rot", "module_pos", "imu_gravity", "tracker_rot", "tracker_pos",
                 "pressures_Pa"):
        np.testing.assert_allclose(getattr(r_fast, name), getattr(r_ref, name), atol=1e-9)
    ea, eb = ref.energy(), fast.energy()
    for name in ("kinetic", "elastic", "gravity"):
        assert getattr(eb, name) == pytest.approx(getattr(ea, name), rel=1e-9, abs=1e-12)
    ga, gb = ref.ground_truth(), fast.ground_truth()
    for f in dataclasses.fields(ga):
        np.testing.assert_allclose(getattr(gb, f.name), getattr(ga, f.name), atol=1e-9,
                                   err_msg=f.name)


def test_clamping_is_the_same() -> None:
    ref, fast = plants(PlantConfig(n_modules=2))
    command = np.array([[9e6, 4e6, -1e5], [4e6, 4e6, 4e6]])
    for plant in (ref, fast):
        plant.reset()
    assert fast.step(command).clamped and ref.step(command).clamped
    np.testing.assert_array_equal(fast.pressures_Pa, ref.pressures_Pa)


def diverging(plant: Plant, pressures: np.ndarray) -> tuple[str, int, np.ndarray]:
    """(DivergenceError's message, steps made, q) of a run that must diverge."""
    with pytest.raises(DivergenceError) as info:
        for p in pressures:
            plant.step(p)
    return str(info.value), plant.steps, plant.q.copy()


def test_divergence_beyond_the_strain_limit_is_the_same() -> None:
    config = PlantConfig(n_modules=3, integrator=IntegratorParams(strain_limit=0.1))
    pressures = pressure_sequence(3, 2000)
    results = []
    for plant in plants(config):
        plant.reset()
        results.append(diverging(plant, pressures))
    (msg_a, steps_a, q_a), (msg_b, steps_b, q_b) = results
    assert "beyond the limit" in msg_a
    assert (msg_b, steps_b) == (msg_a, steps_a)
    np.testing.assert_allclose(q_b, q_a, atol=1e-12)  # the state left at the last good step


def test_non_finite_divergence_is_the_same() -> None:
    config = PlantConfig(n_modules=2, integrator=IntegratorParams(strain_limit=1e300))
    messages = []
    for plant in plants(config):
        plant.reset(v=np.full(plant.model.n, 1e200))
        q_before = plant.q.copy()
        with np.errstate(over="ignore", invalid="ignore"):  # numpy's overflow is the point
            message, steps, q = diverging(plant, pressure_sequence(2, 5))
        assert steps == 0 and np.array_equal(q, q_before)
        plant.ground_truth()  # the plant stays usable at its last good state
        messages.append(message)
    assert messages[0] == messages[1] and "non-finite" in messages[0]


def test_bad_kernel_name_is_a_value_error() -> None:
    with pytest.raises(ValueError, match=r"PlantConfig.kernel must be one of \('numpy', 'c'\), "
                                         r"got 'fortran'"):
        PlantConfig(kernel="fortran")


def test_a_kernel_that_cannot_be_built_falls_back_or_fails_under_ci(monkeypatch, capsys) -> None:
    def no_compiler() -> None:
        raise build.KernelBuildError("no C compiler found ('cc' or gcc on PATH)")

    monkeypatch.setattr(build, "load", no_compiler)
    kernel_choice._notice.cache_clear()
    monkeypatch.setenv("CI", "false")
    plant = Plant(PlantConfig(n_modules=2, kernel="c"))
    assert plant.kernel == "numpy"
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["plant: C kernel unavailable (no C compiler found ('cc' or gcc on PATH)); "
                   "running the numpy kernel"]
    monkeypatch.setenv("CI", "true")
    with pytest.raises(build.KernelBuildError, match="no C compiler"):
        Plant(PlantConfig(n_modules=2, kernel="c"))
    assert kernel_choice.KERNELS == ("numpy", "c")


def test_the_closed_loop_runs_the_c_kernel() -> None:
    with pytest.raises(ValueError, match="plant_kernel: must be one of"):
        LoopConfig(plant_kernel="fortran").check()
    tips = {}
    for kernel in KERNELS:
        result = ClosedLoop(LoopConfig(duration_s=0.5, plant_kernel=kernel)).run()
        assert result.plant_kernel == kernel
        tips[kernel] = result.tip
    np.testing.assert_allclose(tips["c"], tips["numpy"], rtol=0, atol=1e-9)


def test_sources_are_clean_under_the_strict_warning_set(tmp_path: Path) -> None:
    compiler = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
    assert compiler is not None
    for source in build.SOURCES:
        for opt in ("-O0", "-O2", "-O3"):
            done = subprocess.run([compiler, *build.STRICT, opt, "-c", str(source), "-o",
                                   str(tmp_path / "kernel.o")], capture_output=True, text=True)
            assert done.returncode == 0, (source.name, done.stderr)
