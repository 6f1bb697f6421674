"""The whole arm in wall-clock time (``softarm launch``): N nodes, the plant + tracker, the host
commander and a bus logger on one python-can arm bus and one HIL I/O bus.

Parts: for the ``virtual`` interface the nodes and the plant run in this process, all in one
thread (hil_sim/runtime/cooperative.py: one executor, every part with its own bus instances on
the channels, since a virtual bus instance does not receive its own frames), else as one OS
process each (``python3 -m hil_sim.cli node|plant ...``). The host commander and the logger
(BusLogger: DIR/arm.log, .blf, .asc) always run here. Sequence:
start the plant, then the nodes; wait until every module's status frame has been seen (the
nodes are up; t = 0); send STOP until ``start_delay_s``, then START; run until
``duration_s``; stop everything (executor: stopped; processes: SIGTERM, then SIGKILL
after ``stop_timeout_s``). ``kill`` / ``restart`` events ((module, t_s) pairs) power a node
off (SIGKILL, or taken out of the executor without clean-up) and on again, for the dropout
tests. Times (durations, events, records) are arm time (hil_sim/runtime/timebase.py): real
time, or ``time_scale`` times slower for machines too slow for the loop; timeouts for the
parts to come up and to stop are wall-clock.

Results: the plant writes its ground truth to DIR/plant_history.npz and every node its history
to DIR/node_II.npz (see plant_process / node_process); :func:`collect` turns them into a
:class:`hil_sim.closed_loop.LoopResult` for ``summarize`` and ``write_figures``, on the
plant's time grid (t = 0 when the nodes were up).
"""

from __future__ import annotations

import gc
import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

from firmware import frames
from firmware.codec import FrameCodec
from hil_sim.closed_loop import LoopConfig, LoopResult
from hil_sim.runtime.calibrate import DEFAULT_MARGIN, DEFAULT_SECONDS, Calibration, calibrate
from hil_sim.runtime.cooperative import Cooperative
from hil_sim.runtime.interfaces import check_channel, open_bus
from hil_sim.runtime.node_process import NodeOptions, NodeRuntime
from hil_sim.runtime.options import (
    SWITCH_INTERVAL_S,
    node_io_ids,
    open_pair,
    plant_io_ids,
)
from hil_sim.runtime.plant_process import PlantOptions, PlantRuntime
from hil_sim.runtime.pump import SafeTxPort
from hil_sim.runtime.timebase import TimeBase, check_time_scale
from host.bus.logger import NOTIFIER_TIMEOUT_S, BusLogger
from host.nodes.commander import HostCommander

ROOT = Path(__file__).resolve().parents[2]


@dataclass
class LaunchOptions:
    """Bus, rates and process layout of one launch (the arm itself is the LoopConfig)."""

    interface: str = "virtual"
    channel: str = "softarm"
    io_channel: str = "softarm_io"
    bus_options: dict[str, Any] = field(default_factory=dict)
    bitrate: int | None = None
    processes: bool = False
    kinematic_hz: float = 100.0
    dynamic_hz: float = 1000.0
    plant_dt_ms: float = 1.0
    timeout_cycles: int = 3
    trigger: str = "sensor"
    time_scale: float | str = 1.0  #: or "auto": calibrated before the run (calibrate.py)
    margin: float = DEFAULT_MARGIN  #: headroom of the "auto" scale
    calibrate_s: float = DEFAULT_SECONDS  #: arm seconds the "auto" calibration measures
    ready_timeout_s: float = 30.0
    stop_timeout_s: float = 15.0
    kill: list[tuple[int, float]] = field(default_factory=list)
    restart: list[tuple[int, float]] = field(default_factory=list)
    quiet: bool = True
    nice: int = -10  # priority of the real-time parts (needs privilege; ignored without)


def uses_processes(opts: LaunchOptions) -> bool:
    """True if the parts run as OS processes (every interface but ``virtual``, or asked)."""
    return opts.processes or opts.interface != "virtual"


def node_options(cfg: LoopConfig, opts: LaunchOptions, index: int) -> NodeOptions:
    """Module ``index``'s run options in a launch of ``cfg`` with ``opts``."""
    return NodeOptions(index=index, modules=cfg.modules, kinematic_hz=opts.kinematic_hz,
                       dynamic_hz=opts.dynamic_hz, plant_dt_ms=opts.plant_dt_ms,
                       timeout_cycles=opts.timeout_cycles, fd=cfg.fd,
                       agent=dict(cfg.agent, law=cfg.law), dynamic=dict(cfg.dynamic),
                       loss=cfg.loss, latency_ms=cfg.latency_ms, jitter_ms=cfg.jitter_ms,
                       seed=cfg.seed, trigger=opts.trigger)


