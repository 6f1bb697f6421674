"""The C kernel behind MidpointIntegrator's interface (step, frames_at, dynamics_at, reset).

Every array the kernel reads or writes is a preallocated numpy array of this object, handed to C
once by pointer (``ffi.from_buffer``): a step copies q, v and f in, makes one C call (the whole
midpoint step: extrapolation, solve, divergence check, the end-of-step evaluation of frames, M
and F), and copies q1 and v1 out as new arrays. The caching follows MidpointIntegrator: the
frames (and M, F) of the state a step returned are those of its end-of-step evaluation; any
other state is evaluated on demand. Results equal the numpy integrator's up to rounding
(tests/test_plant_kernel.py).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from host.plant import lie
from host.plant.integrator import IntegratorParams, check_state, step_constants
from host.plant.kernel_c import build
from host.plant.rod import ArmModel, Evaluation

F64 = NDArray[np.float64]


class CMidpointIntegrator:
    """Steps an ArmModel with the C kernel; same interface and results as MidpointIntegrator."""

    def __init__(self, model: ArmModel, params: IntegratorParams | None = None) -> None:
        self.model = model
        self.params = params if params is not None else IntegratorParams()
        self._lib, self._ffi = build.load()
        n, nodes = model.n, model.n_nodes
        implicit, d_explicit, self._limit = step_constants(model, self.params)
        phi1, phi2, half_h, c_h2, wms = model.module_tables()
        self._const = {
            "phi1": phi1, "phi2": phi2, "half_h": half_h, "c_h2": c_h2, "wms": wms,
            "gravity": model.gravity, "series": lie.SERIES_TABLE,
            "stiffness": model.stiffness, "implicit": implicit, "d_explicit": d_explicit,
            "limit": self._limit,
        }
        self._const = {k: np.ascontiguousarray(a, dtype=np.float64)
                       for k, a in self._const.items()}
        self._q, self._v, self._f, self._q1, self._v1 = (np.zeros(n) for _ in range(5))
        self._rot = np.zeros((nodes, 3, 3))
        self._pos = np.zeros((nodes, 3))
        self._hist_mass = np.zeros((2, n, n))
        self._hist_force = np.zeros((2, n))
        self._scratch_mass = np.zeros((n, n))
        self._scratch_force = np.zeros(n)
        p = self._ffi.new("sp_plant *")
        p.n_modules, p.nm, p.n_gauss = model.n_modules, model.nm, model.n_gauss
        p.series_terms = lie.SERIES_TERMS
        p.series_limit = lie.SERIES_LIMIT
        p.dt_s = self.params.dt_s
        p.every_s = self.params.evaluate_every * self.params.dt_s
        p.correctors = self.params.correctors
        p.extrapolate_mass = int(self.params.extrapolate_mass)
        self._p = p
        for name, array in self._const.items():
            setattr(p, name, self.pointer(array))
        for name in ("q", "v", "f", "q1", "v1", "rot", "pos", "hist_mass", "hist_force",
                     "scratch_mass", "scratch_force"):
            setattr(p, name, self.pointer(getattr(self, "_" + name)))
        self._work = np.zeros(int(self._lib.sp_work_doubles(p)))
        p.work = self.pointer(self._work)
        self._lib.sp_reset(p)
        #: the (q, v) objects the frames buffer belongs to, and where their M and F are:
        #: "hist" (the step's end evaluation), "scratch" (sp_dynamics) or None (frames only)
        self._state: tuple[F64, F64] | None = None
        self._dynamics: str | None = None

    def pointer(self, array: F64) -> Any:
        """A double* to the (C-contiguous float64) array's memory; the array must stay alive
        as long as the pointer is used (this object keeps its own as attributes)."""
        assert array.flags.c_contiguous and array.dtype == np.float64
        return self._ffi.cast("double *", self._ffi.from_buffer(array))

    def step(self, q: F64, v: F64, f: F64, time_s: float = 0.0) -> tuple[F64, F64]:
        """(q1, v1) after one step from (q, v) at time_s [s], actuation force f (n,) held
        (MidpointIntegrator.step); DivergenceError leaves the caller's state untouched."""
        self._q[:] = q
        self._v[:] = v
        self._f[:] = f
        return self._stepped(self._lib.sp_step(self._p, time_s), time_s)

    def period_step(self, period: Any, q: F64, v: F64, time_s: float) -> tuple[F64, F64] | int:
        """(q1, v1) after one plant period (sp_period_step) from (q, v) at time_s [s] with the
        ``sp_period *`` ``period`` (host/plant/kernel_c/period.py), or its code (< -1) for a
        non-finite command; DivergenceError leaves the caller's state untouched."""
        self._q[:] = q
        self._v[:] = v
        status = self._lib.sp_period_step(self._p, period, time_s)
        if status < -1:
            return int(status)
        return self._stepped(status, time_s)

    def _stepped(self, status: int, time_s: float) -> tuple[F64, F64]:
        """(q1, v1) of a step that returned ``status`` (DivergenceError unless 0)."""
        if status != 0:
            check_state(self._q1, self._v1, self._limit, time_s, self.params.dt_s)
        q1, v1 = self._q1.copy(), self._v1.copy()
        self._state = (q1, v1)
        self._dynamics = "hist" if self._p.end_full else None
        return q1, v1

    @property
    def plant(self) -> Any:
        """The ``sp_plant *`` this integrator steps."""
        return self._p

    def _at(self, q: F64, v: F64) -> None:
        """Make the frames buffer that of (q, v)."""
        if self._state is None or self._state[0] is not q or self._state[1] is not v:
            self._q[:] = q
            self._lib.sp_frames(self._p, self._p.q)
            self._state = (q, v)
            self._dynamics = None

    def frames_at(self, q: F64, v: F64) -> Evaluation:
        """Node frames at the state (copies; the step's own evaluation when it made one)."""
        self._at(q, v)
        return Evaluation(rot=self._rot.copy(), pos=self._pos.copy())

    def dynamics_at(self, q: F64, v: F64) -> Evaluation:
        """Frames, M and F at the state (copies; evaluated once per state)."""
        self._at(q, v)
        if self._dynamics is None:
            self._q[:] = q
            self._v[:] = v
            self._lib.sp_dynamics(self._p, self._p.q, self._p.v)
            self._dynamics = "scratch"
        if self._dynamics == "hist":
            last = self._p.hist_last
            mass, force = self._hist_mass[last], self._hist_force[last]
        else:
            mass, force = self._scratch_mass, self._scratch_force
        return Evaluation(rot=self._rot.copy(), pos=self._pos.copy(), mass=mass.copy(),
                          force=force.copy())

    def reset(self) -> None:
        """Forget recorded evaluations (call when the state is set from outside)."""
        self._lib.sp_reset(self._p)
        self._state = None
        self._dynamics = None
