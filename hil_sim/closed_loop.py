"""The whole arm in the loop, in deterministic simulated time: the engine of ``softarm run``.

Parts (each its own module): N firmware nodes (firmware/node.py) on their own drifting,
jittery clocks (hil_sim/clock.py); the arm bus, a modelled CAN bus with arbitration and exact
frame durations (hil_sim/simbus.py), and the HIL I/O channel, an ideal point-to-point channel
(sensors and pressures, dbc/hil_io.dbc); the plant (host/plant), stepped every plant dt in
global time; the tip tracker (host/nodes/tracker.py) and the host commander
(host/nodes/commander.py) as
nodes on the arm bus; faults from one seeded plan (hil_sim/faults.py); a tap that logs the
arm bus. Everything is driven by one Scheduler (hil_sim/scheduler.py), so a run is a pure
function of its configuration and seed.

Topology events (``LoopConfig.events``, either firmware): ``add_module`` bolts a new module
(a new serial) onto the tip (the plant by Plant.resized, the new node, its ports and tasks,
the plant's channel end), ``remove_module`` takes the tip module off (its node powered off
for good, the plant shrunk), ``replace_module`` swaps module ``module`` for a new one (a new
serial) that boots into the same place; the host then announces the new N with the next
topology version (HostCommander.set_modules) and every running module re-forms without a
restart (firmware/node.py, _change_topology). The tracker measures whichever module is the
tip, and the tip error is the arm's as it is. Each module keeps a boot count per serial (its
non-volatile memory), sent in its status frame.
"""

from __future__ import annotations

import math
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import can
import numpy as np

from firmware import frames
from firmware.commands import GRAPH_NAMES, LAW_NAMES, STRATEGY_NAMES
from firmware.node import DYNAMIC_LAWS, ModuleNode, NodeConfig
from hil_sim import cfirmware
from hil_sim.arm_fanout import ArmFanOut
from hil_sim.clock import NodeClock
from hil_sim.cplant_io import CPlantIO
from hil_sim.faults import FaultPlan, Scope, loss_and_latency
from hil_sim.firmwares import check_firmware, make_node
from hil_sim.hil_link import HilLink
from hil_sim.pressure_steps import CommandSteps
from hil_sim.scheduler import NS_PER_S, Scheduler
from hil_sim.settling import settle_time
from hil_sim.simbus import DataTxPort, SimBus, SimNodeBus
from host.nodes.canport import BusTxPort
from host.nodes.commander import HostCommander
from host.nodes.plant_io import PlantIO
from host.nodes.tracker import TipTracker
from host.plant.integrator import IntegratorParams
from host.plant.kernels import KERNELS
from host.plant.plant import Plant, PlantConfig
from host.plant.sensors import SensorConfig

MS = 1_000_000  # ns
#: the sensor readings a StuckSensor or NoiseBurst fault can act on (their ``sensor`` names)
FAULTY_SENSORS: tuple[str, ...] = ("tip_position",)
#: the loop's two channels (a fault's ``channel``)
CHANNELS: tuple[str, ...] = ("arm", "hil")
#: the topology events of a run (TopologyEvent.kind)
EVENT_KINDS: tuple[str, ...] = ("add_module", "remove_module", "replace_module")
#: the serial number of the first module; module i of the initial arm has SERIAL_BASE + i,
#: each module added or swapped in later the next unused one
SERIAL_BASE: int = 0x1000
#: the pressure-step window after each event [s] (LoopResult.event_pressure_step_kpa)
EVENT_WINDOW_S: float = 2.0


@dataclass
class TopologyEvent:
    """At ``t_s`` [s]: a module added at the tip, the tip module removed, or module
    ``module`` (1..N-1) replaced by a new one, off the bus for ``swap_s`` [s]; ``p_ref``: the
    formation's reference local tips (N', 3) [m] for the arm after the event (Formation)."""

    kind: str
    t_s: float
    module: int | None = None
    swap_s: float = 0.5
    p_ref: np.ndarray | None = None


