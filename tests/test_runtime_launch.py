"""``softarm launch`` in one process: 3 modules in wall-clock time, every part in one thread
(the cooperative executor), on python-can's ``virtual`` interface (the reference path: Python
firmware, numpy plant) and on this project's ``local`` bus (the fast path: C firmware, C plant
kernel; hil_sim/runtime/localbus.py).

Rates: the plant steps every 2 ms and the nodes' dynamic task runs on each sensor sample
(500 Hz), kinematic loop and tracker 50 Hz (a 1 ms deadline is at the mercy of the scheduler
on a machine whose cores other work holds, whatever the CPU time: the default rates are
bench/bench_runtime.py's). The arm runs at ``--time-scale auto``: the launch
measures what one arm second costs on this machine now and dilates time so that the parts use
at most half of the wall time they get (hil_sim/runtime/calibrate.py); the test prints the
scale and the margin. Checked at that scale: no part missed more than 5 % of any loop's
deadlines (late or skipped), and the ground-truth tip error is below 10 mm over the last 2 s
of a 10 s run (arm time), its median there below 5 mm (the paper's target, from 194 mm away;
measured: 0.1-0.9 mm at the end of 15 s runs, 1 mm at about 7 s; the udp run checks tighter
bounds after 10 s). No skip: a machine that cannot hold the run fails it with
the figures.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from runtime_checks import (
    assert_kept_its_rates,
    launch_timeout,
    launch_until_it_holds,
    load_summary,
    timing_report,
)

from hil_sim.runtime.launch import MIN_REACHED_FRACTION

ROOT = Path(__file__).resolve().parents[1]
RATES = ["--kinematic-hz", "50", "--dynamic-hz", "500", "--plant-dt-ms", "2"]
KINEMATIC_HZ = 50.0
DURATION_S = 10.0


#: (firmware, plant kernel, interface): the reference path, and the fast path (the C nodes:
#: issue 15; the C plant kernel and period, the local bus: issue 17)
PATHS = [("python", "numpy", "virtual"), ("c", "c", "local")]


@pytest.fixture(scope="module", params=PATHS, ids=[path[0] for path in PATHS])
def launched(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
             ) -> tuple[subprocess.CompletedProcess, Path, tuple[str, str, str]]:
    """The launch on each path, its output folder and the path's (firmware, kernel,
    interface)."""
    firmware, kernel, interface = request.param

    def start(margin: float, out: Path) -> subprocess.CompletedProcess:
        proc = subprocess.run(
            [sys.executable, "-m", "hil_sim.cli", "launch", "--interface", interface,
             "--firmware", firmware, "--plant-kernel", kernel,
             "--modules", "3", "--duration", str(DURATION_S), *RATES, "--time-scale", "auto",
             "--margin", f"{margin:g}", "--tolerance-mm", "5", "--out", str(out)], cwd=ROOT,
            capture_output=True, text=True, timeout=launch_timeout(DURATION_S, margin),
            check=False)
        print(proc.stdout, proc.stderr)
        return proc

    proc, out = launch_until_it_holds(start,
                                      lambda: tmp_path_factory.mktemp(f"launch-{interface}"))
    print(timing_report(load_summary(out, proc)))
    return proc, out, request.param


def test_virtual_launch_keeps_its_rates_at_the_calibrated_scale(launched,
                                                               record_property) -> None:
    proc, out, _ = launched
    summary = json.loads((out / "summary.json").read_text())
    record_property("timing", timing_report(summary))
    assert summary["runtime"]["calibration"]["scale"] == summary["runtime"]["time_scale"]
    assert set(summary["runtime"]["missed_fraction"]) == {"PLANT", "MODULE_01", "MODULE_02",
                                                          "MODULE_03"}
    assert_kept_its_rates(summary)
    # and says so: every part reached the run's arm time, the realtime factor is about 1/S
    rt = summary["runtime"]
    print(f"arm reached {rt['arm_s']:.3f} of {rt['window_s']:g} s in {rt['window_wall_s']:.2f} "
          f"wall s: realtime factor {rt['realtime_factor']:.4f} at scale {rt['time_scale']:g}")
    assert not summary["interrupted"] and "fell behind" not in proc.stderr
    assert (rt["fell_behind"], rt["behind"], rt["suggested_time_scale"]) == (False, [], None)
    assert rt["window_s"] == DURATION_S and rt["arm_s"] >= MIN_REACHED_FRACTION * DURATION_S
    assert set(rt["parts"]) == set(rt["missed_fraction"])
    assert all(p["reached_fraction"] >= MIN_REACHED_FRACTION for p in rt["parts"].values())
    assert summary["realtime_factor"] == rt["realtime_factor"]
    assert 0.95 <= rt["realtime_factor"] * rt["time_scale"] <= 1.001


def test_virtual_launch_converges(launched) -> None:
    proc, out, _ = launched
    h = np.load(out / "plant_history.npz")
    t = h["t"] - h["t"][0]
    err = h["tip_error"]
    last = err[t >= t[-1] - 2.0]
    assert last.max() < 10e-3 and float(np.median(last)) < 5e-3, \
        f"tip error over the last 2 s: max {last.max() * 1e3:.2f} mm"
    assert proc.returncode == 0, proc.stdout


def test_virtual_launch_writes_what_run_writes(launched) -> None:
    """summary.json (the same fields as softarm run, plus runtime), bus logs, figures."""
    proc, out, (firmware, kernel, interface) = launched
    summary = json.loads((out / "summary.json").read_text())
    for key in ("final_tip_error_m", "time_to_1mm_s", "final_q", "shape_residual", "bus_load",
                "nodes", "realtime_factor", "runtime"):
        assert key in summary
    assert summary["runtime"]["interface"] == interface and not summary["runtime"]["processes"]
    assert (summary["firmware"], summary["plant_kernel"]) == (firmware, kernel)
    for name in ("arm.log", "arm.blf", "arm.asc", "q_components.png", "tip_error.png",
                 "shape_3d.png"):
        assert (out / name).stat().st_size > 0, name
    # every module's tip frames on the logged arm bus, at about 50 Hz
    assert all(summary["nodes"][f"MODULE_0{i}"]["sent"] > 0.8 * KINEMATIC_HZ * DURATION_S * 1.1
               for i in (1, 2, 3))
    loops = summary["runtime"]["loops"]
    assert set(loops) == {"MODULE_01", "MODULE_02", "MODULE_03", "PLANT"}
    assert all("jitter_p99_us" in loops[f"MODULE_0{i}"]["loops"]["kinematic"] for i in (1, 2, 3))
