"""Kinematic closed-loop simulator (float64): N agents, no plant dynamics, no bus.

Each kinematic period dt every module computes qdot_i with ``host.reference.laws.law_rates``
from its measured q_i, the neighbours' tip positions it last received, and (leader) the
tracker's world tip pose; then commands q_cmd += dt qdot, clamped to the configuration box.
Optional non-idealities: a first-order lag of the achieved q behind q_cmd (time constant
``lag_tau`` [s]) and i.i.d. loss of each received neighbour frame (``loss``; the receiver holds
the last value). This is the float reference the firmware's closed loop is compared with.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike

from firmware import params
from firmware.commands import LAW_NAMES
from hil_sim.settling import settle_time
from host.reference.kinematics import F64, chain, chain_frames, kinematics, position, wrap_angle
from host.reference.laws import (
    LawConfig,
    branch_hints,
    clamp_configuration,
    default_config,
    family_model,
    formation_warm_start,
    law_rates,
    paper_config,
    plan_leader,
    planned_leader_rate,
    plans,
    saturate_rates,
)


@dataclass
class KinResult:
    """Outcome of a kinematic run: t [s], tip error norm [m] per step, final q (N, 3)."""

    t: F64
    err: F64
    q: F64
    tip: F64
    cfg: LawConfig
    q_history: F64 | None = field(default=None, repr=False)

    @property
    def final_error(self) -> float:
        """Tip error [m] at the end of the run."""
        return float(self.err[-1])

    def time_to(self, tol: float) -> float:
        """First time [s] after which the error stays below tol [m]; inf if never."""
        return settle_time(self.t, self.err, tol)


def straight_start(n: int, k0: float = 1e-4, length: float = params.MODULE_LENGTH_M) -> F64:
    """Initial q (N, 3): every module straight (k = k0 [1/m], phi = 0, s = L [m])."""
    return np.tile(np.array([k0, 0.0, length]), (n, 1))


def simulate_kinematic(
    n: int,
    strategy: str,
    target: ArrayLike,
    *,
    law: str = "default",
    cfg: LawConfig | None = None,
    p_ref: ArrayLike | None = None,
    q0: ArrayLike | None = None,
    k0: float = 1e-4,
    dt: float = 0.01,
    t_max: float = 30.0,
    lag_tau: float = 0.0,
    loss: float = 0.0,
    seed: int = 0,
    stop_error: float = 0.0,
    record_q: bool = False,
) -> KinResult:
    """Run the kinematic closed loop and return the tip error history.

    n: modules; strategy: "consensus" | "bipartite" | "formation"; target: world tip [m].
    law: "default" | "paper" (ignored if cfg is given; cfg.strategy is overridden).
    p_ref (N, 3) [m]: formation reference local tip positions (z_ij = p_ref_i - p_ref_j).
    q0 (N, 3): start configuration (default: straight with k = k0 [1/m], s = L).
    dt [s]: kinematic period; t_max [s]: duration; lag_tau [s]: achieved-q lag (0: none);
    loss: probability each neighbour frame is lost per period (hold last value).
    stop_error [m]: stop early once the error is below it for 1 s (0: never).
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    if not dt > 0.0 or not t_max > 0.0:
        raise ValueError(f"dt and t_max must be > 0, got dt={dt}, t_max={t_max}")
    if not 0.0 <= loss < 1.0:
        raise ValueError(f"loss must be in [0, 1), got {loss}")
    if lag_tau < 0.0:
        raise ValueError(f"lag_tau must be >= 0, got {lag_tau}")
    if law not in LAW_NAMES:
        raise ValueError(f"law must be 'default' or 'paper', got {law!r}")
    base = cfg if cfg is not None else (
        paper_config(strategy) if law == "paper" else default_config(strategy))
    config = replace(base, strategy=strategy)
    tgt = np.asarray(target, dtype=np.float64)
    if tgt.shape != (3,) or not np.all(np.isfinite(tgt)):
        raise ValueError(f"target must be 3 finite values, got {target!r}")
    z = None
    hints = np.zeros(n)
    if strategy == "formation":
        if p_ref is None:
            raise ValueError("p_ref must be given for strategy 'formation'")
        pr = np.asarray(p_ref, dtype=np.float64)
        if pr.shape != (n, 3):
            raise ValueError(f"p_ref must have shape ({n}, 3), got {pr.shape}")
        z = pr[:, None, :] - pr[None, :, :]
        hints = branch_hints(pr)
    q_cmd = (np.array(q0, dtype=np.float64) if q0 is not None
             else straight_start(n, k0, config.module_length))
    if q_cmd.shape != (n, 3):
        raise ValueError(f"q0 must have shape ({n}, 3), got {q_cmd.shape}")
    q_act = q_cmd.copy()
    alpha = 1.0 - np.exp(-dt / lag_tau) if lag_tau > 0.0 else 1.0
    rng = np.random.default_rng(seed)
    steps = int(round(t_max / dt))
    p_rx = np.broadcast_to(position(q_act), (n, n, 3)).copy()
    t_hist = np.empty(steps + 1)
    e_hist = np.empty(steps + 1)
    q_hist = np.empty((steps + 1, n, 3)) if record_q else None
    q_plan = None  # the leader's phase-1 goal (see planned_leader_rate)
    if strategy == "formation" and config.law == "default":
        q_plan = formation_warm_start(pr)  # its own reference configuration
    elif plans(config, n):
        q_plan, _ = plan_leader(config, n, tgt, q_cmd[-1])
    near_steps = 0  # consecutive periods the leader has been near q_plan
    hold = int(round(1.0 / dt))
    last = steps
    for step in range(steps + 1):
        p_now, r_now, _ = kinematics(q_act)
        origins, rots = chain_frames(p_now, r_now)
        e_hist[step] = np.linalg.norm(origins[-1] - tgt)
        t_hist[step] = step * dt
        if q_hist is not None:
            q_hist[step] = q_act
        if stop_error > 0.0 and step >= hold and np.all(e_hist[step - hold:step + 1] < stop_error):
            last = step
            break
        if step == steps:
            break
        fresh = rng.random((n, n)) >= loss if loss > 0.0 else np.ones((n, n), dtype=bool)
        p_rx[fresh] = np.broadcast_to(p_now, (n, n, 3))[fresh]
        qdot = law_rates(config, q_act, p_rx, origins[-1], rots[-1], tgt, z, hints)
        if q_plan is not None:
            _, tip_model = family_model(config, q_act[-1], n, None if z is None else z[-1],
                                        hints[:-1])
            miss = float(np.linalg.norm(origins[-1] - tip_model))
            rate, near = planned_leader_rate(config, q_act[-1], q_plan, n, miss, near_steps, dt)
            near_steps = near_steps + 1 if near else 0
            if rate is None:
                q_plan = None
            else:
                qdot[-1] = saturate_rates(rate[None], config.rate_max)[0]
        q_cmd = clamp_configuration(config, q_cmd + dt * qdot)
        diff = q_cmd - q_act
        diff[:, 1] = wrap_angle(diff[:, 1])
        q_act = q_act + alpha * diff
        q_act[:, 1] = wrap_angle(q_act[:, 1])
    sl = slice(0, last + 1)
    return KinResult(t=t_hist[sl], err=e_hist[sl], q=q_act, tip=chain(q_act)[0][-1], cfg=config,
                     q_history=None if q_hist is None else q_hist[sl])
