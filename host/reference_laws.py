"""Float64 reference of the distributed kinematic laws: the paper's (4), (9), (10) and ours.

Both variants compute one Euler rate qdot_i [k: 1/(m s), phi: rad/s, s: m/s] per module from
that module's local data only: its own q_i, the (possibly stale) local tip positions p_j [m]
received from its graph neighbours, and, for the leader (module N, the last row), the world tip
position from the tracker and the target. The arrays are vectorised over modules for speed, but
row i uses only what module i knows. The exact step order of the default law is specified in
docs/control_laws.md; the firmware ports it line by line.

Strategies: "consensus" (4), "bipartite" (9) with w = [1, -1, 1], "formation" (10) with
z_ij = p_ref_i - p_ref_j. Graphs: "path" (the paper's N_i = {i-1, i+1}), "all" (every module
hears every tip frame, which a CAN bus delivers anyway), "star" (every follower hears the
leader; the leader hears nobody).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from host.reference import F64, dls_pinv, kinematics

STRATEGIES: tuple[str, ...] = ("consensus", "bipartite", "formation")
GRAPHS: tuple[str, ...] = ("path", "all", "star")
LAWS: tuple[str, ...] = ("default", "paper")
#: bipartite edge weight of DESIGN.md: (k, phi) -> (-k, -phi) maps p to W * p
BIPARTITE_W: F64 = np.array([1.0, -1.0, 1.0])


@dataclass(frozen=True)
class LawConfig:
    """Gains and limits of a kinematic law (units in brackets; see docs/control_laws.md).

    module_length: nominal module length L [m], used only to make the DLS dimensionless.
    coupling: consensus gain c [1/s] (the paper's is 1); leader_gain: K [1/s] (paper 0.20).
    damping: DLS lambda (dimensionless for "default", metric J_p for "paper": 1e-3).
    leader_damping: DLS lambda of the leader's family Jacobian (dimensionless).
    rate_max: |kdot| [1/(m s)], |phidot| [rad/s], |sdot| [m/s] limits; the whole qdot vector of
    a module is scaled down uniformly when one component exceeds its limit (0 disables).
    k_max [1/m], s_min, s_max [m]: configuration box the commanded q is clamped to.
    """

    law: str = "default"
    strategy: str = "consensus"
    graph: str = "star"
    module_length: float = 0.205
    coupling: float = 5.0
    leader_gain: float = 1.0
    damping: float = 0.05
    leader_damping: float = 0.05
    rate_max: tuple[float, float, float] = (10.0, 10.0, 0.2)
    k_max: float = 8.0
    s_min: float = 0.7 * 0.205
    s_max: float = 1.3 * 0.205

    def __post_init__(self) -> None:
        if self.law not in LAWS:
            raise ValueError(f"law must be one of {LAWS}, got {self.law!r}")
        if self.strategy not in STRATEGIES:
            raise ValueError(f"strategy must be one of {STRATEGIES}, got {self.strategy!r}")
        if self.graph not in GRAPHS:
            raise ValueError(f"graph must be one of {GRAPHS}, got {self.graph!r}")
        for name in ("module_length", "coupling", "leader_gain", "damping", "leader_damping",
                     "k_max", "s_min"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        if not self.s_max > self.s_min:
            raise ValueError(f"s_max must be > s_min, got {self.s_max} <= {self.s_min}")
        if len(self.rate_max) != 3 or any(not (np.isfinite(r) and r >= 0) for r in self.rate_max):
            raise ValueError(f"rate_max must be 3 finite values >= 0, got {self.rate_max}")


def paper_config(strategy: str = "consensus") -> LawConfig:
    """The laws exactly as printed: path graph, c = 1, K_p = 0.2, metric DLS lambda = 1e-3."""
    return LawConfig(law="paper", strategy=strategy, graph="path", coupling=1.0,
                     leader_gain=0.2, damping=1e-3, leader_damping=1e-3,
                     rate_max=(0.0, 0.0, 0.0), k_max=1e9, s_min=1e-6, s_max=1e9)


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
        raise ValueError(f"graph must be one of {GRAPHS}, got {graph!r}")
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


def family_jacobian(q_leader: NDArray[np.float64], n: int, strategy: str) -> F64:
    """World tip Jacobian d tip / d q (3, 3) of the N-module arm in the strategy's family.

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
    return d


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
              z: F64 | None = None) -> F64:
    """qdot (N, 3) of every module for one kinematic period.

    q (N, 3): each module's own measured configuration. p_rx (N, N, 3): p_rx[i, j] is the
    last local tip position of module j that module i received [m] (rows of non-neighbours
    are ignored). tip [m], rot_tip: the tracker's world tip pose (leader only). target [m]
    in {S_0}. z (N, N, 3): z_ij = p_ref_i - p_ref_j [m] for formation, else None.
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
    qdot = scaled_dls(j_own, v, cfg.module_length, cfg.module_length, cfg.damping)
    gain = 1.0 if cfg.graph == "star" else float(n)  # consensus averages the leader's input
    j_fam = family_jacobian(q[-1], n, cfg.strategy)
    qdot[-1] -= cfg.leader_gain * gain * scaled_dls(
        j_fam, err, n * cfg.module_length, cfg.module_length, cfg.leader_damping)
    return saturate_rates(qdot, cfg.rate_max)


def clamp_configuration(cfg: LawConfig, q: F64) -> F64:
    """Commanded q (N, 3) clamped to the box: |k| <= k_max, s in [s_min, s_max], phi wrapped."""
    out = np.array(q, dtype=np.float64)
    out[:, 0] = np.clip(out[:, 0], -cfg.k_max, cfg.k_max)
    out[:, 1] = (out[:, 1] + np.pi) % (2.0 * np.pi) - np.pi
    out[:, 2] = np.clip(out[:, 2], cfg.s_min, cfg.s_max)
    return out
