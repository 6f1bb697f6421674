"""The wall-clock runtime's topology events (issue 19), without the wall clock: the plant part
grows and shrinks at its tip when asked (PlantRuntime.request_modules, the ``modules N`` lines
of ``softarm plant --topology-stdin``), its history keeps every record at the arm's size then,
a part started by a launch stops when the launch is gone, a module's boot counter counts its
power-ons, and ``softarm launch`` refuses the
events it cannot run, naming them. The whole run (a module process added to a running arm on
udp_multicast) is tests/test_runtime_udp.py's."""

from __future__ import annotations

import io
import subprocess
import sys
import threading
from pathlib import Path

import can
import numpy as np
import pytest

from firmware import frames
from hil_sim.runtime import options
from hil_sim.runtime.node_process import power_on_count
from hil_sim.runtime.plant_process import PlantOptions, PlantRuntime, follow_stdin

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def plant(request: pytest.FixtureRequest):
    """A 3-module plant part that may grow to 4, on a private virtual bus pair, and a
    receiver on its I/O channel."""
    channel = f"topology-{request.node.name}"
    arm = can.Bus(interface="virtual", channel=channel)
    hil = can.Bus(interface="virtual", channel=f"{channel}-io")
    listener = can.Bus(interface="virtual", channel=f"{channel}-io")
    runtime = PlantRuntime(PlantOptions(modules=3, max_modules=4, plant_dt_ms=1.0), arm, [hil])
    yield runtime, listener
    runtime.close()
    listener.shutdown()


def _pose_senders(listener: can.BusABC) -> set[int]:
    """The modules whose pose frames wait on ``listener``."""
    seen = set()
    while (msg := listener.recv(timeout=0.0)) is not None:
        offset = msg.arbitration_id - frames.ID_BASE_HIL_TIP_POSITION
        if 1 <= offset <= frames.MAX_MODULES:
            seen.add(offset)
    return seen


def test_the_plant_grows_and_shrinks_at_its_tip_before_the_next_step(plant) -> None:
    runtime, listener = plant
    runtime._step(0)
    assert _pose_senders(listener) == {1, 2, 3}
    tip_before = runtime.plant.ground_truth().frame_pos[-1].copy()
    runtime.request_modules(4)
    assert runtime.plant.n_modules == 3  # carried out at the next step, not in the caller
    runtime._step(0)
    assert runtime.modules == runtime.plant.n_modules == runtime.io.modules == 4
    assert _pose_senders(listener) == {1, 2, 3, 4}
    # the added module hangs from the old tip: the arm's first three frames stay put
    frames_now = runtime.plant.ground_truth().frame_pos
    assert np.linalg.norm(frames_now[-2] - tip_before) < 1e-3
    runtime._record(0)
    runtime.request_modules(3)
    runtime._step_quiet(0)
    assert runtime.modules == runtime.plant.n_modules == 3
    assert [n for _, n in runtime.resizes] == [4, 3]
    assert runtime.stats()["modules"] == 3


def test_a_module_count_beyond_the_plants_io_is_refused(plant) -> None:
    runtime, _ = plant
    for bad in (5, 0, True, 3.0):
        with pytest.raises(ValueError, match="max_modules"):
            runtime.request_modules(bad)
    assert runtime.requested_modules == 3
    with pytest.raises(ValueError, match="max_modules"):
        PlantOptions(modules=3, max_modules=2).check()


def test_the_history_pads_the_records_of_a_smaller_arm(plant, tmp_path: Path) -> None:
    runtime, _ = plant
    runtime._step(0)
    runtime._record(0)
    runtime.request_modules(4)
    runtime._step(0)
    runtime._record(1_000_000)
    runtime.write(tmp_path)
    h = np.load(tmp_path / "plant_history.npz")
    assert h["q"].shape == (2, 4, 3) and h["pressures_kpa"].shape == (2, 4, 3)
    assert list(h["modules"]) == [3, 4]
    assert np.isnan(h["q"][0, 3]).all() and np.isfinite(h["q"][0, :3]).all()
    assert np.isfinite(h["q"][1]).all()


