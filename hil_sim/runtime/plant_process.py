"""The plant in real time on the HIL I/O channel, and the tip tracker on the arm bus
(``softarm plant``).

The same parts as the simulated-time loop: :class:`host.plant.plant.Plant` (the sensors in
the modules' material frames, as ``LoopConfig`` has them), :class:`host.nodes.plant_io.PlantIO`
(pressure commands in, pose frames every step and gravity frames every 10 steps out) and
:class:`host.nodes.tracker.TipTracker`. A :class:`~hil_sim.runtime.deadline.DeadlineLoop` steps the
plant every ``plant_dt_ms`` of wall clock; when it is late it catches up with several steps
(at most ``catch_up`` in a row, counted as late steps; deadlines beyond that are skipped and
counted), so plant time keeps up with wall time. The ground truth is recorded every
``record_ms`` and written to ``plant_history.npz`` at exit, each record with the largest
step of the commanded chamber pressures from one plant step to the next since the record
before it (hil_sim/pressure_steps.py: the launch's per-event pressure steps).

Modules bolted on or taken off at run time (``softarm launch``'s topology events): the plant
opens its I/O for ``max_modules`` from the start; :meth:`PlantRuntime.request_modules` (any
thread; ``softarm plant --topology-stdin`` reads ``modules N`` lines from standard input) asks
for another module count, carried out before the next plant step: the plant grows or shrinks
at its tip (:meth:`host.plant.plant.Plant.resized`: an added module starts straight at the old
tip's pose and velocity, its chambers at the bias) and the channel end with it
(:meth:`host.nodes.plant_io.PlantIO.resized`).
"""

from __future__ import annotations

import json
import os
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import numpy as np

from firmware import frames
from hil_sim import cfirmware
from hil_sim.closed_loop import frame_message
from hil_sim.cplant_io import CPlantIO
from hil_sim.pressure_steps import CommandSteps
from hil_sim.runtime.deadline import NS_PER_S, Periodic
from hil_sim.runtime.part import Part
from hil_sim.runtime.pump import RxSource, SafeTxPort
from hil_sim.runtime.timebase import TimeBase
from host.nodes.plant_io import PlantIO
from host.nodes.tracker import TipTracker
from host.plant.integrator import IntegratorParams
from host.plant.kernels import check_kernel
from host.plant.plant import Plant, PlantConfig
from host.plant.rod import HANGING, UPRIGHT, RodParams
from host.plant.sensors import SensorConfig

GRAVITY = {"hanging": HANGING, "upright": UPRIGHT, "none": (0.0, 0.0, 0.0)}


@dataclass
class PlantOptions:
    """The plant's run: module count, steps [ms], tracker period [ms], target [m] (for the
    recorded error), gravity case, seed, the kernel that steps the physics ("numpy" or
    "c", host/plant/kernels.py) and the most modules the arm will have (None: ``modules``; the
    I/O is opened for that many, see the module doc)."""

    modules: int
    plant_dt_ms: float = 1.0
    tracker_period_ms: float = 10.0
    record_ms: float = 20.0
    target: tuple[float, float, float] = (0.0723, -0.175, 0.574)
    gravity: str = "hanging"
    seed: int = 0
    catch_up: int = 5
    fd: bool = False
    kernel: str = "numpy"
    max_modules: int | None = None

    @property
    def most_modules(self) -> int:
        """The most modules of the run (the I/O's size)."""
        return self.modules if self.max_modules is None else self.max_modules

    def check(self) -> None:
        """ValueError naming the first bad field."""
        if not isinstance(self.modules, int) or not 1 <= self.modules <= frames.MAX_MODULES:
            raise ValueError(f"modules: must be an integer in 1..{frames.MAX_MODULES}, "
                             f"got {self.modules!r}")
        top = self.max_modules
        if top is not None and (not isinstance(top, int) or
                                not self.modules <= top <= frames.MAX_MODULES):
            raise ValueError(f"max_modules: must be an integer in {self.modules}.."
                             f"{frames.MAX_MODULES} (modules = {self.modules}), got {top!r}")
        for name in ("plant_dt_ms", "tracker_period_ms", "record_ms"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0 < value <= 100):
                raise ValueError(f"{name}: must be in (0, 100] ms, got {value!r}")
        if self.gravity not in GRAVITY:
            raise ValueError(f"gravity: must be one of {sorted(GRAVITY)}, got {self.gravity!r}")
        check_kernel(self.kernel)