@dataclass
class LoopConfig:
    """One closed-loop run (SI units; periods in ms). Validated by ``check``."""

    modules: int = 3
    strategy: str = "consensus"
    graph: str = "star"
    law: str = "default"
    target: tuple[float, float, float] = (0.0723, -0.175, 0.574)
    p_ref: np.ndarray | None = None
    duration_s: float = 20.0
    seed: int = 0
    bitrate: int = 1_000_000
    fd: bool = False
    data_bitrate: int | None = None
    kinematic_period_ms: int = 10
    dynamic_period_ms: int = 1
    status_period_ms: int = 100
    tracker_period_ms: int = 10
    host_period_ms: int = 100
    plant_dt_ms: int = 1
    start_delay_s: float = 0.2  # host sends START after this (modules boot, sensors settle)
    loss: float = 0.0
    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    faults: list[Scope] = field(default_factory=list)
    clock_drift_ppm: float = 50.0  # module i drifts by +-clock_drift_ppm * i / N (seeded sign)
    clock_jitter_us: float = 20.0
    record_period_ms: int = 20
    gravity: str = "hanging"
    # the modules' pose sensors measure in their physical (material, torsion-free) flange
    # frames, where the chambers are: see docs/closed_loop.md, "Frames"
    sensors: SensorConfig = field(default_factory=lambda: SensorConfig(frames="material"))
    agent: dict = field(default_factory=dict)
    dynamic: dict = field(default_factory=dict)
    firmware: str = "python"  # or "c": the C twin of the module firmware (hil_sim/cnode.py)
    #: what steps the plant's physics: "numpy" (the reference) or "c" (host/plant/kernel_c/;
    #: where it cannot be built the plant falls back to numpy with a notice, CI=true fails)
    plant_kernel: str = "numpy"
    #: topology events in time order (TopologyEvent; the C firmware's images hold every N
    #: they reach: arm_sizes)
    events: list[TopologyEvent] = field(default_factory=list)
    #: the modules' dynamic law (NodeConfig.dynamic_law): "eq14", the paper's, or "gravity",
    #: the gravity-compensated law for long arms (g0 = ``gravity``)
    dynamic_law: str = "eq14"

    def check(self) -> None:
        """ValueError naming the first bad field."""
        check_firmware(self.firmware)
        if self.plant_kernel not in KERNELS:
            raise ValueError(f"plant_kernel: must be one of {KERNELS}, got {self.plant_kernel!r}")
        if not isinstance(self.modules, int) or not 1 <= self.modules <= frames.MAX_MODULES:
            raise ValueError(f"modules: must be an integer in 1..{frames.MAX_MODULES}, "
                             f"got {self.modules!r}")
        if self.strategy not in STRATEGY_NAMES:
            raise ValueError(f"strategy: must be consensus, bipartite or formation, "
                             f"got {self.strategy!r}")
        if self.graph not in GRAPH_NAMES:
            raise ValueError(f"graph: must be path, all or star, got {self.graph!r}")
        if self.law not in LAW_NAMES:
            raise ValueError(f"law: must be default or paper, got {self.law!r}")
        t = np.asarray(self.target, dtype=float)
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise ValueError(f"target: expected three finite numbers, got {self.target!r}")
        if self.strategy == "formation" and self.p_ref is None:
            raise ValueError("p_ref: the formation strategy needs reference local tips")
        for name in ("duration_s", "start_delay_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name}: must be a finite number >= 0, got {value!r}")
        if not self.duration_s > 0:
            raise ValueError(f"duration_s: must be > 0, got {self.duration_s!r}")
        if self.bitrate not in (125_000, 250_000, 500_000, 1_000_000):
            raise ValueError(f"bitrate: must be 125000, 250000, 500000 or 1000000, "
                             f"got {self.bitrate!r}")
        for name in ("kinematic_period_ms", "dynamic_period_ms", "status_period_ms",
                     "tracker_period_ms", "host_period_ms", "plant_dt_ms", "record_period_ms"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}: must be an integer >= 1, got {value!r}")
        if not 0.0 <= self.loss < 1.0:
            raise ValueError(f"loss: must be in [0, 1), got {self.loss!r}")
        for name in ("latency_ms", "jitter_ms", "clock_jitter_us"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name}: must be finite and >= 0, got {value!r}")
        if self.jitter_ms > self.latency_ms and self.jitter_ms > 0:
            raise ValueError(f"jitter_ms: must be <= latency_ms={self.latency_ms}, "
                             f"got {self.jitter_ms!r}")
        if self.gravity not in ("hanging", "upright", "none"):
            raise ValueError(f"gravity: must be hanging, upright or none, got {self.gravity!r}")
        if self.dynamic_law not in DYNAMIC_LAWS:
            raise ValueError(f"dynamic_law: must be one of {', '.join(DYNAMIC_LAWS)}, "
                             f"got {self.dynamic_law!r}")
        self._check_events()

    def arm_sizes(self) -> list[int]:
        """Every N the arm has in this run, sorted: the start's and each add_module's or
        remove_module's (the topologies a C node's image holds: hil_sim/cnode.py)."""
        sizes = {self.modules}
        n = self.modules
        for ev in self.events:
            n += {"add_module": 1, "remove_module": -1}.get(ev.kind, 0)
            sizes.add(n)
        return sorted(sizes)

    def _check_events(self) -> None:
        """ValueError naming the first bad event (events[k].field)."""
        if self.events and self.firmware == "c":
            from hil_sim import cfirmware

            most = cfirmware.load()[0].NODE_TOPOLOGIES_MAX
            if len(self.arm_sizes()) > most:
                raise ValueError(f"events: the C firmware's image holds at most {most} arm "
                                 f"sizes (NODE_TOPOLOGIES_MAX), the events reach "
                                 f"{len(self.arm_sizes())}: {self.arm_sizes()}")
        n = self.modules
        last = 0.0
        for k, ev in enumerate(self.events):
            at = f"events[{k}]"
            if ev.kind not in EVENT_KINDS:
                raise ValueError(f"{at}.kind: must be one of {', '.join(EVENT_KINDS)}, "
                                 f"got {ev.kind!r}")
            if not (isinstance(ev.t_s, (int, float)) and math.isfinite(ev.t_s)
                    and last <= ev.t_s < self.duration_s):
                raise ValueError(f"{at}.t_s: must be in [{last:g}, {self.duration_s:g}) s "
                                 f"(events in time order, within the run), got {ev.t_s!r}")
            last = ev.t_s
            if ev.kind == "add_module":
                n += 1
            elif ev.kind == "remove_module":
                n -= 1
            if not 2 <= n <= frames.MAX_MODULES:
                raise ValueError(f"{at}.kind: {ev.kind} leaves {n} modules (2.."
                                 f"{frames.MAX_MODULES} needed)")
            if ev.kind == "replace_module":
                if isinstance(ev.module, bool) or not isinstance(ev.module, int) or \
                        not 1 <= ev.module < n:
                    raise ValueError(f"{at}.module: must be a module 1..{n - 1} (the tip is "
                                     f"removed or added instead), got {ev.module!r}")
                if not (isinstance(ev.swap_s, (int, float)) and 0 < ev.swap_s < 10):
                    raise ValueError(f"{at}.swap_s: must be in (0, 10) s, got {ev.swap_s!r}")
            elif ev.module is not None:
                raise ValueError(f"{at}.module: only replace_module names a module (the "
                                 f"tip is added or removed), got {ev.module!r}")
            if self.strategy == "formation" and ev.kind != "replace_module":
                p = None if ev.p_ref is None else np.asarray(ev.p_ref, dtype=float)
                if p is None or p.shape != (n, 3) or not np.all(np.isfinite(p)):
                    raise ValueError(f"{at}.p_ref: a formation needs {n} reference local "
                                     f"tips (x, y, z [m]) for the arm after the event")


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C during :meth:`ClosedLoop.run`: ``result`` holds the run up to that instant."""

    def __init__(self, result: LoopResult) -> None:
        super().__init__("interrupted")
        self.result = result


@dataclass
class LoopResult:
    """Histories (every record period) and end-of-run statistics of one run."""

    config: LoopConfig
    t: np.ndarray  # [s]
    tip_error: np.ndarray  # [m], ground truth
    q: np.ndarray  # (T, N, 3) ground-truth CC fit of every module
    q_cmd: np.ndarray  # (T, N, 3) each node's commanded configuration
    pressures_kpa: np.ndarray  # (T, N, 3)
    states: np.ndarray  # (T, N) node states
    stale: np.ndarray  # (T, N) stale neighbours each node reports
    backbone: np.ndarray  # final backbone points (P, 3) [m]
    frame_pos: np.ndarray  # final convention frame origins (N+1, 3) [m]
    tip: np.ndarray  # final tip [m]
    arm_stats: dict
    node_stats: dict[str, dict]
    rx_counts: dict[str, dict[str, int]]
    wall_s: float
    start_time_s: float
    plant_kernel: str = "numpy"  # the kernel that stepped the plant (numpy if "c" fell back)
    modules: np.ndarray | None = None  # (T,) modules of the arm at each record
    #: (t_s, kind, modules after) of each topology event
    events: list[tuple[float, str, int]] = field(default_factory=list)
    #: largest commanded chamber pressure step between two consecutive dynamic periods [kPa]
    #: of any module both before and after, within EVENT_WINDOW_S of each event
    event_pressure_step_kpa: list[float] = field(default_factory=list)

    @property
    def final_error(self) -> float:
        """Tip error [m] at the end of the run."""
        return float(self.tip_error[-1])

    def time_to(self, tol: float) -> float:
        """Time [s] after START from which the error stays below tol [m]; inf if never."""
        settled = settle_time(self.t, self.tip_error, tol)
        return 0.0 if settled == 0.0 else settled - self.start_time_s

    def settles_after_events(self, tol: float = 1e-3) -> list[float]:
        """Per topology event, the seconds after it from which the error stays below tol [m]
        until the next event (or the end): 0.0 if it never rose to tol, inf if it is not
        back below it by then (or no record falls between the two)."""
        times = [ev[0] for ev in self.events]
        settles: list[float] = []
        for t0, t1 in zip(times, [*times[1:], math.inf][:len(times)], strict=True):
            sel = (self.t > t0) & (self.t < t1)
            t, err = self.t[sel], self.tip_error[sel]
            above = np.nonzero(err >= tol)[0]
            if len(err) == 0 or (len(above) and above[-1] == len(err) - 1):
                settles.append(math.inf)
            else:
                settles.append(0.0 if len(above) == 0 else float(t[above[-1] + 1] - t0))
        return settles

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall second."""
        return self.config.duration_s / self.wall_s if self.wall_s > 0 else math.inf


