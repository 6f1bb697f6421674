"""A wall-clock launch tells the truth about itself (docs/runtime.md, *What a run reached*).

- The arm time a loop reached in a window (hil_sim.runtime.deadline.reached), on a fake
  clock: skipped periods and a loop that stopped early count against it, time outside the
  window does not.
- A launch that cannot hold its rates on any machine (plant steps of 0.02 ms and a 10 kHz
  dynamic loop in real time, all in one Python thread: 50,000 plant steps per second)
  reports the arm time it reached and its skipped periods in summary.json, a realtime factor
  from them, one line on stderr naming a ``--time-scale``, and exit code 3.
- Ctrl-C: the launch stops its parts, closes its logs, writes summary.json with
  ``"interrupted": true`` into DIR.interrupted, says so in one line and exits 130; the DIR
  of an earlier run stays as it was.

The launch that holds its rates (``--time-scale auto``) and reports so is
tests/test_runtime_launch.py.
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
from fake_clock import FakeClock

from firmware import frames
from firmware.codec import FrameCodec
from hil_sim.runtime.deadline import DeadlineLoop, Periodic, reached
from hil_sim.runtime.launch import MIN_REACHED_FRACTION, timing_report

ROOT = Path(__file__).resolve().parents[1]
MS = 1_000_000
#: rates no machine holds in real time (one Python thread for every part)
IMPOSSIBLE = ["--plant-dt-ms", "0.02", "--dynamic-hz", "10000", "--kinematic-hz", "100"]
BEHIND_S = 3.0
#: wall-clock bound of a 3 s launch at scale 1: start-up, the run, the stop, the summary
BEHIND_TIMEOUT_S = 60.0
#: wall-clock bounds of the Ctrl-C test: the nodes up, and the stop after SIGINT [s]
UP_TIMEOUT_S = 90.0
STOP_TIMEOUT_S = 60.0


def test_reached_counts_skipped_periods_and_an_early_stop_in_the_window_only() -> None:
    """A 1 ms loop stalls 20.5 ms at 50 ms (19 deadlines skipped at its 70.5 ms start) and
    stops at 100 ms: 81 of 100 ms reached in [0, 100 ms], all of [0, 40 ms], 81 of 200 ms
    in [0, 200 ms]; after a late first start (a part restarted), the window counts from it."""
    clock = FakeClock()

    def work(now: int) -> None:
        if now == 50 * MS:
            clock.now += 20_500_000

    task = Periodic("kin", MS, work)
    DeadlineLoop([task], clock.wait, clock).run(threading.Event(), until_ns=100 * MS)
    s = task.stats.summary()
    assert (s["skipped"], s["skips_ms"]) == (19, {"70": 19})
    assert reached(s, 0.0, 0.1) == {"expected_s": 0.1, "reached_s": 0.081, "skipped": 19}
    assert reached(s, 0.0, 0.04) == {"expected_s": 0.04, "reached_s": 0.04, "skipped": 0}
    assert reached(s, 0.0, 0.2) == {"expected_s": 0.2, "reached_s": 0.081, "skipped": 19}
    assert reached(s, -1.0, 0.04)["expected_s"] == 0.04  # from its first start, at 0
    never = Periodic("status", 100 * MS, work).stats.summary()
    assert reached(never, 0.0, 0.1) == {"expected_s": 0.1, "reached_s": 0.0, "skipped": 0}


def _loop_summary(until_ms: int) -> dict:
    """A 1 ms loop's summary after it ran from 0 to ``until_ms`` on a fake clock."""
    clock = FakeClock()
    task = Periodic("dynamic", MS, lambda now: None)
    DeadlineLoop([task], clock.wait, clock).run(threading.Event(), until_ns=until_ms * MS)
    return task.stats.summary()


def test_a_module_taken_off_the_arm_is_judged_up_to_its_removal() -> None:
    """A module removed at 100 ms of a 200 ms run served all it ran for: with its stop the run
    held; judged over the whole window it would have 'fallen behind' at half of it."""
    def stats() -> dict:
        return {"PLANT": {"loops": {"plant": _loop_summary(200)}},
                "MODULE_06": {"loops": {"dynamic": _loop_summary(100)}}}

    def report(**extra) -> dict:
        return timing_report(stats(), 0.0, 0.2, {}, 0.2, scale=1.0, margin=2.0, busy=1.0,
                             **extra)

    held = report(stops={"MODULE_06": 0.1})
    assert not held["fell_behind"], held["behind"]
    assert held["parts"]["MODULE_06"]["expected_s"] == 0.1
    assert report()["behind"] == ["MODULE_06 reached 0.10 of 0.20 arm s (dynamic loop)"]


def _softarm(*args: str, timeout: float) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hil_sim.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout, check=False)