def channel_end(opts: PlantOptions, kernel: str) -> PlantIO | CPlantIO:
    """The plant's end of the HIL channel: in C (hil_sim/cplant_io.py, bit for bit PlantIO,
    resized as PlantIO is) where the C plant kernel runs (``kernel``: the plant's), else
    PlantIO; PlantIO too, with a one-line notice, where the C core cannot be built (under
    CI=true that fails the run, as cfirmware.load does)."""
    if kernel != "c":
        return PlantIO(opts.modules)
    try:
        return CPlantIO(opts.modules)
    except cfirmware.CBuildError as exc:
        if os.environ.get("CI") == "true":
            raise
        print(f"softarm plant: the HIL channel in Python ({exc})", file=sys.stderr)
        return PlantIO(opts.modules)


class PlantRuntime(Part):
    """Plant + PlantIO on ``hil`` (one shared I/O bus, or one per module in module order),
    tracker on ``arm``, in arm time ``timebase`` (see module doc)."""

    def __init__(self, opts: PlantOptions, arm: can.BusABC, hil: list[can.BusABC],
                 timebase: TimeBase | None = None) -> None:
        opts.check()
        self.opts = opts
        self.timebase = timebase or TimeBase()
        self.arm = arm
        self.hil = hil
        n = opts.modules
        top = opts.most_modules
        self.modules = n  #: the arm's module count now
        #: the module count asked for (request_modules), carried out before the next step
        self.requested_modules = n
        self.resizes: list[tuple[float, int]] = []  # (plant time [s], modules after)
        self.plant = Plant(PlantConfig(
            n_modules=n, rod=RodParams(gravity_m_s2=GRAVITY[opts.gravity]),
            integrator=IntegratorParams(dt_s=opts.plant_dt_ms / 1e3),
            sensors=SensorConfig(frames="material"), seed=opts.seed, kernel=opts.kernel))
        self.readings = self.plant.reset(equilibrium=opts.gravity != "none")
        self.io = channel_end(opts, self.plant.kernel)
        self.tracker = TipTracker(n, fd=opts.fd)
        self.tracker_port = SafeTxPort(arm, opts.fd)
        own_hil = frozenset(b + i for b in (frames.ID_BASE_HIL_TIP_POSITION,
                                            frames.ID_BASE_HIL_TIP_ORIENTATION,
                                            frames.ID_BASE_HIL_GRAVITY) for i in range(1, top + 1))
        if len(hil) not in (1, top):
            raise ValueError(f"hil: expected 1 or {top} I/O buses, got {len(hil)}")
        self.buses = [arm, *hil]
        self.sources = [RxSource(b, "hil", own_hil) for b in hil]
        self.sources.append(RxSource(arm, None))  # drained, not read
        self.t0_ns = self.timebase.now_ns()
        self.target = np.asarray(opts.target, dtype=float)
        self.tasks = {
            "plant": Periodic("plant", round(opts.plant_dt_ms * 1e6), self._step,
                              catch_up=opts.catch_up, catch_up_callback=self._step_quiet),
            "tracker": Periodic("tracker", round(opts.tracker_period_ms * 1e6), self._track,
                                phase_ns=333_000),
            "record": Periodic("record", round(opts.record_ms * 1e6), self._record),
        }
        self.history: list[tuple] = []
        self.command_steps = CommandSteps()  #: the commands' steps since the last record
        self.hil_errors = 0
        self.gravity_step = -10

    def handle(self, tag: str, msg: can.Message) -> None:
        """One pressure command frame to the valves' inputs."""
        self.io.on_frame(msg.arbitration_id, msg.dlc, msg.data,
                         (self.timebase.now_ns() - self.t0_ns) // 1000)

    def _send_hil(self, module: int, frame) -> None:
        """Send one frame of module (1-based) on its I/O bus."""
        try:
            self.hil[(module - 1) % len(self.hil)].send(frame_message(frame))
        except (can.CanError, OSError):
            self.hil_errors += 1

    def request_modules(self, modules: int) -> None:
        """Ask for an arm of ``modules`` modules (any thread; carried out before the next plant
        step). ValueError if it is outside 1..max_modules."""
        top = self.opts.most_modules
        if isinstance(modules, bool) or not isinstance(modules, int) or not 1 <= modules <= top:
            raise ValueError(f"modules: must be an integer in 1..{top} (the plant's "
                             f"max_modules), got {modules!r}")
        self.requested_modules = modules

    def _follow_topology(self) -> None:
        """Grow or shrink the plant and its channel end to the requested module count."""
        n = self.requested_modules
        if n == self.modules:
            return
        self.plant, self.readings = self.plant.resized(n)
        self.io = self.io.resized(n)
        self.modules = n
        self.resizes.append((self.plant.time_s, n))

    def _step(self, _now_ns: int) -> None:
        self._follow_topology()
        self.command_steps.observe(self.io.pressure_cmd_pa)
        self.readings = r = self.plant.step(self.io.pressure_cmd_pa)
        for k, frame in enumerate(self.io.pose_frames(r)):  # position, orientation per module
            self._send_hil(k // 2 + 1, frame)
        if self.plant.steps - self.gravity_step >= 10:  # every 10 steps, as in the sim
            self.gravity_step = self.plant.steps
            for k, frame in enumerate(self.io.gravity_frames(r)):
                self._send_hil(k + 1, frame)

    def _step_quiet(self, _now_ns: int) -> None:
        """A catch-up step: integrate only (its sensor sample would be stale on arrival)."""
        self._follow_topology()
        self.command_steps.observe(self.io.pressure_cmd_pa)
        self.readings = self.plant.step(self.io.pressure_cmd_pa)

    def _track(self, _now_ns: int) -> None:
        r = self.readings
        for frame in self.tracker.encode(r.tracker_pos, r.tracker_rot):
            self.tracker_port.send(frame.can_id, frame.buf, frame.length)

    def _record(self, now_ns: int) -> None:
        gt = self.plant.ground_truth()
        err = float(np.linalg.norm(gt.frame_pos[-1] - self.target))
        self.history.append((now_ns / NS_PER_S, err, gt.cc.copy(),
                             self.plant.pressures_Pa / 1e3, self.command_steps.take()))

    def stats(self) -> dict[str, Any]:
        """Loop statistics (late and skipped plant steps), steps, the kernel that ran, send
        errors (JSON-ready)."""
        return {"loops": {k: t.stats.summary() for k, t in self.tasks.items()},
                "steps": self.plant.steps, "plant_time_s": self.plant.time_s,
                "kernel": self.plant.kernel, "modules": self.modules,
                "resizes": [list(r) for r in self.resizes],
                "tx_errors": self.hil_errors + self.tracker_port.errors}

    def write(self, out_dir: Path) -> None:
        """DIR/plant_history.npz (t [s, monotonic], tip_error [m], q (T, N, 3) CC fit,
        pressures_kpa (T, N, 3), command_step_kpa (T,) the largest step of a commanded
        pressure from one plant step to the next since the record before, modules (T,) of the
        arm at each record, final backbone,
        frame_pos, tip) and plant.json. N is the most modules of the run; the rows of the
        modules an arm did not have at a record are NaN."""
        out_dir.mkdir(parents=True, exist_ok=True)
        h = self.history
        gt = self.plant.ground_truth()
        n = max([self.modules, *(len(r[2]) for r in h)])
        q = np.full((len(h), n, 3), np.nan)
        p = np.full((len(h), n, 3), np.nan)
        for k, r in enumerate(h):
            q[k, :len(r[2])] = r[2]
            p[k, :len(r[3])] = r[3]
        np.savez(out_dir / "plant_history.npz", t=np.array([r[0] for r in h]),
                 tip_error=np.array([r[1] for r in h]), q=q, pressures_kpa=p,
                 command_step_kpa=np.array([r[4] for r in h]),
                 modules=np.array([len(r[2]) for r in h], dtype=int),
                 backbone=gt.backbone, frame_pos=gt.frame_pos, tip=gt.frame_pos[-1])
        (out_dir / "plant.json").write_text(json.dumps(self.stats(), indent=2) + "\n")


def follow_stdin(runtime: PlantRuntime, stream=None) -> threading.Thread:
    """A daemon thread that reads ``modules N`` lines from ``stream`` (standard input by
    default) into ``runtime.request_modules(N)`` until end of file; a line that is not one is
    reported on standard error with what is wrong, and changes nothing."""
    source = sys.stdin if stream is None else stream

    def read() -> None:
        for line in source:
            words = line.split()
            if not words:
                continue
            try:
                if len(words) != 2 or words[0] != "modules":
                    raise ValueError("expected 'modules N'")
                runtime.request_modules(int(words[1]))
            except ValueError as exc:
                print(f"softarm plant: topology line {line.strip()!r}: {exc}", file=sys.stderr,
                      flush=True)

    thread = threading.Thread(target=read, daemon=True, name="topology")
    thread.start()
    return thread
