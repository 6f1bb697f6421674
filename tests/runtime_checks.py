"""What every wall-clock test checks of a launch's own timing: the calibrated scale, and that
no part fell behind at it (summary.json ``runtime``)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

from hil_sim.runtime.launch import MAX_MISSED_FRACTION


def timing_report(summary: dict[str, Any]) -> str:
    """The scale chosen, the calibration's margin, and each part's missed deadlines."""
    rt = summary["runtime"]
    cal = rt.get("calibration")
    head = (f"time scale {rt['time_scale']:g}" + (
        f" (calibrated: margin {cal['margin']:g} x demand {cal['demand']:.3f} wall s per arm "
        f"s on {cal['cpus']} CPU(s), loads {cal['loads']})" if cal else " (given)"))
    executor = rt.get("executor")
    if executor:
        head += f"; executor CPU load in the run {executor['load']:.2f}"
    parts = ", ".join(f"{k} {v:.2%}" for k, v in rt["missed_fraction"].items())
    return f"{head}; missed deadlines: {parts}"


def fell_behind(summary: dict[str, Any]) -> bool:
    """The launch's own verdict (a part reached less than 99 % of the run, or missed more than
    MAX_MISSED_FRACTION of a loop's deadlines: docs/runtime.md)."""
    rt = summary["runtime"]
    return bool(rt["fell_behind"]) or any(
        v > MAX_MISSED_FRACTION for v in rt["missed_fraction"].values())


def assert_kept_its_rates(summary: dict[str, Any]) -> None:
    """Late plus skipped periods of every part at most MAX_MISSED_FRACTION."""
    assert not fell_behind(summary), f"fell behind at the chosen scale: {timing_report(summary)}"


def load_summary(out: Path, proc: subprocess.CompletedProcess) -> dict[str, Any]:
    """``out``/summary.json of a finished launch; if the launch wrote none (it could not
    calibrate, start or collect its parts), AssertionError with what it said."""
    path = out / "summary.json"
    assert path.exists(), (f"launch wrote no summary (exit {proc.returncode}): "
                           f"{proc.stdout[-2000:]}{proc.stderr[-2000:]}")
    return json.loads(path.read_text())