def plant_options(cfg: LoopConfig, opts: LaunchOptions) -> PlantOptions:
    """The plant's run options in a launch of ``cfg`` with ``opts``."""
    return PlantOptions(modules=cfg.modules, plant_dt_ms=opts.plant_dt_ms,
                        tracker_period_ms=1000.0 / opts.kinematic_hz,
                        target=tuple(cfg.target), gravity=cfg.gravity, seed=cfg.seed,
                        fd=cfg.fd)


def calibrate_launch(cfg: LoopConfig, opts: LaunchOptions) -> Calibration:
    """The calibration (hil_sim/runtime/calibrate.py) of a launch of ``cfg`` with ``opts``:
    its parts, rates, interface and process layout, on this machine now."""
    cfg.check()
    return calibrate(cfg, [node_options(cfg, opts, i) for i in range(1, cfg.modules + 1)],
                     plant_options(cfg, opts), interface=opts.interface,
                     io_channel=opts.io_channel, options=opts.bus_options,
                     processes=uses_processes(opts), margin=opts.margin,
                     seconds=opts.calibrate_s)


class StatusMonitor:
    """Decodes ModuleStatus frames seen by the logger: last state per module, and a record."""

    def __init__(self, modules: int, timebase: TimeBase) -> None:
        self.timebase = timebase
        bus = frames.arm_bus(modules)
        self.codecs = {f.can_id: (f.module, FrameCodec(f)) for f in bus.frames
                       if f.kind == frames.KIND_MODULE_STATUS}
        self.raw = [0] * 8
        self.seen: dict[int, int] = {}
        self.records: list[tuple[float, int, int, int, int]] = []  # t, module, state, flags, stale

    def on(self, msg) -> None:
        entry = self.codecs.get(msg.arbitration_id)
        if entry is None or len(msg.data) != 8:
            return
        module, codec = entry
        codec.unpack(msg.data, self.raw)
        self.seen[module] = self.raw[2]
        self.records.append((self.timebase.now_s(), module, self.raw[2], self.raw[3], self.raw[4]))


