"""One module's firmware in wall-clock time on python-can buses (``softarm node``).

The same :class:`firmware.node.ModuleNode` as in the simulated-time loop, driven by a
:class:`~hil_sim.runtime.deadline.DeadlineLoop`: dynamic task every ``1/dynamic_hz``, kinematic
task every ``1/kinematic_hz`` (phase 0.5 ms), status every 100 ms, and a history record every
``record_ms``; received frames are handed to the firmware between deadlines (one thread owns
the firmware). ``now_us`` is the node's own monotonic clock since boot [us].

Receive timeouts: the firmware's default is 3 cycles of each frame's DBC cycle time. With
other rates than the DBC's (emulated machines), ``timeouts_us`` scales them to the rates of
this run: tip and tracker frames ``timeout_cycles`` x the kinematic period, HIL pose frames
x the plant period, HIL gravity x 10 plant periods.

Dynamic trigger: ``timer`` (default) runs the dynamic task on its deadlines; ``sensor`` runs it
when this module's pose sample is complete (the orientation frame, sent after the position
frame, arrived: an MCU's ADC-complete interrupt), so the sensor-to-valve delay is the transport
time only, and the timer task becomes a watchdog that runs it when no sample came for one
period. The dynamic controller's delay margin is small (about 0.5 ms at 500 Hz,
docs/runtime.md), which is why the wall-clock launch uses ``sensor``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

from firmware import frames
from firmware.node import NodeConfig
from hil_sim.faults import FaultPlan, loss_and_latency
from hil_sim.firmwares import check_firmware, make_node
from hil_sim.runtime.deadline import NS_PER_S, LoopStats, Periodic
from hil_sim.runtime.livefaults import FaultyBus
from hil_sim.runtime.part import Part
from hil_sim.runtime.pump import RxSource, SafeTxPort
from hil_sim.runtime.timebase import TimeBase

STATUS_PERIOD_NS = frames.STATUS_PERIOD_MS * 1_000_000


@dataclass
class NodeOptions:
    """One node's run: index 1..modules, rates [Hz], receive timeouts, live arm-bus faults."""

    index: int
    modules: int
    kinematic_hz: float = 100.0
    dynamic_hz: float = 1000.0
    plant_dt_ms: float = 1.0
    timeout_cycles: int = 3
    fd: bool = False
    agent: dict[str, Any] = field(default_factory=dict)
    dynamic: dict[str, Any] = field(default_factory=dict)
    loss: float = 0.0
    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    seed: int = 0
    record_ms: float = 20.0
    trigger: str = "timer"
    firmware: str = "python"
    #: powered on into a running arm (an added or a replacement module, NodeConfig.hot_join)
    hot_join: bool = False
    #: this power-on's number (NodeConfig.boot_count; power_on_count keeps it in a file)
    boot_count: int = 0
    #: the dynamic law (NodeConfig.dynamic_law: "eq14" or "gravity") and the arm's mounting,
    #: the gravity g0 it assumes (NodeConfig.mounting)
    dynamic_law: str = "eq14"
    mounting: str = "hanging"

    def check(self) -> None:
        """ValueError naming the first bad field."""
        if not isinstance(self.modules, int) or not 1 <= self.modules <= frames.MAX_MODULES:
            raise ValueError(f"modules: must be an integer in 1..{frames.MAX_MODULES}, "
                             f"got {self.modules!r}")
        if not isinstance(self.index, int) or not 1 <= self.index <= self.modules:
            raise ValueError(f"index: must be in 1..{self.modules} (modules = {self.modules}), "
                             f"got {self.index!r}")
        for name in ("kinematic_hz", "dynamic_hz", "plant_dt_ms", "record_ms"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0 < value < 1e6):
                raise ValueError(f"{name}: must be a number > 0, got {value!r}")
        check_firmware(self.firmware)
        if self.trigger not in ("timer", "sensor"):
            raise ValueError(f"trigger: must be 'timer' or 'sensor', got {self.trigger!r}")
        if not isinstance(self.timeout_cycles, int) or self.timeout_cycles < 1:
            raise ValueError(f"timeout_cycles: must be an integer >= 1, "
                             f"got {self.timeout_cycles!r}")
        if not 0.0 <= self.loss < 1.0:
            raise ValueError(f"fault_loss: must be in [0, 1), got {self.loss!r}")
        if self.latency_ms < 0 or not 0 <= self.jitter_ms <= max(self.latency_ms, 0.0):
            raise ValueError(f"fault_jitter_ms: must be in [0, latency {self.latency_ms}] ms "
                             f"(latency >= 0), got {self.jitter_ms!r}")

    def timeouts_us(self) -> dict[int, int]:
        """Receive timeouts for this run's rates (see module doc)."""
        c = self.timeout_cycles
        kin = round(c * 1e6 / self.kinematic_hz)
        pose = round(c * self.plant_dt_ms * 1e3)
        return {frames.KIND_MODULE_TIP: kin, frames.KIND_TRACKER_POSITION: kin,
                frames.KIND_TRACKER_ORIENTATION: kin, frames.KIND_HIL_TIP_POSITION: pose,
                frames.KIND_HIL_TIP_ORIENTATION: pose, frames.KIND_HIL_GRAVITY: 10 * pose}

    def fault_plan(self) -> FaultPlan | None:
        """The receive faults of this node's arm bus (None: no faults)."""
        faults = loss_and_latency(self.loss, self.latency_ms, self.jitter_ms)
        return FaultPlan(faults, seed=self.seed * 1000 + self.index) if faults else None


