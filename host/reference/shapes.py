"""Reachable test targets of each strategy's shape family (float64, numpy).

Consensus: all q_i equal. Bipartite: q_i = [sigma_i k, sigma_i phi, s] alternating from the
leader (sigma_N = +1). Formation: any per-module shape q_i; its local tip positions p_ref_i
define z_ij = p_ref_i - p_ref_j. Every shape is drawn inside the box the laws clamp to, and
non-planar (phi != 0), so the target is reachable within the limits by construction.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from firmware.params import MODULE_LENGTH_M
from host.reference.kinematics import (
    F64,
    chain_frames,
    inverse_kinematics_position,
    kinematics,
    position,
    rot_z,
    tip_position,
    wrap_angle,
)
from host.reference.laws import family_jacobian_flange, family_signs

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
    Geometric limits only (s in (0.8, 1.25) L, |k s| < 1.5): the pressures the plant needs
    to hold it are host.plant.feasibility.feasible_formations' check.
    """
    tgt = np.asarray(target, dtype=np.float64)
    for _ in range(tries):
        q_ref = _draw_q(rng, n, n)
        q_ref[:, 0] *= 0.5
        q = offset_to_target(position(q_ref), q_ref[:, 1], tgt, tip_position)
        ok_s = np.all((q[:, 2] > 0.8 * MODULE_LENGTH_M) & (q[:, 2] < 1.25 * MODULE_LENGTH_M))
        ok_k = np.all(np.abs(q[:, 0] * q[:, 2]) < 1.5)
        if np.linalg.norm(tip_position(q) - tgt) < 1e-9 and ok_s and ok_k:
            return ShapeCase("formation", q, tgt.copy(), position(q))
    raise ValueError(f"no feasible formation found for target {tgt.tolist()}")


def offset_to_target(p_ref: F64, phi_hint: F64, target: F64,
                     tip: Callable[[F64], F64]) -> F64:
    """The formation shape q (N, 3) = IK(p_ref + c) (on the branches nearest ``phi_hint``
    (N,) [rad]) whose ``tip`` (a chain: shape -> world tip [m]) is nearest ``target`` [m]:
    the common local offset c [m] by Newton with finite differences, steps of at most 5 cm,
    60 iterations at most. The caller checks the tip error of the result."""
    def shape(c: F64) -> F64:
        return inverse_kinematics_position(p_ref + c, phi_hint)

    c = np.zeros(3)
    for _ in range(60):
        f = tip(shape(c)) - target
        if np.linalg.norm(f) < 1e-12:
            break
        jac = np.empty((3, 3))
        for j in range(3):
            dc = np.zeros(3)
            dc[j] = 1e-7
            jac[:, j] = (tip(shape(c + dc)) - tip(shape(c - dc))) / 2e-7
        step = np.linalg.lstsq(jac, -f, rcond=None)[0]
        c = c + step * min(1.0, 0.05 / max(np.linalg.norm(step), 1e-300))
    return shape(c)


def flange_tip_position(q: ArrayLike) -> F64:
    """World tip position [m] of modules q (N, 3) chained at their flanges, the physical
    arm's frames (docs/closed_loop.md, "Frames"): each module's tip flange is
    R(q) Rz(-phi), untwisted, and q_i is in module i's own base flange frame, as the
    closed loop's pose sensors measure it."""
    qa = np.asarray(q, dtype=np.float64)
    p, r, _ = kinematics(qa)
    return chain_frames(p, r @ rot_z(-qa[:, 1]))[0][-1]


def convention_from_flange(q: ArrayLike) -> F64:
    """The same shape in DESIGN.md's convention frames (N, 3): k and s unchanged,
    phi_i - phi_{i-1} [rad] (the flange bending planes of modules i and i - 1), since the
    convention chain twists each base frame by the upstream phis (Plant.q_from_cc)."""
    out = np.array(q, dtype=np.float64)
    out[1:, 1] = wrap_angle(out[1:, 1] - np.asarray(q, dtype=np.float64)[:-1, 1])
    return out


def flange_arc_through_target(target: ArrayLike, n: int) -> F64:
    """[k 1/m, phi rad, s m] of the planar arc of N equal modules (Consensus in flange
    frames) whose tip is ``target`` [m] in {S_0}: Newton on ``family_jacobian_flange``
    from k = 0.5 1/m, s = L in the target's bending plane, steps of at most 0.05 in
    (k, phi, s). ValueError if no arc reaches the target within 1e-9 m."""
    tgt = np.asarray(target, dtype=np.float64)
    q = np.array([0.5, np.arctan2(tgt[0], -tgt[1]), MODULE_LENGTH_M])
    for _ in range(200):
        jac, tip = family_jacobian_flange(q, n, "consensus")
        f = tip - tgt
        if np.linalg.norm(f) < 1e-12:
            break
        step = np.linalg.lstsq(jac, -f, rcond=None)[0]
        q = q + step * min(1.0, 0.05 / max(np.linalg.norm(step), 1e-300))
    if not np.linalg.norm(family_jacobian_flange(q, n, "consensus")[1] - tgt) < 1e-9 \
            or q[2] <= 0.0:
        raise ValueError(f"target: {tgt.tolist()} m is on no planar arc of {n} equal modules")
    return q
