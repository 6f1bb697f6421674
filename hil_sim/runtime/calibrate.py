"""What this machine can hold now: the time scale at which a wall-clock launch keeps its rates.

A launch runs every part on deadlines in arm time (hil_sim/runtime/timebase.py); with
``--time-scale S`` each arm second gets S wall seconds. The calibration measures, right before
a run and on the machine as it is (other processes included), what one arm second of the
whole arm costs, and picks S so that the parts use at most ``1 / margin`` of what they get:

1. **The parts on a stepped clock.** The real parts of the run (the plant with the tracker,
   the N firmware nodes, the host commander and the bus logger, writing real log files into a
   temporary folder) run in one cooperative executor on private in-process buses (the
   launch's own kind for an in-process launch, ``virtual`` or ``local``; python-can's
   ``virtual`` for a process layout, whose interface is step 3's), on a clock that jumps to
   the next deadline instead of sleeping, so they run flat out: the executor's per-part wall
   time (``Cooperative.busy_ns``) over the arm seconds run is each part's **load**, wall
   seconds per arm second at scale 1. A CPU-bound process on the same core takes its share
   of that wall time, so it raises every load, and so the scale. The host sends START and
   the run's target from the start, so the nodes run their laws; the first ``warmup_s`` are
   not counted. Live faults are left out (their delays need a real clock).
2. **The real clock.** A stepped clock never sleeps, but a real run wakes up for every
   deadline and reads the clock for every frame: the same parts run once more, in one
   executor on the real clock at the one-thread scale of step 1, for 0.6 x the measured arm
   seconds; this thread's CPU time per arm second over the stepped run's is the
   **real-clock factor** (measured: about 1.3 on the host, more under emulation), which
   multiplies every load. The same trial measures each task's **wake-up lateness** (start
   minus deadline, in wall time): where other work holds the cores, a thread that sleeps
   until a 1 ms deadline waits for the scheduler whatever CPU time it needs, so the scale
   must also put LATE_MARGIN x its 99th percentile within the shortest period
   (:func:`latency_scale`; 6-10 % of the deadlines of a 2 ms loop missed at the CPU's scale
   1.0-1.2 on the local bus beside two CPU-bound processes before this bound).
3. **The interface's cost per frame** (``processes`` only: udp_multicast, socketcan, ...): a
   burst of frames sent and received on the run's HIL I/O channel (a simulator-only bus; no
   part runs yet), through the same receive thread and queue as a part process. Each
   process's load adds its frames per arm second (sent, received, and on udp_multicast its
   own frames again, which the interface loops back; counted in step 1) times that cost.
4. **The CPUs** (one process per part): a fixed busy loop runs alone, then in one forked
   child per CPU this process may run on (its affinity: ``taskset``), all over the same
   wall-clock window; their summed speed over the lone speed is the **capacity**, in CPUs
   of the speed the loads were measured at. It is what the parts can get side by side: it
   drops when other processes hold some CPUs, and it also sees what /proc/stat cannot (a
   virtual machine's vCPUs sharing the host's cores with other work).
5. **The scale.** One thread (``virtual``: every part in the executor, the logger in a second
   thread under the same GIL): demand = the sum of the loads (wall time: it already holds
   whatever other processes took of this thread's CPU). One process per part: demand =
   max(the busiest process, the sum of the loads / the capacity). The scale is
   ``margin x demand``, rounded up to 0.1, at least 1 (real time) and at least the latency
   scale of step 2.

``softarm calibrate`` prints it; ``softarm launch --time-scale auto`` runs at it and records
the calibration in summary.json (``runtime.calibration``).
"""

from __future__ import annotations

import math
import os
import queue
import struct
import tempfile
import threading
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import can
import numpy as np

from firmware import frames
from hil_sim.closed_loop import LoopConfig
from hil_sim.runtime.cooperative import Cooperative
from hil_sim.runtime.deadline import NS_PER_S, LoopStats, Periodic
from hil_sim.runtime.interfaces import IN_PROCESS_INTERFACES, io_options, open_bus
from hil_sim.runtime.node_process import NodeOptions, NodeRuntime
from hil_sim.runtime.options import node_io_ids, open_pair, plant_io_ids
from hil_sim.runtime.part import Part
from hil_sim.runtime.plant_process import PlantOptions, PlantRuntime
from hil_sim.runtime.pump import RxPump, RxSource, SafeTxPort
from hil_sim.runtime.timebase import TimeBase, check_time_scale
from host.bus.logger import BusLogger
from host.nodes.commander import HostCommander