class ModuleSlot:
    """One module's hardware: its firmware (replaced on restart), clock node and ports."""

    def __init__(self, loop: ClosedLoop, index: int, sim_node, arm_port: SimNodeBus,
                 hil_port: SimNodeBus, serial: int) -> None:
        self.loop = loop
        self.index = index
        self.serial = serial
        self.tasks: list = []  # its scheduled tasks (cancelled when the module is removed)
        #: powered on into a running arm (an added or a replacement module: NodeConfig.hot_join)
        self.joins_running = loop.sched.now_s > 0
        self.sim_node = sim_node
        self.arm_port = arm_port
        self.arm = BusTxPort(arm_port, loop.config.fd)
        self.hil_port = hil_port
        self.hil = DataTxPort(hil_port)
        self.firmware = self.boot()

    def boot(self) -> ModuleNode:
        """Power-on: fresh RAM, fresh state (a restarted node resynchronises from sensors), the
        arm's N as it is now, and the boot count of its serial stepped (non-volatile)."""
        cfg = self.loop.config
        boots = self.loop.boot_counts
        boots[self.serial] = boots.get(self.serial, 0) + 1
        node_cfg = NodeConfig(modules=self.loop.modules, index=self.index, fd=cfg.fd,
                              kinematic_hz=1000.0 / cfg.kinematic_period_ms,
                              agent=dict(cfg.agent, law=cfg.law),
                              dynamic=dict(cfg.dynamic, rate_hz=1000.0 / cfg.dynamic_period_ms),
                              boot_count=boots[self.serial],
                              hot_join=self.joins_running, dynamic_law=cfg.dynamic_law,
                              mounting=cfg.gravity)
        return make_node(cfg.firmware, node_cfg, self.arm, self.hil,
                         topologies=cfg.arm_sizes())

    def on_arm(self, msg: can.Message) -> None:
        self.firmware.on_arm_frame(msg.arbitration_id, msg.dlc, msg.data,
                                   self.sim_node.local_us())

    def on_hil(self, can_id: int, dlc: int, data: bytes) -> None:
        self.firmware.on_hil_frame(can_id, dlc, data, self.sim_node.local_us())

    def kinematic(self) -> None:
        self.firmware.kinematic_task(self.sim_node.local_us())

    def dynamic(self) -> None:
        self.firmware.dynamic_task(self.sim_node.local_us())

    def status(self) -> None:
        self.firmware.status_task(self.sim_node.local_us())

    def restart(self, _node=None) -> None:
        self.firmware = self.boot()
        if self.loop.hil_link is not None:
            self.loop.hil_link.refresh()
        if self.loop.arm_fanout is not None:
            self.loop.arm_fanout.refresh()