class Launch:
    """One launch (see the module doc); ``run()`` returns the LoopResult."""

    def __init__(self, cfg: LoopConfig, opts: LaunchOptions, out: Path) -> None:
        cfg.check()
        if cfg.faults:
            raise ValueError("faults: scenario [[faults]] are not run by launch; use --loss, "
                             "--latency-ms and --jitter-ms (live arm-bus faults)")
        for name in ("ready_timeout_s", "stop_timeout_s"):
            value = getattr(opts, name)
            if not (isinstance(value, (int, float)) and 0 < value < 1e5):
                raise ValueError(f"{name}: must be positive (seconds), got {value!r}")
        check_channel(opts.interface, opts.channel)
        check_channel(opts.interface, opts.io_channel, "io_channel")
        for module, _ in opts.kill + opts.restart:
            if not 1 <= module <= cfg.modules:
                raise ValueError(f"kill/restart: module must be in 1..{cfg.modules}, "
                                 f"got {module}")
        self.cfg = cfg
        self.opts = opts
        self.out = out
        self.processes = uses_processes(opts)
        self.calibration: Calibration | None = None
        if opts.time_scale == "auto":
            self.calibration = calibrate_launch(cfg, opts)
            opts.time_scale = self.calibration.scale
        self.timebase = TimeBase(check_time_scale(opts.time_scale))
        self.monitor = StatusMonitor(cfg.modules, self.timebase)
        self.children: dict[str, subprocess.Popen] = {}
        self.executor = Cooperative(self.timebase)
        self.executor_stop = threading.Event()
        self.executor_thread: threading.Thread | None = None
        self.parts: dict[str, Any] = {}  # name -> runtime in the executor (virtual)
        self.t0 = 0.0  # arm time [s] when every module was up (t = 0 of the run)
        self.t0_unix = 0.0  # that instant in Unix time [s] (python-can's timestamps)
        self.events: list[tuple[float, str]] = []

    # --- parts ----------------------------------------------------------------------------
    def node_options(self, index: int) -> NodeOptions:
        """Module ``index``'s run options."""
        return node_options(self.cfg, self.opts, index)

    def plant_options(self) -> PlantOptions:
        """The plant's run options."""
        return plant_options(self.cfg, self.opts)

    def _bus_args(self) -> list[str]:
        o = self.opts
        args = ["--interface", o.interface, "--channel", o.channel, "--io-channel", o.io_channel,
                "--time-scale", str(o.time_scale)]
        for key, value in o.bus_options.items():
            args += ["--bus-option", f"{key}={value}"]
        if o.bitrate is not None:
            args += ["--bitrate", str(o.bitrate)]
        return args

    def _spawn(self, name: str, argv: list[str]) -> None:
        log = open(self.out / f"{name}.out", "ab")  # noqa: SIM115 (closed with the process)
        cmd = [sys.executable, "-m", "hil_sim.cli", *argv, *self._bus_args(),
               "--out", str(self.out)]
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]))
        child = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT, env=env)
        log.close()
        self.children[name] = child
        if self.opts.nice:
            try:  # the real-time parts ahead of other work on the machine (needs privilege)
                os.setpriority(os.PRIO_PROCESS, child.pid, self.opts.nice)
            except OSError:
                pass

    def _start_node(self, index: int) -> None:
        name = frames.module_node(index)
        if self.processes:
            n = self.node_options(index)
            self._spawn(name, ["node", "--index", str(index), "--modules", str(n.modules),
                               "--kinematic-hz", str(n.kinematic_hz),
                               "--dynamic-hz", str(n.dynamic_hz),
                               "--plant-dt-ms", str(n.plant_dt_ms),
                               "--timeout-cycles", str(n.timeout_cycles),
                               "--trigger", n.trigger,
                               "--fault-loss", str(n.loss),
                               "--fault-latency-ms", str(n.latency_ms),
                               "--fault-jitter-ms", str(n.jitter_ms), "--seed", str(n.seed),
                               "--agent-json", json.dumps(n.agent),
                               "--dynamic-json", json.dumps(n.dynamic), "--quiet"])
        else:
            arm, (hil,) = self._pair(node_io_ids(index), [index])
            self._add_part(name, NodeRuntime(self.node_options(index), arm, hil,
                                             self.timebase))

    def _start_plant(self) -> None:
        if self.processes:
            p = self.plant_options()
            self._spawn("PLANT", ["plant", "--modules", str(p.modules),
                                  "--plant-dt-ms", str(p.plant_dt_ms),
                                  "--tracker-period-ms", str(p.tracker_period_ms),
                                  "--target", ",".join(str(v) for v in p.target),
                                  "--gravity", p.gravity, "--seed", str(p.seed), "--quiet"])
        else:
            arm, hil = self._pair(plant_io_ids(self.cfg.modules),
                                  list(range(1, self.cfg.modules + 1)))
            self._add_part("PLANT", PlantRuntime(self.plant_options(), arm, hil, self.timebase))

    def _pair(self, io_ids: list[int], modules: list[int]):
        o = self.opts
        return open_pair(o.interface, o.channel, o.io_channel, o.bus_options, o.bitrate,
                         io_ids=io_ids, modules=modules)

    def _add_part(self, name: str, runtime: Any) -> None:
        """Run ``runtime`` in the executor (started on first use)."""
        self.parts[name] = runtime
        self.executor.add(name, runtime)
        if self.executor_thread is None:
            self.executor_thread = threading.Thread(
                target=self.executor.run, args=(self.executor_stop,), name="executor",
                daemon=True)
            self.executor_thread.start()

    def executor_stats(self) -> dict[str, float] | None:
        """Polls, frames handed over and CPU load (CPU time / wall time) of the executor
        (None: the parts ran as processes)."""
        if self.executor_thread is None:
            return None
        e = self.executor
        return {"polls": e.polls, "frames": e.frames, "cpu_s": round(e.cpu_s, 3),
                "wall_s": round(e.wall_s, 3), "load": round(e.cpu_s / max(e.wall_s, 1e-9), 3)}

    def _kill_node(self, index: int) -> None:
        name = frames.module_node(index)
        self.events.append((self._t(), f"kill {name}"))
        if name in self.children:
            self.children.pop(name).kill()
        elif name in self.parts:  # power off: no clean-up, no files
            self.parts.pop(name)
            self.executor.remove(name, then=lambda part: part.close()).wait(
                self.opts.stop_timeout_s)

    def _t(self) -> float:
        """Arm time since the nodes were up [s]."""
        return self.timebase.now_s() - self.t0

    # --- run -------------------------------------------------------------------------------
    def run(self) -> LoopResult:
        cfg, o = self.cfg, self.opts
        self.out.mkdir(parents=True, exist_ok=True)
        for stale in self.out.glob("node_*.npz"):
            stale.unlink()
        logs = [self.out / "arm.log", self.out / "arm.blf", self.out / "arm.asc"]
        log_bus = open_bus(o.interface, o.channel, options=o.bus_options, bitrate=o.bitrate)
        host_bus = open_bus(o.interface, o.channel, options=o.bus_options, bitrate=o.bitrate)
        logger = BusLogger(log_bus, logs, quiet=True, bitrate=cfg.bitrate,
                           channel_map={o.channel: 0})
        # python-can's Notifier receives on its own thread: the logger writes every frame and
        # the status monitor reads the modules' states from the same stream
        log_notifier = can.Notifier(log_bus, [logger.handle, self.monitor.on],
                                    timeout=NOTIFIER_TIMEOUT_S)
        host = HostCommander(cfg.modules, fd=cfg.fd)
        host.set(mode="stop", strategy=cfg.strategy, graph=cfg.graph)
        host.set_target(np.asarray(cfg.target, dtype=float))
        if cfg.p_ref is not None:
            host.set_references(np.asarray(cfg.p_ref, dtype=float))
        host_port = SafeTxPort(host_bus, cfg.fd)
        wall0 = time.monotonic()
        if self.opts.nice:
            try:  # the host commander and the logger are bus nodes with deadlines too;
                # threads started from here on inherit it (Linux: per thread)
                os.setpriority(os.PRIO_PROCESS, 0, self.opts.nice)
            except OSError:
                pass
        switch = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)  # threads: hand the GIL over sooner
        collecting = gc.isenabled()
        gc.freeze()  # no collector pauses in the executor (its loops free by reference counting)
        gc.disable()
        try:
            self._start_plant()
            for i in range(1, cfg.modules + 1):
                self._start_node(i)
            self._wait_ready(host, host_port)
            self.t0 = self.timebase.now_s()
            self.t0_unix = time.time()  # the same instant on the bus logs' clock
            self._drive(host, host_port)
        finally:
            self._stop_everything()
            log_notifier.stop(timeout=o.stop_timeout_s)
            logger.close()
            log_bus.shutdown()
            host_bus.shutdown()
            sys.setswitchinterval(switch)
            gc.unfreeze()
            if collecting:
                gc.enable()
        wall = time.monotonic() - wall0
        return collect(self, logger, wall)

    def _send_host(self, host: HostCommander, port: SafeTxPort) -> None:
        for frame in host.frames():
            port.send(frame.can_id, frame.buf, frame.length)

    def _wait_ready(self, host: HostCommander, port: SafeTxPort) -> None:
        """STOP every host period (arm time) until every module sent a status frame past
        INIT; RuntimeError after ``ready_timeout_s`` of wall clock."""
        deadline = time.monotonic() + self.opts.ready_timeout_s
        n = self.cfg.modules
        while True:
            self._check_children()
            up = [m for m, state in self.monitor.seen.items() if state != frames.STATE_INIT]
            if len(up) == n:
                return
            if time.monotonic() > deadline:
                missing = sorted(set(range(1, n + 1)) - set(up))
                raise RuntimeError(f"launch: modules {missing} not up after "
                                   f"{self.opts.ready_timeout_s:.0f} s (see {self.out}/*.out)")
            self._send_host(host, port)
            self.timebase.sleep(self.cfg.host_period_ms / 1e3)

    def _check_children(self) -> None:
        for name, child in self.children.items():
            if child.poll() is not None:
                text = (self.out / f"{name}.out").read_text(errors="replace").strip()
                last = text.splitlines()[-1] if text else "no output"
                raise RuntimeError(f"launch: {name} exited with code {child.returncode}: {last}")

    def _drive(self, host: HostCommander, port: SafeTxPort) -> None:
        """The host's 100 ms cycle until the end; kills and restarts on time."""
        cfg = self.cfg
        schedule = sorted([(t, "kill", m) for m, t in self.opts.kill]
                          + [(t, "restart", m) for m, t in self.opts.restart])
        period = cfg.host_period_ms / 1e3
        k = 0
        while True:
            t = self._t()
            if t >= cfg.duration_s:
                return
            while schedule and schedule[0][0] <= t:
                _, what, module = schedule.pop(0)
                if what == "kill":
                    self._kill_node(module)
                else:
                    self.events.append((t, f"restart {frames.module_node(module)}"))
                    self._start_node(module)
            if t >= cfg.start_delay_s:
                host.set(mode="start")
            self._send_host(host, port)
            k += 1
            self.timebase.sleep(min(k * period, cfg.duration_s) - self._t())

    def _stop_everything(self) -> None:
        """Executor: stopped, then every part closed and written; processes: SIGTERM, then
        SIGKILL after stop_timeout_s."""
        for child in self.children.values():
            if child.poll() is None:
                child.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + self.opts.stop_timeout_s
        if self.executor_thread is not None:
            self.executor_stop.set()
            self.executor_thread.join(timeout=self.opts.stop_timeout_s)
            for runtime in self.parts.values():
                runtime.close()
                runtime.write(self.out)
        for name, child in self.children.items():
            try:
                child.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait(timeout=2.0)
                self.events.append((self._t(), f"SIGKILL {name} (no exit after SIGTERM)"))


