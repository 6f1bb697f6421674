"""Three-chamber pneumatic actuation of each module (geometry and formulas: firmware/params.py).

Chambers j = 0, 1, 2 run the whole module at radius r_c and angles theta_j = 0, 120, 240 deg
about the local z axis (from local x), each of bore area A_c. With dp_j = p_j - P_BIAS the
chambers create the internal stress resultant in the module's cross-section frame

    M_x = A_c r_c sum_j dp_j sin(theta_j),  M_y = -A_c r_c sum_j dp_j cos(theta_j),
    F   = A_c sum_j dp_j                                   [N m, N m, N]

uniform along the module (at the bias pressure the prestress balances: zero net actuation).
The rod model turns it into generalised forces int Phi^T [M; F] dX (rod.py).

Valves are first order: dp/dt = (p_cmd - p) / tau, integrated exactly over a step of dt with
p_cmd held: p(t + dt) = p_cmd + (p - p_cmd) a, a = exp(-dt / tau); the step uses the exact
mean pressure p_cmd + (p - p_cmd) (1 - a) tau / dt. Commands are clamped to [P_MIN, P_MAX]
(documented clamping; the readings flag it); NaN or infinite commands raise ValueError.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from firmware import params

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class ChamberParams:
    """Chamber geometry [m^2, m, rad], pressure limits [Pa gauge] and valve time constant [s]."""

    area_m2: float = params.CHAMBER_AREA_M2
    radius_m: float = params.CHAMBER_RADIUS_M
    angles_rad: tuple[float, float, float] = params.CHAMBER_ANGLES_RAD
    p_min_pa: float = params.P_MIN_PA
    p_max_pa: float = params.P_MAX_PA
    p_bias_pa: float = params.P_BIAS_PA
    time_constant_s: float = params.VALVE_TIME_CONSTANT_S

    def __post_init__(self) -> None:
        for name in ("area_m2", "radius_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"ChamberParams.{name} must be finite and > 0, got {value!r}")
        if len(self.angles_rad) != 3 or not all(math.isfinite(a) for a in self.angles_rad):
            raise ValueError(
                f"ChamberParams.angles_rad must be 3 finite angles, got {self.angles_rad!r}"
            )
        lo, hi, bias = self.p_min_pa, self.p_max_pa, self.p_bias_pa
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"ChamberParams: need finite p_min_pa < p_max_pa, got {lo!r}, {hi!r}")
        if not (math.isfinite(bias) and lo <= bias <= hi):
            raise ValueError(
                f"ChamberParams.p_bias_pa must be in [p_min_pa, p_max_pa], got {bias!r}"
            )
        tau = self.time_constant_s
        if not (math.isfinite(tau) and tau >= 0.0):
            raise ValueError(f"ChamberParams.time_constant_s must be finite and >= 0, got {tau!r}")


class ChamberActuation:
    """Pressure checks, valve dynamics and the chamber-to-wrench map of N modules."""

    def __init__(self, n_modules: int, chambers: ChamberParams | None = None) -> None:
        self.n_modules = n_modules
        self.chambers = chambers if chambers is not None else ChamberParams()
        c = self.chambers
        th = np.asarray(c.angles_rad, dtype=np.float64)
        #: rows [M_x, M_y, F] per unit dp_j [m^3, m^3, m^2]
        self.wrench_matrix = np.stack(
            [
                c.area_m2 * c.radius_m * np.sin(th),
                -c.area_m2 * c.radius_m * np.cos(th),
                np.full(3, c.area_m2),
            ]
        )

    def check(self, pressures_pa: ArrayLike, name: str = "pressures_Pa") -> tuple[F64, bool]:
        """Validate commands (N, 3) [Pa]; return (clamped copy, whether any was clamped)."""
        p = np.array(pressures_pa, dtype=np.float64)
        if p.shape != (self.n_modules, 3):
            raise ValueError(f"{name} must have shape ({self.n_modules}, 3), got {p.shape}")
        finite = np.isfinite(p)
        if not finite.all():
            bad = np.argwhere(~finite)[0]
            raise ValueError(f"{name}[{bad[0]}, {bad[1]}] is not finite ({p[tuple(bad)]!r})")
        c = self.chambers
        clamped = np.minimum(np.maximum(p, c.p_min_pa), c.p_max_pa)  # np.clip, without its overhead
        return clamped, bool((clamped != p).any())

    def valve_factors(self, dt: float) -> tuple[float, float] | tuple[None, None]:
        """(decay exp(-dt / tau), mean share (1 - decay) tau / dt) of the valves over dt [s]:
        p(dt) = p_cmd + decay (p_now - p_cmd), mean = p_cmd + share (p_now - p_cmd);
        (None, None) for tau = 0 (the pressure is the command)."""
        tau = self.chambers.time_constant_s
        if tau == 0.0:
            return None, None
        a = math.exp(-dt / tau)
        return a, (1.0 - a) * tau / dt

    def valve_step(self, p_now: F64, p_cmd: F64, dt: float) -> tuple[F64, F64]:
        """(pressure after dt, mean pressure over the step) [Pa] for commands held over dt [s]."""
        decay, share = self.valve_factors(dt)
        if decay is None:
            return p_cmd.copy(), p_cmd.copy()
        diff = p_now - p_cmd
        return p_cmd + diff * decay, p_cmd + diff * share

    def wrench(self, pressures_pa: F64) -> F64:
        """Internal stress resultant per module (N, 3) = [M_x, M_y, F] [N m, N m, N]."""
        return (pressures_pa - self.chambers.p_bias_pa) @ self.wrench_matrix.T

    def pressures_for(self, wrench: ArrayLike) -> F64:
        """Chamber pressures (N, 3) [Pa] that give wrench (N, 3) = [M_x, M_y, F] (unclamped)."""
        w = np.asarray(wrench, dtype=np.float64)
        return np.linalg.solve(self.wrench_matrix, w[..., None])[..., 0] + self.chambers.p_bias_pa
