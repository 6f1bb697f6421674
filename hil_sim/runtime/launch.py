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
tests. The scenario's topology events (``LoopConfig.events``, Python firmware) change the arm
while it runs, as the simulated-time loop does (hil_sim/closed_loop.py): ``add_module`` grows
the plant at its tip (PlantRuntime.request_modules; a plant process reads it from its
standard input) and starts module N+1 as a hot-joining node; once its status frame says it
is up (its boot takes a process start), the host announces N+1 with the next topology version
(HostCommander.set_modules) and the running modules re-form. ``remove_module`` stops the tip
module (SIGTERM: its history is kept), shrinks the plant and announces N-1 at once;
``replace_module`` powers module M off (as ``kill``) and a new, hot-joining node on in its
place ``swap_s`` later; N does not change. Times (durations, events, records) are arm time
(hil_sim/runtime/timebase.py): real time, or ``time_scale`` times slower for machines too
slow for the loop; timeouts for the parts to come up and to stop are wall-clock.

Results: the plant writes its ground truth to DIR/plant_history.npz and every node its history
to DIR/node_II.npz (see plant_process / node_process); :func:`collect` turns them into a
:class:`hil_sim.closed_loop.LoopResult` for ``summarize`` and ``write_figures``, on the
plant's time grid (t = 0 when the nodes were up). :meth:`Launch.timing` says what the run
really did: the arm time each part reached in the run's window (its loops' served periods,
from their skipped deadlines), whether the run fell behind (:func:`fell_behind`) and the
time scale that would hold it (:func:`suggest_scale`).

