"""Fixed-step, linearly implicit midpoint integrator for M(q) q'' = F(q, q') - K q - D q' + f.

The stiff parts of the arm (elasticity K and Kelvin-Voigt damping D) are linear and constant in
the strain coordinates, so they are treated implicitly; the soft nonlinear parts (inertia M(q),
Coriolis/centrifugal and gravity forces F(q, v)) are explicit. One step of size h from (q, v)
at time t, generalised actuation force f held over the step:

    M_m (v1 - v) = h [F_m + f - K (q + q1) / 2 - D ((1 - th) v + th v1)],
    q1 = q + h (v + v1) / 2,

one linear solve (M_m + h^2 K / 4 + th h D) v1 = rhs. F_m = F at t + h/2, extrapolated linearly
in time from the last two full evaluations of the model (made at step ends, every
evaluate_every steps); M_m = M of the last evaluation (or extrapolated like F with
extrapolate_mass). Optional corrector passes re-evaluate M and F at ((q + q1)/2, (v + v1)/2)
(converged: the implicit midpoint rule). th = damping_theta: 1/2 (default) trapezoidal damping,
1 backward Euler (L-stable for the overdamped stiff modes, first order).

Order and error: second order in F (gravity, Coriolis); holding M is first order in the
variation of M only (tip error ~0.01 mm after a violent 0.3 s swing at dt = 1 ms, see
bench/bench_plant.py); with extrapolate_mass the scheme is second order (0.0074 mm at 1 ms,
ratio 4 per halving). Undamped linear modes are integrated by the trapezoidal rule: no
amplitude error at any h, phase error (omega h)^2 / 12. Unconditionally stable in the linear
stiff part; each step checks for non-finite or non-physical values and raises DivergenceError
with the step's time, leaving the caller's state untouched.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from host.plant.rod import ArmModel, Evaluation

F64 = NDArray[np.float64]


class DivergenceError(RuntimeError):
    """The integration produced a non-finite or non-physical state; the step was rejected."""


@dataclass(frozen=True)
class IntegratorParams:
    """dt [s]; corrector passes (0 = one evaluation per step); damping weight th in [0.5, 1]."""

    dt_s: float = 1.0e-3
    correctors: int = 0
    damping_theta: float = 0.5
    #: full evaluations of M(q), F(q, v) every this many steps (1: every step); in between
    #: they are extrapolated linearly in time (multirate: the stiff linear part is still
    #: implicit at every step, the soft nonlinear part is sampled at dt * evaluate_every)
    evaluate_every: int = 1
    #: also extrapolate M(q) to the midpoint: second order throughout, but the extrapolation
    #: amplifies stiff-mode content of M, and violent actuation can then diverge; the default
    #: holds M from the last evaluation (first order in the variation of M only)
    extrapolate_mass: bool = False
    #: a bending/torsion coordinate beyond strain_limit / L [1/m] (a 50 rad bend) or a stretch or
    #: shear coordinate beyond 0.95 means divergence
    strain_limit: float = 50.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.dt_s) and 0.0 < self.dt_s <= 0.1):
            raise ValueError(f"IntegratorParams.dt_s must be in (0, 0.1] s, got {self.dt_s!r}")
        if int(self.correctors) != self.correctors or not 0 <= self.correctors <= 10:
            raise ValueError(
                f"IntegratorParams.correctors must be an integer in [0, 10], got {self.correctors}"
            )
        if int(self.evaluate_every) != self.evaluate_every or not 1 <= self.evaluate_every <= 100:
            raise ValueError(
                f"IntegratorParams.evaluate_every must be an integer in [1, 100], "
                f"got {self.evaluate_every}"
            )
        if not 0.5 <= self.damping_theta <= 1.0:
            raise ValueError(
                f"IntegratorParams.damping_theta must be in [0.5, 1], got {self.damping_theta!r}"
            )
        if not self.strain_limit > 0.0:
            raise ValueError(
                f"IntegratorParams.strain_limit must be > 0, got {self.strain_limit!r}"
            )


def step_constants(model: ArmModel, params: IntegratorParams) -> tuple[F64, F64, F64]:
    """The step's constant diagonals (n,) each: h^2 / 4 K + th h D (added to M in the solve),
    the explicit damping (1 - th) D, and the |q| limits (strain_limit / L [1/m] for bending
    and torsion coordinates, 0.95 for stretch and shear)."""
    h = params.dt_s
    th = params.damping_theta
    k, d = model.stiffness, model.damping
    comps = np.tile(model.basis.components(), model.n_modules)
    limit = np.where(comps < 3, params.strain_limit / model.rod.length_m, 0.95)
    return h * h / 4.0 * k + th * h * d, (1.0 - th) * d, limit


def check_state(q1: F64, v1: F64, limit: F64, time_s: float, dt_s: float) -> None:
    """DivergenceError (naming the time and the coordinate) unless q1 is within limit (n,)
    and q1, v1 are finite."""
    ok = np.abs(q1) <= limit  # False for NaN too
    if ok.all() and np.isfinite(v1).all():
        return
    where = f"integrator diverged at t = {time_s:.6f} s (dt = {dt_s} s): "
    keep = "; step rejected, state left at the last good step"
    if not (np.isfinite(q1).all() and np.isfinite(v1).all()):
        raise DivergenceError(where + "non-finite state" + keep)
    i = int(np.argmin(ok))
    raise DivergenceError(
        where + f"strain coordinate {i} = {q1[i]:.4g} beyond the limit {limit[i]:.4g}" + keep
    )


class MidpointIntegrator:
    """Steps an ArmModel; holds the constant matrices for its step size."""

    def __init__(self, model: ArmModel, params: IntegratorParams | None = None) -> None:
        self.model = model
        self.params = params if params is not None else IntegratorParams()
        implicit, self._d_explicit, self._limit = step_constants(model, self.params)
        self._implicit = np.diag(implicit)  # added to M
        self._k = model.stiffness
        self._cache: tuple[F64, F64, Evaluation] | None = None
        self._hist: list[tuple[float, Evaluation]] = []

    def _solve(self, q: F64, v: F64, mass: F64, force: F64, f: F64) -> tuple[F64, F64]:
        h = self.params.dt_s
        rhs = mass @ v + h * (force + f - self._k * (q + 0.25 * h * v) - self._d_explicit * v)
        v1 = np.linalg.solve(mass + self._implicit, rhs)
        return q + 0.5 * h * (v + v1), v1

    def frames_at(self, q: F64, v: F64) -> Evaluation:
        """Frames at the current state (the step's own evaluation when it made one)."""
        if self._cache is None or self._cache[0] is not q or self._cache[1] is not v:
            self._cache = (q, v, self.model.evaluate(q, v, dynamics=False))
        return self._cache[2]

    def dynamics_at(self, q: F64, v: F64) -> Evaluation:
        """Full evaluation (M, F) at the current state (cached)."""
        ev = self.frames_at(q, v)
        if ev.mass is None:
            ev = self.model.evaluate(q, v)
            self._cache = (q, v, ev)
        return ev

    def _midpoint_dynamics(self, time_s: float) -> tuple[F64, F64]:
        """M, F at time_s + dt/2: F extrapolated linearly from the last two full evaluations,
        M held from the last one (or extrapolated too with extrapolate_mass)."""
        (tb, eb) = self._hist[-1]
        assert eb.mass is not None and eb.force is not None
        if len(self._hist) < 2:
            return eb.mass, eb.force
        (ta, ea) = self._hist[0]
        assert ea.mass is not None and ea.force is not None
        c = (time_s + 0.5 * self.params.dt_s - tb) / (tb - ta)
        force = eb.force + c * (eb.force - ea.force)
        if not self.params.extrapolate_mass:
            return eb.mass, force
        return eb.mass + c * (eb.mass - ea.mass), force

    def _record(self, time_s: float, ev: Evaluation) -> None:
        self._hist = [*self._hist[-1:], (time_s, ev)]

    def _due(self, time_s: float) -> bool:
        every = self.params.evaluate_every * self.params.dt_s
        return not self._hist or time_s - self._hist[-1][0] >= every - 1e-9 * self.params.dt_s

    def step(self, q: F64, v: F64, f: F64, time_s: float = 0.0) -> tuple[F64, F64]:
        """(q1, v1) after one step from (q, v) at time_s [s], actuation force f (n,) held.

        Midpoint M and F are extrapolated linearly in time from the last two full evaluations
        (made every evaluate_every steps, at step ends; the first step uses its start alone).
        An end-of-step evaluation also serves the sensors (frames_at).
        """
        if self._due(time_s):
            self._record(time_s, self.dynamics_at(q, v))
        mass, force = self._midpoint_dynamics(time_s)
        q1, v1 = self._solve(q, v, mass, force, f)
        self._check(q1, v1, time_s)
        for _ in range(self.params.correctors):
            mid = self.model.evaluate(0.5 * (q + q1), 0.5 * (v + v1))
            assert mid.mass is not None and mid.force is not None
            q1, v1 = self._solve(q, v, mid.mass, mid.force, f)
            self._check(q1, v1, time_s)
        t1 = time_s + self.params.dt_s
        if self._due(t1):
            ev = self.model.evaluate(q1, v1)
            self._cache = (q1, v1, ev)
            self._record(t1, ev)
        return q1, v1

    def reset(self) -> None:
        """Forget cached evaluations (call when the state is set from outside)."""
        self._cache = None
        self._hist = []

    def _check(self, q1: F64, v1: F64, time_s: float) -> None:
        check_state(q1, v1, self._limit, time_s, self.params.dt_s)