def power_on_count(path: Path) -> int:
    """A module's non-volatile boot counter kept in the file ``path`` (missing: never booted):
    read, stepped and written back; this power-on's number. ValueError if the file holds
    anything but a count."""
    text = path.read_text().strip() if path.exists() else "0"
    if not text.isdigit():
        raise ValueError(f"nvm: {path} must hold a boot count (an integer >= 0), got {text!r}")
    count = int(text) + 1
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"{count}\n")
    return count


class NodeRuntime(Part):
    """One module on two buses (arm, HIL I/O), in arm time ``timebase`` (see module doc)."""

    def __init__(self, opts: NodeOptions, arm: can.BusABC, hil: can.BusABC,
                 timebase: TimeBase | None = None) -> None:
        opts.check()
        self.opts = opts
        self.timebase = timebase or TimeBase()
        plan = opts.fault_plan()
        self.arm = FaultyBus(arm, rx=plan, node=frames.module_node(opts.index), channel="arm",
                             time_scale=self.timebase.scale) if plan is not None else arm
        self.hil = hil
        self.buses = [self.arm, hil]
        self.arm_port = SafeTxPort(self.arm, opts.fd)
        self.hil_port = SafeTxPort(hil, False)
        cfg = NodeConfig(modules=opts.modules, index=opts.index, fd=opts.fd,
                         kinematic_hz=float(opts.kinematic_hz), agent=dict(opts.agent),
                         dynamic=dict(opts.dynamic, rate_hz=float(opts.dynamic_hz)),
                         timeouts_us=opts.timeouts_us(), hot_join=opts.hot_join,
                         boot_count=opts.boot_count, dynamic_law=opts.dynamic_law,
                         mounting=opts.mounting)
        self.node = make_node(opts.firmware, cfg, self.arm_port, self.hil_port)
        i = opts.index
        own_arm = frozenset((frames.ID_BASE_MODULE_TIP + i, frames.ID_BASE_MODULE_STATUS + i))
        self.sources = [RxSource(self.arm, "arm", own_arm),
                        RxSource(hil, "hil", frozenset((frames.ID_BASE_HIL_PRESSURE_CMD + i,)))]
        self.t0_ns = self.timebase.now_ns()
        node = self.node
        self.pose_id = frames.ID_BASE_HIL_TIP_ORIENTATION + i
        self.sensor_runs = LoopStats(round(NS_PER_S / opts.dynamic_hz))
        self.last_dynamic_ns = 0
        self.tasks = {
            "dynamic": Periodic("dynamic", round(NS_PER_S / opts.dynamic_hz), self._dynamic_timer,
                                on_overrun=node.note_overrun),
            "kinematic": Periodic("kinematic", round(NS_PER_S / opts.kinematic_hz),
                                  lambda now: node.kinematic_task(self._us(now)),
                                  phase_ns=500_000, on_overrun=node.note_overrun),
            "status": Periodic("status", STATUS_PERIOD_NS,
                               lambda now: node.status_task(self._us(now)), phase_ns=250_000),
            "record": Periodic("record", round(opts.record_ms * 1e6), self._record),
        }
        self.history: list[tuple] = []
        self.frames_in = {"arm": 0, "hil": 0}

    def _dynamic_timer(self, now_ns: int) -> None:
        if self.opts.trigger == "timer" or \
                now_ns - self.last_dynamic_ns >= self.tasks["dynamic"].period_ns:
            self._dynamic(now_ns)

    def _dynamic(self, now_ns: int) -> None:
        self.last_dynamic_ns = now_ns
        self.node.dynamic_task(self._us(now_ns))

    def _us(self, now_ns: int) -> int:
        return (now_ns - self.t0_ns) // 1000

    def handle(self, tag: str, msg: can.Message) -> None:
        """Hand one received frame to the firmware (its receive interrupt); with the sensor
        trigger, a complete pose sample runs the dynamic task at once."""
        now_ns = self.timebase.now_ns()
        now = self._us(now_ns)
        self.frames_in[tag] += 1
        node = self.node
        if tag == "arm":
            node.on_arm_frame(msg.arbitration_id, msg.dlc, msg.data, now)
            return
        node.on_hil_frame(msg.arbitration_id, msg.dlc, msg.data, now)
        if msg.arbitration_id == self.pose_id and self.opts.trigger == "sensor":
            self.sensor_runs.record(now_ns, now_ns)
            self._dynamic(now_ns)

    def _record(self, now_ns: int) -> None:
        n = self.node
        self.history.append((now_ns / NS_PER_S, np.array(n.agent.q_cmd) / 2.0**24, n.state,
                             n.stale_neighbours, n.fault_flags))

    def stats(self) -> dict[str, Any]:
        """Loop statistics, receive counts, firmware counters and the topology (JSON-ready)."""
        n = self.node
        name = frames.module_node(self.opts.index)
        return {
            "node": name,
            "loops": {k: t.stats.summary() for k, t in self.tasks.items() if k != "record"}
            | ({"sensor": self.sensor_runs.summary()} if self.opts.trigger == "sensor" else {}),
            "overruns": n.overruns,
            "frames_in": dict(self.frames_in),
            "tx_errors": self.arm_port.errors + self.hil_port.errors,
            "rx": {"accepted": n.arm_rx.accepted, "lost": n.arm_rx.lost,
                   "ignored": n.arm_rx.counts[0], "rejected": n.arm_rx.rejected(),
                   "sensor_rejected": n.sensor_rejected},
            "faults": getattr(self.arm, "stats", None) if isinstance(self.arm, FaultyBus)
            else None,
            "final_state": n.state,
            # the run-time topology (Python firmware): changes carried out without a restart,
            # and the arm's N at the end
            "topology": {"changes": n.topo_changes, "modules": n.cfg.modules}
            if self.opts.firmware == "python" else None,
        }

    def write(self, out_dir: Path) -> None:
        """DIR/node_II.npz (t [s, monotonic], q_cmd, state, stale, flags) and node_II.json."""
        out_dir.mkdir(parents=True, exist_ok=True)
        stem = out_dir / f"node_{self.opts.index:02d}"
        h = self.history
        np.savez(f"{stem}.npz", t=np.array([r[0] for r in h]),
                 q_cmd=np.array([r[1] for r in h]).reshape(len(h), 3),
                 state=np.array([r[2] for r in h], dtype=int),
                 stale=np.array([r[3] for r in h], dtype=int),
                 flags=np.array([r[4] for r in h], dtype=int))
        Path(f"{stem}.json").write_text(json.dumps(self.stats(), indent=2) + "\n")


def format_loop_stats(stats: dict[str, Any]) -> str:
    """One line per loop: nominal period, jitter and lateness p50/p99/max [us], overruns."""
    lines = []
    for name, s in stats["loops"].items():
        lines.append(f"{stats['node']} {name:9s} period {s['period_us']:8.0f} us  jitter p50 "
                     f"{s['jitter_p50_us']:7.0f} p99 {s['jitter_p99_us']:7.0f} max "
                     f"{s['jitter_max_us']:7.0f} us  overruns {s['overruns']}  runs {s['runs']}")
    return "\n".join(lines)