Ctrl-C (SIGINT) during the run stops it as at its end (the parts stopped and written, the
logs closed, the result collected) and ``run`` returns with ``interrupted`` set; a SIGINT
during that stop, or after the run's end, only sets ``interrupted`` (the stop has its own
timeouts).
"""

from __future__ import annotations

import gc
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import can
import numpy as np

from firmware import frames
from firmware.codec import FrameCodec
from hil_sim.closed_loop import EVENT_WINDOW_S, LoopConfig, LoopResult
from hil_sim.pressure_steps import steps_after_events
from hil_sim.runtime.calibrate import DEFAULT_MARGIN, DEFAULT_SECONDS, Calibration, calibrate
from hil_sim.runtime.cooperative import Cooperative
from hil_sim.runtime.deadline import reached
from hil_sim.runtime.interfaces import IN_PROCESS_INTERFACES, check_channel, open_bus
from hil_sim.runtime.node_process import NodeOptions, NodeRuntime, power_on_count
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

    def check(self, modules: int, duration_s: float) -> None:
        """ValueError naming the first option that cannot work in a launch of ``modules``
        modules for ``duration_s`` arm seconds: a timeout, ``processes`` on the ``virtual``
        interface (python-can's virtual bus does not cross processes), a kill/restart module
        or time out of range, a restart of a module not killed before it, a second kill of a
        module without a restart between."""
        for name in ("ready_timeout_s", "stop_timeout_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0 < value < 1e5):
                raise ValueError(f"{name}: must be positive (seconds), got {value!r}")
        if self.processes and self.interface in IN_PROCESS_INTERFACES:
            raise ValueError(f"processes: the {self.interface} bus does not cross processes; "
                             f"use --processes with socketcan or udp_multicast, or leave it "
                             f"out ({self.interface} runs every part in one thread)")
        events = [(t, "kill", m) for m, t in self.kill] + \
            [(t, "restart", m) for m, t in self.restart]
        for t, what, module in events:
            if not 1 <= module <= modules:
                raise ValueError(f"kill/restart: module must be in 1..{modules}, got {module}")
            if not (math.isfinite(t) and 0 <= t <= duration_s):
                raise ValueError(f"{what}: {module}@{t:g} is outside the run [0, "
                                 f"{duration_s:g}] s")
        powered: dict[int, float | None] = {}  # module -> time of its kill, None: running
        for t, what, module in sorted(events):  # the order _drive runs them in
            killed_at = powered.get(module)
            if what == "kill":
                if killed_at is not None:
                    raise ValueError(f"kill: module {module} is killed at {killed_at:g} s and "
                                     f"again at {t:g} s without a --restart {module}@T between")
                powered[module] = t
            elif killed_at is None or killed_at >= t:
                raise ValueError(f"restart: {module}@{t:g} without an earlier --kill "
                                 f"{module}@T0 (T0 < {t:g}): module {module} is running")
            else:
                powered[module] = None


def uses_processes(opts: LaunchOptions) -> bool:
    """True if the parts run as OS processes (every interface but the in-process ``virtual``
    and ``local``, or asked)."""
    return opts.processes or opts.interface not in IN_PROCESS_INTERFACES


def module_counts(cfg: LoopConfig) -> list[int]:
    """The arm's module count at the start of ``cfg``'s run and after each topology event."""
    counts = [cfg.modules]
    for ev in cfg.events:
        counts.append(counts[-1] + {"add_module": 1, "remove_module": -1}.get(ev.kind, 0))
    return counts


def most_modules(cfg: LoopConfig) -> int:
    """The most modules the arm of ``cfg`` has during the run."""
    return max(module_counts(cfg))


def node_options(cfg: LoopConfig, opts: LaunchOptions, index: int, modules: int | None = None,
                 hot_join: bool = False) -> NodeOptions:
    """Module ``index``'s run options in a launch of ``cfg`` with ``opts``, in an arm of
    ``modules`` modules (default ``cfg.modules``), joining it running if ``hot_join``."""
    return NodeOptions(index=index, modules=cfg.modules if modules is None else modules,
                       hot_join=hot_join, dynamic_law=cfg.dynamic_law, mounting=cfg.gravity,
                       kinematic_hz=opts.kinematic_hz,
                       dynamic_hz=opts.dynamic_hz, plant_dt_ms=opts.plant_dt_ms,
                       timeout_cycles=opts.timeout_cycles, fd=cfg.fd,
                       agent=dict(cfg.agent, law=cfg.law), dynamic=dict(cfg.dynamic),
                       loss=cfg.loss, latency_ms=cfg.latency_ms, jitter_ms=cfg.jitter_ms,
                       seed=cfg.seed, trigger=opts.trigger, firmware=cfg.firmware)


def largest_arm(cfg: LoopConfig) -> LoopConfig:
    """``cfg``'s arm at its most modules, without events: the start's, or the one the first
    event that takes the arm there leaves (with that event's formation references)."""
    counts = module_counts(cfg)
    most = max(counts)
    p_ref = cfg.p_ref
    if counts[0] != most:
        p_ref = next(ev.p_ref for ev, n in zip(cfg.events, counts[1:], strict=True)
                     if n == most)
    return replace(cfg, modules=most, events=[], p_ref=p_ref)


def plant_options(cfg: LoopConfig, opts: LaunchOptions) -> PlantOptions:
    """The plant's run options in a launch of ``cfg`` with ``opts``."""
    return PlantOptions(modules=cfg.modules, plant_dt_ms=opts.plant_dt_ms,
                        tracker_period_ms=1000.0 / opts.kinematic_hz,
                        target=tuple(cfg.target), gravity=cfg.gravity, seed=cfg.seed,
                        fd=cfg.fd, kernel=cfg.plant_kernel, max_modules=most_modules(cfg))


def calibrate_launch(cfg: LoopConfig, opts: LaunchOptions) -> Calibration:
    """The calibration (hil_sim/runtime/calibrate.py) of a launch of ``cfg`` with ``opts``:
    its parts, rates, interface and process layout, on this machine now; an arm that grows is
    calibrated at its largest (largest_arm)."""
    cfg.check()
    cfg = largest_arm(cfg)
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
        self.raw = [0] * max(codec.n_signals for _, codec in self.codecs.values())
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
    """One launch (see the module doc): the options checked and the time scale calibrated
    when made; ``run(out)`` runs it into the folder ``out`` and returns the LoopResult."""

    def __init__(self, cfg: LoopConfig, opts: LaunchOptions) -> None:
        cfg.check()
        if cfg.events and cfg.firmware != "python":
            raise ValueError(f"firmware: topology events in a launch need the Python firmware "
                             f"(a C node process's image holds its boot arm size only; the "
                             f"simulated run gives the C nodes every size the events reach), "
                             f"got {cfg.firmware!r}")
        if cfg.faults:
            raise ValueError("faults: scenario [[faults]] are not run by launch; use --loss, "
                             "--latency-ms and --jitter-ms (live arm-bus faults)")
        opts.check(min(module_counts(cfg)), cfg.duration_s)
        check_channel(opts.interface, opts.channel)
        check_channel(opts.interface, opts.io_channel, "io_channel")
        self.cfg = cfg
        self.opts = opts
        self.out = Path()  # the output folder, set by run()
        self.processes = uses_processes(opts)
        self.calibration: Calibration | None = None
        if opts.time_scale == "auto":
            self.calibration = calibrate_launch(cfg, opts)
            opts.time_scale = self.calibration.scale
        self.timebase = TimeBase(check_time_scale(opts.time_scale))
        self.most = most_modules(cfg)  #: the most modules of the run
        self.monitor = StatusMonitor(self.most, self.timebase)
        self.children: dict[str, subprocess.Popen] = {}
        self.executor = Cooperative(self.timebase)
        self.executor_stop = threading.Event()
        self.executor_thread: threading.Thread | None = None
        self.parts: dict[str, Any] = {}  # name -> runtime in the executor (virtual)
        self.t0 = 0.0  # arm time [s] when every module was up (t = 0 of the run)
        self.t0_unix = 0.0  # that instant in Unix time [s] (python-can's timestamps)
        self.started = False  # every module was up: the run's window began
        self.t_end = 0.0  # arm time [s] when the host stopped driving (end or interrupt)
        self.wall_t0 = 0.0  # monotonic wall clock [s] at t0 ...
        self.wall_end = 0.0  # ... and at t_end
        self.interrupted = False  # Ctrl-C (SIGINT) came during the run
        self._armed = False  # a SIGINT raises KeyboardInterrupt (while starting and driving)
        self.events: list[tuple[float, str]] = []
        self.modules = cfg.modules  #: N of the arm as it is now
        #: (t_s, kind, modules after) of each topology event carried out (LoopResult.events)
        self.topology: list[tuple[float, str, int]] = []
        #: an added module the host announces once it is up: (index, p_ref, wall deadline [s])
        self._joining: tuple[int, Any, float] | None = None
        self.retired: list[tuple[str, subprocess.Popen]] = []  # removed modules' processes
        #: module index -> the serial number of the module in that place (a new module, added
        #: or a replacement, gets the next one); each serial's boot counter is its NVM file
        self.serials = {i: i for i in range(1, cfg.modules + 1)}
        self._next_serial = cfg.modules + 1

    # --- parts ----------------------------------------------------------------------------
    def node_options(self, index: int, hot_join: bool = False) -> NodeOptions:
        """Module ``index``'s run options in the arm as it is now."""
        return node_options(self.cfg, self.opts, index, self.modules, hot_join)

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

    def _spawn(self, name: str, argv: list[str], stdin: int | None = None) -> None:
        log = open(self.out / f"{name}.out", "ab")  # noqa: SIM115 (closed with the process)
        cmd = [sys.executable, "-m", "hil_sim.cli", *argv, *self._bus_args(),
               "--out", str(self.out), "--stop-with-parent"]
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]))
        child = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT, env=env,
                                 stdin=stdin)
        log.close()
        self.children[name] = child
        if self.opts.nice:
            try:  # the real-time parts ahead of other work on the machine (needs privilege)
                os.setpriority(os.PRIO_PROCESS, child.pid, self.opts.nice)
            except OSError:
                pass

    def _nvm(self, index: int) -> Path:
        """The non-volatile boot counter of the module now at ``index`` (DIR/nvm/)."""
        return self.out / "nvm" / f"serial_{self.serials[index]:04d}"

    def _new_serial(self, index: int) -> None:
        """A new module (a new serial number) in place ``index``."""
        self.serials[index] = self._next_serial
        self._next_serial += 1

    def _start_node(self, index: int, hot_join: bool = False) -> None:
        name = frames.module_node(index)
        if self.processes:
            n = self.node_options(index, hot_join)
            self._spawn(name, ["node", "--index", str(index), "--modules", str(n.modules),
                               "--kinematic-hz", str(n.kinematic_hz),
                               "--dynamic-hz", str(n.dynamic_hz),
                               "--plant-dt-ms", str(n.plant_dt_ms),
                               "--timeout-cycles", str(n.timeout_cycles),
                               "--trigger", n.trigger, "--firmware", n.firmware,
                               "--fault-loss", str(n.loss),
                               "--fault-latency-ms", str(n.latency_ms),
                               "--fault-jitter-ms", str(n.jitter_ms), "--seed", str(n.seed),
                               "--agent-json", json.dumps(n.agent),
                               "--dynamic-json", json.dumps(n.dynamic), "--quiet",
                               "--nvm", str(self._nvm(index)),
                               "--dynamic-law", n.dynamic_law, "--mounting", n.mounting,
                               *(["--hot-join"] if hot_join else [])])
        else:
            n = self.node_options(index, hot_join)
            n.boot_count = power_on_count(self._nvm(index))
            arm, (hil,) = self._pair(node_io_ids(index), [index])
            self._add_part(name, NodeRuntime(n, arm, hil, self.timebase))

    def _start_plant(self) -> None:
        if self.processes:
            p = self.plant_options()
            self._spawn("PLANT", ["plant", "--modules", str(p.modules),
                                  "--plant-dt-ms", str(p.plant_dt_ms),
                                  "--tracker-period-ms", str(p.tracker_period_ms),
                                  "--target", ",".join(str(v) for v in p.target),
                                  "--gravity", p.gravity, "--seed", str(p.seed),
                                  "--plant-kernel", p.kernel, "--quiet",
                                  *(["--max-modules", str(self.most), "--topology-stdin"]
                                    if self.cfg.events else [])],
                        stdin=subprocess.PIPE if self.cfg.events else None)
        else:
            arm, hil = self._pair(plant_io_ids(self.most), list(range(1, self.most + 1)))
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
        wall = max(e.wall_s, 1e-9)
        return {"polls": e.polls, "frames": e.frames, "cpu_s": round(e.cpu_s, 3),
                "wall_s": round(e.wall_s, 3), "load": round(e.cpu_s / wall, 3),
                "busy": round(min(1.0, sum(e.busy_ns.values()) / 1e9 / wall), 3)}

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
    def run(self, out: Path) -> LoopResult:
        """Run the arm, its files into the folder ``out`` (made if missing); Ctrl-C stops
        it early (``interrupted``, see the module doc)."""
        cfg, o = self.cfg, self.opts
        self.out = out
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
        with self._sigint_handled():
            try:
                try:
                    self._armed = True
                    self._start_plant()
                    for i in range(1, cfg.modules + 1):
                        self._start_node(i)
                    self._wait_ready(host, host_port)
                    self.t0 = self.timebase.now_s()
                    self.t0_unix = time.time()  # the same instant on the bus logs' clock
                    self.wall_t0 = time.monotonic()
                    self.started = True
                    self._drive(host, host_port)
                    self._armed = False
                except KeyboardInterrupt:
                    self.events.append((self._t() if self.started else 0.0,
                                        "interrupted (SIGINT)"))
                self.t_end = self.timebase.now_s()
                self.wall_end = time.monotonic()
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

    @contextmanager
    def _sigint_handled(self) -> Iterator[None]:
        """While armed, SIGINT raises KeyboardInterrupt once (and disarms); any SIGINT sets
        ``interrupted``. The previous handler is back afterwards. Only in the main thread
        (elsewhere Python's own handling stays)."""
        if threading.current_thread() is not threading.main_thread():
            yield
            return

        def on_sigint(_sig: int, _frame: object) -> None:
            self.interrupted = True
            if self._armed:
                self._armed = False
                raise KeyboardInterrupt

        previous = signal.signal(signal.SIGINT, on_sigint)
        try:
            yield
        finally:
            signal.signal(signal.SIGINT, signal.default_int_handler if previous is None
                          else previous)

    def timing(self, loop_stats: dict[str, dict]) -> dict[str, Any]:
        """What the run really did, from its parts' loop statistics (``LoopResult.loop_stats``,
        whose loops gain ``run_expected_s``, ``run_reached_s`` and ``run_skipped``, and lose
        their ``skips_ms``): see :func:`timing_report`."""
        # the window's arm length: the duration itself unless interrupted (t0 + duration - t0
        # is not the duration in floating point)
        window = min(max(self.t_end - self.t0, 0.0), self.cfg.duration_s)
        starts = {name: self.t0 + t for t, event in self.events
                  for what, _, name in [event.partition(" ")] if what == "restart"}
        stops: dict[str, float] = {}  # a module taken off (and not added again) ran until then
        for t, event in self.events:
            what, _, name = event.partition(" ")
            if what == "remove":
                stops[name] = self.t0 + t
            elif what == "add":
                stops.pop(name, None)
        executor = self.executor_stats()
        return timing_report(loop_stats, self.t0, window, starts, self.wall_end - self.wall_t0,
                             scale=self.timebase.scale, margin=self.opts.margin,
                             busy=executor["busy"] if executor else 1.0, stops=stops)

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
                said = "".join(f"; {name}: {self._last_line(name)}" for name in
                               map(frames.module_node, missing) if name in self.children)
                raise RuntimeError(f"launch: modules {missing} not up after "
                                   f"{self.opts.ready_timeout_s:.0f} s{said}")
            self._send_host(host, port)
            self.timebase.sleep(self.cfg.host_period_ms / 1e3)

    def _check_children(self) -> None:
        for name, child in self.children.items():
            if child.poll() is not None:
                raise RuntimeError(f"launch: {name} exited with code {child.returncode}: "
                                   f"{self._last_line(name)}")

    def _last_line(self, name: str) -> str:
        """The last line part process ``name`` wrote to its DIR/NAME.out (the message names
        it: a failed launch's folder does not stay, hil_sim/outputs.py)."""
        text = (self.out / f"{name}.out").read_text(errors="replace").strip()
        return text.splitlines()[-1] if text else "no output"

    def _drive(self, host: HostCommander, port: SafeTxPort) -> None:
        """The host's 100 ms cycle until the end; kills and restarts on time."""
        cfg = self.cfg
        schedule = sorted([(t, "kill", m) for m, t in self.opts.kill]
                          + [(t, "restart", m) for m, t in self.opts.restart]
                          + [(ev.t_s, ev.kind, k) for k, ev in enumerate(cfg.events)]
                          + [(ev.t_s + ev.swap_s, "swap_in", k)
                             for k, ev in enumerate(cfg.events) if ev.kind == "replace_module"])
        period = cfg.host_period_ms / 1e3
        k = 0
        while True:
            t = self._t()
            if t >= cfg.duration_s:
                return
            while schedule and schedule[0][0] <= t:
                _, what, which = schedule.pop(0)
                if what == "kill":
                    self._kill_node(which)
                elif what == "restart":
                    self.events.append((t, f"restart {frames.module_node(which)}"))
                    self._start_node(which)
                else:
                    self._topology_event(what, cfg.events[which], host)
            self._announce_joined(host)
            if t >= cfg.start_delay_s:
                host.set(mode="start")
            self._send_host(host, port)
            k += 1
            self.timebase.sleep(min(k * period, cfg.duration_s) - self._t())

    # --- topology events --------------------------------------------------------------------
    def _topology_event(self, what: str, ev: Any, host: HostCommander) -> None:
        """Carry out a topology event (or a replacement's swap-in) now (module doc)."""
        t = self._t()
        if what == "replace_module":
            self._kill_node(ev.module)
            self.topology.append((t, what, self.modules))
        elif what == "swap_in":
            self.events.append((t, f"swap in {frames.module_node(ev.module)}"))
            self._new_serial(ev.module)
            self._start_node(ev.module, hot_join=True)
        elif what == "add_module":
            if self._joining is not None:
                raise RuntimeError(f"launch: add_module at {ev.t_s:g} s while module "
                                   f"{self._joining[0]} is still booting")
            n = self.modules + 1
            self._resize_plant(n)
            self.modules = n
            self.events.append((t, f"add {frames.module_node(n)}"))
            self._new_serial(n)
            self._start_node(n, hot_join=True)
            self._joining = (n, ev.p_ref, time.monotonic() + self.opts.ready_timeout_s)
            self.topology.append((t, what, n))
        else:  # remove_module
            n = self.modules - 1
            self._stop_node(n + 1)
            self._resize_plant(n)
            self.modules = n
            host.set_modules(n, ev.p_ref)
            self.topology.append((t, what, n))

    def _announce_joined(self, host: HostCommander) -> None:
        """Announce the added module's arm once its status frame says it is up (RuntimeError
        if it is not within ready_timeout_s)."""
        if self._joining is None:
            return
        index, p_ref, deadline = self._joining
        if self.monitor.seen.get(index, frames.STATE_INIT) != frames.STATE_INIT:
            self._joining = None
            host.set_modules(index, p_ref)
            self.events.append((self._t(), f"announce {index} modules"))
        elif time.monotonic() > deadline:
            name = frames.module_node(index)
            said = f": {self._last_line(name)}" if name in self.children else ""
            raise RuntimeError(f"launch: added module {index} not up after "
                               f"{self.opts.ready_timeout_s:.0f} s{said}")

    def _resize_plant(self, n: int) -> None:
        """Ask the plant for an arm of ``n`` modules (its process reads it on stdin)."""
        plant = self.parts.get("PLANT")
        if plant is not None:
            plant.request_modules(n)
            return
        pipe = self.children["PLANT"].stdin
        assert pipe is not None  # spawned with a pipe when the run has topology events
        pipe.write(f"modules {n}\n".encode())
        pipe.flush()

    def _stop_node(self, index: int) -> None:
        """Take module ``index`` off: stopped cleanly (SIGTERM; the executor: closed and
        written), so its history up to now is kept."""
        name = frames.module_node(index)
        self.events.append((self._t(), f"remove {name}"))
        if name in self.children:
            child = self.children.pop(name)
            child.send_signal(signal.SIGTERM)
            self.retired.append((name, child))
        elif name in self.parts:
            self.parts.pop(name)
            self.executor.remove(name, then=lambda part: (part.close(), part.write(self.out)))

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
        plant = self.children.get("PLANT")
        if plant is not None and plant.stdin is not None:
            plant.stdin.close()
        for name, child in [*self.children.items(), *self.retired]:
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
    """Build the LoopResult of a finished launch from the files the parts wrote
    (RuntimeError if the plant wrote none or nothing after t = 0)."""
    cfg, out, t0 = launch.cfg, launch.out, launch.t0
    path = out / "plant_history.npz"
    plant_json = out / "plant.json"
    if not launch.started:
        raise RuntimeError("launch: stopped before every module was up")
    if not (path.exists() and plant_json.exists()):
        said = f": {launch._last_line('PLANT')}" if "PLANT" in launch.children else ""
        raise RuntimeError(f"launch: the plant did not write {path.name} and "
                           f"{plant_json.name}{said}")
    plant = np.load(path)
    t_abs = plant["t"]
    keep = t_abs >= t0
    if not keep.any():
        raise RuntimeError("launch: the plant recorded nothing after t = 0")
    t = t_abs[keep] - t0
    n = launch.most  # the module axis: the most modules of the run (NaN where fewer)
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
    plant_stats = json.loads(plant_json.read_text())
    result = LoopResult(config=cfg, t=t, tip_error=plant["tip_error"][keep], q=plant["q"][keep],
                        q_cmd=q_cmd, pressures_kpa=plant["pressures_kpa"][keep], states=states,
                        stale=stale, backbone=plant["backbone"], frame_pos=plant["frame_pos"],
                        tip=plant["tip"], arm_stats=arm_stats, node_stats=per_sender,
                        rx_counts=rx_counts, wall_s=wall_s, start_time_s=cfg.start_delay_s,
                        plant_kernel=plant_stats["kernel"],
                        modules=plant["modules"][keep] if cfg.events else None,
                        events=list(launch.topology),
                        event_pressure_step_kpa=steps_after_events(
                            t, plant["command_step_kpa"][keep], [ev[0] for ev in launch.topology],
                            EVENT_WINDOW_S, plant_options(cfg, launch.opts).record_ms / 1e3))
    node_stats["PLANT"] = {"loops": plant_stats["loops"]}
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


