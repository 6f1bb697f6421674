"""Multi-process ``softarm launch`` on python-can's ``udp_multicast`` inside a private network
namespace (``unshare -n``: loopback only, with a multicast route on ``lo``): 3 node processes,
the plant + tracker process (on the C plant kernel), the host and the logger. One 12 s run in
which MODULE_02 is killed with SIGKILL at 4 s and restarted at 7 s, on the path graph 1-2-3 (so
both others have MODULE_02 as a neighbour). Skipped, with the reason, where network namespaces
(or msgpack, which python-can's udp_multicast needs) are not available.

Checked on the logged arm bus (arm.log, decoded with the firmware's own codecs): every module
ran in its own process and sent tip and status frames; while MODULE_02 is dead the others
report it as a stale neighbour and the leader (MODULE_03) keeps running (it leaves the stale
neighbour out of its law); the restarted MODULE_02 rejoins (RUNNING, the others' stale count
back to 0); the launch stops every process within its timeouts and leaves none behind.

A second, undisturbed 10 s run checks that the multi-process arm reaches its target: 3 node
processes, the plant process and the logger, at the virtual run's rates. Tolerance: the
ground-truth tip error below 5 mm over the last 2 s, median below 2 mm (the paper's target,
from 194 mm away; measured on a quiet machine: 0.31 mm at the end, max 0.6 mm over the last
2 s).

A third run bolts a fourth module onto the running 3-module arm (``--add-module``, issue 19):
its node process starts at 2 s as a hot-joining module, the plant process grows at its tip,
the host announces N = 4 once the new module's status frame says it is up, and the arm goes
on to the tip of a 4-module arc (1.2 rad of bend in all). Checked: the event sequence, the
plant's resize, every running module's one topology change without a restart (its process
and its frames carry on: every status frame's BootCount is 1, and ``softarm report`` on
arm.log finds no gap in any periodic frame),
the new module RUNNING, and the ground-truth tip error below 5 mm over the last 2 s, median
below 2 mm (measured in simulated time, ``softarm run`` at these rates: 1 mm 11.1 s after the
join, 0.26 mm at 16 s; in the executor, ``--interface virtual``, 0.80 mm at 14 s).

All runs use ``--time-scale auto`` (hil_sim/runtime/calibrate.py: the parts' cost per arm
second on this machine now, the udp frame cost, the CPUs this process may use): every time
above is arm time, log timestamps are divided by the chosen scale, and each run checks that
no part missed more than 5 % of any loop's deadlines at that scale (printed with the margin).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import can
import numpy as np
import pytest
from runtime_checks import (
    assert_kept_its_rates,
    launch_timeout,
    launch_until_it_holds,
    load_summary,
    timing_report,
)

from firmware import frames
from firmware.codec import FrameCodec
from firmware.node import FAULT_NEIGHBOUR_STALE
from hil_sim.hotplug_metrics import STEP_KPA
from host.bus.dbcgen import dbc_text

ROOT = Path(__file__).resolve().parents[1]
SETUP = "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo"
DURATION_S = 12.0
KILL_S, RESTART_S = 4.0, 7.0
CONVERGE_S = 10.0
ADD_S, HOTPLUG_S = 2.0, 15.0
#: the tip of a 4-module arc (k = 1.5 1/m, phi = 0.2 rad, s = 0.2 m in each module): the
#: target of the arm after the join
HOTPLUG_TARGET = "0.1578,-0.3880,0.6269"
#: the plant process on the C kernel (within 1e-9 m of the numpy reference:
#: tests/test_plant_kernel.py): these runs test the processes, not the numpy plant, which
#: costs about 3 wall s per arm s here and so sets a large calibrated time scale; the numpy
#: plant's wall-clock run is tests/test_runtime_launch.py's reference path
PLANT_KERNEL = ["--plant-kernel", "c"]


def _reason() -> str | None:
    if importlib.util.find_spec("msgpack") is None:
        return "python-can's udp_multicast needs msgpack (pip install msgpack)"
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return "no unshare / ip (util-linux, iproute2)"
    probe = subprocess.run(["unshare", "-n", "sh", "-c", SETUP], capture_output=True,
                           text=True, check=False)
    if probe.returncode != 0:
        return f"no private network namespace here: {probe.stderr.strip()}"
    return None


REASON = _reason()
pytestmark = pytest.mark.skipif(REASON is not None, reason=str(REASON))


def _in_namespace(launch: list[str], timeout_s: float) -> subprocess.CompletedProcess:
    """``launch`` inside a private network namespace with multicast on the loopback."""
    cmd = ["unshare", "-n", "sh", "-c", f'{SETUP} && exec "$@"', "sh", *launch]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout_s,
                          check=False)
    print(proc.stdout, proc.stderr)
    return proc


def _calibrated_launch(tmp_path_factory: pytest.TempPathFactory, name: str,
                       duration_s: float, *options: str
                       ) -> tuple[subprocess.CompletedProcess, Path]:
    """A 3-module udp_multicast launch of ``duration_s`` arm seconds at the tests' rates with
    ``options``, calibrated (``--time-scale auto``) and run once more if the load changed
    after the calibration; its process and folder."""
    def start(margin: float, out: Path) -> subprocess.CompletedProcess:
        launch = [sys.executable, "-m", "hil_sim.cli", "launch", "--interface",
                  "udp_multicast", "--modules", "3", "--duration", str(duration_s),
                  "--kinematic-hz", "50", "--dynamic-hz", "500", "--plant-dt-ms", "2",
                  *PLANT_KERNEL, *options, "--no-figures", "--time-scale", "auto",
                  "--margin", f"{margin:g}", "--out", str(out)]
        return _in_namespace(launch, launch_timeout(duration_s, margin))

    proc, out = launch_until_it_holds(start, lambda: tmp_path_factory.mktemp(name))
    print(timing_report(load_summary(out, proc)))
    return proc, out


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[subprocess.CompletedProcess, Path]:
    return _calibrated_launch(tmp_path_factory, "launch-udp", DURATION_S, "--graph", "path",
                              "--kill", f"2@{KILL_S}", "--restart", f"2@{RESTART_S}",
                              "--tolerance-mm", "1000")


@pytest.fixture(scope="module")
def converged(tmp_path_factory: pytest.TempPathFactory) -> tuple[subprocess.CompletedProcess,
                                                                 Path]:
    return _calibrated_launch(tmp_path_factory, "launch-udp-converge", CONVERGE_S,
                              "--tolerance-mm", "5")


@pytest.fixture(scope="module")
def joined(tmp_path_factory: pytest.TempPathFactory) -> tuple[subprocess.CompletedProcess, Path]:
    return _calibrated_launch(tmp_path_factory, "launch-udp-hotplug", HOTPLUG_S,
                              "--target", HOTPLUG_TARGET, "--add-module", str(ADD_S),
                              "--tolerance-mm", "5")


def test_multi_process_arm_reaches_its_target(converged, record_property) -> None:
    proc, out = converged
    summary = json.loads((out / "summary.json").read_text())
    record_property("timing", timing_report(summary))
    assert summary["runtime"]["processes"]
    assert summary["runtime"]["time_scale"] == summary["runtime"]["calibration"]["scale"]
    plant = json.loads((out / "plant.json").read_text())["loops"]["plant"]
    print(f"plant: {plant['runs']} steps on time, {plant['late_steps']} late, "
          f"{plant['skipped']} skipped; lateness p99 {plant['late_p99_us'] / 1e3:.1f} ms")
    assert_kept_its_rates(summary)
    h = np.load(out / "plant_history.npz")
    t = h["t"] - h["t"][0]
    last = h["tip_error"][t >= t[-1] - 2.0]
    print(f"tip error over the last 2 s: max {last.max() * 1e3:.2f} mm, median "
          f"{np.median(last) * 1e3:.2f} mm")
    assert last.max() < 5e-3 and float(np.median(last)) < 2e-3
    assert proc.returncode == 0, proc.stdout


def _status(out: Path, modules: int = 3) -> list[tuple[float, int, int, int, int, int]]:
    """(t [s of arm time] from the run's t = 0, module, state, fault flags, stale neighbours,
    boot count) per ModuleStatus frame of arm.log (whose timestamps are Unix time: less the
    run's ``t0_unix``, divided by its time scale)."""
    runtime = json.loads((out / "summary.json").read_text())["runtime"]
    scale, t0 = runtime["time_scale"], runtime["t0_unix"]
    codecs = {f.can_id: (f.module, FrameCodec(f)) for f in frames.arm_bus(modules).frames
              if f.kind == frames.KIND_MODULE_STATUS}
    raw = [0] * 9  # ModuleStatus: E2E header and 7 signals
    rows = []
    for msg in can.LogReader(str(out / "arm.log")):
        if msg.arbitration_id in codecs:
            module, codec = codecs[msg.arbitration_id]
            codec.unpack(msg.data, raw)
            rows.append(((msg.timestamp - t0) / scale, module, raw[2], raw[3], raw[4], raw[8]))
    return rows


def _dilated_dbc(path: Path, modules: int, time_scale: float) -> Path:
    """The arm bus DBC of ``modules`` modules with every cycle time at the wall-clock period
    of a run at 50 Hz kinematic rate and ``time_scale``."""
    kinds = (frames.KIND_MODULE_TIP, frames.KIND_TRACKER_POSITION,
             frames.KIND_TRACKER_ORIENTATION)
    bus = frames.arm_bus(modules)
    bus = dataclasses.replace(bus, frames=tuple(
        dataclasses.replace(f, cycle_ms=round((20 if f.kind in kinds else f.cycle_ms)
                                              * time_scale)) if f.cycle_ms else f
        for f in bus.frames))
    path.write_text(dbc_text(bus))
    return path


def test_a_module_process_added_at_run_time_joins_and_the_arm_reaches_its_target(
        joined, tmp_path: Path, record_property) -> None:
    proc, out = joined
    summary = json.loads((out / "summary.json").read_text())
    record_property("timing", timing_report(summary))
    runtime = summary["runtime"]
    assert runtime["processes"] and runtime["interface"] == "udp_multicast"
    assert [e[1] for e in runtime["events"]] == ["add MODULE_04", "announce 4 modules"]
    assert [(e["type"], e["modules"]) for e in summary["events"]] == [("add_module", 4)]
    # measured from the plant's records (every 20 ms: the largest command step from one plant
    # step to the next since the record before). The join comes 2 s into the approach, while
    # the plan still moves fast: at these rates the kinematic reference steps the commands by
    # about 500 kPa a kinematic period, here and in the simulated loop alike (docs/runtime.md),
    # so the 200 kPa bound, which the converged hot-plug scenarios meet, is not
    # asserted here; that the launch measures it, from the arm's moving commands, is
    step = summary["event_pressure_step_kpa"]
    print(f"largest commanded pressure step in the 2 s after the join: {step[0]} kPa "
          f"(the converged scenarios' bound: {STEP_KPA:g} kPa)")
    assert len(step) == 1 and step[0] is not None and step[0] > 0.0
    assert summary["final_modules"] == 4
    assert_kept_its_rates(summary)
    plant = json.loads((out / "plant.json").read_text())
    assert plant["modules"] == 4 and [n for _, n in plant["resizes"]] == [4]
    for i in (1, 2, 3):  # re-formed once, in the same process (no restart)
        node = json.loads((out / f"node_{i:02d}.json").read_text())
        assert node["topology"] == {"changes": 1, "modules": 4}, (i, node["topology"])
    rows = _status(out, modules=4)
    new = [r for r in rows if r[1] == 4]
    assert new and min(r[0] for r in new) >= ADD_S - 0.1, "MODULE_04 sent before it was added"
    assert {r[5] for r in rows} == {1}, "a module restarted (BootCount)"
    end = rows[-1][0]
    assert [r for r in new if end - 3.0 <= r[0] <= end - 0.5 and r[2] == frames.STATE_RUNNING]
    h = np.load(out / "plant_history.npz")
    t = h["t"] - h["t"][0]
    assert set(h["modules"][t < ADD_S - 0.5]) == {3} and h["modules"][-1] == 4
    last = h["tip_error"][t >= t[-1] - 2.0]
    print(f"tip error over the last 2 s: max {last.max() * 1e3:.2f} mm, median "
          f"{np.median(last) * 1e3:.2f} mm")
    assert last.max() < 5e-3 and float(np.median(last)) < 2e-3
    assert proc.returncode == 0, proc.stdout
    dbc = _dilated_dbc(tmp_path / "arm4.dbc", 4, runtime["time_scale"])
    report = subprocess.run([sys.executable, "-m", "hil_sim.cli", "report",
                             str(out / "arm.log"), "--dbc", str(dbc)], cwd=ROOT,
                            capture_output=True, text=True, timeout=300, check=False)
    print(report.stdout[-2500:])
    assert report.returncode == 0, report.stdout + report.stderr


def test_every_part_ran_in_its_own_process_and_stopped(run, record_property) -> None:
    proc, out = run
    assert proc.returncode in (0, 1), proc.stderr  # 1: tolerance not met (not checked here)
    summary = json.loads((out / "summary.json").read_text())
    record_property("timing", timing_report(summary))
    assert summary["runtime"]["processes"] and summary["runtime"]["interface"] == "udp_multicast"
    assert [e[1] for e in summary["runtime"]["events"]] == ["kill MODULE_02", "restart MODULE_02"]
    for name in ("MODULE_01", "MODULE_02", "MODULE_03", "TRACKER", "HOST"):
        assert summary["nodes"][name]["sent"] > 0, name
    for name in ("node_01.json", "node_02.json", "node_03.json", "plant.json",
                 "plant_history.npz", "arm.log", "arm.blf", "arm.asc"):
        assert (out / name).stat().st_size > 0, name  # written by clean SIGTERM exits
    # the parts ran with the launch's staging folder (.NAME.staging-PID) as their --out
    leftover = subprocess.run(["pgrep", "-f", re.escape(out.name)], capture_output=True,
                              text=True, check=False)
    assert leftover.stdout.strip() == "", "processes left behind"
    assert_kept_its_rates(summary)


def test_killed_node_is_flagged_and_the_leader_keeps_running(run) -> None:
    _, out = run
    rows = _status(out)
    t_kill = KILL_S  # the log's times count from the run's t = 0, as --kill does
    dead = [r for r in rows if t_kill + 1.0 <= r[0] <= t_kill + 2.5]
    assert dead and not [r for r in dead if r[1] == 2], "MODULE_02 still sent while killed"
    for module in (1, 3):
        mine = [r for r in dead if r[1] == module]
        assert mine and all(r[4] >= 1 and r[3] & FAULT_NEIGHBOUR_STALE for r in mine), module
    # the leader keeps running; a single FAULT heartbeat is a sensor sample that came late
    # (the plant process fell behind its 2 ms step), not the dead neighbour
    leader = [r[2] for r in dead if r[1] == 3]
    running = sum(s in (frames.STATE_RUNNING, frames.STATE_HOLD) for s in leader)
    assert running >= 0.8 * len(leader), leader


def test_restarted_node_rejoins(run) -> None:
    """Over the last seconds before the shutdown (whose SIGTERMs make the last heartbeats
    stale) MODULE_02 is RUNNING again and the others mostly see all neighbours fresh."""
    _, out = run
    rows = _status(out)
    end = rows[-1][0]
    tail = [r for r in rows if end - 3.0 <= r[0] <= end - 0.5]
    assert [r for r in tail if r[1] == 2 and r[2] == frames.STATE_RUNNING], "no rejoin"
    # its boot counter (the launch's NVM file of its serial) says it powered on twice
    assert {r[5] for r in rows if r[1] == 2 and r[0] < KILL_S} == {1}
    assert {r[5] for r in tail if r[1] == 2} == {2}
    for module in (1, 3):
        stale = [r[4] for r in tail if r[1] == module]
        assert stale and sum(s == 0 for s in stale) >= 0.8 * len(stale), (module, stale)