#: default headroom: the parts may use at most half of the wall time they get
DEFAULT_MARGIN: float = 2.0
#: arm seconds measured by default (after the warm-up)
DEFAULT_SECONDS: float = 0.5
DEFAULT_WARMUP_S: float = 0.2
#: frames of the interface measurement
FRAME_BURST: int = 20
FRAME_COUNT: int = 400
#: an ID no part uses, on the HIL I/O channel, sent only before any part starts
CALIBRATION_ID: int = 0x7F0
#: the launcher's own bus nodes (one process with the logger thread)
LAUNCHER: str = "LAUNCHER"
LOGGER: str = "LOGGER"
#: the capacity probe: its window [s], the forked children's common start after the fork
#: [s], the busy loop's round, and the least capacity it reports [CPUs]
CAPACITY_S: float = 0.3
CAPACITY_START_S: float = 0.1
SPIN_ROUND: int = 1000
MIN_CAPACITY: float = 0.25
#: the real-clock trial: its share of the measured arm seconds (at least TRIAL_MIN_S), and
#: the largest factor it may report
TRIAL_SHARE: float = 0.6
TRIAL_MIN_S: float = 0.1
MAX_REAL_CLOCK_FACTOR: float = 4.0
#: the wake-up lateness the scale must absorb: its quantile over the trial's task starts, the
#: headroom on it, and the fewest starts of a task that count
LATE_QUANTILE: float = 0.99
LATE_MARGIN: float = 1.5
LATE_MIN_STARTS: int = 20


class SteppedTimeBase(TimeBase):
    """Arm time that stands still while a part computes and jumps over every sleep, so an
    executor on it runs as fast as the machine lets it (scale 1; integer nanoseconds)."""

    def __init__(self) -> None:
        super().__init__(1.0)
        self._now_ns = 0

    def now_ns(self) -> int:
        """Arm time [ns]: advanced only by ``sleep``."""
        return self._now_ns

    def sleep(self, arm_s: float) -> None:
        """Advance arm time by ``arm_s`` seconds at once (at least 1 ns)."""
        if arm_s > 0:
            self._now_ns += max(1, round(arm_s * NS_PER_S))


class HostPart(Part):
    """The host commander as a part: its frames every ``period_ms`` of arm time."""

    def __init__(self, host: HostCommander, bus: can.BusABC, period_ms: int, fd: bool) -> None:
        self.host = host
        self.port = SafeTxPort(bus, fd)
        self.buses = [bus]
        self.sources = []
        self.tasks = {"host": Periodic("host", period_ms * 1_000_000, self._send)}

    def _send(self, _now_ns: int) -> None:
        for frame in self.host.frames():
            self.port.send(frame.can_id, frame.buf, frame.length)

    def handle(self, tag: str, msg: can.Message) -> None:
        """The host receives nothing."""


class LoggerPart(Part):
    """The bus logger as a part: every arm-bus frame to its files."""

    def __init__(self, logger: BusLogger, bus: can.BusABC) -> None:
        self.logger = logger
        self.buses = [bus]
        self.sources = [RxSource(bus, "arm")]
        self.tasks = {}

    def handle(self, tag: str, msg: can.Message) -> None:
        """One frame to the log files."""
        self.logger.handle(msg)


