"""Kinematic-only closed loop of N FIRMWARE agents: ideal communication, no plant, no bus.

Every kinematic period each module's agent (firmware/agent.py, fixed point) gets its measured
q (= its last command, or a first-order lag of it), the current local tip positions of all
other modules (ideal communication: every tip frame arrives, fresh), and the leader gets the
world tip position of the arm (an ideal tracker: the constant-curvature chain of DESIGN.md,
evaluated in float64 by host/reference/kinematics.py) and the target. This is the
firmware-side twin of
hil_sim/reference_loop.py (the float64 reference loop) and the engine of ``softarm demo``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from firmware import agent as ag
from firmware import params
from firmware.commands import GRAPH_NAMES, STRATEGY_NAMES
from hil_sim.settling import settle_time
from host.reference import kinematics as ref

Q24 = float(1 << 24)


@dataclass
class KinematicRun:
    """Result: t [s], tip error norm [m] per period, final q (N, 3) [1/m, rad, m], tip [m]."""

    t: np.ndarray
    err: np.ndarray
    q: np.ndarray
    tip: np.ndarray
    q_history: np.ndarray

    @property
    def final_error(self) -> float:
        """Tip error [m] at the end."""
        return float(self.err[-1])

    def time_to(self, tol: float) -> float:
        """First time [s] after which the error stays below tol [m]; inf if never."""
        return settle_time(self.t, self.err, tol)


def to_q24(values: np.ndarray) -> list[int]:
    """Float array -> list of Q24 ints (configuration conversion, outside the firmware step)."""
    return [int(round(float(v) * Q24)) for v in np.ravel(values)]


def run_kinematic(
    n: int,
    strategy: str,
    target: np.ndarray,
    *,
    law: str = "default",
    graph: str | None = None,
    duration_s: float = 30.0,
    rate_hz: float = 100.0,
    p_ref: np.ndarray | None = None,
    q0: np.ndarray | None = None,
    k0: float = 1e-4,
    lag_tau_s: float = 0.0,
    agent_options: dict | None = None,
    stop_error_m: float = 0.0,
) -> KinematicRun:
    """Run N firmware agents to the target; see the module docstring.

    graph defaults to the law's ("star" for the default law, "path" for the paper's).
    p_ref (N, 3) [m]: formation reference local tips. q0 (N, 3): start (default straight with
    k = k0). lag_tau_s: first-order lag of the measured q behind the command (0: none).
    stop_error_m: stop once the error stayed below it for 1 s (0: run the whole duration).
    """
    if strategy not in STRATEGY_NAMES:
        raise ValueError(f"strategy: must be one of {STRATEGY_NAMES}, got {strategy!r}")
    graph = graph or ("path" if law == "paper" else "star")
    if graph not in GRAPH_NAMES:
        raise ValueError(f"graph: must be one of {GRAPH_NAMES}, got {graph!r}")
    if strategy == "formation" and p_ref is None:
        raise ValueError("p_ref: required for the formation strategy")
    options = dict(agent_options or {})
    cfgs = [ag.AgentConfig(modules=n, index=i + 1, law=law, rate_hz=rate_hz, **options)
            for i in range(n)]
    states = [ag.AgentState(n) for _ in range(n)]
    strategy_code = STRATEGY_NAMES.index(strategy)
    graph_code = GRAPH_NAMES.index(graph)
    start = (np.asarray(q0, dtype=float) if q0 is not None
             else np.tile([k0, 0.0, params.MODULE_LENGTH_M], (n, 1)))
    target_raw = to_q24(np.asarray(target, dtype=float))
    ref_raw = to_q24(p_ref) if p_ref is not None else [0] * (3 * n)
    for st in states:
        st.strategy = strategy_code
        st.graph = graph_code
        st.target[:] = target_raw
        st.target_fresh = 1
        st.p_ref[:] = ref_raw
        st.p_ref_fresh[:] = [1] * n
    for st, q in zip(states, start, strict=True):
        st.q_cmd[:] = to_q24(q)
        st.q_meas[:] = st.q_cmd
    alpha = 1.0 - math.exp(-1.0 / (rate_hz * lag_tau_s)) if lag_tau_s > 0.0 else 1.0
    q_act = start.copy()
    steps = int(round(duration_s * rate_hz))
    t_hist = np.empty(steps + 1)
    e_hist = np.empty(steps + 1)
    q_hist = np.empty((steps + 1, n, 3))
    hold = int(round(rate_hz))
    tgt = np.asarray(target, dtype=float)
    last = steps
    for step in range(steps + 1):
        tip = ref.tip_position(q_act)
        t_hist[step] = step / rate_hz
        e_hist[step] = float(np.linalg.norm(tip - tgt))
        q_hist[step] = q_act
        settled = step >= hold and np.all(e_hist[step - hold:step + 1] < stop_error_m)
        if stop_error_m > 0.0 and settled:
            last = step
            break
        if step == steps:
            break
        p_now = ref.position(q_act)
        p_raw = to_q24(p_now)
        tip_raw = to_q24(tip)
        for i, st in enumerate(states):
            st.q_meas[:] = to_q24(q_act[i])
            st.nbr_p[:] = p_raw
            st.nbr_fresh[:] = [1] * n
            st.tip[:] = tip_raw
            st.tip_fresh = 1
        rot_tip = ref.chain(q_act)[1][-1]
        states[-1].tip_rot[:] = [int(round(v * (1 << 30))) for v in rot_tip.ravel()]
        for cfg, st in zip(cfgs, states, strict=True):
            ag.agent_step(cfg, st)
        q_cmd = np.array([st.q_cmd for st in states], dtype=float) / Q24
        diff = q_cmd - q_act
        diff[:, 1] = ref.wrap_angle(diff[:, 1])
        q_act = q_act + alpha * diff
        q_act[:, 1] = ref.wrap_angle(q_act[:, 1])
    sl = slice(0, last + 1)
    return KinematicRun(t=t_hist[sl], err=e_hist[sl], q=q_act, tip=ref.tip_position(q_act),
                        q_history=q_hist[sl])
