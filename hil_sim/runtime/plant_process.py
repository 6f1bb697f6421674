"""The plant in real time on the HIL I/O channel, and the tip tracker on the arm bus
(``softarm plant``).

The same parts as the simulated-time loop: :class:`host.plant.plant.Plant` (the sensors in
the modules' material frames, as ``LoopConfig`` has them), :class:`host.nodes.plant_io.PlantIO`
(pressure commands in, pose frames every step and gravity frames every 10 steps out) and
:class:`host.nodes.tracker.TipTracker`. A :class:`~hil_sim.runtime.deadline.DeadlineLoop` steps the
plant every ``plant_dt_ms`` of wall clock; when it is late it catches up with several steps
(at most ``catch_up`` in a row, counted as late steps; deadlines beyond that are skipped and
counted), so plant time keeps up with wall time. The ground truth is recorded every
``record_ms`` and written to ``plant_history.npz`` at exit.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import numpy as np

from firmware import frames
from hil_sim.closed_loop import frame_message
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
    recorded error), gravity case, seed and the kernel that steps the physics ("numpy" or
    "c", host/plant/kernels.py)."""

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

    def check(self) -> None:
        """ValueError naming the first bad field."""
        if not isinstance(self.modules, int) or not 1 <= self.modules <= frames.MAX_MODULES:
            raise ValueError(f"modules: must be an integer in 1..{frames.MAX_MODULES}, "
                             f"got {self.modules!r}")
        for name in ("plant_dt_ms", "tracker_period_ms", "record_ms"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0 < value <= 100):
                raise ValueError(f"{name}: must be in (0, 100] ms, got {value!r}")
        if self.gravity not in GRAVITY:
            raise ValueError(f"gravity: must be one of {sorted(GRAVITY)}, got {self.gravity!r}")
        check_kernel(self.kernel)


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
        self.plant = Plant(PlantConfig(
            n_modules=n, rod=RodParams(gravity_m_s2=GRAVITY[opts.gravity]),
            integrator=IntegratorParams(dt_s=opts.plant_dt_ms / 1e3),
            sensors=SensorConfig(frames="material"), seed=opts.seed, kernel=opts.kernel))
        self.readings = self.plant.reset(equilibrium=opts.gravity != "none")
        self.io = PlantIO(n)
        self.tracker = TipTracker(n, fd=opts.fd)
        self.tracker_port = SafeTxPort(arm, opts.fd)
        own_hil = frozenset(b + i for b in (frames.ID_BASE_HIL_TIP_POSITION,
                                            frames.ID_BASE_HIL_TIP_ORIENTATION,
                                            frames.ID_BASE_HIL_GRAVITY) for i in range(1, n + 1))
        if len(hil) not in (1, n):
            raise ValueError(f"hil: expected 1 or {n} I/O buses, got {len(hil)}")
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

    def _step(self, _now_ns: int) -> None:
        self.readings = r = self.plant.step(self.io.pressure_cmd_pa)
        for k, frame in enumerate(self.io.pose_frames(r)):  # position, orientation per module
            self._send_hil(k // 2 + 1, frame)
        if self.plant.steps - self.gravity_step >= 10:  # every 10 steps, as in the sim
            self.gravity_step = self.plant.steps
            for k, frame in enumerate(self.io.gravity_frames(r)):
                self._send_hil(k + 1, frame)

    def _step_quiet(self, _now_ns: int) -> None:
        """A catch-up step: integrate only (its sensor sample would be stale on arrival)."""
        self.readings = self.plant.step(self.io.pressure_cmd_pa)

    def _track(self, _now_ns: int) -> None:
        r = self.readings
        for frame in self.tracker.encode(r.tracker_pos, r.tracker_rot):
            self.tracker_port.send(frame.can_id, frame.buf, frame.length)

    def _record(self, now_ns: int) -> None:
        gt = self.plant.ground_truth()
        err = float(np.linalg.norm(gt.frame_pos[-1] - self.target))
        self.history.append((now_ns / NS_PER_S, err, gt.cc.copy(),
                             self.plant.pressures_Pa / 1e3))

    def stats(self) -> dict[str, Any]:
        """Loop statistics (late and skipped plant steps), steps, the kernel that ran, send
        errors (JSON-ready)."""
        return {"loops": {k: t.stats.summary() for k, t in self.tasks.items()},
                "steps": self.plant.steps, "plant_time_s": self.plant.time_s,
                "kernel": self.plant.kernel,
                "tx_errors": self.hil_errors + self.tracker_port.errors}

    def write(self, out_dir: Path) -> None:
        """DIR/plant_history.npz (t [s, monotonic], tip_error [m], q (T, N, 3) CC fit,
        pressures_kpa (T, N, 3), final backbone, frame_pos, tip) and plant.json."""
        out_dir.mkdir(parents=True, exist_ok=True)
        h = self.history
        gt = self.plant.ground_truth()
        n = self.opts.modules
        np.savez(out_dir / "plant_history.npz", t=np.array([r[0] for r in h]),
                 tip_error=np.array([r[1] for r in h]),
                 q=np.array([r[2] for r in h]).reshape(len(h), n, 3),
                 pressures_kpa=np.array([r[3] for r in h]).reshape(len(h), n, 3),
                 backbone=gt.backbone, frame_pos=gt.frame_pos, tip=gt.frame_pos[-1])
        (out_dir / "plant.json").write_text(json.dumps(self.stats(), indent=2) + "\n")