@dataclass
class Calibration:
    """What one arm second costs here, and the scale chosen from it (see module doc).

    Loads are wall seconds per arm second at scale 1; frames per arm second; the frame cost
    in microseconds of wall time per frame sent or received (0 for the executor)."""

    modules: int
    processes: bool
    interface: str
    rates: dict[str, float]
    measured_s: float
    wall_s: float
    part_load: dict[str, float]
    part_frames_per_s: dict[str, float]
    frame_cost_us: float
    cpus: int
    capacity: float
    cpu_share: float
    real_clock_factor: float
    #: the smallest scale at which the trial's wake-up lateness (LATE_QUANTILE of every
    #: task's starts, x LATE_MARGIN) stays within the task's period (1: no lower bound)
    latency_scale: float
    loads: dict[str, float]
    demand: float
    margin: float
    scale: float

    def to_json(self) -> dict[str, Any]:
        """JSON-ready fields, rounded for reading."""
        out = asdict(self)
        for key in ("part_load", "part_frames_per_s", "loads"):
            out[key] = {k: round(v, 4) for k, v in out[key].items()}
        for key in ("measured_s", "wall_s", "frame_cost_us", "demand", "capacity",
                    "cpu_share", "real_clock_factor", "latency_scale"):
            out[key] = round(out[key], 4)
        return out

    def line(self) -> str:
        """One line: the scale, the demand and the busiest process."""
        busiest = max(self.loads, key=self.loads.get)
        layout = "one process per part" if self.processes else "one thread"
        return (f"calibration: time scale {self.scale:g} (margin {self.margin:g} x demand "
                f"{self.demand:.3f}; {layout} on {self.cpus} CPU(s)"
                + (f", capacity {self.capacity:.2f}" if self.processes else "")
                + f"; busiest {busiest} "
                f"{self.loads[busiest]:.3f} wall s per arm s; {self.measured_s:g} arm s "
                f"measured in {self.wall_s:.2f} wall s"
                + (f"; wake-up lateness asks for {self.latency_scale:g}"
                   if self.latency_scale > 1.0 else "") + ")")


def choose_scale(loads: dict[str, float], processes: bool, capacity: float,
                 margin: float) -> tuple[float, float]:
    """(demand, scale) from the loads (see module doc, step 5); ``capacity`` in CPUs."""
    total = sum(loads.values())
    demand = max(max(loads.values()), total / capacity) if processes else total
    scale = max(1.0, math.ceil(margin * demand * 10 - 1e-9) / 10)
    return demand, scale


def spin_rate(until: float) -> float:
    """Rounds of a fixed busy loop per wall second from now until ``until``
    (time.perf_counter seconds)."""
    rounds = 0
    t0 = now = time.perf_counter()
    while (now := time.perf_counter()) < until:
        for _ in range(SPIN_ROUND):
            pass
        rounds += 1
    return rounds / max(now - t0, 1e-9)


def parallel_capacity(cpus: int, seconds: float = CAPACITY_S) -> float:
    """What ``cpus`` processes side by side get, in CPUs of this process's lone speed
    (module doc, step 4): the busy loop alone, then in ``cpus`` forked children over one
    wall-clock window. At least MIN_CAPACITY, at most ``cpus``."""
    solo = spin_rate(time.perf_counter() + seconds)
    start = time.perf_counter() + CAPACITY_START_S  # every child spins over this window
    children: list[tuple[int, int]] = []
    for _ in range(cpus):
        read_fd, write_fd = os.pipe()
        pid = os.fork()
        if pid == 0:  # child: spin over the window, report the rate, leave at once
            os.close(read_fd)
            while time.perf_counter() < start:
                pass
            os.write(write_fd, struct.pack("d", spin_rate(start + seconds)))
            os._exit(0)
        os.close(write_fd)
        children.append((pid, read_fd))
    total = 0.0
    for pid, read_fd in children:
        with os.fdopen(read_fd, "rb") as pipe:
            data = pipe.read(8)
        os.waitpid(pid, 0)
        total += struct.unpack("d", data)[0] if len(data) == 8 else 0.0
    return min(float(cpus), max(MIN_CAPACITY, total / max(solo, 1e-9)))


@dataclass
class PartsMeasurement:
    """What the stepped run measured: its wall time [s], each part's load [wall s per arm s],
    frames sent and received per arm second, and the CPUs (module doc, step 1)."""

    wall_s: float
    load: dict[str, float]
    tx_per_s: dict[str, float]
    rx_per_s: dict[str, float]
    cpu_share: float  #: this process's CPU time / wall time (below 1: other work took some)