#: a run in which a part reached less than this share of the run's arm time fell behind
MIN_REACHED_FRACTION: float = 0.99
#: the smallest share of its periods the plant is taken to have served (suggest_scale)
MIN_SHARE: float = 0.01
#: the largest time scale there is (hil_sim/runtime/timebase.py)
MAX_SCALE: float = 1000.0


def fell_behind(parts: dict[str, dict[str, Any]]) -> list[str]:
    """Why a run fell behind (empty: it did not), from :func:`timing_report`'s ``parts``: a
    part that reached less than MIN_REACHED_FRACTION of the arm time it ran for, or missed
    more than MAX_MISSED_FRACTION of a loop's deadlines (skipped, caught up or late)."""
    why = [f"{name} reached {p['reached_s']:.2f} of {p['expected_s']:.2f} arm s "
           f"({p['loop']} loop)" for name, p in parts.items()
           if p["reached_fraction"] < MIN_REACHED_FRACTION]
    why += [f"{name} missed {p['missed_fraction']:.1%} of its {p['missed_loop']} deadlines"
            for name, p in parts.items() if p["missed_fraction"] > MAX_MISSED_FRACTION]
    return why


def suggest_scale(scale: float, margin: float, busy: float, share: float) -> float:
    """The time scale that would hold a run that fell behind at ``scale``: the parts' demand
    ``busy`` x ``scale`` / ``share`` (wall s per arm s: the wall time they were busy per arm
    second, ``busy`` being their share of the wall clock, divided by the share of the
    plant's periods served on time), times ``margin`` (as the calibration), rounded up to
    0.1, at least ``scale`` + 0.1, at most MAX_SCALE."""
    demand = busy * scale / max(share, MIN_SHARE)
    return min(MAX_SCALE, math.ceil(round(max(scale + 0.1, margin * demand) * 10, 6)) / 10)


