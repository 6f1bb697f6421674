"""The whole arm in the loop (firmware nodes, GVS plant, modelled CAN bus), simulated time.

The bars of issue 5: every paper scenario reaches < 1 mm with its shape property; 30 % loss
plus 10 +- 5 ms latency still < 1 mm; a middle module dropped for 1 s is flagged within three
kinematic periods, the tip stays within 5 cm, and the arm is back below 1 mm within 5 s; the
same seed gives a byte-identical bus log and a different seed a different one.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest
from loop_paths import REFERENCE, fast

from firmware import frames
from hil_sim.closed_loop import ClosedLoop, LoopConfig
from hil_sim.faults import Latency
from hil_sim.scenario import config_from_tables, load_scenario
from hil_sim.summary import shape_residual, summarize
from host.bus.logger import BusLogger
from host.reference.kinematics import position

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
PAPER = sorted(p.name for p in SCENARIOS.glob("*.toml")  # hotplug: test_hotplug.py, long
               if not p.name.startswith(("fault_", "hotplug_", "long_")))  # test_long_arms.py
#: the scenario that also runs on the reference path (Python firmware, numpy plant)
REFERENCE_SCENARIO = "paper_3_consensus.toml"


def run_file(name: str, path: dict[str, str] | None = None, **changes
             ) -> tuple[LoopConfig, object]:
    """Scenario ``name`` with ``changes``, on the fast path (tests/loop_paths.py) unless
    ``path`` names the firmware and plant kernel."""
    cfg, _ = load_scenario(SCENARIOS / name)
    cfg = dataclasses.replace(cfg, **(fast() if path is None else path), **changes)
    return cfg, ClosedLoop(cfg).run()


@pytest.mark.parametrize(("name", "path"), [*((name, "fast") for name in PAPER),
                                            (REFERENCE_SCENARIO, "reference")])
def test_paper_scenarios_reach_the_target_with_their_shape(name: str, path: str):
    cfg, result = run_file(name, REFERENCE if path == "reference" else None)
    summary = summarize(result)
    print(f"{name} ({cfg.firmware} firmware, {result.plant_kernel} plant): "
          f"{result.final_error * 1e3:.3f} mm, 1 mm at {result.time_to(1e-3):.2f} s, "
          f"shape residual {summary['shape_residual']:.2e} (planned "
          f"{summary['shape_residual_planned']:.2e}), pressures "
          f"{summary['min_pressure_kpa']:.0f}..{summary['max_pressure_kpa']:.0f} kPa, "
          f"realtime x{result.realtime_factor:.2f}")
    assert result.final_error < 1e-3
    q = result.q[-1]
    # the property on the real (GVS) arm's local tip positions, within 0.5 mm (Formation:
    # relative positions equal the references'); the followers copy the leader's measured tip
    assert shape_residual(cfg.strategy, q, cfg.p_ref) < 0.5e-3
    assert np.all(result.states[-1] == 2)  # every node RUNNING


def test_loss_and_latency_still_reach_the_target():
    cfg, result = run_file("fault_loss30_latency10.toml")
    assert cfg.loss == 0.3 and cfg.latency_ms == 10.0 and cfg.jitter_ms == 5.0
    lost = sum(n["rx_lost"] for n in result.node_stats.values())
    print(f"30 % loss + 10 +- 5 ms: {result.final_error * 1e3:.3f} mm, "
          f"1 mm at {result.time_to(1e-3):.2f} s, {lost} frame receptions lost")
    assert lost > 0.2 * result.arm_stats["frames"]  # the loss really happened
    assert result.final_error < 1e-3


def sensor_to_valve_delay(modules: int, latency_ms: float, jitter_ms: float) -> list[Latency]:
    """HIL-channel delay: sensor frames ``latency_ms`` late, pressure commands uniformly
    0..2 ``jitter_ms`` late (bench/sweep_delay.py's default model)."""
    return [Latency(latency_s=latency_ms / 1e3, channel="hil",
                    receivers=frozenset(frames.module_node(i) for i in range(1, modules + 1))),
            Latency(latency_s=jitter_ms / 1e3, jitter_s=jitter_ms / 1e3, channel="hil",
                    receivers=frozenset([frames.PLANT]))]


@pytest.mark.parametrize(("latency_ms", "periods"), [(5.0, (20, 2, 2)), (2.0, (10, 1, 1))])
def test_dynamic_loop_tolerates_sensor_to_valve_delay(latency_ms: float,
                                                      periods: tuple[int, int, int]):
    """5 ms (at the wall-clock runtime's 20/2/2 ms periods) and 2 ms (at the default 10/1/1)
    of sensor latency plus 1 +- 1 ms of command jitter: the arm still ends below 1 mm (the
    first design's gains lost the arm at 2 ms, docs/dynamic_control.md)."""
    kin, dyn, plant = periods
    cfg, _ = load_scenario(SCENARIOS / "paper_3_consensus.toml")
    cfg = dataclasses.replace(cfg, duration_s=10.0, kinematic_period_ms=kin,
                              tracker_period_ms=kin, dynamic_period_ms=dyn, plant_dt_ms=plant,
                              faults=sensor_to_valve_delay(cfg.modules, latency_ms, 1.0),
                              **fast())
    result = ClosedLoop(cfg).run()
    late = result.t >= 8.0
    print(f"{latency_ms} ms at {periods}: {result.final_error * 1e3:.3f} mm, 1 mm at "
          f"{result.time_to(1e-3):.2f} s, max over the last 2 s "
          f"{result.tip_error[late].max() * 1e3:.3f} mm")
    assert result.final_error < 1e-3
    assert float(result.tip_error[late].max()) < 2e-3  # settled, not passing through
    assert np.all(result.states[-1] == 2)  # every node RUNNING (no sensor FAULT)


def test_middle_module_dropout_is_flagged_bounded_and_recovered():
    cfg, result = run_file("fault_middle_dropout.toml", record_period_ms=5)
    fault = cfg.faults[0]
    t = result.t
    start, end = fault.start_s, fault.end_s
    # both neighbours (path graph) flag the dropped module within three kinematic periods
    for module in (1, 3):
        flagged = t[(t >= start) & (result.stale[:, module - 1] > 0)]
        assert flagged.size > 0
        delay = flagged[0] - start
        print(f"module {module} flagged the dropout after {delay * 1e3:.1f} ms")
        assert delay <= 3 * cfg.kinematic_period_ms / 1e3
    during = (t >= start) & (t <= end + 0.5)
    excursion = float(result.tip_error[during].max())
    print(f"tip excursion during the dropout {excursion * 1e3:.1f} mm")
    assert excursion < 0.05
    after = t >= end + 5.0
    assert after.any() and float(result.tip_error[after].max()) < 1e-3
    assert result.states[-1, 1] == 2  # the restarted module rejoined (RUNNING)


def test_tracker_dropout_holds_and_recovers():
    cfg, result = run_file("fault_tracker_dropout.toml")
    fault = cfg.faults[0]
    during = (result.t > fault.start_s + 0.1) & (result.t < fault.end_s)
    held = result.q_cmd[during, -1]
    print(f"leader plan drift while the tracker was silent: {np.ptp(held, axis=0)}")
    assert result.final_error < 1e-3


def logged_run(seed: int, out: pathlib.Path) -> bytes:
    cfg = LoopConfig(duration_s=1.5, seed=seed, loss=0.2, latency_ms=2.0, jitter_ms=1.0)
    path = out / f"seed{seed}-{len(list(out.iterdir()))}.log"
    logger = BusLogger(None, [path], quiet=True, channel_map={"arm": 0})
    ClosedLoop(cfg, tap=logger.handle).run()
    logger.close()
    return path.read_bytes()


def test_same_seed_gives_a_byte_identical_bus_log(tmp_path: pathlib.Path):
    first = logged_run(7, tmp_path)
    again = logged_run(7, tmp_path)
    other = logged_run(8, tmp_path)
    assert len(first) > 10000
    assert first == again
    assert first != other


def test_formation_reference_positions_are_feasible_shapes():
    cfg, _ = load_scenario(SCENARIOS / "paper_3_formation.toml")
    from host.reference.kinematics import inverse_kinematics_position, tip_position

    q = inverse_kinematics_position(cfg.p_ref, np.zeros(3))
    assert np.allclose(position(q), cfg.p_ref)
    assert np.linalg.norm(tip_position(q) - np.array(cfg.target)) < 2e-5  # p_ref rounded to 1 um


@pytest.mark.parametrize(
    ("args", "field"),
    [
        (["--modules", "0"], "--modules"),
        (["--loss", "1.5"], "--loss"),
        (["--target", "1,2"], "--target"),
        (["--duration", "-1"], "--duration"),
        (["--bitrate", "123"], "--bitrate"),
    ],
)
def test_run_bad_options_exit_2_naming_the_field(args: list[str], field: str, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "hil_sim.cli", "run", *args, "--out",
                           str(tmp_path), "--quiet"], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)
    assert proc.returncode == 2, proc.stderr
    assert field in proc.stderr
    assert "Traceback" not in proc.stderr


