"""Float64 reference of the distributed kinematic laws: the paper's (4), (9), (10) and ours.

Both variants compute one Euler rate qdot_i [k: 1/(m s), phi: rad/s, s: m/s] per module from
that module's local data only: its own q_i, the (possibly stale) local tip positions p_j [m]
received from its graph neighbours, and, for the leader (module N, the last row), the world tip
position from the tracker and the target. The arrays are vectorised over modules for speed, but
row i uses only what module i knows. The exact step order of the default law is specified in
docs/control_laws.md; the firmware ports it line by line.

Strategies: "consensus" (4), "bipartite" (9) with w = [1, -1, 1], "formation" (10) with
z_ij = p_ref_i - p_ref_j. Default-law Formation: every follower drives its q towards the
position IK of the tip its neighbours imply, on the branch of its own reference shape, and the
leader first heads for its own reference configuration (warm start), then feeds back E through
the formation family's Jacobian built with the same branches (docs/control_laws.md).
Graphs: "path" (the paper's N_i = {i-1, i+1}), "all" (every module
hears every tip frame, which a CAN bus delivers anyway), "star" (every follower hears the
leader; the leader hears nobody).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from firmware.commands import GRAPH_NAMES, LAW_NAMES, STRATEGY_NAMES
from firmware.params import K_MAX_PER_M, MODULE_LENGTH_M, S_MAX_FACTOR, S_MIN_FACTOR
from host.reference.kinematics import (
    F64,
    chain_frames,
    dls_pinv,
    inverse_kinematics_position,
    kinematics,
    position,
    rot_z,
    wrap_angle,
)

#: bipartite edge weight of DESIGN.md: (k, phi) -> (-k, -phi) maps p to W * p
BIPARTITE_W: F64 = np.array([1.0, -1.0, 1.0])
#: plan=None (auto) plans for arms of at least this many modules (firmware: agent.PLAN_AUTO_N)
PLAN_AUTO_N: int = 10
#: phase 1 of the planned leader ends within this normalised distance of q*
PLAN_DONE: float = 0.05
#: ... and the tracker tip within this of the model's tip [m] (followers settled) ...
PLAN_SETTLE: float = 2e-3
#: ... or q_N has stayed within PLAN_DONE this long [s] (the arm differs from the model,
#: e.g. a real plant: the followers have settled long before)
PLAN_DWELL: float = 1.0
#: a coordinate this close to its bound counts as on it (active-set rule)
BOUND_TOL: float = 1e-9
#: how the leader's family model chains the modules: DESIGN.md's convention frames (the
#: paper's, exact in the kinematic-only runs) or the physical flange frames (the plant's)
FAMILY_FRAMES: tuple[str, ...] = ("convention", "flange")


@dataclass(frozen=True)
class LawConfig:
    """Gains and limits of a kinematic law (units in brackets; see docs/control_laws.md).

    module_length: nominal module length L [m], used only to make the DLS dimensionless.
    coupling: consensus gain c [1/s] (the paper's is 1); leader_gain: K [1/s] (paper 0.20).
    damping: DLS lambda (dimensionless for "default", metric J_p for "paper": 1e-3).
    leader_damping: DLS lambda of the leader's family Jacobian (dimensionless).
    rate_max: |kdot| [1/(m s)], |phidot| [rad/s], |sdot| [m/s] limits; the whole qdot vector of
    a module is scaled down uniformly when one component exceeds its limit (0 disables).
    k_max [1/m], phi_max [rad], s_min, s_max [m]: the box the commanded q is clamped to
    (phi_max >= pi: phi is wrapped to [-pi, pi) instead of clipped).
    family_frames: "convention" (default) or "flange": the leader's family model chains the
    modules in DESIGN.md's frames or at their flanges (``family_jacobian_flange``; the
    physical arm, where the plant's sensors report flange frames).
    plan: the leader first solves its family model for q* (``plan_leader``) and drives
    q_N -> q* (``planned_leader_rate``) before switching to the E-feedback term; it picks the
    right basin for long arms (N >= 10). None (default): on for N >= PLAN_AUTO_N
    (``plans``); Consensus and Bipartite only (Formation has its own warm start).
    Long-arm options (the firmware's AgentConfig; docs/dynamic_control.md, "The kinematic
    layer on 12 and 16 modules"): plan_s_per_module [s] > 0, the planned leader's phase 1
    along the minimum-jerk path of T = plan_s_per_module N (``min_jerk_leader_rate``);
    tip_bias_tau_s [s] > 0, the leader's loop on its model plus the low-passed miss of the
    tracker against the chain of the plans (the caller's ``TipBias``: law_rates takes the tip
    it gives); follower_ik, Consensus / Bipartite followers in configuration space
    (``ik_follower_rates``).
    """

    law: str = "default"
    strategy: str = "consensus"
    graph: str = "star"
    module_length: float = MODULE_LENGTH_M
    coupling: float = 5.0
    leader_gain: float = 1.0
    damping: float = 0.05
    leader_damping: float = 0.05
    rate_max: tuple[float, float, float] = (10.0, 10.0, 0.2)
    k_max: float = K_MAX_PER_M
    s_min: float = S_MIN_FACTOR * MODULE_LENGTH_M
    s_max: float = S_MAX_FACTOR * MODULE_LENGTH_M
    phi_max: float = np.pi
    plan: bool | None = None
    family_frames: str = "convention"
    plan_s_per_module: float = 0.0
    tip_bias_tau_s: float = 0.0
    follower_ik: bool = False

    def __post_init__(self) -> None:
        if self.law not in LAW_NAMES:
            raise ValueError(f"law must be one of {LAW_NAMES}, got {self.law!r}")
        if self.strategy not in STRATEGY_NAMES:
            raise ValueError(f"strategy must be one of {STRATEGY_NAMES}, got {self.strategy!r}")
        if self.graph not in GRAPH_NAMES:
            raise ValueError(f"graph must be one of {GRAPH_NAMES}, got {self.graph!r}")
        for name in ("module_length", "coupling", "leader_gain", "damping", "leader_damping",
                     "k_max", "phi_max", "s_min"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        if not self.s_max > self.s_min:
            raise ValueError(f"s_max must be > s_min, got {self.s_max} <= {self.s_min}")
        if self.family_frames not in FAMILY_FRAMES:
            raise ValueError(f"family_frames must be one of {FAMILY_FRAMES}, "
                             f"got {self.family_frames!r}")
        if not (np.isfinite(self.plan_s_per_module) and self.plan_s_per_module >= 0.0):
            raise ValueError(f"plan_s_per_module must be finite and >= 0, "
                             f"got {self.plan_s_per_module}")
        if not (np.isfinite(self.tip_bias_tau_s) and self.tip_bias_tau_s >= 0.0):
            raise ValueError(f"tip_bias_tau_s must be finite and >= 0, got {self.tip_bias_tau_s}")
        if self.plan is not None and not isinstance(self.plan, bool):
            raise ValueError(f"plan must be True, False or None, got {self.plan!r}")
        if len(self.rate_max) != 3 or any(not (np.isfinite(r) and r >= 0) for r in self.rate_max):
            raise ValueError(f"rate_max must be 3 finite values >= 0, got {self.rate_max}")


def plans(cfg: LawConfig, n: int) -> bool:
    """Whether the leader of an N-module arm plans (cfg.plan, or N >= PLAN_AUTO_N if None)."""
    if cfg.law != "default" or cfg.strategy == "formation":
        return False
    return cfg.plan if cfg.plan is not None else n >= PLAN_AUTO_N


def default_config(strategy: str = "consensus") -> LawConfig:
    """The default law for a strategy (star graph, gains of LawConfig's defaults)."""
    return LawConfig(strategy=strategy)


def paper_config(strategy: str = "consensus") -> LawConfig:
    """The laws exactly as printed: path graph, c = 1, K_p = 0.2, metric DLS lambda = 1e-3."""
    return LawConfig(law="paper", strategy=strategy, graph="path", coupling=1.0,
                     leader_gain=0.2, damping=1e-3, leader_damping=1e-3,
                     rate_max=(0.0, 0.0, 0.0), k_max=1e9, phi_max=1e9, s_min=1e-6,
                     s_max=1e9)


def adjacency(n: int, graph: str) -> F64:
    """Edge weights a_ij (N, N) of the communication graph (row i: what module i hears).

    "path": 1 for |i - j| = 1 (paper). "all": 1/(N-1) for every j != i (the mean, so the
    coupling rate is independent of N). "star": follower i hears the leader with weight 1.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    a = np.zeros((n, n))
    if n == 1:
        return a
    if graph == "path":
        idx = np.arange(n - 1)
        a[idx, idx + 1] = 1.0
        a[idx + 1, idx] = 1.0
    elif graph == "all":
        a[:] = 1.0 / (n - 1)
        np.fill_diagonal(a, 0.0)
    elif graph == "star":
        a[: n - 1, n - 1] = 1.0
    else:
        raise ValueError(f"graph must be one of {GRAPH_NAMES}, got {graph!r}")
    return a


def edge_signs(n: int, strategy: str) -> F64:
    """Per-edge weight vectors w_ij (N, N, 3): [1,1,1], or W^|i-j| for bipartite."""
    w = np.ones((n, n, 3))
    if strategy == "bipartite":
        odd = (np.abs(np.subtract.outer(np.arange(n), np.arange(n))) % 2) == 1
        w[odd] = BIPARTITE_W
    return w


def family_signs(n: int, strategy: str) -> F64:
    """sigma_i (N,): module i of the shape family has (k, phi) = sigma_i (k_N, phi_N)."""
    if strategy == "bipartite":
        return np.where((n - 1 - np.arange(n)) % 2 == 0, 1.0, -1.0)
    return np.ones(n)


def family_jacobian(q_leader: NDArray[np.float64], n: int, strategy: str) -> tuple[F64, F64]:
    """World tip Jacobian d tip / d q (3, 3) and tip [m] of the N-module arm in the family.

    The family has module i = [sigma_i k, sigma_i phi, s] for the leader's q = [k, phi, s]
    (sigma = 1 for consensus and formation, alternating for bipartite), base at the world
    origin. Backward recursion over modules i = N..1 (t: tip in frame {S_i}, D: its Jacobian):
    D <- (J_p,i + [s R (x cross t), z cross (R t), k_i R (x cross t)]) S_i + R_i D,
    t <- p_i + R_i t, starting from t = 0, D = 0. Cost: O(N) 3x3 products.
    """
    k, phi, s = (float(v) for v in q_leader)
    # the two members of the family: sigma = +1 (even distance from the leader), -1 (odd)
    p2, r2, j2 = kinematics(np.array([[k, phi, s], [-k, -phi, s]]))
    flip = strategy == "bipartite"
    sign_cols = (np.ones(3), np.array([-1.0, -1.0, 1.0]))
    t = np.zeros(3)
    d = np.zeros((3, 3))
    for dist in range(n):
        m_idx = 1 if (flip and dist % 2 == 1) else 0
        r, ki = r2[m_idx], (-k if m_idx else k)
        rt = r @ t
        rxt = r @ np.array([0.0, -t[2], t[1]])  # R (x cross t)
        m = np.empty((3, 3))
        m[:, 0] = s * rxt
        m[:, 1] = (-rt[1], rt[0], 0.0)  # z cross (R t)
        m[:, 2] = ki * rxt
        d = (j2[m_idx] + m) * sign_cols[m_idx] + r @ d
        t = p2[m_idx] + rt
    return d, t


def _central_jacobian(tip: Callable[[F64], F64], q_leader: ArrayLike, step: float
                      ) -> tuple[F64, F64]:
    """(d tip / d q by central differences of ``step`` per coordinate (s relative: times s),
    tip(q)) at the leader's q."""
    q0 = np.asarray(q_leader, dtype=np.float64)
    jac = np.empty((3, 3))
    for col in range(3):
        dq = np.zeros(3)
        dq[col] = step * (q0[2] if col == 2 else 1.0)
        jac[:, col] = (tip(q0 + dq) - tip(q0 - dq)) / (2.0 * dq[col])
    return jac, tip(q0)


def family_jacobian_flange(q_leader: NDArray[np.float64], n: int, strategy: str,
                           step: float = 1e-7) -> tuple[F64, F64]:
    """``family_jacobian`` for a physical arm whose modules are chained at their flanges
    (each module's tip frame is R(q) Rz(-phi), untwisted: docs/closed_loop.md, "Frames"):
    the same family (module i = [sigma_i k, sigma_i phi, s]) and base, the tip by the chain
    of flange frames, its Jacobian by central differences (``step`` per coordinate, in
    units of k, phi, s). Consensus in these frames is a planar arc of N equal modules."""
    def tip(q: F64) -> F64:
        k, phi, s = q
        flip = strategy == "bipartite"
        sig = np.where(flip & ((n - 1 - np.arange(n)) % 2 == 1), -1.0, 1.0)
        qs = np.stack([sig * k, sig * phi, np.full(n, s)], axis=-1)
        p, r, _ = kinematics(qs)
        r = r @ rot_z(-qs[:, 1])
        return chain_frames(p, r)[0][-1]

    return _central_jacobian(tip, q_leader, step)


def formation_family_jacobian_flange(q_leader: F64, z_leader: F64, step: float = 1e-7
                                     ) -> tuple[F64, F64]:
    """(J, tip) of the Formation family chained at the modules' flanges: module j's local tip
    is the leader's p(q_N) - z_Nj (z_leader (N, 3), z_Nj = p_ref_N - p_ref_j, the followers'
    fixed point), the tip their flange chain (``plan_chain_tip``, every module's flange frame
    from its local tip alone, so no branch hint enters), J by central differences."""
    z = np.asarray(z_leader, dtype=np.float64)

    def tip(q: F64) -> F64:
        local = position(q[None])[0] - z
        return plan_chain_tip(inverse_kinematics_position(local, np.zeros(len(z))))

    return _central_jacobian(tip, q_leader, step)


def branch_hints(p_ref: F64) -> F64:
    """Branch hint phi_h,i [rad] (N,) of each module's formation reference p_ref (N, 3) [m].

    The position IK of p_ref_i on the branch nearest phi = 0 (|phi_h| <= pi/2). A module's
    formation configuration is always taken on the branch nearest its hint, by the module
    itself (``law_rates``) and by the leader's family model alike, so both always describe
    the same frames (the branch twins (k, phi) and (-k, phi + pi) have equal tips but frames
    rotated by pi about the tip axis).
    """
    pr = np.asarray(p_ref, dtype=np.float64)
    return inverse_kinematics_position(pr, np.zeros(pr.shape[:-1]))[..., 1]


def formation_warm_start(p_ref: F64) -> F64:
    """The leader's own reference configuration q_ref,N = IK(p_ref_N) on its hint's branch."""
    pr = np.asarray(p_ref, dtype=np.float64)
    return inverse_kinematics_position(pr[-1], 0.0)


def formation_family_jacobian(q_leader: F64, z_leader: F64, module_length: float,
                              damping: float, phi_hint: F64 | None = None
                              ) -> tuple[F64, F64]:
    """World tip Jacobian d tip / d q_N (3, 3) and tip [m] of the formation family.

    Built from the leader's data only.
    The family is the set of shapes with p_j = p_N - z_Nj for every module j (all gamma_j equal),
    z_leader[j] = z_Nj = p_ref_N - p_ref_j [m] (the leader's own references, z_NN = 0). The
    leader rebuilds each module j < N by position IK and runs the
    backward recursion in the common offset c = p_N: D <- I, then for j = N-1..1
    D <- I + M_j J_p,j^+ + R_j D, t <- p_j + R_j t (M_j as in ``family_jacobian``,
    J_p,j^+ the scaled DLS inverse, bounded at straight modules); finally J = D J_p,N.
    phi_hint (N-1,) [rad]: each rebuilt module's branch hint (``branch_hints`` of the
    references; None: nearest 0); the IK takes the branch nearest it, as the module does.
    """
    n = z_leader.shape[0]
    p_n, _, j_n = kinematics(q_leader)
    p_f = p_n - z_leader[: n - 1]
    q_f = inverse_kinematics_position(p_f, np.zeros(n - 1) if phi_hint is None else phi_hint)
    p_f, r_f, j_f = kinematics(q_f)
    scale = np.array([1.0 / module_length, 1.0, module_length])
    jinv = scale[:, None] * dls_pinv(j_f * scale / module_length, damping) / module_length
    t = p_n.copy()
    d = np.eye(3)
    for j in range(n - 2, -1, -1):
        r = r_f[j]
        rt = r @ t
        rxt = r @ np.array([0.0, -t[2], t[1]])
        m = np.empty((3, 3))
        m[:, 0] = q_f[j, 2] * rxt
        m[:, 1] = (-rt[1], rt[0], 0.0)
        m[:, 2] = q_f[j, 0] * rxt
        d = np.eye(3) + m @ jinv[j] + r @ d
        t = p_f[j] + rt
    return d @ j_n, t


def scaled_dls(jac: F64, vel: F64, length: float, module_length: float, damping: float) -> F64:
    """qdot = D Jn^+ (vel / length) with Jn = J D / length and D = diag(1/length, 1, L).

    The column scaling makes the DLS dimensionless: for an arm of total length ``length``
    (N L for the family Jacobian, L for one module) every column of Jn is O(1) (the k column
    ~ 1/2, the s column ~ 1, the phi column ~ bending angle / 2). ``jac`` (..., 3, 3),
    ``vel`` (..., 3) [m/s]; returns (..., 3).
    """
    scale = np.array([1.0 / length, 1.0, module_length])
    jn = jac * scale / length
    return scale * np.einsum("...ij,...j->...i", dls_pinv(jn, damping), vel / length)


def consensus_velocity(p_own: F64, p_rx: F64, a: F64, w: F64, z: F64 | None) -> F64:
    """Collaborative term -sum_j a_ij e_ij [m/s per unit gain], shape (N, 3).

    e_ij = p_i - w_ij * p_j - z_ij with p_rx[i, j] the last p_j module i received and
    z[i, j] = p_ref_i - p_ref_j (formation) or None.
    """
    e = p_own[:, None, :] - w * p_rx
    if z is not None:
        e = e - z
    return -np.einsum("ij,ijk->ik", a, e)


def saturate_rates(qdot: F64, rate_max: tuple[float, float, float]) -> F64:
    """Scale each module's qdot (N, 3) uniformly so no component exceeds rate_max (0: off)."""
    lim = np.asarray(rate_max, dtype=np.float64)
    if not np.any(lim > 0.0):
        return qdot
    ratio = np.where(lim > 0.0, np.abs(qdot) / np.where(lim > 0.0, lim, 1.0), 0.0)
    worst = np.max(ratio, axis=-1, keepdims=True)
    return qdot / np.maximum(worst, 1.0)


def law_rates(cfg: LawConfig, q: F64, p_rx: F64, tip: F64, rot_tip: F64, target: F64,
              z: F64 | None = None, hints: F64 | None = None) -> F64:
    """qdot (N, 3) of every module for one kinematic period.

    q (N, 3): each module's own measured configuration. p_rx (N, N, 3): p_rx[i, j] is the
    last local tip position of module j that module i received [m] (rows of non-neighbours
    are ignored). tip [m], rot_tip: the tracker's world tip pose (leader only). target [m]
    in {S_0}. z (N, N, 3): z_ij = p_ref_i - p_ref_j [m] for formation, else None.
    hints (N,) [rad]: formation branch hints (``branch_hints`` of p_ref; None: all 0).
    """
    n = q.shape[0]
    if cfg.strategy == "formation" and z is None:
        raise ValueError("z must be given for strategy 'formation'")
    zz = z if cfg.strategy == "formation" else None
    p_own, r_own, j_own = kinematics(q)
    v = cfg.coupling * consensus_velocity(p_own, p_rx, adjacency(n, cfg.graph),
                                          edge_signs(n, cfg.strategy), zz)
    err = tip - target
    if cfg.law == "paper":
        r_base = rot_tip @ r_own[-1].T  # orientation of {S_N-1} in {S_0}
        v[-1] -= cfg.leader_gain * (r_base.T @ err)
        return np.einsum("nij,nj->ni", dls_pinv(j_own, cfg.damping), v)
    gain = 1.0 if cfg.graph == "star" else float(n)  # consensus averages the leader's input
    hint = np.zeros(n) if hints is None else np.asarray(hints, dtype=np.float64)
    j_fam, _ = family_model(cfg, q[-1], n, None if z is None else z[-1], hint[:-1])
    free = np.ones((n, 3))
    qdot = _masked_rates(cfg, j_own, v, j_fam, err, gain, free)
    # active set: a coordinate at its bound that would be pushed further out is frozen and
    # the DLS is solved again without it, so the other two take over (no stall at a limit)
    lo, hi = bounds(cfg)
    pushed = ((q >= hi - BOUND_TOL) & (qdot > 0.0)) | ((q <= lo + BOUND_TOL) & (qdot < 0.0))
    if cfg.phi_max >= np.pi:
        pushed[:, 1] = False  # a wrapped phi has no bound
    if np.any(pushed):
        free = np.where(pushed, 0.0, 1.0)
        qdot = _masked_rates(cfg, j_own, v, j_fam, err, gain, free)
    if zz is not None:
        qdot[:-1] = formation_follower_rates(cfg, q, p_rx, zz, hint)
    elif cfg.follower_ik:
        qdot[:-1] = ik_follower_rates(cfg, q, p_rx)
    return saturate_rates(qdot, cfg.rate_max)


def formation_follower_rates(cfg: LawConfig, q: F64, p_rx: F64, z: F64, hints: F64) -> F64:
    """Default-law Formation rates (N-1, 3) of the followers i < N, in configuration space.

    Follower i aims at the tip its neighbours imply, p*_i = sum_j a_ij (p_j + z_ij) / sum_j
    a_ij [m], takes q*_i = IK_pos(p*_i) on the branch nearest its hint (``branch_hints``) and
    moves q_i -> q*_i at rate c: qdot_i = c (q*_i - q_i) (phi difference wrapped). Same fixed
    point as the DLS of (10), but the branch is a function of p*_i alone, never of the path,
    so the leader's family model (built with the same hints) has the arm's real frames.
    """
    n = q.shape[0]
    a = adjacency(n, cfg.graph)[:-1]
    deg = a.sum(axis=1)
    p_star = np.einsum("ij,ijk->ik", a, p_rx[:-1] + z[:-1])
    heard = deg > 0.0
    p_star[heard] /= deg[heard, None]
    q_star = inverse_kinematics_position(p_star, hints[:-1])
    dq = q_star - q[:-1]
    dq[:, 1] = wrap_angle(dq[:, 1])
    return np.where(heard[:, None], cfg.coupling * dq, 0.0)


def _masked_rates(cfg: LawConfig, j_own: F64, v: F64, j_fam: F64, err: F64, gain: float,
                  free: F64) -> F64:
    """Default-law qdot (N, 3) with the Jacobian columns of frozen coordinates zeroed."""
    n = j_own.shape[0]
    qdot = scaled_dls(j_own * free[:, None, :], v, cfg.module_length, cfg.module_length,
                      cfg.damping)
    qdot[-1] -= cfg.leader_gain * gain * scaled_dls(
        j_fam * free[-1], err, n * cfg.module_length, cfg.module_length, cfg.leader_damping)
    return qdot * free


def bounds(cfg: LawConfig) -> tuple[F64, F64]:
    """Lower and upper corners of the configuration box [k 1/m, phi rad, s m]."""
    return (np.array([-cfg.k_max, -cfg.phi_max, cfg.s_min]),
            np.array([cfg.k_max, cfg.phi_max, cfg.s_max]))


def clamp_configuration(cfg: LawConfig, q: F64) -> F64:
    """Commanded q (N, 3) clamped to the box (phi wrapped to [-pi, pi) if phi_max >= pi)."""
    lo, hi = bounds(cfg)
    out = np.clip(np.asarray(q, dtype=np.float64), lo, hi)
    if cfg.phi_max >= np.pi:
        out[:, 1] = (out[:, 1] + np.pi) % (2.0 * np.pi) - np.pi
    return out


def family_model(cfg: LawConfig, q_leader: F64, n: int, z_leader: F64 | None,
                 phi_hint: F64 | None) -> tuple[F64, F64]:
    """(J, tip) of the leader's model of its strategy's family at q_leader.

    Consensus/bipartite: ``family_jacobian``; formation: ``formation_family_jacobian`` with
    the leader's z_Nj (z_leader) and the followers' branch hints phi_hint (N-1,).
    """
    if cfg.strategy == "formation" and cfg.family_frames == "flange":
        return formation_family_jacobian_flange(q_leader, z_leader)
    if cfg.strategy == "formation":
        return formation_family_jacobian(q_leader, z_leader, cfg.module_length, cfg.damping,
                                         phi_hint)
    if cfg.family_frames == "flange":
        return family_jacobian_flange(q_leader, n, cfg.strategy)
    return family_jacobian(q_leader, n, cfg.strategy)


def plan_leader(cfg: LawConfig, n: int, target: F64, q_start: F64, z_leader: F64 | None = None,
                phi_hint: F64 | None = None, starts: int = 8, iters: int = 60,
                good_enough: float = 0.0) -> tuple[F64, float]:
    """Leader's model-only solve of tip_family(q) = target: (q*, model residual [m]).

    Multi-start damped Gauss-Newton in the leader's own family model (no motion): from q_start
    and from ``starts`` bends k = 1/(N L) at phi = 2 pi m / starts, each iterated
    q <- clamp(q - Jn^+ (tip - target)) (scaled DLS, step <= 0.2 normalised). A start whose
    residual is at most ``good_enough`` [m] ends the search (0: try every start). A Bipartite
    plan chained at the flanges takes the branch nearest q_start's phi (``nearest_branch``).
    """
    lo, hi = bounds(cfg)
    seeds = [np.array(q_start, dtype=np.float64)]
    for m in range(starts):
        seeds.append(np.array([1.0 / (n * cfg.module_length), 2 * np.pi * m / starts - np.pi,
                               cfg.module_length]))
    best_q, best_r = seeds[0], np.inf
    for q in seeds:
        for _ in range(iters):
            jac, tip = family_model(cfg, q, n, z_leader, phi_hint)
            step = scaled_dls(jac, tip - target, n * cfg.module_length, cfg.module_length,
                              cfg.leader_damping)
            norm = np.linalg.norm(step * [n * cfg.module_length, 1.0, 1.0 / cfg.module_length])
            q = np.clip(q - step * min(1.0, 0.2 / max(norm, 1e-300)), lo, hi)
        _, tip = family_model(cfg, q, n, z_leader, phi_hint)
        res = float(np.linalg.norm(tip - target))
        if res < best_r:
            best_q, best_r = q, res
        if best_r <= good_enough:
            break
    if cfg.family_frames == "flange" and cfg.strategy == "bipartite":
        best_q = nearest_branch(best_q, float(np.asarray(q_start)[1]))
    return best_q, best_r


def nearest_branch(q_plan: F64, phi_start: float) -> F64:
    """A Bipartite plan [k 1/m, phi rad, s m] chained at the flanges on the branch nearest
    ``phi_start`` [rad] (the firmware's agent._nearest_branch): (k, phi) and (-k, phi + pi)
    are one module shape in the flange frames and the family maps onto itself, but phase 1
    sweeps phi from the start, and at phi = +-pi/2 the family is a planar arc (its bends add
    up at the base), at 0 and pi an S; so q* flips when |wrap(phi* - phi_start)| > pi/2."""
    q = np.array(q_plan, dtype=np.float64)
    if 2.0 * abs(wrap_angle(q[1] - phi_start)) > np.pi:
        q[0] = -q[0]
        q[1] = wrap_angle(q[1] + np.pi)
    return q


def ik_follower_rates(cfg: LawConfig, q: F64, p_rx: F64) -> F64:
    """Consensus / Bipartite follower rates (N-1, 3) with cfg.follower_ik: qdot_i = c (q*_i -
    q_i), q*_i = IK_pos(p*_i) on the branch nearest phi_i, p*_i = sum_j a_ij w_ij p_j / sum_j
    a_ij (w_ij mirrors y at odd graph distance for Bipartite); 0 without a neighbour."""
    n = q.shape[0]
    a = adjacency(n, cfg.graph)[:-1]
    w = edge_signs(n, cfg.strategy)[:-1]
    deg = a.sum(axis=1)
    p_star = np.einsum("ij,ijk->ik", a, w * p_rx[:-1])
    heard = deg > 0.0
    p_star[heard] /= deg[heard, None]
    dq = inverse_kinematics_position(p_star, q[:-1, 1]) - q[:-1]
    dq[:, 1] = wrap_angle(dq[:, 1])
    return np.where(heard[:, None], cfg.coupling * dq, 0.0)


def min_jerk_leader_rate(cfg: LawConfig, q_leader: F64, q_start: F64, q_plan: F64, n: int,
                         t: float) -> F64 | None:
    """The planned leader's phase-1 rate [per s] t [s] after arming with plan_s_per_module:
    the min-jerk path q_ref = q_0 + (q* - q_0) s(u), u = t / T, T = plan_s_per_module N, its
    rate plus K (q_ref - q_N) (phi differences wrapped); None once u >= 1 (then
    ``planned_leader_rate``)."""
    period = cfg.plan_s_per_module * n
    u = t / period
    if u >= 1.0:
        return None
    dq = np.asarray(q_plan, dtype=np.float64) - q_start
    dq[1] = wrap_angle(dq[1])
    ref = q_start + dq * (10 * u**3 - 15 * u**4 + 6 * u**5)
    off = ref - q_leader
    off[1] = wrap_angle(off[1])
    return dq * 30 * u**2 * (1 - u) ** 2 / period + cfg.leader_gain * off


def formation_ramp_fraction(cfg: LawConfig, n: int, t: float) -> float:
    """s(u) = 10 u^3 - 15 u^4 + 6 u^5, u = t / T, T = plan_s_per_module n [s], by which the
    Formation followers scale their offsets z_ij t [s] after the leader's min-jerk path was
    armed (the firmware's agent._formation_ramp from the straight arm's d_0 = 0); 1 once the
    path is done or without one (plan_s_per_module = 0)."""
    period = cfg.plan_s_per_module * n
    if period <= 0.0 or t >= period:
        return 1.0
    u = max(t, 0.0) / period
    return 10 * u**3 - 15 * u**4 + 6 * u**5


def plan_chain_tip(q: F64) -> F64:
    """The world tip [m] of modules q (N, 3) chained at their flanges (each tip frame
    R(q) Rz(-phi)): the arm the plans describe (the firmware's gravity_load.plan_chain_tip
    of the broadcast tips)."""
    p, r, _ = kinematics(q)
    return chain_frames(p, r @ rot_z(-q[:, 1]))[0][-1]


class TipBias:
    """The leader's tip bias b: a critically damped second-order low pass (time constant tau
    [s]) of tip_tracker - tip_plans, stepped every kinematic period dt [s] (the firmware's
    agent.update_tip_bias); ``tip(model)`` = model + b, the tip law_rates then takes."""

    def __init__(self, tau: float, dt: float) -> None:
        self.w = 1.0 / tau
        self.dt = dt
        self.b = np.zeros(3)
        self.rate = np.zeros(3)

    def update(self, tip_tracker: F64, tip_plans: F64) -> None:
        acc = self.w**2 * (tip_tracker - tip_plans - self.b) - 2.0 * self.w * self.rate
        self.rate = self.rate + self.dt * acc
        self.b = self.b + self.dt * self.rate

    def tip(self, tip_model: F64) -> F64:
        return tip_model + self.b


def planned_leader_rate(cfg: LawConfig, q_leader: F64, q_plan: F64, n: int, miss: float,
                        near_steps: int, dt: float) -> tuple[F64 | None, bool]:
    """(phase-1 leader rate K (q* - q_N) [per s] or None when phase 2 starts, near).

    near: q_N is within PLAN_DONE of q* (normalised units k N L, phi, s / L, phi difference
    wrapped). Planned leader: phase 2 starts when near and the arm has settled into the
    family: miss = |tip_tracker - tip_model(q_N)| <= PLAN_SETTLE [m], or near_steps
    (consecutive near periods of dt [s] before this one, kept by the caller) reach PLAN_DWELL.
    The formation warm start moves at the followers' rate c instead of K (their branches do
    not depend on the path, so the leader may move as fast as they follow).
    """
    dq = np.asarray(q_plan, dtype=np.float64) - q_leader
    dq[1] = (dq[1] + np.pi) % (2.0 * np.pi) - np.pi
    scale = np.array([n * cfg.module_length, 1.0, 1.0 / cfg.module_length])
    near = bool(np.linalg.norm(dq * scale) <= PLAN_DONE)
    settled = miss <= PLAN_SETTLE or near_steps >= int(round(PLAN_DWELL / dt))
    if near and settled:
        return None, near
    gain = cfg.coupling if cfg.strategy == "formation" else cfg.leader_gain
    return gain * dq, near