def test_a_launch_that_cannot_hold_its_rates_says_so_and_exits_3(tmp_path: Path,
                                                                 record_property) -> None:
    out = tmp_path / "behind"
    t_wall = time.monotonic()
    proc = _softarm("launch", "--interface", "virtual", "--duration", str(BEHIND_S),
                    *IMPOSSIBLE, "--time-scale", "1", "--no-figures", "--out", str(out),
                    timeout=BEHIND_TIMEOUT_S)
    t_wall = time.monotonic() - t_wall
    print(proc.stdout[-3000:], proc.stderr)
    assert proc.returncode == 3, proc.stdout[-2000:] + proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    rt = summary["runtime"]
    plant = rt["parts"]["PLANT"]
    text = (f"time scale 1 (given), {t_wall:.1f} s wall: the arm reached {rt['arm_s']:.3f} of "
            f"{rt['window_s']:g} s, realtime factor {rt['realtime_factor']:.3f}; plant skipped "
            f"{plant['skipped']} periods in the run, missed {plant['missed_fraction']:.1%}; "
            f"suggested --time-scale {rt['suggested_time_scale']:g}")
    print(text)
    record_property("timing", text)
    # the truth: what the plant reached, from its steps, not the requested duration
    assert rt["fell_behind"] and rt["window_s"] == BEHIND_S
    assert rt["arm_s"] < MIN_REACHED_FRACTION * BEHIND_S
    assert rt["arm_s"] == plant["reached_s"] and plant["loop"] == "plant"
    steps = json.loads((out / "plant.json").read_text())
    assert rt["arm_s"] <= steps["plant_time_s"] + 1e-9  # no more than it stepped in all
    assert plant["skipped"] > 0 and rt["loops"]["PLANT"]["loops"]["plant"]["run_skipped"] > 0
    assert rt["realtime_factor"] == summary["realtime_factor"]
    assert abs(rt["realtime_factor"] - rt["arm_s"] / rt["window_wall_s"]) < 1e-12
    assert rt["window_wall_s"] >= BEHIND_S  # scale 1: the window's wall time is its arm time
    assert any(why.startswith("PLANT reached") for why in rt["behind"])
    # one line on stderr naming the time scale, which is in summary.json too
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "fell behind at time scale 1" in lines[0], proc.stderr
    named = re.search(r"--time-scale (\d+(\.\d)?)$", lines[0])
    assert named is not None, lines[0]
    scale = float(named.group(1))
    assert scale == rt["suggested_time_scale"] >= 1.1
    assert round(scale * 10) == scale * 10  # rounded up to 0.1


def _modules_up(log: Path, modules: int) -> bool:
    """True once ``log`` (candump -l lines, being written) holds a ModuleStatus frame past
    INIT from every module: the launch's t = 0 has come."""
    if not log.exists():
        return False
    codecs = {f.can_id: (f.module, FrameCodec(f)) for f in frames.arm_bus(modules).frames
              if f.kind == frames.KIND_MODULE_STATUS}
    raw = [0] * 9  # ModuleStatus: E2E header and 7 signals
    up = set()
    for line in log.read_text(errors="replace").splitlines():  # "(t) can0 ID#DATA R"
        fields = line.split()
        can_id, sep, data = (fields[2] if len(fields) > 2 else "").partition("#")
        if not sep or len(data) != 16 or not can_id.isalnum():
            continue
        entry = codecs.get(int(can_id, 16))
        if entry is not None:
            entry[1].unpack(bytes.fromhex(data), raw)
            if raw[2] != frames.STATE_INIT:
                up.add(entry[0])
    return len(up) == modules


def test_ctrl_c_stops_cleanly_into_dir_interrupted_and_keeps_dir(tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "marker").write_text("an earlier run\n")
    proc = subprocess.Popen(
        [sys.executable, "-m", "hil_sim.cli", "launch", "--interface", "virtual",
         "--duration", "30", "--kinematic-hz", "50", "--dynamic-hz", "500",
         "--plant-dt-ms", "2", "--time-scale", "1", "--out", str(out)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + UP_TIMEOUT_S
        while not any(_modules_up(stage / "arm.log", 3)
                      for stage in tmp_path.glob(".run.staging-*")):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, f"modules not up after {UP_TIMEOUT_S:.0f} s"
            time.sleep(0.2)
        time.sleep(1.0)  # well inside the run
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=STOP_TIMEOUT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    print(stdout[-2000:], stderr)
    assert proc.returncode == 130, stderr
    assert stderr.strip().splitlines() == ["softarm launch: interrupted"], stderr
    assert "Traceback" not in stderr + stdout
    # the earlier run is untouched, no staging folder is left
    assert sorted(p.name for p in out.iterdir()) == ["marker"]
    assert (out / "marker").read_text() == "an earlier run\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "run.interrupted"]
    done = tmp_path / "run.interrupted"
    summary = json.loads((done / "summary.json").read_text())
    assert summary["interrupted"] is True
    t_int, what = summary["runtime"]["events"][-1]
    assert what == "interrupted (SIGINT)" and 0 < t_int < 30
    assert abs(summary["runtime"]["window_s"] - t_int) < 0.1  # the run's window ends there
    assert summary["logs"][0] == str(done / "arm.log")
    # the logs were closed: every frame in each file, the last one at the interrupt
    logged = list(can.LogReader(str(done / "arm.log")))
    lines = (done / "arm.log").read_text().splitlines()
    assert len(logged) == len(lines) > 0
    assert len(list(can.BLFReader(str(done / "arm.blf")))) == len(logged)
    t0_unix = summary["runtime"]["t0_unix"]
    assert logged[-1].timestamp >= t0_unix + t_int - 0.5
    for i in (1, 2, 3):  # every part stopped and wrote its files
        assert (done / f"node_{i:02d}.json").stat().st_size > 0
    assert (done / "plant_history.npz").stat().st_size > 0