def build_parts(cfg: LoopConfig, node_opts: list[NodeOptions], plant_opts: PlantOptions,
                clock: TimeBase, log_dir: Path, bus: str = "virtual"
                ) -> tuple[dict[str, Part], BusLogger, list[can.BusABC]]:
    """The run's parts on private in-process buses (``bus``: "virtual" or "local"), on
    ``clock``: (parts by name, the logger writing into ``log_dir``, a listener bus on the arm
    channel and one on the I/O channel). The host sends START and the target from the
    start."""
    n = cfg.modules
    tag = uuid.uuid4().hex[:12]
    arm_ch, io_ch = f"calibrate-{tag}", f"calibrate-{tag}-io"
    listeners = [can.Bus(interface=bus, channel=ch) for ch in (arm_ch, io_ch)]
    parts: dict[str, Part] = {}
    arm, hil = open_pair(bus, arm_ch, io_ch, {}, io_ids=plant_io_ids(n),
                         modules=list(range(1, n + 1)))
    parts["PLANT"] = PlantRuntime(plant_opts, arm, hil, clock)
    for opts in node_opts:
        arm, (hil_bus,) = open_pair(bus, arm_ch, io_ch, {},
                                    io_ids=node_io_ids(opts.index), modules=[opts.index])
        parts[frames.module_node(opts.index)] = NodeRuntime(opts, arm, hil_bus, clock)
    host = HostCommander(n, fd=cfg.fd)
    host.set(mode="start", strategy=cfg.strategy, graph=cfg.graph)
    host.set_target(np.asarray(cfg.target, dtype=float))
    if cfg.p_ref is not None:
        host.set_references(np.asarray(cfg.p_ref, dtype=float))
    parts[frames.HOST] = HostPart(host, can.Bus(interface=bus, channel=arm_ch),
                                  cfg.host_period_ms, cfg.fd)
    logs = [log_dir / f"arm{s}" for s in (".log", ".blf", ".asc")]
    logger = BusLogger(None, logs, quiet=True, bitrate=cfg.bitrate)
    parts[LOGGER] = LoggerPart(logger, can.Bus(interface=bus, channel=arm_ch))
    return parts, logger, listeners


def _close(parts: dict[str, Part], logger: BusLogger | None,
           listeners: list[can.BusABC]) -> None:
    if logger is not None:
        logger.close()
    for part in parts.values():
        part.close()
    for bus in listeners:
        bus.shutdown()


@contextmanager
def executor_with_parts(cfg: LoopConfig, node_opts: list[NodeOptions],
                        plant_opts: PlantOptions, clock: TimeBase, bus: str = "virtual"
                        ) -> Iterator[tuple[Cooperative, dict[str, Part], list[can.BusABC]]]:
    """An executor on ``clock`` with the run's parts added (build_parts on ``bus``, logs in a
    temporary folder), and the listeners; every part, the logger and the listeners closed at
    exit."""
    executor = Cooperative(clock)
    with tempfile.TemporaryDirectory(prefix="softarm-calibrate-") as tmp:
        parts, logger, listeners = build_parts(cfg, node_opts, plant_opts, clock, Path(tmp),
                                               bus)
        try:
            for name, part in parts.items():
                executor.add(name, part)
            yield executor, parts, listeners
        finally:
            _close(parts, logger, listeners)


def measure_parts(cfg: LoopConfig, node_opts: list[NodeOptions], plant_opts: PlantOptions,
                  seconds: float, warmup_s: float, bus: str = "virtual") -> PartsMeasurement:
    """Run the parts on a stepped clock on ``bus`` buses (module doc, step 1)."""
    with executor_with_parts(cfg, node_opts, plant_opts, SteppedTimeBase(), bus) as (
            executor, parts, listeners):
        stop = threading.Event()
        executor.run(stop, round(warmup_s * NS_PER_S))
        busy0 = dict(executor.busy_ns)
        rx0 = {name: _received(part) for name, part in parts.items()}
        _drain(listeners)
        cpu0 = time.process_time()
        wall0 = time.perf_counter()
        executor.run(stop, round((warmup_s + seconds) * NS_PER_S))
        wall = time.perf_counter() - wall0
        share = min(1.0, (time.process_time() - cpu0) / max(wall, 1e-9))
        tx = _sent_by(cfg.modules, listeners, cfg.fd)
        rx = {name: (_received(part) - rx0[name]) / seconds for name, part in parts.items()}
    load = {name: (executor.busy_ns[name] - busy0[name]) / NS_PER_S / seconds
            for name in parts}
    overhead = max(0.0, wall / seconds - sum(load.values()))  # the executor's own loop
    total = sum(load.values()) or 1.0
    load = {name: v + overhead * v / total for name, v in load.items()}
    return PartsMeasurement(wall_s=wall, load=load,
                            tx_per_s={name: tx.get(name, 0) / seconds for name in parts},
                            rx_per_s=rx, cpu_share=share)