def _at(times: np.ndarray, values: np.ndarray, t: np.ndarray, fill: Any) -> np.ndarray:
    """values at times t (the last record at or before each t; fill before the first)."""
    idx = np.searchsorted(times, t, side="right") - 1
    out = np.empty((len(t), *values.shape[1:]), dtype=values.dtype)
    ok = idx >= 0
    out[ok] = values[idx[ok]] if len(values) else fill
    out[~ok] = fill
    return out


def collect(launch: Launch, logger: BusLogger, wall_s: float) -> LoopResult:
    """Build the LoopResult of a finished launch from the files the parts wrote."""
    cfg, out, t0 = launch.cfg, launch.out, launch.t0
    path = out / "plant_history.npz"
    if not path.exists():
        raise RuntimeError(f"launch: the plant wrote no {path} (see {out}/PLANT.out)")
    plant = np.load(path)
    t_abs = plant["t"]
    keep = t_abs >= t0
    t = t_abs[keep] - t0
    n = cfg.modules
    q_cmd = np.full((len(t), n, 3), np.nan)
    states = np.full((len(t), n), -1, dtype=int)
    stale = np.zeros((len(t), n), dtype=int)
    rx_counts: dict[str, dict] = {}
    node_stats: dict[str, dict] = {}
    for i in range(1, n + 1):
        name = frames.module_node(i)
        f = out / f"node_{i:02d}.npz"
        if f.exists():
            h = np.load(f)
            q_cmd[:, i - 1] = _at(h["t"] - t0, h["q_cmd"], t, np.nan)
            states[:, i - 1] = _at(h["t"] - t0, h["state"], t, -1)
            stale[:, i - 1] = _at(h["t"] - t0, h["stale"], t, 0)
        js = out / f"node_{i:02d}.json"
        if js.exists():
            s = json.loads(js.read_text())
            rx_counts[name] = s["rx"]
            node_stats[name] = {"loops": s["loops"], "overruns": s["overruns"]}
    c = logger.counters
    per_sender: dict[str, dict] = {}
    senders = {fr.can_id: fr.sender for fr in frames.arm_bus(n, fd=cfg.fd).frames}
    for can_id, count in c.per_id.items():
        who = senders.get(can_id, f"0x{can_id:03x}")
        entry = per_sender.setdefault(who, {"tx_frames": 0, "rx_lost": 0, "rx_corrupted": 0})
        entry["tx_frames"] += count
    elapsed = max(wall_s, 1e-9)
    arm_stats = {"load": c.busy_s / elapsed, "frames": c.frames, "error_frames": c.error_frames,
                 "nodes": per_sender}
    result = LoopResult(config=cfg, t=t, tip_error=plant["tip_error"][keep], q=plant["q"][keep],
                        q_cmd=q_cmd, pressures_kpa=plant["pressures_kpa"][keep], states=states,
                        stale=stale, backbone=plant["backbone"], frame_pos=plant["frame_pos"],
                        tip=plant["tip"], arm_stats=arm_stats, node_stats=per_sender,
                        rx_counts=rx_counts, wall_s=wall_s, start_time_s=cfg.start_delay_s)
    plant_json = out / "plant.json"
    if plant_json.exists():
        node_stats["PLANT"] = {"loops": json.loads(plant_json.read_text())["loops"]}
    result.loop_stats = node_stats  # type: ignore[attr-defined]
    return result


#: a part that missed more than this fraction of any loop's deadlines fell behind
MAX_MISSED_FRACTION: float = 0.05


def missed_fractions(loop_stats: dict[str, dict]) -> dict[str, float]:
    """Per part, the largest fraction of deadlines missed by any of its loops (LoopStats:
    skipped, caught up or started a whole period late); a node's sensor-triggered dynamic
    runs have no deadlines of their own and are left out."""
    return {name: max((v["missed_fraction"] for loop, v in s["loops"].items()
                       if loop != "sensor"), default=0.0)
            for name, s in loop_stats.items()}