def test_bad_scenario_files_are_rejected_by_field(tmp_path: pathlib.Path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[run]\nmodules = 3\nspeed = 2\n')
    with pytest.raises(ValueError, match="speed"):
        load_scenario(bad)
    with pytest.raises(ValueError, match="faults"):
        config_from_tables({"run": {}, "faults": [{"type": "NoSuchFault"}]})
    with pytest.raises(ValueError, match="kp_scale"):
        config_from_tables({"run": {}, "dynamic": {"kp_scale": -1.0}})
    proc = subprocess.run([sys.executable, "-m", "hil_sim.cli", "run", str(bad), "--quiet",
                           "--out", str(tmp_path)], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)
    assert proc.returncode == 2 and "speed" in proc.stderr


def test_run_writes_logs_that_the_report_passes(tmp_path: pathlib.Path):
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "hil_sim.cli", "run", "--duration", "2",
                           "--quiet", "--no-figures", "--out", str(out)], capture_output=True,
                          text=True, timeout=600, cwd=ROOT)
    assert proc.returncode in (0, 1), proc.stderr  # 2 s is too short to reach 1 mm
    summary = json.loads((out / "summary.json").read_text())
    for key in ("final_tip_error_m", "time_to_1mm_s", "final_q", "shape_residual", "bus_load",
                "nodes", "realtime_factor"):
        assert key in summary
    assert {p.name for p in out.iterdir()} >= {"arm.log", "arm.blf", "arm.asc", "summary.json"}
    report = subprocess.run([sys.executable, "-m", "hil_sim.cli", "report", str(out / "arm.log"),
                             "--dbc", str(ROOT / "dbc" / "softarm.dbc")], capture_output=True,
                            text=True, timeout=300, cwd=ROOT)
    print(report.stdout[-1500:])
    assert report.returncode == 0, report.stdout + report.stderr
