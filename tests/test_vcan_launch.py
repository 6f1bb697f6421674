"""The final end-to-end test (issue 8): ``softarm launch`` on a real Linux vcan0/vcan1 inside
the QEMU guest (tests/vcan/guest.py), one OS process per module plus the plant + tracker
process, while ``candump -l vcan0`` records the arm bus; then, on the host: the arm reached its
target, ``python3 -m cantools decode dbc/softarm.dbc`` decodes every line of the candump log,
and ``softarm report`` on that log passes its timing checks (printed: the report is attached
to the test output). Skipped, with the harness's reason, where the guest cannot run.

Time dilated for software emulation: under QEMU without KVM a plant step costs ~6 ms alone and
20-60 ms beside the nodes (0.3-0.8 ms on the host; Python runs 10-70x slower there), so no rate
the closed loop is stable with can be held in real time. The launch therefore runs at
``--time-scale auto --margin 3``, calibrated inside the guest right before the run
(hil_sim/runtime/calibrate.py: the parts' cost per arm second in the guest, the vcan frame cost,
the guest's free vCPUs), so the scale follows the machine the guest runs on (about 30 on a
machine where the host plant step costs 0.6 ms; with the real-clock factor of emulation, 31 at
the earlier 4 ms / 250 Hz / 50 Hz rates). Arm time is the wall clock divided by the scale
(hil_sim/runtime/timebase.py); every part keeps its rates in arm time: plant 8 ms, dynamic task
on each sensor sample = 125 Hz, kinematic loop and tracker 25 Hz, status and host 100 ms, a
quarter of the virtual run's 2 ms / 500 Hz / 50 Hz (in simulated time, `softarm run`'s loop with
these periods: 0.60 mm after 8 s, 1 mm at 6.76 s, against 0.62 mm and 6.82 s at 4 ms / 250 Hz /
50 Hz and 0.53 mm at 2 ms / 500 Hz), so the guest run takes half the wall time it took at 4 ms.
The nodes' receive timeouts are TIMEOUT_CYCLES cycles of each frame (the default is 3): the
emulated plant's samples arrive up to ~14 ms (arm time) late now and then (measured), which with
3 cycles of 4 ms made a module miss one tip frame, a gap the report rightly fails. Checked at
the chosen scale: no part missed more than 5 % of any loop's deadlines; a run that fell behind
because the host's load changed after its calibration (another process started mid-run) runs
once more, calibrated again, and only that run counts. The report's DBC is the generated
3-module arm bus with every frame's GenMsgCycleTime at this run's wall-clock period (arm period
x scale); the report's checks themselves are not loosened. Target tolerance: the ground-truth
tip error at the end of the run is below TOLERANCE_MM, from 194 mm away at the start.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from runtime_checks import (
    ATTEMPTS,
    assert_kept_its_rates,
    fell_behind,
    retry_margin,
    timing_report,
)
from vcan import guest, record

from firmware import frames
from host.bus.dbcgen import dbc_text

ROOT = Path(__file__).resolve().parents[1]
MODULES = 3
KINEMATIC_HZ = 25
PLANT_DT_MS = 8
TIMEOUT_CYCLES = 5
DURATION_S = 8.0  # arm time (x the time scale on the wall clock)
TOLERANCE_MM = 2.0
#: the guest's wall-clock bound: boot, calibration, start-up and 8 arm seconds at scales up
#: to ~130
GUEST_TIMEOUT_S = 1200.0


def _reasons() -> list[str]:
    reasons = guest.unavailable()
    if shutil.which("candump") is None:
        reasons.insert(0, "no candump (Debian package can-utils)")
    return reasons


REASONS = _reasons()
pytestmark = [pytest.mark.skipif(bool(REASONS), reason="vcan guest: " + "; ".join(REASONS)),
              pytest.mark.alone]  # the emulated guest needs every host CPU (conftest.py)


def dilated_dbc(path: Path, time_scale: float) -> Path:
    """The 3-module arm bus DBC with every cycle time at the wall-clock period of a run at
    ``time_scale``."""
    kinematic_ms = 1000 / KINEMATIC_HZ
    kinds = (frames.KIND_MODULE_TIP, frames.KIND_TRACKER_POSITION,
             frames.KIND_TRACKER_ORIENTATION)
    bus = frames.arm_bus(MODULES)
    bus = dataclasses.replace(bus, frames=tuple(
        dataclasses.replace(f, cycle_ms=round(
            (kinematic_ms if f.kind in kinds else f.cycle_ms) * time_scale))
        if f.cycle_ms else f for f in bus.frames))
    path.write_text(dbc_text(bus))
    return path


#: the calibration's margin in the guest: the emulated guest shares the host's CPUs with
#: whatever else runs there, so it keeps more headroom than launch's default 2
MARGIN = 3.0


def _guest_run(out: Path, margin: float) -> tuple[guest.GuestResult, float]:
    """One calibrated launch (``--margin margin``) in a freshly booted guest, its files in
    ``out``."""
    py = sys.executable
    # the run writes into the guest's RAM (its /tmp overlay) and copies to the shared output
    # folder at the end: writing logs over 9p during the run stalls the whole guest now and then
    local = f"/tmp/softarm-vcan-{out.name}"
    launch = [py, "-m", "hil_sim.cli", "launch", "--interface", "socketcan",
              "--channel", "vcan0", "--io-channel", "vcan1", "--modules", str(MODULES),
              "--duration", str(DURATION_S), "--kinematic-hz", str(KINEMATIC_HZ),
              "--dynamic-hz", str(1000 // PLANT_DT_MS), "--plant-dt-ms", str(PLANT_DT_MS),
              "--time-scale", "auto", "--margin", f"{margin:g}",
              "--timeout-cycles", str(TIMEOUT_CYCLES),
              "--ready-timeout", "240", "--stop-timeout", "60",
              "--tolerance-mm", str(TOLERANCE_MM),
              "--out", f"{local}/launch", "--no-figures"]
    recorder = [py, "-m", "tests.vcan.record", "--out", local, "--", *launch]
    argv = ["sh", "-c", f'{shlex.join(recorder)}; rc=$?; cp -r {local}/. {shlex.quote(str(out))}'
            f' && exit $rc', "sh"]
    t0 = time.monotonic()
    # as many vCPUs as host CPUs this test may use (the suite gives it one of two)
    res = guest.run(argv, out_dir=out, cwd=ROOT, timeout=GUEST_TIMEOUT_S,
                    cpus=min(2, len(os.sched_getaffinity(0))))
    wall = time.monotonic() - t0
    print(f"guest run: exit {res.returncode}, boot {res.boot_s:.1f} s, wall {wall:.1f} s: "
          f"{shlex.join(argv)}")
    print(res.stdout[-4000:], res.stderr[-2000:])
    return res, wall


@pytest.fixture(scope="module")
def guest_launch(tmp_path_factory: pytest.TempPathFactory) -> tuple[guest.GuestResult, Path,
                                                                    float]:
    margin = MARGIN
    for attempt in range(1, ATTEMPTS + 1):
        out = tmp_path_factory.mktemp("vcan-launch")
        res, wall = _guest_run(out, margin)
        summary = out / "launch" / "summary.json"
        if not summary.exists():
            break
        data = json.loads(summary.read_text())
        print(timing_report(data))
        if not fell_behind(data) or attempt == ATTEMPTS:
            break
        margin = retry_margin(data, margin)
        print(f"attempt {attempt} fell behind (the load changed after the calibration): "
              f"running again with margin {margin:g}")
    return res, out, wall


def _candump_log(out: Path) -> Path:
    logs = sorted(out.glob("candump-*.log"))
    assert len(logs) == 1, f"expected one candump -l log, found {logs}"
    return logs[0]


def test_arm_reaches_its_target_on_vcan(guest_launch, record_property) -> None:
    res, out, wall = guest_launch
    summary_path = out / "launch" / "summary.json"
    assert summary_path.exists(), f"no summary: exit {res.returncode}\n{res.stdout}\n{res.stderr}"
    summary = json.loads(summary_path.read_text())
    record_property("timing", f"guest run {wall:.0f} s; {timing_report(summary)}")
    assert summary["runtime"]["processes"] and summary["runtime"]["interface"] == "socketcan"
    assert summary["runtime"]["time_scale"] == summary["runtime"]["calibration"]["scale"]
    assert_kept_its_rates(summary)
    plant = json.loads((out / "launch" / "plant.json").read_text())["loops"]["plant"]
    print(f"plant: {plant['runs']} steps, late {plant['late_steps']}, skipped "
          f"{plant['skipped']}, lateness p99 {plant['late_p99_us'] / 1e3:.1f} ms (arm time)")
    h = np.load(out / "launch" / "plant_history.npz")
    err_mm = h["tip_error"] * 1e3
    print(f"tip error: start {err_mm[0]:.1f} mm, final {err_mm[-1]:.2f} mm")
    assert err_mm[-1] < TOLERANCE_MM and res.returncode == 0


def test_candump_log_decodes_completely(guest_launch) -> None:
    res, out, _ = guest_launch
    assert (out / "launch" / "summary.json").exists(), res.stdout + res.stderr
    summary = json.loads((out / "launch" / "summary.json").read_text())
    assert summary["runtime"]["processes"] and summary["runtime"]["interface"] == "socketcan"
    # every module ran as its own process in the guest and reached the bus
    assert all(summary["nodes"][f"MODULE_0{i}"]["sent"] > 0 for i in (1, 2, 3))
    log = _candump_log(out)
    lines = log.read_text().splitlines()
    assert len(lines) > MODULES * KINEMATIC_HZ * DURATION_S * 0.5  # tip frames alone
    decoded = record.cantools_decode(log, ROOT / "dbc" / "softarm.dbc")
    assert len(decoded) == len(lines)
    bad = [d for d in decoded if " :: " not in d or "Unknown frame id" in d]
    assert not bad, bad[:5]


def test_candump_log_passes_report_timing_checks(guest_launch, tmp_path: Path) -> None:
    _, out, wall = guest_launch
    scale = json.loads((out / "launch" / "summary.json").read_text())["runtime"]["time_scale"]
    dbc = dilated_dbc(tmp_path / f"softarm_3_x{scale:g}.dbc", scale)
    proc = subprocess.run([sys.executable, "-m", "hil_sim.cli", "report",
                           str(_candump_log(out)), "--dbc", str(dbc)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120, check=False)
    print(proc.stdout, proc.stderr)
    print(f"vcan launch test: guest run {wall:.1f} s")
    assert proc.returncode == 0, proc.stdout + proc.stderr