def test_each_record_holds_the_largest_command_step_since_the_one_before(plant,
                                                                        tmp_path: Path) -> None:
    runtime, _ = plant
    cmd = runtime.io.pressure_cmd_pa
    runtime._step(0)
    cmd[2, 1] += 120e3  # a step of 120 kPa, then one of 40 kPa, before the first record
    runtime._step(0)
    cmd[0, 0] -= 40e3
    runtime._step_quiet(0)  # a catch-up step sees the commands as well
    runtime._record(0)
    runtime._step(0)
    runtime._record(20_000_000)
    runtime.request_modules(4)  # the grown arm's first period is not a step
    runtime._step(0)
    runtime.io.pressure_cmd_pa[3, 2] += 15e3
    runtime._step(0)
    runtime._record(40_000_000)
    runtime.write(tmp_path)
    h = np.load(tmp_path / "plant_history.npz")
    np.testing.assert_allclose(h["command_step_kpa"], [120.0, 0.0, 15.0])


def test_topology_lines_are_read_and_bad_ones_reported(plant, capsys) -> None:
    runtime, _ = plant
    follow_stdin(runtime, io.StringIO("modules 4\n\nmodules\nmodules 9\ngrow 1\n")).join(5)
    assert runtime.requested_modules == 4
    err = capsys.readouterr().err
    assert "'modules'" in err and "expected 'modules N'" in err
    assert "'modules 9'" in err and "max_modules" in err
    assert "'grow 1'" in err


def test_a_part_stops_when_its_parent_is_gone(monkeypatch, capsys) -> None:
    parents = iter([100, 100, 1])
    monkeypatch.setattr(options.os, "getppid", lambda: next(parents, 1))
    stop = threading.Event()
    options.stop_with_parent(stop, poll_s=0.01).join(5)
    assert stop.is_set() and "parent process 100 is gone" in capsys.readouterr().err


def test_a_part_keeps_running_while_its_parent_lives() -> None:
    stop = threading.Event()
    watcher = options.stop_with_parent(stop, poll_s=0.01)
    watcher.join(0.2)
    assert watcher.is_alive() and not stop.is_set()
    stop.set()
    watcher.join(5)


@pytest.mark.parametrize(("extra", "named"), [
    (["--strategy", "formation", "--add-module", "2"], "p_ref"),
    (["--firmware", "c", "--add-module", "2"], "firmware"),
    (["--add-module", "30"], "events[0].t_s"),
    (["--remove-module", "1", "--remove-module", "2"], "leaves 1 modules"),
    (["--kill", "3@5", "--remove-module", "1"], "kill/restart"),
])
def test_launch_refuses_topology_events_it_cannot_run(extra: list[str], named: str,
                                                      tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "hil_sim.cli", "launch", "--modules", "3",
                           "--duration", "10", "--out", str(tmp_path / "out"), *extra],
                          capture_output=True, text=True, timeout=120, cwd=ROOT, check=False)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert named in proc.stdout + proc.stderr
    assert not (tmp_path / "out").exists()


def test_the_boot_counter_counts_power_ons_in_its_file(tmp_path: Path) -> None:
    nvm = tmp_path / "nvm" / "serial_0007"
    assert [power_on_count(nvm) for _ in range(3)] == [1, 2, 3]
    assert nvm.read_text() == "3\n"
    nvm.write_text("x\n")
    with pytest.raises(ValueError, match="serial_0007"):
        power_on_count(nvm)
    assert nvm.read_text() == "x\n"


class _Child:
    """A stand-in for a part's subprocess.Popen: the signals it got, its stdin."""

    def __init__(self) -> None:
        self.signals: list[int] = []
        self.stdin = io.BytesIO()
        self.killed = False

    def send_signal(self, sig: int) -> None:
        self.signals.append(sig)

    def kill(self) -> None:
        self.killed = True

    def poll(self) -> None:
        return None


