"""The plant: the N-module arm's physics with its sensors, behind one small interface.

    plant = Plant(PlantConfig(n_modules=5))
    readings = plant.reset()                  # straight, at rest, chambers at the bias pressure
    readings = plant.step(pressures_Pa)       # (N, 3) chamber pressure commands [Pa]
    plant.energy(), plant.ground_truth(), plant.time_s, plant.q, plant.v

Units: SI throughout (m, rad, s, Pa, N, J). Pressures are gauge [Pa]; dt is fixed per plant.
Errors: bad configuration or input -> ValueError naming the field; a diverging step ->
DivergenceError (the state stays at the last good step). Commands outside [P_MIN, P_MAX] are
clamped (readings.clamped tells).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from host.plant.actuation import ChamberActuation, ChamberParams
from host.plant.basis import DEFAULT_ORDERS, StrainBasis
from host.plant.integrator import DivergenceError, IntegratorParams
from host.plant.kernel_c.period import CPlantPeriod
from host.plant.kernel_c.period import applies as period_applies
from host.plant.kernels import check_kernel, make_integrator
from host.plant.rod import ArmModel, RodParams
from host.plant.sensors import SensorConfig, SensorReadings, SensorSuite, fit_cc

F64 = NDArray[np.float64]
_EYE3 = np.eye(3)


@dataclass(frozen=True)
class PlantConfig:
    """Everything that defines a plant (defaults: the paper's arm, hanging, 1 ms steps)."""

    n_modules: int = 3
    rod: RodParams = field(default_factory=RodParams)
    orders: Mapping[str, int] = field(default_factory=lambda: dict(DEFAULT_ORDERS))
    n_gauss: int = 2
    integrator: IntegratorParams = field(default_factory=IntegratorParams)
    chambers: ChamberParams = field(default_factory=ChamberParams)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    seed: int = 0
    #: what steps the physics: "numpy" (the reference, default) or "c" (the compiled kernel,
    #: host/plant/kernel_c/; falls back to numpy with a notice where it cannot be built)
    kernel: str = "numpy"

    def __post_init__(self) -> None:
        check_kernel(self.kernel)


@dataclass(frozen=True)
class Energy:
    """Energies [J]: kinetic, elastic (strain), gravitational (0 at the base height), total."""

    kinetic: float
    elastic: float
    gravity: float

    @property
    def total(self) -> float:
        """kinetic + elastic + gravity [J]."""
        return self.kinetic + self.elastic + self.gravity


@dataclass(frozen=True)
class GroundTruth:
    """Exact state for plots and checks (no sensor effects).

    frame_rot (N+1, 3, 3), frame_pos (N+1, 3): convention frames {S_0..S_N} in {S_0};
    material_rot (N+1, 3, 3): the rod's material frames there; rel_rot/rel_pos: pose of {S_i}
    in {S_i-1} (convention); cc (N, 3): CC fit [k, phi, s] of each module; backbone (P, 3):
    points along the arm (Gauss points and module tips) [m]; q, v: strain coordinates and rates.
    """

    time_s: float
    frame_rot: F64
    frame_pos: F64
    material_rot: F64
    rel_rot: F64
    rel_pos: F64
    cc: F64
    backbone: F64
    q: F64
    v: F64
    pressures_Pa: F64


class Plant:
    """N-module GVS arm with valves and sensors, stepped at a fixed dt."""

    def __init__(self, config: PlantConfig | None = None) -> None:
        self.config = config if config is not None else PlantConfig()
        c = self.config
        self.model = ArmModel(c.n_modules, c.rod, StrainBasis(dict(c.orders)), c.n_gauss)
        self.actuation = ChamberActuation(c.n_modules, c.chambers)
        #: kernel: the one that runs ("numpy" where "c" was asked for but cannot be built)
        self.integrator, self.kernel = make_integrator(c.kernel, self.model, c.integrator)
        self.dt_s = c.integrator.dt_s
        self.n_modules = c.n_modules
        self.rng = np.random.default_rng(c.seed)
        self.sensors = SensorSuite(c.n_modules, c.sensors, self.rng)
        self._force_map = self._actuation_map()
        #: the whole period in C where the kernel is C and the readings need only the frames
        self._period = self._c_period()
        n = self.model.n
        self.q = np.zeros(n)
        self.v = np.zeros(n)
        self.pressures_Pa = np.full((c.n_modules, 3), c.chambers.p_bias_pa)
        self.time_s = 0.0
        self.steps = 0
        self._clamped = False
        self._frames: tuple[F64, F64] | None = None

    # --- configuration helpers ------------------------------------------------------------
    def _actuation_map(self) -> F64:
        """(n, 3N) map from chamber dp [Pa] to generalised forces: int Phi^T [M; F] dX."""
        m = self.model
        out = np.zeros((m.n, 3 * self.n_modules))
        wm = self.actuation.wrench_matrix  # rows Mx, My, F
        for i in range(self.n_modules):
            for row, comp in ((0, 0), (1, 1), (2, 5)):
                if m.basis.has(comp):
                    out[m.coordinate(i, comp), 3 * i : 3 * i + 3] = m.rod.length_m * wm[row]
        return out

    @property
    def actuation_map(self) -> F64:
        """(n, 3N) map from chamber dp [Pa] to generalised forces (a copy)."""
        return self._force_map.copy()

    def _c_period(self) -> CPlantPeriod | None:
        """The C plant period (host/plant/kernel_c/period.py), where it applies."""
        if self.kernel != "c" or not period_applies(self.config.sensors):
            return None
        return CPlantPeriod(self.integrator, self.actuation,  # type: ignore[arg-type]
                            self._force_map, self.model.tip_nodes, self.sensors.frames,
                            self.config.sensors.frames == "convention")

    def q_from_cc(self, cc: ArrayLike) -> F64:
        """Strain coordinates of modules in constant-curvature shapes cc (N, 3) = [k, phi, s].

        phi_i is in the convention base frame, i.e. the material bending plane of module i is
        at sum_{j<=i} phi_j; curvature per reference length k s / L, stretch s / L - 1.
        """
        a = np.asarray(cc, dtype=np.float64)
        if a.shape != (self.n_modules, 3) or not np.all(np.isfinite(a)):
            raise ValueError(f"cc must be finite with shape ({self.n_modules}, 3), got {a.shape}")
        if np.any(a[:, 2] <= 0.0):
            raise ValueError("cc[:, 2] (arc length s) must be > 0")
        m = self.model
        length = m.rod.length_m
        psi = np.cumsum(a[:, 1])
        kref = a[:, 0] * a[:, 2] / length
        q = np.zeros(m.n)
        for i in range(self.n_modules):
            for comp, val in ((0, kref[i] * np.cos(psi[i])), (1, kref[i] * np.sin(psi[i]))):
                if m.basis.has(comp):
                    q[m.coordinate(i, comp)] = val
                elif abs(val) > 1e-12:
                    raise ValueError(f"cc[{i}]: this basis has no bending component {comp}")
            stretch = a[i, 2] / length - 1.0
            if m.basis.has(5):
                q[m.coordinate(i, 5)] = stretch
            elif abs(stretch) > 1e-12:
                raise ValueError(f"cc[{i}]: this basis has no stretch: s must equal L")
        return q

    # --- interface --------------------------------------------------------------------------
    def reset(
        self,
        cc: ArrayLike | None = None,
        q: ArrayLike | None = None,
        v: ArrayLike | None = None,
        pressures_Pa: ArrayLike | None = None,
        equilibrium: bool = False,
    ) -> SensorReadings:
        """Set the state at t = 0 and return the readings there.

        cc (N, 3): start in these CC shapes [k, phi, s]; q (n,): or at these strain coordinates;
        neither: straight at rest length. v (n,): strain rates (default 0). pressures_Pa (N, 3):
        initial chamber pressures (default the bias). equilibrium=True: start at the static
        equilibrium under gravity and those pressures (v = 0).
        """
        n = self.model.n
        if cc is not None and q is not None:
            raise ValueError("reset: give cc or q, not both")
        q0 = self.q_from_cc(cc) if cc is not None else np.zeros(n)
        if q is not None:
            q0 = np.array(q, dtype=np.float64)
            if q0.shape != (n,) or not np.all(np.isfinite(q0)):
                raise ValueError(f"q must be finite with shape ({n},), got {q0.shape}")
        v0 = np.zeros(n) if v is None else np.array(v, dtype=np.float64)
        if v0.shape != (n,) or not np.all(np.isfinite(v0)):
            raise ValueError(f"v must be finite with shape ({n},), got {v0.shape}")
        p0 = np.full((self.n_modules, 3), self.config.chambers.p_bias_pa)
        if pressures_Pa is not None:
            p0, _ = self.actuation.check(pressures_Pa)
        self.pressures_Pa = p0
        if equilibrium:
            q0 = self.static_equilibrium(p0, q0)
            v0 = np.zeros(n)
        self.q, self.v = q0, v0
        self.time_s = 0.0
        self.steps = 0
        self._clamped = False
        psi = None
        if cc is not None:
            psi = np.concatenate([[0.0], np.cumsum(np.asarray(cc, dtype=np.float64)[:, 1])])
        self.sensors.reset(psi)
        self.integrator.reset()
        self._frames = None
        return self._read()

    def resized(self, n_modules: int) -> tuple[Plant, SensorReadings]:
        """This arm with modules bolted onto or taken off its tip, now: a plant of
        ``n_modules`` modules (same configuration otherwise) and its readings.

        Modules 1..min(N, n_modules) keep their strains, strain rates and chamber pressures
        [Pa]; an added module starts straight at rest length and without strain rate, so at
        the old tip's pose and velocity, its chambers at the bias pressure; removed modules
        take their state with them. Time, step count and the sensors carry on
        (:meth:`host.plant.sensors.SensorSuite.carry`); the integrator starts afresh (its
        recorded evaluations were of the other arm). ValueError names a bad ``n_modules``.
        """
        new = Plant(replace(self.config, n_modules=n_modules))
        keep = min(self.n_modules, new.n_modules) * self.model.nm
        for name in ("q", "v"):
            state = np.zeros(new.model.n)
            state[:keep] = getattr(self, name)[:keep]
            setattr(new, name, state)
        rows = min(self.n_modules, new.n_modules)
        new.pressures_Pa[:rows] = self.pressures_Pa[:rows]
        new.time_s, new.steps = self.time_s, self.steps
        new.rng = self.rng
        new.sensors.carry(self.sensors)
        new.integrator.reset()
        return new, new._read()

    def step(self, pressures_Pa: ArrayLike) -> SensorReadings:
        """Advance one dt with chamber pressure commands (N, 3) [Pa]; return the new readings
        (in one C call with the C kernel and ideal sensors: kernel_c/period.py)."""
        period = self._period
        if period is not None:
            q1, v1, p1 = period.step(self.q, self.v, self.pressures_Pa, pressures_Pa,
                                     self.time_s)
            clamped = period.clamped
        else:
            cmd, clamped = self.actuation.check(pressures_Pa)
            p1, pmean = self.actuation.valve_step(self.pressures_Pa, cmd, self.dt_s)
            f = self._force_map @ (pmean - self.config.chambers.p_bias_pa).reshape(-1)
            q1, v1 = self.integrator.step(self.q, self.v, f, self.time_s)
        self.q, self.v, self.pressures_Pa = q1, v1, p1
        self.steps += 1
        self.time_s = self.steps * self.dt_s
        self._clamped = clamped
        self._frames = None
        if period is not None:
            return period.readings(self.time_s, p1)
        return self._read()

    def _material_frames(self) -> tuple[F64, F64]:
        """Material frames {S_0..S_N} (rot (N+1, 3, 3), pos (N+1, 3)) and caches the nodes."""
        if self._frames is None:
            ev = self.integrator.frames_at(self.q, self.v)
            rot = np.empty((self.n_modules + 1, 3, 3))
            pos = np.empty((self.n_modules + 1, 3))
            rot[0], pos[0] = _EYE3, 0.0
            rot[1:], pos[1:] = ev.rot[self.model.tip_nodes], ev.pos[self.model.tip_nodes]
            self._frames = (rot, pos)
            self._nodes = ev.pos
        return self._frames

    def _read(self) -> SensorReadings:
        rot, pos = self._material_frames()
        return self.sensors.read(
            self.time_s, self.dt_s, rot, pos, self.model.gravity, self.pressures_Pa, self._clamped
        )

    def energy(self) -> Energy:
        """Energies of the current state [J] (gravity energy: 0 with all mass at the base)."""
        self._material_frames()
        mass = self.integrator.dynamics_at(self.q, self.v).mass
        assert mass is not None
        return Energy(
            kinetic=0.5 * float(self.v @ mass @ self.v),
            elastic=self.model.elastic_energy(self.q),
            gravity=self.model.gravity_energy(self._nodes),
        )

    def ground_truth(self) -> GroundTruth:
        """The exact state now (convention frames as the sensors use them)."""
        mrot, pos = self._material_frames()
        srot, spos = self.sensors.sensor_frames(mrot, pos)
        base_t = np.swapaxes(srot[:-1], -1, -2)
        rel_r = base_t @ srot[1:]
        rel_p = (base_t @ (spos[1:] - spos[:-1])[..., None])[..., 0]
        hint = np.diff(self.sensors.frames.psi)
        return GroundTruth(
            time_s=self.time_s,
            frame_rot=srot,
            frame_pos=spos,
            material_rot=mrot,
            rel_rot=rel_r,
            rel_pos=rel_p,
            cc=fit_cc(rel_r, rel_p, hint),
            backbone=self._nodes.copy(),
            q=self.q.copy(),
            v=self.v.copy(),
            pressures_Pa=self.pressures_Pa.copy(),
        )

    def static_equilibrium(
        self, pressures_Pa: ArrayLike, q0: ArrayLike | None = None, tol: float = 1e-10
    ) -> F64:
        """Strain coordinates of the static equilibrium K q = F(q, 0) + B u (Newton, FD Jacobian).

        pressures_Pa (N, 3) held [Pa]; q0 the start (default straight). Raises DivergenceError
        (from the integrator module) if Newton fails to converge in 50 iterations.
        """
        p, _ = self.actuation.check(pressures_Pa)
        f = self._force_map @ (p - self.config.chambers.p_bias_pa).reshape(-1)
        m = self.model
        q = np.zeros(m.n) if q0 is None else np.array(q0, dtype=np.float64)
        k = m.stiffness

        def residual(x: F64) -> F64:
            ev = m.evaluate(x)
            assert ev.force is not None
            return k * x - ev.force - f

        r = residual(q)
        scale = np.max(np.abs(f)) + np.max(np.abs(k * q)) + m.total_mass() * 10.0 + 1.0
        for _ in range(50):
            if np.max(np.abs(r)) < tol * scale:
                return q
            jac = np.empty((m.n, m.n))
            for j in range(m.n):
                eps = 1e-7 * max(1.0, abs(q[j]))
                dq = q.copy()
                dq[j] += eps
                jac[:, j] = (residual(dq) - r) / eps
            q = q - np.linalg.solve(jac, r)
            if not np.all(np.isfinite(q)):
                break
            r = residual(q)
        raise DivergenceError(
            "static_equilibrium: Newton did not converge (load beyond a stable equilibrium?)"
        )