def real_clock_factor(cfg: LoopConfig, node_opts: list[NodeOptions], plant_opts: PlantOptions,
                      m: PartsMeasurement, scale: float, seconds: float,
                      bus: str = "virtual") -> tuple[float, float]:
    """How much more CPU the parts take per arm second on the real clock than on the stepped
    one (module doc, step 2): the same parts in one executor at ``scale`` for ``seconds`` of
    arm time; this thread's CPU time per arm second over the stepped run's, in [1, 4]; and
    the latency scale of that trial's task starts (:func:`latency_scale`)."""
    clock = TimeBase(scale)
    with executor_with_parts(cfg, node_opts, plant_opts, clock, bus) as (executor, _,
                                                                        listeners):
        cpu0 = time.thread_time()
        executor.run(threading.Event(), clock.now_ns() + round(seconds * NS_PER_S))
        cpu = time.thread_time() - cpu0
        _drain(listeners)
        late = latency_scale([task.stats for task in executor.tasks], scale)
    stepped = sum(m.load.values()) * m.cpu_share
    return min(MAX_REAL_CLOCK_FACTOR, max(1.0, cpu / seconds / max(stepped, 1e-9))), late


def latency_scale(stats: list[LoopStats], scale: float) -> float:
    """The smallest time scale at which the tasks' wake-up lateness, as measured at ``scale``
    (their LoopStats on the arm clock: lateness x scale is wall time), stays within their
    periods: max over the tasks with LATE_MIN_STARTS starts or more of LATE_MARGIN x the
    LATE_QUANTILE of the wall lateness / the period, rounded up to 0.1 (at least 1). CPU time
    is not all a run needs: where other work holds the cores, a thread that wakes for a 1 ms
    deadline waits for the scheduler, whatever it would have used."""
    needed = 1.0
    for st in stats:
        if len(st.lateness) < LATE_MIN_STARTS:
            continue
        late = sorted(st.lateness)
        q = late[min(len(late) - 1, int(LATE_QUANTILE * len(late)))] * scale
        needed = max(needed, LATE_MARGIN * q / st.period_ns)
    return math.ceil(needed * 10 - 1e-9) / 10


def _received(part: Part) -> int:
    return sum(src.received for src in part.sources)


def _drain(buses: list[can.BusABC]) -> None:
    for bus in buses:
        while bus.recv(timeout=0.0) is not None:
            pass


def _sent_by(n: int, listeners: list[can.BusABC], fd: bool) -> dict[str, int]:
    """Frames waiting on the listeners, counted per part that sent them (the tracker counts
    for the plant: they share a process)."""
    sender = {f.can_id: f.sender for f in frames.arm_bus(n, fd=fd).frames}
    hil_sender = {f.can_id: f.sender for f in frames.hil_bus(n).frames}
    out: dict[str, int] = {}
    for bus, names in zip(listeners, (sender, hil_sender), strict=True):
        while (msg := bus.recv(timeout=0.0)) is not None:
            who = names.get(msg.arbitration_id, "")
            who = "PLANT" if who == frames.TRACKER else who
            out[who] = out.get(who, 0) + 1
    return out


def frame_cost_s(interface: str, io_channel: str, options: dict[str, Any],
                 count: int = FRAME_COUNT) -> float:
    """Wall seconds per frame sent and received on ``interface``'s channel ``io_channel``
    through a receive thread and a queue, as a part process receives (module doc, step 3)."""
    opts = io_options(interface, options, 0)
    tx = open_bus(interface, io_channel, options=opts, field="io_channel")
    rx = open_bus(interface, io_channel, options=dict(
        opts, can_filters=[{"can_id": CALIBRATION_ID, "can_mask": 0x7FF, "extended": False}]),
        field="io_channel")
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    pump = RxPump(RxSource(rx, "calibration"), inbox, poll_s=0.01)
    msg = can.Message(arbitration_id=CALIBRATION_ID, is_extended_id=False, data=bytes(8))
    got = 0
    try:
        t0 = time.perf_counter()
        for k in range(count):
            tx.send(msg)
            if k % FRAME_BURST == FRAME_BURST - 1:
                while got < k + 1 - FRAME_BURST // 2:
                    inbox.get(timeout=2.0)
                    got += 1
        while got < count:
            inbox.get(timeout=2.0)
            got += 1
        wall = time.perf_counter() - t0
    except queue.Empty:
        raise ValueError(f"io_channel: calibration frames sent on {interface} channel "
                         f"{io_channel!r} did not come back ({got} of {count})") from None
    finally:
        pump.stop()
        tx.shutdown()
        rx.shutdown()
    return wall / (2 * count)  # each frame is sent once and received once


