"""Reachable test targets of each strategy's shape family (float64, numpy).

Consensus: all q_i equal. Bipartite: q_i = [sigma_i k, sigma_i phi, s] alternating from the
leader (sigma_N = +1). Formation: any per-module shape q_i; its local tip positions p_ref_i
define z_ij = p_ref_i - p_ref_j. Every shape is drawn inside the box the laws clamp to, and
non-planar (phi != 0), so the target is reachable within the limits by construction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from firmware.params import MODULE_LENGTH_M
from host.reference.kinematics import F64, inverse_kinematics_position, position, tip_position
from host.reference.laws import family_signs

#: the paper's targets [m] in {S_0} by module count (numerical validation, SoRoSim 5 modules)
PAPER_TARGETS: dict[int, tuple[float, float, float]] = {
    3: (0.0723, -0.175, 0.574),
    5: (0.011, -0.370, 1.008),
}


@dataclass(frozen=True)
class ShapeCase:
    """A target and the shape that reaches it: q (N, 3), target [m], p_ref (N, 3) [m]."""

    strategy: str
    q: F64
    target: F64
    p_ref: F64


def bend_limit(n: int) -> float:
    """Largest |k s| [rad] per module drawn for an N-module arm (total bend <= ~3 rad)."""
    return min(1.2, 3.0 / n)


def family_shape(q_leader: F64, n: int, strategy: str) -> F64:
    """Module configurations (N, 3) of the strategy's family for the leader's q."""
    sig = family_signs(n, strategy)
    out = np.tile(np.asarray(q_leader, dtype=np.float64), (n, 1))
    out[:, 0] *= sig
    out[:, 1] *= sig
    return out


def _draw_q(rng: np.random.Generator, n: int, count: int) -> F64:
    s = rng.uniform(0.8, 1.25, count) * MODULE_LENGTH_M
    theta = rng.uniform(0.15, bend_limit(n), count) * rng.choice([-1.0, 1.0], count)
    phi = rng.uniform(0.2, 1.0, count) * rng.choice([-1.0, 1.0], count)
    return np.stack([theta / s, phi, s], axis=-1)


def random_case(n: int, strategy: str, rng: np.random.Generator) -> ShapeCase:
    """A random reachable non-planar target of the strategy's family (|phi| in [0.2, 1])."""
    if strategy == "formation":
        q = _draw_q(rng, n, n)
    else:
        q = family_shape(_draw_q(rng, n, 1)[0], n, strategy)
    return ShapeCase(strategy, q, tip_position(q), position(q))


def formation_for_target(target: F64, n: int, rng: np.random.Generator,
                         tries: int = 50) -> ShapeCase:
    """A random formation (p_ref) that is feasible for ``target`` within the limits.

    Draws a random shape, then solves for the common local offset c with
    tip(IK(p_ref + c)) = target (Newton, finite differences); retries on failure.
    """
    tgt = np.asarray(target, dtype=np.float64)
    for _ in range(tries):
        q_ref = _draw_q(rng, n, n)
        q_ref[:, 0] *= 0.5
        p_ref = position(q_ref)

        def shape(c: F64, p_ref: F64 = p_ref, q_ref: F64 = q_ref) -> F64:
            return inverse_kinematics_position(p_ref + c, q_ref[:, 1])

        c = np.zeros(3)
        for _ in range(60):
            f = tip_position(shape(c)) - tgt
            if np.linalg.norm(f) < 1e-12:
                break
            jac = np.empty((3, 3))
            for j in range(3):
                dc = np.zeros(3)
                dc[j] = 1e-7
                jac[:, j] = (tip_position(shape(c + dc)) - tip_position(shape(c - dc))) / 2e-7
            step = np.linalg.lstsq(jac, -f, rcond=None)[0]
            c = c + step * min(1.0, 0.05 / max(np.linalg.norm(step), 1e-300))
        q = shape(c)
        ok_s = np.all((q[:, 2] > 0.8 * MODULE_LENGTH_M) & (q[:, 2] < 1.25 * MODULE_LENGTH_M))
        ok_k = np.all(np.abs(q[:, 0] * q[:, 2]) < 1.5)
        if np.linalg.norm(tip_position(q) - tgt) < 1e-9 and ok_s and ok_k:
            return ShapeCase("formation", q, tgt.copy(), position(q))
    raise ValueError(f"no feasible formation found for target {tgt.tolist()}")