class ClosedLoop:
    """Builds and runs one closed-loop simulation (see the module docstring)."""

    def __init__(self, config: LoopConfig, tap: Callable[[can.Message], None] | None = None,
                 direct_hil: bool = True) -> None:
        """``tap`` sees every arm-bus frame; ``direct_hil`` lets the C firmware's frames go
        from C to C: the HIL frames where the channel could not act on them
        (hil_sim/hil_link.py), and each arm-bus frame to the modules in one C call
        (hil_sim/arm_fanout.py; the bus still routes and counts it). False: every frame
        through the simulated bus's Python callbacks, the same results."""
        config.check()
        self.config = config
        self.hil_link: HilLink | None = None
        #: the C nodes' arm-bus receive group (hil_sim/arm_fanout.py), with direct_hil
        self.arm_fanout: ArmFanOut | None = None
        self._direct_hil = direct_hil
        self.modules = config.modules  #: N of the arm as it is now
        self.boot_counts: dict[int, int] = {}  #: serial -> power-ons (each module's NVM)
        self._next_serial = SERIAL_BASE + config.modules + 1
        self._events: list[tuple[float, str, int]] = []
        self._event_steps: list[float] = []
        self._event_until_s = -1.0  # the current event's pressure-step window ends then
        self._command_steps = CommandSteps()  # the commands' steps in that window
        cfg = config
        self.sched = Scheduler()
        fault_list = [*cfg.faults, *loss_and_latency(cfg.loss, cfg.latency_ms, cfg.jitter_ms)]
        self.plan = FaultPlan(fault_list, seed=cfg.seed)
        self.arm = SimBus(self.sched, "arm", bitrate=cfg.bitrate, fd=cfg.fd,
                          data_bitrate=cfg.data_bitrate, faults=self.plan, tap=tap)
        self.hil = SimBus(self.sched, "hil", arbitration=False, faults=self.plan)
        try:
            self._build(cfg)
        except BaseException:
            self._shutdown()
            raise

    def _build(self, cfg: LoopConfig) -> None:
        """The nodes, the plant, the tracker and the host on the two buses."""
        n = cfg.modules
        rng = np.random.default_rng(cfg.seed)
        self.slots: list[ModuleSlot] = []
        self._rng = rng
        for i in range(1, n + 1):
            self.slots.append(self._new_slot(i, SERIAL_BASE + i))
        # with the C firmware, the plant's end of the HIL channel runs in C too (the same
        # frames bit for bit: tests/test_cplant_io.py)
        self.plant_io: PlantIO | CPlantIO = CPlantIO(n) if cfg.firmware == "c" else PlantIO(n)
        plant_node = self.sched.add_node(frames.PLANT)
        # modules added at run time send on IDs above N's (PlantIO checks the arm's N)
        top = frames.MAX_MODULES if cfg.events else n
        self.plant_hil = self.hil.attach(
            plant_node, accept_ids=[frames.ID_BASE_HIL_PRESSURE_CMD + i for i in range(1, top + 1)],
            data_callback=self._on_pressure)
        self.tracker = TipTracker(n, fd=cfg.fd)
        self.tracker_port = BusTxPort(self.arm.attach(self.sched.add_node(frames.TRACKER)), cfg.fd)
        self.commander = HostCommander(n, fd=cfg.fd)
        self.commander.set(mode="stop", strategy=cfg.strategy, graph=cfg.graph)
        self.commander.set_target(np.asarray(cfg.target, dtype=float))
        if cfg.p_ref is not None:
            self.commander.set_references(np.asarray(cfg.p_ref, dtype=float))
        self.host_port = BusTxPort(self.arm.attach(self.sched.add_node(frames.HOST)), cfg.fd)
        self.plant = Plant(self._plant_config())
        self.readings = self.plant.reset(equilibrium=cfg.gravity != "none")
        self.sensor_filter = self.plan.sensor_filter()
        self._records: list[tuple] = []
        # (the link and the fan-out join a fixed set of modules: not with topology events)
        if self._direct_hil and isinstance(self.plant_io, CPlantIO) and not self.plan.faults \
                and not cfg.events:
            self.hil_link = HilLink.build(self.hil, self.plant_hil, self.plant_io, self.slots,
                                          [slot.hil_port for slot in self.slots],
                                          self.plant_io.ffi)
        if self._direct_hil and cfg.firmware == "c":
            if not cfg.events:
                self.arm_fanout = ArmFanOut(self.sched, self.slots)
            self.arm.use_c_timing(cfirmware.load())

    def _new_slot(self, i: int, serial: int) -> ModuleSlot:
        """Module i's hardware (clock, ports) on both buses, its firmware booted."""
        cfg = self.config
        rng = self._rng
        clock = NodeClock(offset_s=float(rng.uniform(0.0, 2e-3)),
                          drift_ppm=float(rng.uniform(-1.0, 1.0)) * cfg.clock_drift_ppm,
                          jitter_s=cfg.clock_jitter_us * 1e-6, seed=cfg.seed * 1000 + i)
        sim_node = self.sched.add_node(frames.module_node(i), clock)
        arm_port = self.arm.attach(sim_node, rx_callback=self._arm_receiver(i))
        hil_ids = (frames.ID_BASE_HIL_TIP_POSITION + i, frames.ID_BASE_HIL_TIP_ORIENTATION + i,
                   frames.ID_BASE_HIL_GRAVITY + i)
        hil_port = self.hil.attach(sim_node, accept_ids=hil_ids,
                                   data_callback=self._hil_receiver(i))
        slot = ModuleSlot(self, i, sim_node, arm_port, hil_port, serial)
        sim_node.on_up.append(slot.restart)
        return slot

    def _schedule(self, slot: ModuleSlot) -> None:
        """The module's dynamic, kinematic and status tasks on its own clock."""
        cfg = self.config
        sched = self.sched
        node = slot.sim_node
        link = self.hil_link
        dynamic = slot.dynamic if link is None else link.dynamic_runner(slot.index)
        slot.tasks = [
            sched.every(cfg.dynamic_period_ms * MS, dynamic, node=node, phase_ns=0),
            sched.every(cfg.kinematic_period_ms * MS, slot.kinematic, node=node,
                        phase_ns=MS // 2),
            sched.every(cfg.status_period_ms * MS, slot.status, node=node, phase_ns=MS // 4),
        ]

    # --- topology events -------------------------------------------------------------------
    def _event(self, ev: TopologyEvent) -> None:
        """Carry out one topology event now (module docstring)."""
        if ev.kind == "replace_module":
            slot = self.slots[ev.module - 1]
            slot.sim_node.set_down()
            self.sched.after(int(round(ev.swap_s * NS_PER_S)), self._swap_in, slot)
            self._note_event(ev.kind)
            return
        if ev.kind == "add_module":
            n = self.modules + 1
            self._resize_plant(n)
            self.modules = n
            slot = self._new_slot(n, self._take_serial())
            self.slots.append(slot)
            self._schedule(slot)
        else:
            n = self.modules - 1
            slot = self.slots.pop()
            for task in slot.tasks:
                task.cancel()
            slot.sim_node.set_down()
            self._resize_plant(n)
            self.modules = n
        self.commander.set_modules(n, ev.p_ref)
        self._note_event(ev.kind)

    def _swap_in(self, slot: ModuleSlot) -> None:
        """The new module of a replace_module event powers on in the old one's place."""
        slot.serial = self._take_serial()
        slot.joins_running = True
        slot.sim_node.set_up()

    def _take_serial(self) -> int:
        serial = self._next_serial
        self._next_serial += 1
        return serial

    def _resize_plant(self, n: int) -> None:
        """The plant and its channel end for n modules, state carried (Plant.resized)."""
        self.plant, self.readings = self.plant.resized(n)
        self.plant_io = self.plant_io.resized(n)

    def _note_event(self, kind: str) -> None:
        """Record the event and open its pressure-step window: the commands it finds are the
        first period's baseline (an arm that changed size starts a new one, CommandSteps)."""
        self._events.append((self.sched.now_s, kind, self.modules))
        self._command_steps.observe(self.plant_io.pressure_cmd_pa)
        self._command_steps.take()
        self._event_steps.append(0.0)
        self._event_until_s = self.sched.now_s + EVENT_WINDOW_S

    def _track_pressure_step(self) -> None:
        """The largest commanded pressure step between two consecutive periods so far in the
        window of the last event (EVENT_WINDOW_S)."""
        self._command_steps.observe(self.plant_io.pressure_cmd_pa)
        self._event_steps[-1] = self._command_steps.largest_kpa

    def _plant_config(self) -> PlantConfig:
        from host.plant.rod import HANGING, UPRIGHT, RodParams

        cfg = self.config
        gravity = {"hanging": HANGING, "upright": UPRIGHT, "none": (0.0, 0.0, 0.0)}[cfg.gravity]
        return PlantConfig(n_modules=cfg.modules, rod=RodParams(gravity_m_s2=gravity),
                           integrator=IntegratorParams(dt_s=cfg.plant_dt_ms / 1e3),
                           sensors=cfg.sensors, seed=cfg.seed, kernel=cfg.plant_kernel)

    def _arm_receiver(self, index: int) -> Callable[[can.Message], None]:
        return lambda msg: self.slots[index - 1].on_arm(msg)

    def _hil_receiver(self, index: int) -> Callable[[int, int, bytes], None]:
        return lambda can_id, dlc, data: self.slots[index - 1].on_hil(can_id, dlc, data)

    # --- plant side ------------------------------------------------------------------------
    def _on_pressure(self, can_id: int, dlc: int, data: bytes) -> None:
        self.plant_io.on_frame(can_id, dlc, data, self.sched.now // 1000)

    def _plant_step(self) -> None:
        if self.sched.now_s <= self._event_until_s:
            self._track_pressure_step()
        self.readings = self.plant.step(self.plant_io.pressure_cmd_pa)
        r = self.readings
        if self.hil_link is not None:
            self.hil_link.sensor_frames(r, gravity=self.plant.steps % 10 == 0)
            return
        if self.plan.faults:
            r = self._apply_sensor_faults(r)
        send = self.plant_hil.send_data
        for frame in self.plant_io.pose_frames(r):
            send(frame.can_id, bytes(frame.buf))
        if self.plant.steps % 10 == 0:
            for frame in self.plant_io.gravity_frames(r):
                send(frame.can_id, bytes(frame.buf))

    def _apply_sensor_faults(self, r):
        t = self.sched.now_s
        pos = r.module_pos.copy()
        for i in range(self.modules):
            pos[i] = np.asarray(self.sensor_filter.apply(t, i + 1, FAULTY_SENSORS[0], pos[i]))
        return _replace_pos(r, pos)

    def _tracker(self) -> None:
        if not self.plan.tracker_available(self.sched.now_s):
            return
        r = self.readings
        for frame in self.tracker.encode(r.tracker_pos, r.tracker_rot):
            self.tracker_port.send(frame.can_id, frame.buf, frame.length)

    def _host(self) -> None:
        if self.sched.now_s >= self.config.start_delay_s:
            self.commander.set(mode="start")
        for frame in self.commander.frames():
            self.host_port.send(frame.can_id, frame.buf, frame.length)

    def _record(self) -> None:
        gt = self.plant.ground_truth()
        tip = gt.frame_pos[-1]
        err = float(np.linalg.norm(tip - np.asarray(self.config.target)))
        q_cmd = [np.array(s.firmware.agent.q_cmd) / 2.0**24 for s in self.slots]
        states = [s.firmware.state for s in self.slots]
        stale = [s.firmware.stale_neighbours for s in self.slots]
        self._records.append((self.sched.now_s, err, gt.cc.copy(), np.array(q_cmd),
                              self.plant.pressures_Pa / 1e3, states, stale))

    def _padded(self, k: int, dtype: type = float) -> np.ndarray:
        """Field k of every record, stacked with the module axis padded to the largest N of
        the run (NaN, or -1 for integer fields) where the arm had fewer modules."""
        rows = [np.asarray(r[k]) for r in self._records]
        width = max(len(r) for r in rows)
        fill = np.nan if dtype is float else -1
        out = np.full((len(rows), width) + rows[0].shape[1:], fill, dtype=dtype)
        for t, r in enumerate(rows):
            out[t, :len(r)] = r
        return out

    # --- run -------------------------------------------------------------------------------
    def run(self, progress: Callable[[float, float], None] | None = None) -> LoopResult:
        """Run for duration_s; progress(t_s, tip_error_m) is called every simulated 0.5 s."""
        cfg = self.config
        sched = self.sched
        for slot in self.slots:
            self._schedule(slot)
        for ev in cfg.events:
            sched.at(int(round(ev.t_s * NS_PER_S)), self._event, ev)
        sched.every(cfg.plant_dt_ms * MS, self._plant_step)
        sched.every(cfg.tracker_period_ms * MS, self._tracker, phase_ns=MS // 3)
        sched.every(cfg.host_period_ms * MS, self._host)
        sched.every(cfg.record_period_ms * MS, self._record)
        self.plan.install(sched)
        if progress is not None:
            sched.every(NS_PER_S // 2, lambda: progress(sched.now_s, self._records[-1][1]
                                                        if self._records else math.nan))
        wall0 = time.perf_counter()
        try:
            with _ctrl_c_between_events(sched) as interrupted:
                sched.run_until(int(round(cfg.duration_s * NS_PER_S)))
            if interrupted.is_set():
                raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise RunInterrupted(self._result(time.perf_counter() - wall0)) from None
        finally:
            self._shutdown()
        return self._result(time.perf_counter() - wall0)

    def _shutdown(self) -> None:
        """Shut down every port of both buses (their statistics stay readable)."""
        self.arm.shutdown()
        self.hil.shutdown()

    def _result(self, wall: float) -> LoopResult:
        rec = self._records
        gt = self.plant.ground_truth()
        arm_stats = self.arm.stats().to_dict()
        node_stats = arm_stats["nodes"]
        rx_counts = {}
        for s in self.slots:
            counts = s.firmware.arm_rx.counts
            rx_counts[frames.module_node(s.index)] = {
                "accepted": s.firmware.arm_rx.accepted, "lost": s.firmware.arm_rx.lost,
                "ignored": counts[0], "rejected": s.firmware.arm_rx.rejected(),
                "sensor_rejected": s.firmware.sensor_rejected}
        if self._events:  # the module axis padded to the largest N of the run
            q, q_cmd, p = (self._padded(k) for k in (2, 3, 4))
            states, stale = (self._padded(k, int) for k in (5, 6))
        else:
            q, q_cmd = np.array([r[2] for r in rec]), np.array([r[3] for r in rec])
            p, states = np.array([r[4] for r in rec]), np.array([r[5] for r in rec])
            stale = np.array([r[6] for r in rec])
        return LoopResult(
            config=self.config,
            t=np.array([r[0] for r in rec]), tip_error=np.array([r[1] for r in rec]),
            q=q, q_cmd=q_cmd, pressures_kpa=p, states=states,
            stale=stale, backbone=gt.backbone, frame_pos=gt.frame_pos,
            tip=gt.frame_pos[-1], arm_stats=arm_stats, node_stats=node_stats,
            rx_counts=rx_counts, wall_s=wall, start_time_s=self.config.start_delay_s,
            plant_kernel=self.plant.kernel,
            modules=np.array([len(r[5]) for r in rec]), events=list(self._events),
            event_pressure_step_kpa=list(self._event_steps))


@contextmanager
def _ctrl_c_between_events(sched: Scheduler) -> Iterator[threading.Event]:
    """While the run lasts, Ctrl-C (SIGINT, main thread only) stops the scheduler after the
    event it is in, so the run ends between two events (a frame is in every log file or in
    none) and the event yielded is set; a second Ctrl-C interrupts at once. The previous
    handler is back afterwards; an ignored SIGINT stays ignored."""
    interrupted = threading.Event()
    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        yield interrupted
        return

    def on_sigint(_sig: int, _frame: object) -> None:
        if interrupted.is_set():
            raise KeyboardInterrupt
        interrupted.set()
        sched.stop()

    previous = signal.signal(signal.SIGINT, on_sigint)
    try:
        yield interrupted
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler if previous is None
                      else previous)


def frame_message(frame) -> can.Message:
    """A classic python-can message of a firmware TxFrame (its ID and first ``length`` bytes)."""
    return can.Message(arbitration_id=frame.can_id, is_extended_id=False,
                       data=bytes(frame.buf[:frame.length]))


def _replace_pos(r, pos):
    from dataclasses import replace

    return replace(r, module_pos=pos)
