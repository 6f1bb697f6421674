"""The plant's whole period in one C call (plant_period.c), for ideal sensors read every step.

:class:`CPlantPeriod` runs what :meth:`host.plant.plant.Plant.step` does around the integrator
step (command check and clamp, valves, chamber-to-force map, the step, the convention frames'
twists, the readings) in C, on the plant's CMidpointIntegrator. It applies where the sensors
add nothing a reading needs numpy for: every channel ideal (no noise, bias or quantisation),
sampled every step, the tracker without latency (:func:`applies`). The readings equal the
numpy path's up to rounding (tests/test_plant_period.py); errors are the numpy path's
(ValueError naming the bad command, DivergenceError), and a failed period changes nothing.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from host.plant.actuation import ChamberActuation
from host.plant.kernel_c import build
from host.plant.kernel_c.binding import CMidpointIntegrator
from host.plant.sensors import ConventionFrames, SensorConfig, SensorReadings

F64 = NDArray[np.float64]


def applies(sensors: SensorConfig) -> bool:
    """Whether readings with these sensors need nothing but the frames (every channel ideal,
    sampled every plant step, no tracker latency)."""
    channels = (sensors.module, sensors.imu, sensors.tracker)
    return (all(c.ideal and c.rate_hz is None for c in channels)
            and sensors.tracker_latency_s == 0.0)


class CPlantPeriod:
    """One plant period in C: state in, (q1, v1) and the readings out (module docstring)."""

    def __init__(self, integrator: CMidpointIntegrator, actuation: ChamberActuation,
                 force_map: F64, tip_nodes: NDArray[np.integer], frames: ConventionFrames,
                 convention: bool) -> None:
        """``force_map`` (n, 3N) chamber dp [Pa] to generalised force; ``tip_nodes`` (N)
        each module's tip node; ``frames`` the sensors' twists psi (read before and written
        after each period); ``convention``: DESIGN.md's convention frames, else material."""
        lib, ffi = build.load()
        self._lib = lib
        self._integrator = integrator
        self._actuation = actuation
        self._frames = frames
        n_mod = actuation.n_modules
        self.n_modules = n_mod
        c = actuation.chambers
        self._force_map = np.ascontiguousarray(force_map, dtype=np.float64)
        self._tip_nodes = np.ascontiguousarray(tip_nodes, dtype=np.intc)
        self._pressures = np.zeros((n_mod, 3))
        self._psi = np.zeros(n_mod + 1)
        self._command = np.zeros((n_mod, 3))
        self._module_rot = np.zeros((n_mod, 3, 3))
        self._module_pos = np.zeros((n_mod, 3))
        self._imu_gravity = np.zeros((n_mod, 3))
        self._tip_rot = np.zeros((3, 3))
        self._tip_pos = np.zeros(3)
        plant = integrator.plant
        self._work = np.zeros(int(lib.sp_period_work_doubles(plant)))
        s = ffi.new("sp_period *")
        s.p_min_pa, s.p_max_pa, s.p_bias_pa = c.p_min_pa, c.p_max_pa, c.p_bias_pa
        decay, share = actuation.valve_factors(integrator.params.dt_s)
        s.valve_instant = int(decay is None)
        s.valve_decay = 0.0 if decay is None else decay
        s.valve_mean = 0.0 if share is None else share
        s.force_map = integrator.pointer(self._force_map)
        s.tip_nodes = ffi.cast("int *", ffi.from_buffer(self._tip_nodes))
        s.convention = int(convention)
        for name in ("pressures", "psi", "command", "module_rot", "module_pos", "imu_gravity",
                     "tip_rot", "tip_pos", "work"):
            setattr(s, name, integrator.pointer(getattr(self, "_" + name)))
        self._s = s

    def step(self, q: F64, v: F64, pressures: F64, command: Any, time_s: float
             ) -> tuple[F64, F64, F64]:
        """(q1, v1, chamber pressures after the step) from the state (q, v, ``pressures``
        (N, 3) [Pa]) at time_s [s] with ``command`` (N, 3) [Pa]; the readings after it are
        :meth:`readings`. ValueError for a command of another shape or not finite,
        DivergenceError from the integrator; either leaves everything as it was."""
        cmd = np.asarray(command, dtype=np.float64)
        if cmd.shape != self._command.shape:
            self._actuation.check(cmd)  # raises its error naming the shape
        self._command[:] = cmd
        self._pressures[:] = pressures
        self._psi[:] = self._frames.psi
        result = self._integrator.period_step(self._s, q, v, time_s)
        if isinstance(result, int):
            self._actuation.check(cmd)  # raises its error naming the non-finite command
            raise AssertionError(f"sp_period_step: code {result} for a valid command")
        self._frames.psi[:] = self._psi
        return result[0], result[1], self._pressures.copy()

    @property
    def clamped(self) -> bool:
        """Whether the last period clamped a command to the chamber limits."""
        return bool(self._s.clamped)

    def readings(self, time_s: float, pressures: F64) -> SensorReadings:
        """The readings of the last period at time_s [s] (each a fresh array) with the
        chamber pressures ``pressures`` (N, 3) [Pa]."""
        return SensorReadings(
            time_s=time_s, module_rot=self._module_rot.copy(),
            module_pos=self._module_pos.copy(), imu_gravity=self._imu_gravity.copy(),
            tracker_rot=self._tip_rot.copy(), tracker_pos=self._tip_pos.copy(),
            tracker_time_s=time_s, module_fresh=True, imu_fresh=True, tracker_fresh=True,
            pressures_Pa=pressures.copy(), clamped=self.clamped)
