"""What every wall-clock test checks of a launch's own timing: the calibrated scale, and that
no part fell behind at it (summary.json ``runtime``)."""

from __future__ import annotations

import json
import math
import subprocess
from collections.abc import Callable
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


#: a calibrated launch's start-up (calibration included) [s] and the largest demand [wall s per
#: arm s] its timeout allows for (measured 1.9-5.9 for the 3-module launches at loads up to 9;
#: at load 6 a virtual launch's calibration took 44 s and a bound of scale 8 killed the run,
#: and a udp retry at margin 5.6, scale 33, overran a bound of 5 x margin)
START_S: float = 60.0
MAX_DEMAND: float = 15.0


def launch_timeout(duration_s: float, margin: float) -> float:
    """The timeout [s] of a launch of ``duration_s`` arm seconds calibrated with ``margin``:
    START_S plus the run at the scale margin x MAX_DEMAND. Only a hung launch reaches it; the
    timing itself is checked on the launch's own figures (assert_kept_its_rates)."""
    return START_S + MAX_DEMAND * margin * duration_s


#: launches at most: one that fell behind because the machine's load changed after its
#: calibration (another process started mid-run) runs once more, calibrated again with the
#: margin that its own lateness asks for
ATTEMPTS = 2
#: the retry's smallest growth of the time scale
RETRY_GROWTH = 1.5
#: the retry's largest calibration margin (launch allows 10; this keeps a retry short)
MAX_RETRY_MARGIN = 6.0


def retry_margin(summary: dict[str, Any], margin: float) -> float:
    """The calibration margin for a second launch after ``summary``'s fell behind at
    ``margin``: scaled by the time scale the launch suggested over the one it used, by at
    least RETRY_GROWTH (a launch whose parts fell short of the arm time, rather than missing
    deadlines, suggests barely more than its scale: measured at load 4, 2.6 after 2.5, and
    the retry at margin 2.1 fell behind again)."""
    rt = summary["runtime"]
    wanted = max(rt.get("suggested_time_scale") or 0.0, RETRY_GROWTH * rt["time_scale"])
    return min(MAX_RETRY_MARGIN, math.ceil(10 * margin * wanted / rt["time_scale"]) / 10)


def launch_until_it_holds(start: Callable[[float, Path], subprocess.CompletedProcess],
                          new_out: Callable[[], Path], margin: float = 2.0
                          ) -> tuple[subprocess.CompletedProcess, Path]:
    """``start(margin, out)`` a calibrated launch into ``new_out()``; if it fell behind, once
    more with ``retry_margin``. The last launch's process and folder."""
    for attempt in range(1, ATTEMPTS + 1):
        out = new_out()
        proc = start(margin, out)
        path = out / "summary.json"
        if not path.exists() or attempt == ATTEMPTS:
            return proc, out
        summary = json.loads(path.read_text())
        if not fell_behind(summary):
            return proc, out
        margin = retry_margin(summary, margin)
        print(f"attempt {attempt} fell behind ({timing_report(summary)}): the load changed "
              f"after the calibration; running again with margin {margin:g}")
    raise AssertionError("unreachable")


def load_summary(out: Path, proc: subprocess.CompletedProcess) -> dict[str, Any]:
    """``out``/summary.json of a finished launch; if the launch wrote none (it could not
    calibrate, start or collect its parts), AssertionError with what it said."""
    path = out / "summary.json"
    assert path.exists(), (f"launch wrote no summary (exit {proc.returncode}): "
                           f"{proc.stdout[-2000:]}{proc.stderr[-2000:]}")
    return json.loads(path.read_text())