def test_removing_the_tip_module_stops_it_cleanly_and_announces_the_smaller_arm() -> None:
    import signal

    from hil_sim.closed_loop import LoopConfig, TopologyEvent
    from hil_sim.runtime.launch import Launch, LaunchOptions
    from host.nodes.commander import HostCommander

    ev = TopologyEvent(kind="remove_module", t_s=1.0)
    cfg = LoopConfig(modules=4, duration_s=5.0, events=[ev])
    launch = Launch(cfg, LaunchOptions(interface="udp_multicast", channel="239.74.163.2",
                                       io_channel="239.74.163.3", time_scale=1.0))
    tip, plant = _Child(), _Child()
    launch.children = {"PLANT": plant, "MODULE_04": tip}
    host = HostCommander(4)
    launch._topology_event("remove_module", ev, host)
    assert tip.signals == [signal.SIGTERM] and "MODULE_04" not in launch.children
    assert launch.retired == [("MODULE_04", tip)]  # waited for at the stop (its files)
    assert plant.stdin.getvalue() == b"modules 3\n"
    assert host.modules == 3 and launch.modules == 3
    assert [(kind, n) for _, kind, n in launch.topology] == [("remove_module", 3)]
    assert launch.plant_options().max_modules == 4


def test_a_replaced_module_boots_as_a_new_serial_that_joins_running(monkeypatch) -> None:
    from hil_sim.closed_loop import LoopConfig, TopologyEvent
    from hil_sim.runtime.launch import Launch, LaunchOptions
    from host.nodes.commander import HostCommander

    ev = TopologyEvent(kind="replace_module", t_s=1.0, module=2, swap_s=0.5)
    cfg = LoopConfig(modules=3, duration_s=5.0, events=[ev])
    launch = Launch(cfg, LaunchOptions(interface="udp_multicast", channel="239.74.163.2",
                                       io_channel="239.74.163.3", time_scale=1.0))
    old = _Child()
    launch.children = {"MODULE_02": old}
    spawned: list[tuple[str, list[str]]] = []
    monkeypatch.setattr(launch, "_spawn", lambda name, argv, stdin=None:
                        spawned.append((name, argv)))
    host = HostCommander(3)
    launch._topology_event("replace_module", ev, host)
    assert old.killed and "MODULE_02" not in launch.children  # powered off, as --kill
    launch._topology_event("swap_in", ev, host)
    (name, argv), = spawned
    assert name == "MODULE_02" and "--hot-join" in argv
    assert argv[argv.index("--index") + 1] == "2" and argv[argv.index("--modules") + 1] == "3"
    assert argv[argv.index("--nvm") + 1].endswith("serial_0004")  # a new module's counter
    assert host.modules == 3 and launch.modules == 3
    assert [(kind, n) for _, kind, n in launch.topology] == [("replace_module", 3)]


def test_an_arm_that_grows_is_calibrated_at_its_largest_with_its_references() -> None:
    """The Formation hot plug's calibration runs the 6-module arm with the 6-module
    references of its add event (the 5-module ones would not fit its host commander)."""
    from dataclasses import replace

    from hil_sim.runtime.launch import largest_arm
    from hil_sim.scenario import load_scenario
    from host.nodes.commander import HostCommander

    cfg, _ = load_scenario(Path(__file__).parent.parent / "scenarios" / "hotplug_5_formation.toml")
    largest = largest_arm(cfg)
    add = next(ev for ev in cfg.events if ev.kind == "add_module")
    assert largest.modules == 6 and largest.events == []
    assert np.array_equal(largest.p_ref, add.p_ref) and len(add.p_ref) == 6
    HostCommander(largest.modules).set_references(np.asarray(largest.p_ref))
    steady = replace(cfg, events=[])
    assert largest_arm(steady).modules == 5 and largest_arm(steady).p_ref is cfg.p_ref