#: interfaces that hand a socket's own frames back to it (udp_multicast loops multicast
#: datagrams back; the receiver drops them by ID, after paying for them)
LOOPS_OWN_FRAMES: frozenset[str] = frozenset({"udp_multicast"})


def part_frames(m: PartsMeasurement, interface: str) -> dict[str, float]:
    """Frames per arm second each part pays for on ``interface``: sent, received, and its own
    frames again where the interface loops them back."""
    own = 2.0 if interface in LOOPS_OWN_FRAMES else 1.0
    return {name: own * m.tx_per_s[name] + m.rx_per_s[name] for name in m.load}


def process_loads(n: int, part_load: dict[str, float], frames_per_s: dict[str, float],
                  cost_s: float) -> dict[str, float]:
    """Load of each process of a multi-process launch: the plant (and tracker), each node,
    and the launcher (host commander and logger)."""
    loads = {name: part_load[name] + frames_per_s[name] * cost_s
             for name in ["PLANT", *(frames.module_node(i) for i in range(1, n + 1))]}
    loads[LAUNCHER] = sum(part_load[k] + frames_per_s[k] * cost_s for k in (frames.HOST, LOGGER))
    return loads


def calibrate(cfg: LoopConfig, node_opts: list[NodeOptions], plant_opts: PlantOptions, *,
              interface: str, io_channel: str, options: dict[str, Any], processes: bool,
              margin: float = DEFAULT_MARGIN, seconds: float = DEFAULT_SECONDS,
              warmup_s: float = DEFAULT_WARMUP_S) -> Calibration:
    """Measure and choose the time scale for a launch of ``cfg`` with these parts (see the
    module doc). ValueError naming margin / calibrate_s if they are out of range, or
    time_scale if the machine needs more than the largest scale."""
    if not (isinstance(margin, (int, float)) and 1.0 <= margin <= 10.0):
        raise ValueError(f"margin: must be in [1, 10] (the parts may use 1/margin of the "
                         f"wall time they get), got {margin!r}")
    if not (isinstance(seconds, (int, float)) and 0.05 <= seconds <= 60.0):
        raise ValueError(f"calibrate_s: must be in [0.05, 60] arm seconds, got {seconds!r}")
    quiet = [NodeOptions(**{**asdict(o), "loss": 0.0, "latency_ms": 0.0, "jitter_ms": 0.0})
             for o in node_opts]
    # an in-process launch is measured on its own kind of bus; the parts of a process layout
    # on virtual buses, their interface's frame cost added below (step 3)
    bus = interface if interface in IN_PROCESS_INTERFACES else "virtual"
    m = measure_parts(cfg, quiet, plant_opts, seconds, warmup_s, bus)
    _, trial_scale = choose_scale(m.load, False, 1.0, margin)
    factor, late_scale = real_clock_factor(cfg, quiet, plant_opts, m, trial_scale,
                                           max(TRIAL_MIN_S, seconds * TRIAL_SHARE), bus)
    m.load = {name: v * factor for name, v in m.load.items()}
    cpus = len(os.sched_getaffinity(0))
    per_s = part_frames(m, interface)
    if processes:
        cost = frame_cost_s(interface, io_channel, options)
        loads = process_loads(cfg.modules, m.load, per_s, cost)
        capacity = parallel_capacity(cpus)
    else:
        cost = 0.0
        loads = {"executor": sum(m.load.values())}
        capacity = 1.0
    demand, scale = choose_scale(loads, processes, capacity, margin)
    scale = max(scale, late_scale)
    if scale > 1000.0:
        raise ValueError(f"time_scale: this machine needs {scale:g} (demand {demand:.1f} wall "
                         f"s per arm s x margin {margin:g}), more than the largest, 1000")
    check_time_scale(scale)
    rates = {"kinematic_hz": node_opts[0].kinematic_hz if node_opts else 0.0,
             "dynamic_hz": node_opts[0].dynamic_hz if node_opts else 0.0,
             "plant_dt_ms": plant_opts.plant_dt_ms}
    return Calibration(modules=cfg.modules, processes=processes, interface=interface,
                       rates=rates, measured_s=seconds, wall_s=m.wall_s, part_load=m.load,
                       part_frames_per_s=per_s, frame_cost_us=cost * 1e6, cpus=cpus,
                       capacity=capacity, cpu_share=m.cpu_share,
                       real_clock_factor=factor, latency_scale=late_scale, loads=loads,
                       demand=demand, margin=float(margin), scale=scale)
