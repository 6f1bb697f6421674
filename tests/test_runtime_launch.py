"""``softarm launch`` on python-can's ``virtual`` interface: 3 modules in wall-clock time, every
part in one thread (the cooperative executor).

Rates: the plant steps every 2 ms and the nodes' dynamic task runs on each sensor sample
(500 Hz), kinematic loop and tracker 50 Hz: one plant step costs 0.3-0.8 ms of CPU on this
shared 2-core machine, and the executor's load at these rates is ~0.7. Tolerance: the
ground-truth tip error is below 10 mm over the last 2 s of a 15 s run, and its median there
below 5 mm (the paper's target, from 194 mm away; measured: 0.1-0.9 mm at the end, with the
plant late for 8-27 % of its steps, from the machine's own 50-150 ms stalls and other jobs).
The convergence check needs the machine to have given the executor some real time: if the
plant was late for more than MAX_LATE of its steps (a machine busy with other jobs), the test
is skipped with the measured figures instead (the launch itself is checked either way).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
RATES = ["--kinematic-hz", "50", "--dynamic-hz", "500", "--plant-dt-ms", "2"]
DURATION_S = 15.0
MAX_LATE = 0.6


@pytest.fixture(scope="module")
def launched(tmp_path_factory: pytest.TempPathFactory) -> tuple[subprocess.CompletedProcess,
                                                                Path]:
    out = tmp_path_factory.mktemp("launch-virtual")
    proc = subprocess.run(
        [sys.executable, "-m", "hil_sim.cli", "launch", "--interface", "virtual",
         "--modules", "3", "--duration", str(DURATION_S), *RATES, "--tolerance-mm", "5",
         "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=90, check=False)
    print(proc.stdout, proc.stderr)
    return proc, out


def test_virtual_launch_converges(launched) -> None:
    proc, out = launched
    plant = json.loads((out / "plant.json").read_text())["loops"]["plant"]
    missed = plant["late_steps"] + plant["skipped"]
    late = missed / max(1, plant["runs"] + missed)
    if late > MAX_LATE:
        pytest.skip(f"no real time here: the plant was late for {late:.0%} of its 2 ms steps "
                    f"(lateness p99 {plant['late_p99_us'] / 1e3:.1f} ms)")
    h = np.load(out / "plant_history.npz")
    t = h["t"] - h["t"][0]
    err = h["tip_error"]
    last = err[t >= t[-1] - 2.0]
    assert last.max() < 10e-3 and float(np.median(last)) < 5e-3, \
        f"tip error over the last 2 s: max {last.max() * 1e3:.2f} mm"
    assert proc.returncode == 0, proc.stdout


def test_virtual_launch_writes_what_run_writes(launched) -> None:
    """summary.json (the same fields as softarm run, plus runtime), bus logs, figures."""
    proc, out = launched
    summary = json.loads((out / "summary.json").read_text())
    for key in ("final_tip_error_m", "time_to_1mm_s", "final_q", "shape_residual", "bus_load",
                "nodes", "realtime_factor", "runtime"):
        assert key in summary
    assert summary["runtime"]["interface"] == "virtual" and not summary["runtime"]["processes"]
    for name in ("arm.log", "arm.blf", "arm.asc", "q_components.png", "tip_error.png",
                 "shape_3d.png"):
        assert (out / name).stat().st_size > 0, name
    # every module's tip frames on the logged arm bus, at about 50 Hz
    assert all(summary["nodes"][f"MODULE_0{i}"]["sent"] > 0.8 * 50 * DURATION_S * 1.1
               for i in (1, 2, 3))
    loops = summary["runtime"]["loops"]
    assert set(loops) == {"MODULE_01", "MODULE_02", "MODULE_03"}
    assert all("jitter_p99_us" in loop["loops"]["kinematic"] for loop in loops.values())