def timing_report(loop_stats: dict[str, dict], t0: float, window: float,
                  starts: dict[str, float], wall_s: float, *, scale: float, margin: float,
                  busy: float, stops: dict[str, float] | None = None) -> dict[str, Any]:
    """What a run really did in its window [t0, t0 + window] of arm time [s] (a part in
    ``starts``, restarted, from that arm time on; one in ``stops``, taken off the arm, up to
    that arm time; ``wall_s``: the window's wall-clock length):

    - ``parts``: per part, of its loop that reached the least (``loop``; a node's sensor
      runs have no deadlines and are left out), ``expected_s`` (the window, from the part's
      first start if later), ``reached_s`` (its served periods x period, deadline.reached)
      and ``reached_fraction``; over all its loops ``skipped`` (periods skipped in the
      window) and ``late`` (catch-up runs and late starts, over the part's life); and its
      largest ``missed_fraction`` (missed_fractions) with that loop (``missed_loop``);
    - ``arm_s``: the arm time the plant reached (its steps in the window x plant dt),
      ``window_s`` the window's arm length (the duration, unless interrupted),
      ``window_wall_s`` its wall-clock length, ``realtime_factor`` = arm_s / window_wall_s;
    - ``fell_behind`` (:func:`fell_behind`), ``behind`` (why) and ``suggested_time_scale``
      (:func:`suggest_scale` with the plant's share of periods on time: reached_fraction x
      (1 - late fraction); None if the run held).
    """
    parts: dict[str, dict[str, Any]] = {}
    end = t0 + window
    stops = stops or {}
    for name, stats in loop_stats.items():
        loops = {k: v for k, v in stats["loops"].items() if k != "sensor"}
        for v in loops.values():
            r = reached(v, starts.get(name, t0), min(end, stops.get(name, end)))
            v.pop("skips_ms")
            v.update(run_expected_s=r["expected_s"], run_reached_s=r["reached_s"],
                     run_skipped=r["skipped"])
        shares = {k: v["run_reached_s"] / v["run_expected_s"] if v["run_expected_s"] else 1.0
                  for k, v in loops.items()}
        worst = min(shares, key=shares.__getitem__)
        missed = max(loops, key=lambda k: loops[k]["missed_fraction"])
        parts[name] = {
            "loop": worst, "expected_s": loops[worst]["run_expected_s"],
            "reached_s": loops[worst]["run_reached_s"], "reached_fraction": shares[worst],
            "skipped": sum(v["run_skipped"] for v in loops.values()),
            "late": sum(v["late_steps"] + v["overruns"] for v in loops.values()),
            "missed_fraction": loops[missed]["missed_fraction"], "missed_loop": missed}
    plant = loop_stats["PLANT"]["loops"]["plant"]
    arm_s = plant["run_reached_s"]
    why = fell_behind(parts)
    on_time = (arm_s / window if window else 0.0) * \
        (1 - (plant["late_steps"] + plant["overruns"]) / max(plant["deadlines"], 1))
    return {"window_s": window, "arm_s": arm_s, "window_wall_s": wall_s,
            "realtime_factor": arm_s / wall_s if wall_s > 0 else 0.0, "parts": parts,
            "fell_behind": bool(why), "behind": why,
            "suggested_time_scale": suggest_scale(scale, margin, busy, on_time) if why
            else None}
