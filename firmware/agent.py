"""The kinematic agent A_i of one module: the distributed laws (4), (9), (10) in fixed point.

One call of ``agent_step`` per kinematic period (100 Hz default) turns what module i knows —
its own measured q_i, the last local tip positions p_j received from its graph neighbours, and
for the leader (i = N) the tracker's world tip position and the target — into a new commanded
configuration q_cmd. The same code runs for any N and any index; strategy and graph change at
run time. The exact law, step by step, is in docs/control_laws.md; the float64 reference is
host/reference/laws.py.

Default law (``LAW_DEFAULT``):
  1. p_i = p(q_i); collaborative velocity v_i = -c sum_j a_ij (p_i - w_ij * p_j - z_ij) over the
     neighbours whose data is fresh (w_ij = [1, -1, 1] at odd graph distance for Bipartite,
     z_ij = p_ref_i - p_ref_j for Formation, else w = 1, z = 0).
  2. q_dot = scaled DLS of J_p(q_i) applied to v_i (column scaling D = diag(1/L, 1, L) / L,
     damping lambda: the diagonal damping lambda^2 diag(L^4, L^2, 1)).
  3. Leader only: q_dot -= K g J_fam^+ E with E = tip - target in {S_0}, J_fam the world tip
     Jacobian of the whole arm in the strategy's family at the leader's own q
     (firmware/family_jacobian.py: all modules equal to the leader, or alternating with its
     mirror for Bipartite; for Formation the shape that holds the references p_ref, rebuilt
     by the leader from its own tip; FlangeAgentConfig chains Consensus and Bipartite at the
     modules' flanges instead, firmware/flange_family.py), scaled DLS with length N L, and
     g = N on a graph where the leader takes part in the consensus (the group moves at 1/N
     of its input), 1 on the leader-star graph.
  4. Active set: a coordinate at its box limit that q_dot pushes further out is frozen and
     steps 2-3 are solved again without it, so the other coordinates take over (no stall).
  5. Rate limit: q_dot scaled down uniformly until every |component| <= rate_max.
  6. q_cmd <- clamp(q_cmd + dt q_dot) to |k| <= k_max, |phi| wrapped to (-pi, pi], s in
     [s_min, s_max]; the rounding remainder of dt q_dot is carried to the next period.
Default-law Formation (the branch twins (k, phi), (-k, phi + pi) have equal tips but frames
rotated by pi about the tip axis, so a tip target alone does not fix the arm's shape):
  * a follower does not run steps 1-4: it aims at the tip its neighbours imply,
    p* = sum_j a_ij (p_j + z_ij) / sum_j a_ij, takes q* = IK_pos(p*) on the branch nearest its
    hint (the phi of IK_pos(p_ref_i) nearest 0) and moves q_dot = c (q* - q_i), phi wrapped;
  * the leader's family model takes every module on the branch of the same hint, and the
    leader first heads for its own reference configuration q* = IK_pos(p_ref_N) (warm start,
    q_dot = c (q* - q_N)) until it is within 0.05 of it (normalised k N L, phi, s / L) and
    the tracker agrees with the model's tip within 2 mm (or it has stayed that near for 1 s);
    then steps 1-6. A new target, reference or strategy re-arms the warm start.
Long-arm options (AgentConfig plan_s_per_module, tip_bias_tau_s, follower_ik; 0 = off,
NodeConfig's gravity law turns them on: docs/dynamic_control.md, "Long arms"):
  * a Consensus / Bipartite follower tracks in configuration space (consensus_ik_rates):
    q_dot = c (IK_pos(p*) - q_i), p* the neighbours' (mirrored) tip, the branch nearest its
    own phi: the fixed point of steps 1-4, at the rate c in phi too (the DLS of step 2 moves
    phi in proportion to k^2, seconds for the small bends of a long arm);
  * the planned leader's phase 1 moves q_N from where it was armed, q_0, to q* along the
    minimum-jerk path q_0 + (q* - q_0) (10 u^3 - 15 u^4 + 6 u^5), u = t / T, T =
    plan_s_per_module N (rate (q* - q_0) 30 u^2 (1 - u)^2 / T) instead of K (q* - q_N): a
    step in the leader's rate rings the hanging arm's first mode, this path barely does;
  * with that path a flange Formation leader's q* is its chain model's solution from
    IK_pos(p_ref_N) (leader_phase1), and a Formation follower ramps its offset in p* along
    the same s(u) (_formation_ramp), so that no follower's point steps at the start;
  * the leader's E is tip_model(q_N) + b - target instead of tip - target, with b the
    tracker's miss against the arm its plans describe (the chain of every module's
    broadcast tip at its flange, ``plan_tip`` from the node), low-passed by a critically
    damped second-order filter of time constant tip_bias_tau_s: the leader's loop then
    runs on its own model (stable at any N) and corrects the model's static error slowly,
    without feeding back the arm's swing or the followers' lag.
Paper law (``LAW_PAPER``): steps 1-2 with the metric DLS (lambda^2 I), the leader adds
-K_p R^T E to v_N with R = R_tip R(q_N)^T (the orientation of its base frame), path graph;
no active set and no rate limit (the box still bounds q).

Formats: q, p, v, rates Q24; rotations Q30; damping terms Q30; gains Q24.
"""

from __future__ import annotations

import math

from firmware import params
from firmware.cc_kinematics import (
    cc_dls_solve_q24,
    cc_ik_position_q24,
    cc_rotation_q30,
    cc_tip_q24,
)
from firmware.commands import (
    GRAPH_ALL_TO_ALL,
    GRAPH_LEADER_STAR,
    GRAPH_PATH,
    LAW_DEFAULT,
    LAW_NAMES,
    LAW_PAPER,
    STRATEGY_BIPARTITE,
    STRATEGY_CONSENSUS,
    STRATEGY_FORMATION,
)
from firmware.family_jacobian import (
    FamilyScratch,
    FormationScratch,
    branch_hint_q24,
    family_jacobian_q24,
    formation_family_jacobian_q24,
)
from firmware.fixmath import (
    PI_Q24,
    abs_sat,
    clamp,
    div_q,
    isqrt_u64,
    q24_from_float,
    q30_from_float,
    sat32,
    wrap_angle_q24,
)
from firmware.flange_family import (
    FlangeFormationScratch,
    flange_family_jacobian_q24,
    flange_formation_family_q24,
)
from firmware.linalg3 import dls3_solve_q24, mat3_mul_q30_qn, mat3t_vec_q30_q24

_R24 = 8388608
#: formation warm start ends within this normalised distance of q* (host: PLAN_DONE) ...
WARM_DONE: float = 0.05
#: ... with the tracker within this of the family model's tip [m] (host: PLAN_SETTLE) ...
WARM_SETTLE_M: float = 2e-3
#: ... or once q_N has stayed that near this long [s] (host: PLAN_DWELL)
WARM_DWELL_S: float = 1.0
#: plan=None (auto): the leader plans on arms of at least this many modules (host: PLAN_AUTO_N)
PLAN_AUTO_N: int = 10
#: the frames the leader's family model chains the modules in: AgentConfig's, or
#: FlangeAgentConfig's (NodeConfig's agent option family_frames)
FAMILY_FRAMES: tuple[str, ...] = ("convention", "flange")
#: planned leader (Consensus, Bipartite; cfg.plan): seeds beside the own q (host: starts)
PLAN_SEEDS: int = 8
#: ... Gauss-Newton iterations per seed (host: iters) and the normalised step bound
PLAN_ITERS: int = 60
PLAN_STEP: float = 0.2


class AgentConfig:
    """Integer configuration of one kinematic agent, converted and checked at init.

    Floats are given in SI units ([1/m], [rad], [m], [s], [1/s]); every bad field raises a
    ValueError that names it.
    """

    __slots__ = (
        "modules", "index", "is_leader", "law", "dt_q24", "coupling_q24", "leader_gain_q24",
        "damp_own_q30", "leader_lam_sq_q30", "leader_col_q24", "leader_out_q24",
        "leader_inv_len_q24", "rate_max_q24", "k_max_q24", "s_min_q24", "s_max_q24",
        "phi_max_q24", "arm_len_q24", "inv_len_q24", "warm_steps", "warm_done_sq",
        "warm_settle_sq", "plan", "plan_k0_q24", "plan_step_q24", "module_len_q24",
        "plan_steps", "plan_inv_t_q24", "bias_w_q24", "bias_w2_q24", "follower_ik",
    )
    #: 1 if the leader's family model chains the modules at their flanges (FlangeAgentConfig)
    flange: int = 0

    def __init__(
        self,
        *,
        modules: int,
        index: int,
        law: str = "default",
        rate_hz: float = 100.0,
        module_length_m: float = params.MODULE_LENGTH_M,
        coupling: float = 5.0,
        leader_gain: float = 1.0,
        damping: float = 0.05,
        leader_damping: float = 0.05,
        rate_max: tuple[float, float, float] = (10.0, 10.0, 0.2),
        k_max: float = params.K_MAX_PER_M,
        s_min_m: float = params.S_MIN_FACTOR * params.MODULE_LENGTH_M,
        s_max_m: float = params.S_MAX_FACTOR * params.MODULE_LENGTH_M,
        plan: bool | None = None,
        plan_s_per_module: float = 0.0,
        tip_bias_tau_s: float = 0.0,
        follower_ik: bool = False,
    ) -> None:
        if isinstance(modules, bool) or not isinstance(modules, int) or not 1 <= modules <= 64:
            raise ValueError(f"modules: must be an integer in 1..64, got {modules!r}")
        if isinstance(index, bool) or not isinstance(index, int) or not 1 <= index <= modules:
            raise ValueError(f"index: must be an integer in 1..{modules}, got {index!r}")
        if law not in LAW_NAMES:
            raise ValueError(f"law: must be one of {LAW_NAMES}, got {law!r}")
        for name, value in (
            ("rate_hz", rate_hz), ("module_length_m", module_length_m), ("coupling", coupling),
            ("leader_gain", leader_gain), ("damping", damping),
            ("leader_damping", leader_damping), ("k_max", k_max), ("s_min_m", s_min_m),
            ("s_max_m", s_max_m),
        ):
            _check_positive(name, value)
        if not s_max_m > s_min_m:
            raise ValueError(f"s_max_m: must be > s_min_m={s_min_m}, got {s_max_m}")
        if len(rate_max) != 3:
            raise ValueError(f"rate_max: expected 3 limits, got {rate_max!r}")
        for n, value in enumerate(rate_max):
            _check_positive(f"rate_max[{n}]", value)
        self.modules = modules
        self.index = index
        self.is_leader = 1 if index == modules else 0
        self.law = LAW_NAMES.index(law)
        length = module_length_m
        self.dt_q24 = q24_from_float(1.0 / rate_hz, "rate_hz")
        self.coupling_q24 = q24_from_float(coupling, "coupling")
        self.leader_gain_q24 = q24_from_float(leader_gain, "leader_gain")
        lam2 = damping * damping
        if self.law == LAW_DEFAULT:
            damp = (lam2 * length**4, lam2 * length**2, lam2)  # lambda^2 (L^2 D)^-2
        else:
            damp = (lam2, lam2, lam2)
        self.damp_own_q30 = [q30_from_float(d, "damping") for d in damp]
        arm = modules * length
        self.leader_lam_sq_q30 = q30_from_float(leader_damping * leader_damping, "leader_damping")
        # Jn = J_fam diag(1/arm^2, 1/arm, L/arm); q_dot = diag(1/arm, 1, L) y
        self.leader_col_q24 = [
            q24_from_float(1.0 / arm**2, "module_length_m"),
            q24_from_float(1.0 / arm, "module_length_m"),
            q24_from_float(length / arm, "module_length_m"),
        ]
        self.leader_out_q24 = [
            q24_from_float(1.0 / arm, "module_length_m"),
            q24_from_float(1.0, "module_length_m"),
            q24_from_float(length, "module_length_m"),
        ]
        self.leader_inv_len_q24 = q24_from_float(1.0 / arm, "module_length_m")
        self.rate_max_q24 = [q24_from_float(r, "rate_max") for r in rate_max]
        if self.law == LAW_PAPER:  # the paper's law has no limits: keep only a safety box
            k_max, s_min_m, s_max_m = 100.0, 1e-3, 100.0
        self.k_max_q24 = q24_from_float(k_max, "k_max")
        self.s_min_q24 = q24_from_float(s_min_m, "s_min_m")
        self.s_max_q24 = q24_from_float(s_max_m, "s_max_m")
        self.phi_max_q24 = PI_Q24
        # formation warm start: normalisation k N L, s / L; thresholds squared (Q48)
        self.arm_len_q24 = q24_from_float(arm, "module_length_m")
        self.inv_len_q24 = q24_from_float(1.0 / length, "module_length_m")
        self.module_len_q24 = q24_from_float(length, "module_length_m")
        self.warm_steps = int(round(WARM_DWELL_S * rate_hz))
        self.warm_done_sq = q24_from_float(WARM_DONE, "warm_done") ** 2
        self.warm_settle_sq = q24_from_float(WARM_SETTLE_M, "warm_settle") ** 2
        if plan is not None and not isinstance(plan, bool):
            raise ValueError(f"plan: expected True, False or None, got {plan!r}")
        self.plan = 1 if (plan if plan is not None else modules >= PLAN_AUTO_N) else 0
        self.plan_k0_q24 = q24_from_float(1.0 / arm, "module_length_m")  # seed bend 1/(N L)
        self.plan_step_q24 = q24_from_float(PLAN_STEP, "plan_step")
        # long-arm options (module docstring): 0 = off
        for name, value in (("plan_s_per_module", plan_s_per_module),
                            ("tip_bias_tau_s", tip_bias_tau_s)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                    not math.isfinite(value) or value < 0.0:
                raise ValueError(f"{name}: must be a finite number >= 0, got {value!r}")
        plan_s = plan_s_per_module * modules
        self.plan_steps = int(round(plan_s * rate_hz))  # the min-jerk path's periods
        self.plan_inv_t_q24 = q24_from_float(1.0 / plan_s, "plan_s_per_module") \
            if self.plan_steps > 0 else 0
        if tip_bias_tau_s > 0.0 and (tip_bias_tau_s < 0.1 or tip_bias_tau_s * rate_hz < 2.0):
            # w^2 stays int32 (Q24) and the filter stable (dt w <= 1/2)
            raise ValueError(f"tip_bias_tau_s: must be 0 (off) or >= max(0.1 s, 2 kinematic "
                             f"periods = {2.0 / rate_hz} s), got {tip_bias_tau_s!r}")
        self.bias_w_q24 = q24_from_float(1.0 / tip_bias_tau_s, "tip_bias_tau_s") \
            if tip_bias_tau_s > 0.0 else 0
        self.bias_w2_q24 = (self.bias_w_q24 * self.bias_w_q24 + _R24) >> 24
        if not isinstance(follower_ik, bool):
            raise ValueError(f"follower_ik: expected True or False, got {follower_ik!r}")
        self.follower_ik = 1 if follower_ik else 0


class FlangeAgentConfig(AgentConfig):
    """AgentConfig whose leader models its family (Consensus, Bipartite) chained at the
    modules' flanges, as the physical arm's pose sensors report them
    (firmware/flange_family.py); FAMILY_FRAMES[1]. The Python firmware's only so far: the C
    agent (firmware/c/agent.c) chains DESIGN.md's frames, and the C node refuses it."""

    __slots__ = ()
    flange = 1


class AgentState:
    """Preallocated state of one agent: inputs written by the node, outputs read by it.

    Inputs: q_meas (own measured q), nbr_p[3 j .. 3 j + 2] and nbr_fresh[j] for module j + 1
    (0-based slots, own slot unused; written and read for the neighbours of the current graph
    only, next_neighbour), p_ref (formation references: a follower's own and its neighbours',
    the leader's of every module, with p_ref_fresh), tip (tracker world tip position),
    tip_rot (tracker world orientation, Q30), tip_fresh, target, target_fresh, strategy,
    graph. Output: q_cmd, and q_dot of the step.
    """

    __slots__ = (
        "strategy", "graph", "q_cmd", "q_meas", "nbr_p", "nbr_fresh", "p_ref", "p_ref_fresh",
        "tip", "tip_rot", "tip_fresh", "target", "target_fresh", "p_own", "v", "q_dot",
        "q_dot_lead", "free", "err", "w", "y", "jfam", "jn", "tip_model", "rot_own",
        "rot_base", "family", "formation", "flange_formation", "ik_in", "ik_out", "q_star",
        "q_iter", "q_rem", "warm",
        "warm_count", "seen", "used_neighbours", "leader_active", "saturated", "q_start",
        "plan_count", "plan_tip", "plan_tip_fresh", "bias", "bias_rate", "ramp_from",
        "ramp_d", "ramp_next",
    )

    def __init__(self, modules: int) -> None:
        self.strategy = STRATEGY_CONSENSUS
        self.graph = GRAPH_LEADER_STAR
        self.q_cmd = [0, 0, q24_from_float(params.MODULE_LENGTH_M, "length")]
        self.q_meas = [0, 0, self.q_cmd[2]]
        self.nbr_p = [0] * (3 * modules)
        self.nbr_fresh = [0] * modules
        self.p_ref = [0] * (3 * modules)
        self.p_ref_fresh = [0] * modules
        self.tip = [0, 0, 0]
        self.tip_rot = [1 << 30, 0, 0, 0, 1 << 30, 0, 0, 0, 1 << 30]
        self.tip_fresh = 0
        self.target = [0, 0, 0]
        self.target_fresh = 0
        self.p_own = [0, 0, 0]
        self.v = [0, 0, 0]
        self.q_dot = [0, 0, 0]
        self.q_dot_lead = [0, 0, 0]
        self.free = [1, 1, 1]
        self.err = [0, 0, 0]
        self.w = [0, 0, 0]
        self.y = [0, 0, 0]
        self.jfam = [0] * 9
        self.jn = [0] * 9
        self.tip_model = [0, 0, 0]
        self.rot_own = [0] * 9
        self.rot_base = [0] * 9
        self.family = FamilyScratch()
        self.formation = FormationScratch(modules)
        self.flange_formation = FlangeFormationScratch(modules)
        self.ik_in = [0, 0, 0]
        self.ik_out = [0, 0, 0]
        self.q_star = [0, 0, 0]  # the leader's phase-1 goal (or a follower's IK target)
        self.q_iter = [0, 0, 0]  # planner iterate
        self.q_rem = [0, 0, 0]  # integration remainders (2^-48 units, see _increment)
        self.warm = 1  # leader phase 1: 2 armed (plan pending), 1 running, 0 done
        self.warm_count = 0  # consecutive phase-1 periods with q_N near q*
        self.seen = [0] * 7  # target, own reference, strategy as last seen (re-arm on change)
        self.used_neighbours = 0  # neighbours whose data entered the last step
        self.leader_active = 0  # 1 if the leader term entered the last step
        self.saturated = 0  # 1 if the rate limit scaled the last step
        self.q_start = [0, 0, 0]  # the planned leader's q_N when phase 1 was armed
        self.plan_count = 0  # periods of the min-jerk path done
        self.plan_tip = [0, 0, 0]  # input: tip of the chain of the broadcast plans (Q24 m)
        self.plan_tip_fresh = 0  # input: 1 if plan_tip is this period's
        # a Formation follower's reference ramp (formation_follower_rates), Q24 m: the offset
        # d = p_ref_i - mean_a p_ref_j it started from (0: the straight arm's), the one it
        # applied last, and the 1-based number of its next period (0: none running)
        self.ramp_from = [0, 0, 0]
        self.ramp_d = [0, 0, 0]
        self.ramp_next = 0
        self.bias = [0, 0, 0]  # the low-passed miss tip - plan_tip (Q24 m) ...
        self.bias_rate = [0, 0, 0]  # ... and its rate (Q24 m/s)


def edge_weight_q24(cfg: AgentConfig, graph: int, j: int) -> int:
    """a_ij in Q24 for this agent (index i = cfg.index) and module j (1-based)."""
    i = cfg.index
    n = cfg.modules
    if j == i or n < 2:
        return 0
    if graph == GRAPH_PATH:
        if j == i - 1 or j == i + 1:
            return 1 << 24
        return 0
    if graph == GRAPH_ALL_TO_ALL:
        return div_q(1, n - 1, 24)
    if i != n and j == n:  # star: followers hear the leader only
        return 1 << 24
    return 0


def next_neighbour(cfg: AgentConfig, graph: int, j: int) -> int:
    """The smallest module k > j (1-based) with a_ik != 0, or cfg.modules + 1 if none.

    Walks the graph's edges of this agent in ascending order, so that a loop over the
    neighbours costs the agent's degree (2 on the path, 1 on the star), not the module count:
    ``j = next_neighbour(cfg, g, 0)`` then ``while j <= cfg.modules``. Domain: the configured
    1 <= cfg.index <= cfg.modules and 0 <= j <= cfg.modules; agrees with edge_weight_q24 there.
    """
    i = cfg.index
    n = cfg.modules
    if n < 2:
        return n + 1
    if graph == GRAPH_PATH:
        if j < i - 1:
            return i - 1
        if j < i + 1 and i + 1 <= n:
            return i + 1
        return n + 1
    if graph == GRAPH_ALL_TO_ALL:
        k = j + 1
        if k == i:
            k += 1
        if k > n:
            return n + 1
        return k
    if i != n and j < n:  # star: followers hear the leader only
        return n
    return n + 1


def collaborative_velocity(cfg: AgentConfig, st: AgentState) -> None:
    """st.v = -c sum_j a_ij (p_i - w_ij * p_j - z_ij) over fresh neighbours (Q24 m/s)."""
    vx = 0
    vy = 0
    vz = 0
    used = 0
    i = cfg.index
    formation = st.strategy == STRATEGY_FORMATION
    j = next_neighbour(cfg, st.graph, 0)
    while j <= cfg.modules:
        a = edge_weight_q24(cfg, st.graph, j)
        slot = j - 1
        if st.nbr_fresh[slot]:
            ex = st.p_own[0] - st.nbr_p[3 * slot]
            ey = st.p_own[1]
            if st.strategy == STRATEGY_BIPARTITE and ((i - j) & 1):
                ey = ey + st.nbr_p[3 * slot + 1]
            else:
                ey = ey - st.nbr_p[3 * slot + 1]
            ez = st.p_own[2] - st.nbr_p[3 * slot + 2]
            if formation:
                me = i - 1
                ex = ex - (st.p_ref[3 * me] - st.p_ref[3 * slot])
                ey = ey - (st.p_ref[3 * me + 1] - st.p_ref[3 * slot + 1])
                ez = ez - (st.p_ref[3 * me + 2] - st.p_ref[3 * slot + 2])
            vx = vx - ((a * ex + _R24) >> 24)
            vy = vy - ((a * ey + _R24) >> 24)
            vz = vz - ((a * ez + _R24) >> 24)
            used += 1
        j = next_neighbour(cfg, st.graph, j)
    c = cfg.coupling_q24
    st.v[0] = sat32((c * vx + _R24) >> 24)
    st.v[1] = sat32((c * vy + _R24) >> 24)
    st.v[2] = sat32((c * vz + _R24) >> 24)
    st.used_neighbours = used


def leader_rates(cfg: AgentConfig, st: AgentState) -> None:
    """st.q_dot_lead = J_fam^+ E (scaled DLS, masked by st.free), Q24; E = tip - target,
    or tip_model + bias - target with cfg.bias_w_q24, but for a Formation leader chained in
    DESIGN.md's frames (that model is not the chain of the plans: the fixed point would be
    off; the flange Formation model is)."""
    q = st.q_meas
    _family_model(cfg, st, q[0], q[1], q[2])
    row = 0
    while row < 3:
        col = 0
        while col < 3:
            m = st.jfam[3 * row + col] * st.free[col]
            st.jn[3 * row + col] = sat32((m * cfg.leader_col_q24[col] + _R24) >> 24)
            col += 1
        if cfg.bias_w_q24 and (cfg.flange or st.strategy != STRATEGY_FORMATION):
            st.err[row] = st.tip_model[row] + st.bias[row] - st.target[row]
        else:
            st.err[row] = st.tip[row] - st.target[row]
        st.w[row] = sat32((st.err[row] * cfg.leader_inv_len_q24 + _R24) >> 24)
        row += 1
    dls3_solve_q24(st.jn, cfg.leader_lam_sq_q30, st.w, st.y)
    row = 0
    while row < 3:
        rate = sat32((st.y[row] * cfg.leader_out_q24[row] + _R24) >> 24)
        st.q_dot_lead[row] = rate * st.free[row]
        row += 1


def default_rates(cfg: AgentConfig, st: AgentState, leader: int) -> None:
    """Steps 2-3 of the default law into st.q_dot (masked by st.free)."""
    q = st.q_meas
    cc_dls_solve_q24(q[0], q[1], q[2], cfg.damp_own_q30, st.v, st.q_dot, st.free)
    if leader:
        leader_rates(cfg, st)
        gain = cfg.leader_gain_q24
        if st.graph != GRAPH_LEADER_STAR:
            gain = gain * cfg.modules
        c = 0
        while c < 3:
            st.q_dot[c] = sat32(st.q_dot[c] - ((gain * st.q_dot_lead[c] + _R24) >> 24))
            c += 1


def _pushed_out(cfg: AgentConfig, st: AgentState) -> int:
    """Freeze (st.free[c] = 0) every coordinate at its limit that q_dot pushes outwards."""
    frozen = 0
    q = st.q_meas
    if (q[0] >= cfg.k_max_q24 and st.q_dot[0] > 0) or (q[0] <= -cfg.k_max_q24 and st.q_dot[0] < 0):
        st.free[0] = 0
        frozen = 1
    if (q[2] >= cfg.s_max_q24 and st.q_dot[2] > 0) or (q[2] <= cfg.s_min_q24 and st.q_dot[2] < 0):
        st.free[2] = 0
        frozen = 1
    return frozen


def limit_rates(cfg: AgentConfig, st: AgentState) -> None:
    """Scale st.q_dot uniformly so that every |component| <= rate_max (cross-multiplied)."""
    worst = -1
    c = 0
    while c < 3:
        mag = abs_sat(st.q_dot[c])
        if mag > cfg.rate_max_q24[c]:
            # compare mag / limit with the current worst ratio without dividing
            if worst < 0:
                worst = c
            elif mag * cfg.rate_max_q24[worst] > abs_sat(st.q_dot[worst]) * cfg.rate_max_q24[c]:
                worst = c
        c += 1
    st.saturated = 0
    if worst >= 0:
        factor = div_q(cfg.rate_max_q24[worst], abs_sat(st.q_dot[worst]), 30)  # Q30, < 1
        c = 0
        while c < 3:
            st.q_dot[c] = (st.q_dot[c] * factor + 536870912) >> 30
            c += 1
        st.saturated = 1


def _increment(st: AgentState, dt_q24: int, c: int) -> int:
    """Rounded Q24 increment dt q_dot[c]; the rounding remainder (|r| <= 2^23, in 2^-48
    units) is carried into the next period, so no rate is lost below 1 LSB per period (a
    plain rounded dt q_dot left a deadband: 0.2 mm of tip error on a 16-module arm)."""
    acc = dt_q24 * st.q_dot[c] + st.q_rem[c]
    inc = (acc + _R24) >> 24
    st.q_rem[c] = acc - (inc << 24)
    return inc


def integrate(cfg: AgentConfig, st: AgentState) -> None:
    """q_cmd <- clamp(q_cmd + dt q_dot) to the configuration box; phi wrapped."""
    dt = cfg.dt_q24
    k = st.q_cmd[0] + _increment(st, dt, 0)
    phi = st.q_cmd[1] + _increment(st, dt, 1)
    s = st.q_cmd[2] + _increment(st, dt, 2)
    if phi > PI_Q24:
        phi -= 2 * PI_Q24
    elif phi <= -PI_Q24:
        phi += 2 * PI_Q24
    st.q_cmd[0] = clamp(k, -cfg.k_max_q24, cfg.k_max_q24)
    st.q_cmd[1] = phi
    st.q_cmd[2] = clamp(s, cfg.s_min_q24, cfg.s_max_q24)


def paper_rates(cfg: AgentConfig, st: AgentState, leader: int) -> None:
    """Eq. (4)/(9)/(10) as printed: v_N -= K_p R^T E, R = R_tip R(q_N)^T; metric DLS."""
    q = st.q_meas
    if leader:
        cc_rotation_q30(q[0], q[1], q[2], st.rot_own)
        _transpose_in_place(st.rot_own)
        mat3_mul_q30_qn(st.tip_rot, st.rot_own, st.rot_base)
        st.err[0] = st.tip[0] - st.target[0]
        st.err[1] = st.tip[1] - st.target[1]
        st.err[2] = st.tip[2] - st.target[2]
        mat3t_vec_q30_q24(st.rot_base, st.err, st.w)
        c = 0
        while c < 3:
            st.v[c] = sat32(st.v[c] - ((cfg.leader_gain_q24 * st.w[c] + _R24) >> 24))
            c += 1
    cc_dls_solve_q24(q[0], q[1], q[2], cfg.damp_own_q30, st.v, st.q_dot, st.free)


def _transpose_in_place(m9: list[int]) -> None:
    t = m9[1]
    m9[1] = m9[3]
    m9[3] = t
    t = m9[2]
    m9[2] = m9[6]
    m9[6] = t
    t = m9[5]
    m9[5] = m9[7]
    m9[7] = t


def _consensus_point(cfg: AgentConfig, st: AgentState) -> int:
    """st.ik_in = p*, the tip the fresh neighbours imply (Q24 m): sum_j a_ij (p_j + z_ij) /
    sum_j a_ij for Formation, sum_j a_ij w_ij p_j / sum_j a_ij otherwise (w_ij mirrors y at
    odd graph distance for Bipartite). Returns 0 (st.ik_in untouched) if none is fresh."""
    i = cfg.index - 1
    formation = st.strategy == STRATEGY_FORMATION
    mirror = st.strategy == STRATEGY_BIPARTITE
    ax = 0
    ay = 0
    az = 0
    asum = 0
    k = next_neighbour(cfg, st.graph, 0)
    while k <= cfg.modules:
        a = edge_weight_q24(cfg, st.graph, k)
        j = k - 1
        if st.nbr_fresh[j]:
            px = st.nbr_p[3 * j]
            py = st.nbr_p[3 * j + 1]
            pz = st.nbr_p[3 * j + 2]
            if formation:
                px = px + st.p_ref[3 * i] - st.p_ref[3 * j]
                py = py + st.p_ref[3 * i + 1] - st.p_ref[3 * j + 1]
                pz = pz + st.p_ref[3 * i + 2] - st.p_ref[3 * j + 2]
            elif mirror and ((i - j) & 1):
                py = -py
            ax += (a * px + _R24) >> 24
            ay += (a * py + _R24) >> 24
            az += (a * pz + _R24) >> 24
            asum += a
        k = next_neighbour(cfg, st.graph, k)
    if asum == 0:
        return 0
    _weighted_mean_q24(ax, ay, az, asum, st.ik_in)
    return 1


def _weighted_mean_q24(sx: int, sy: int, sz: int, asum: int, out: list[int]) -> None:
    """out[0:3] = (sx, sy, sz) / asum: sums of Q24 weight x Q24 value (already shifted to
    Q24) over the sum of the Q24 weights asum; where the weights sum to 1 (asum = 2^24) the
    sums themselves, saturated (asum = 0: div_q's limits, 0 for a zero sum)."""
    if asum == (1 << 24):
        out[0] = sat32(sx)
        out[1] = sat32(sy)
        out[2] = sat32(sz)
    else:
        out[0] = div_q(sx, asum, 24)
        out[1] = div_q(sy, asum, 24)
        out[2] = div_q(sz, asum, 24)


def formation_follower_rates(cfg: AgentConfig, st: AgentState) -> None:
    """Default-law Formation follower: st.q_dot = c (q* - q_i), q* = IK_pos(p*) (Q24).

    p* = sum_j a_ij (p_j + z_ij) / sum_j a_ij over the fresh neighbours [Q24 m]; the branch of
    q* is the one nearest the module's hint (branch_hint_q24); phi difference wrapped. No
    fresh neighbour: q_dot = 0 (hold). With the leader's min-jerk path (cfg.plan_steps) the
    formation offset in p* is ramped along the same path (_formation_ramp).
    """
    if cfg.plan_steps:
        _rearm_formation_ramp(cfg, st)
    if not _consensus_point(cfg, st):
        st.q_dot[0] = 0
        st.q_dot[1] = 0
        st.q_dot[2] = 0
        return
    if cfg.plan_steps:
        _formation_ramp(cfg, st)
    hint = branch_hint_q24(st.p_ref, cfg.index - 1, st.q_star, st.ik_out)
    cc_ik_position_q24(st.ik_in, hint, st.q_star)
    _toward_q_star(st, cfg.coupling_q24)


def _rearm_formation_ramp(cfg: AgentConfig, st: AgentState) -> None:
    """A Formation follower's ramp restarts when its own reference or the strategy changes:
    from the offset it applied last (a new reference), or from 0 (the strategy was another:
    its arm is a consensus shape, every offset 0). st.seen[3..6] as the leader's."""
    own = 3 * (cfg.index - 1)
    changed = 0
    c = 0
    while c < 3:
        if st.seen[3 + c] != st.p_ref[own + c]:
            changed = 1
        st.seen[3 + c] = st.p_ref[own + c]
        c += 1
    other = st.seen[6] != st.strategy
    st.seen[6] = st.strategy
    if changed or other:
        c = 0
        while c < 3:
            st.ramp_from[c] = 0 if other else st.ramp_d[c]
            c += 1
        st.ramp_next = 1


def _formation_ramp(cfg: AgentConfig, st: AgentState) -> None:
    """st.ik_in = p* with its formation offset ramped along the leader's min-jerk path (Q24 m).

    p* = P + d, P = sum_j a_ij p_j / sum_j a_ij, d = p_ref_i - sum_j a_ij p_ref_j / sum_j a_ij
    (the fresh neighbours'). At a straight leader the fixed point P + d is not the straight
    arm (every module's local tip p_N - (p_ref_N - p_ref_j)), so without the ramp each
    follower's plan steps at the start, and its first-order approach at c rings a long
    arm's first mode. Now d(u) = d_0 + (d - d_0) s(u), s(u) = 10 u^3 - 15 u^4 + 6 u^5,
    u = (ramp_next - 1) / plan_steps (the leader's path's T, armed at the same command), d_0 =
    st.ramp_from; afterwards d. st.ramp_d keeps the offset applied (scratch: st.w = d).
    """
    i = cfg.index - 1
    ox = 0
    oy = 0
    oz = 0
    asum = 0
    k = next_neighbour(cfg, st.graph, 0)
    while k <= cfg.modules:
        j = k - 1
        if st.nbr_fresh[j]:
            a = edge_weight_q24(cfg, st.graph, k)
            ox += (a * (st.p_ref[3 * i] - st.p_ref[3 * j]) + _R24) >> 24
            oy += (a * (st.p_ref[3 * i + 1] - st.p_ref[3 * j + 1]) + _R24) >> 24
            oz += (a * (st.p_ref[3 * i + 2] - st.p_ref[3 * j + 2]) + _R24) >> 24
            asum += a
        k = next_neighbour(cfg, st.graph, k)
    _weighted_mean_q24(ox, oy, oz, asum, st.w)
    n = st.ramp_next
    running = 1 <= n <= cfg.plan_steps
    frac = _min_jerk_frac(div_q(n - 1, cfg.plan_steps, 24)) if running else 0
    c = 0
    while c < 3:
        d = st.w[c]
        if running:
            d = st.ramp_from[c] + ((frac * (d - st.ramp_from[c]) + _R24) >> 24)
            st.ik_in[c] = sat32(st.ik_in[c] - st.w[c] + d)
        st.ramp_d[c] = sat32(d)
        c += 1
    if running:
        st.ramp_next = n + 1 if n < cfg.plan_steps else 0


def consensus_ik_rates(cfg: AgentConfig, st: AgentState) -> None:
    """Consensus / Bipartite follower with cfg.follower_ik: st.q_dot = c (q* - q_i), q* =
    IK_pos(p*) on the branch nearest the own phi, p* = sum_j a_ij w_ij p_j / sum_j a_ij (Q24).

    The fixed point of steps 1-2 (p_i = w_ij p_j), reached at the rate c in every coordinate:
    the DLS of J_p moves phi at about c sigma^2 / (sigma^2 + lambda^2), sigma ~ k s^2 / (2 L),
    seconds for the small bends of a long arm. In the flange frames (the gravity law's) the
    two branches (k, phi), (-k, phi + pi) are one frame and one strain. No fresh neighbour:
    q_dot = 0 (hold).
    """
    if not _consensus_point(cfg, st):
        st.q_dot[0] = 0
        st.q_dot[1] = 0
        st.q_dot[2] = 0
        return
    cc_ik_position_q24(st.ik_in, st.q_meas[1], st.q_star)
    _toward_q_star(st, cfg.coupling_q24)


def _toward_q_star(st: AgentState, gain_q24: int) -> None:
    """st.q_dot = gain (st.q_star - st.q_meas), phi difference wrapped (Q24)."""
    q = st.q_meas
    dphi = wrap_angle_q24(st.q_star[1] - q[1])
    st.q_dot[0] = sat32((gain_q24 * (st.q_star[0] - q[0]) + _R24) >> 24)
    st.q_dot[1] = sat32((gain_q24 * dphi + _R24) >> 24)
    st.q_dot[2] = sat32((gain_q24 * (st.q_star[2] - q[2]) + _R24) >> 24)


def update_tip_bias(cfg: AgentConfig, st: AgentState) -> None:
    """The leader's b <- critically damped low pass of tip - plan_tip (Q24 m), one period:
    a = w^2 (miss - b) - 2 w b', b' += dt a, b += dt b' (w = 1 / tip_bias_tau_s, Q24 1/s).
    Held while the tracker or plan_tip is stale."""
    if not (st.tip_fresh and st.plan_tip_fresh):
        return
    w = cfg.bias_w_q24
    w2 = cfg.bias_w2_q24
    dt = cfg.dt_q24
    c = 0
    while c < 3:
        miss = st.tip[c] - st.plan_tip[c]
        acc = ((w2 * (miss - st.bias[c]) + _R24) >> 24) - ((2 * w * st.bias_rate[c] + _R24) >> 24)
        st.bias_rate[c] = sat32(st.bias_rate[c] + ((dt * acc + _R24) >> 24))
        st.bias[c] = sat32(st.bias[c] + ((dt * st.bias_rate[c] + _R24) >> 24))
        c += 1


def _min_jerk_frac(u: int) -> int:
    """s(u) = 10 u^3 - 15 u^4 + 6 u^5 of the min-jerk path, u in [0, 1] (Q24 both)."""
    u2 = (u * u + _R24) >> 24
    u3 = (u2 * u + _R24) >> 24
    return (u3 * ((10 << 24) - 15 * u + 6 * u2) + _R24) >> 24


def _min_jerk_rates(cfg: AgentConfig, st: AgentState) -> None:
    """st.q_dot along the min-jerk path q_ref(u) = q_0 + (q* - q_0) s(u), s = 10 u^3 - 15 u^4
    + 6 u^5, u = plan_count / plan_steps: its rate (q* - q_0) 30 u^2 (1 - u)^2 / T plus
    K (q_ref - q_N), so a q_N moved off the path (a stale tracker lets the consensus move
    it) comes back to it; K (q* - q_N) once the path is done. Advances plan_count (Q24)."""
    n = st.plan_count
    if n < 0 or n >= cfg.plan_steps:
        _toward_q_star(st, cfg.leader_gain_q24)
        return
    u = div_q(n, cfg.plan_steps, 24)
    v = (u * ((1 << 24) - u) + _R24) >> 24  # u (1 - u)
    speed = (30 * ((v * v + _R24) >> 24) * cfg.plan_inv_t_q24 + _R24) >> 24  # s' / T, Q24 1/s
    frac = _min_jerk_frac(u)
    gain = cfg.leader_gain_q24
    q = st.q_meas
    c = 0
    while c < 3:
        dq = st.q_star[c] - st.q_start[c]
        if c == 1:
            dq = wrap_angle_q24(dq)
        off = st.q_start[c] + ((dq * frac + _R24) >> 24) - q[c]
        if c == 1:
            off = wrap_angle_q24(off)
        st.q_dot[c] = sat32(((speed * dq + _R24) >> 24) + ((gain * off + _R24) >> 24))
        c += 1
    st.plan_count = n + 1


def _rearm_warm_start(cfg: AgentConfig, st: AgentState) -> None:
    """Re-arm the leader's warm start when the target, its own reference or the strategy change."""
    own = 3 * (cfg.modules - 1)
    changed = 0
    c = 0
    while c < 3:
        if st.seen[c] != st.target[c] or st.seen[3 + c] != st.p_ref[own + c]:
            changed = 1
        st.seen[c] = st.target[c]
        st.seen[3 + c] = st.p_ref[own + c]
        c += 1
    if st.seen[6] != st.strategy:
        changed = 1
    st.seen[6] = st.strategy
    if changed:
        st.warm = 2
        st.warm_count = 0


def _family_model(cfg: AgentConfig, st: AgentState, k: int, phi: int, s: int) -> None:
    """The leader's family model at q = (k, phi, s): st.jfam (Q24) and st.tip_model (Q24 m)."""
    if st.strategy == STRATEGY_FORMATION and cfg.flange:
        flange_formation_family_q24(k, phi, s, cfg.modules, st.p_ref, st.flange_formation,
                                    st.jfam, st.tip_model)
    elif st.strategy == STRATEGY_FORMATION:
        formation_family_jacobian_q24(k, phi, s, cfg.modules, st.p_ref, cfg.damp_own_q30,
                                      st.formation, st.jfam, st.tip_model)
    elif cfg.flange:
        flange_family_jacobian_q24(k, phi, s, cfg.modules,
                                   1 if st.strategy == STRATEGY_BIPARTITE else 0, st.family,
                                   st.jfam, st.tip_model)
    else:
        family_jacobian_q24(k, phi, s, cfg.modules,
                            1 if st.strategy == STRATEGY_BIPARTITE else 0, st.family,
                            st.jfam, st.tip_model)


def _model_residual_sq(st: AgentState) -> int:
    """|tip_model - target|^2 (Q48 m^2), of the last _family_model call."""
    ex = st.tip_model[0] - st.target[0]
    ey = st.tip_model[1] - st.target[1]
    ez = st.tip_model[2] - st.target[2]
    return ex * ex + ey * ey + ez * ez


def _plan_descend(cfg: AgentConfig, st: AgentState) -> int:
    """PLAN_ITERS damped Gauss-Newton steps of st.q_iter on tip_family(q) = target.

    q <- clamp(q - min(1, PLAN_STEP / |x (N L, 1, 1/L)|) x), x the scaled DLS of the family
    Jacobian applied to tip - target (as the leader term); phi clipped to [-pi, pi]. Returns
    the final model residual squared (Q48 m^2).
    """
    q = st.q_iter
    it = 0
    while it < PLAN_ITERS:
        _family_model(cfg, st, q[0], q[1], q[2])
        row = 0
        while row < 3:
            col = 0
            while col < 3:
                st.jn[3 * row + col] = sat32(
                    (st.jfam[3 * row + col] * cfg.leader_col_q24[col] + _R24) >> 24)
                col += 1
            st.w[row] = sat32(((st.tip_model[row] - st.target[row]) * cfg.leader_inv_len_q24
                               + _R24) >> 24)
            row += 1
        dls3_solve_q24(st.jn, cfg.leader_lam_sq_q30, st.w, st.y)
        row = 0
        while row < 3:
            st.ik_out[row] = sat32((st.y[row] * cfg.leader_out_q24[row] + _R24) >> 24)
            row += 1
        nk = (st.ik_out[0] * cfg.arm_len_q24 + _R24) >> 24
        ns = (st.ik_out[2] * cfg.inv_len_q24 + _R24) >> 24
        norm = isqrt_u64(nk * nk + st.ik_out[1] * st.ik_out[1] + ns * ns)
        if norm > cfg.plan_step_q24:
            scale = div_q(cfg.plan_step_q24, norm, 24)
            row = 0
            while row < 3:
                st.ik_out[row] = (st.ik_out[row] * scale + _R24) >> 24
                row += 1
        q[0] = clamp(q[0] - st.ik_out[0], -cfg.k_max_q24, cfg.k_max_q24)
        q[1] = clamp(q[1] - st.ik_out[1], -PI_Q24, PI_Q24)
        q[2] = clamp(q[2] - st.ik_out[2], cfg.s_min_q24, cfg.s_max_q24)
        it += 1
    _family_model(cfg, st, q[0], q[1], q[2])
    return _model_residual_sq(st)


def plan_leader(cfg: AgentConfig, st: AgentState) -> None:
    """Planned leader (cfg.plan, Consensus/Bipartite): the model-only solve -> st.q_star.

    Multi-start: from the own measured q and from PLAN_SEEDS bends [1/(N L), pi m / 4 - pi, L]
    (m = 0 .. 7), each descended by _plan_descend; keeps the q of least model residual (the
    first one on a tie); a Bipartite plan chained at the flanges then takes the branch
    nearest the own phi (_nearest_branch). Runs once when phase 1 is armed: PLAN_ITERS
    (PLAN_SEEDS + 1) family evaluations in one period (docs/control_laws.md, "planned
    leader").
    """
    best = -1
    m = -1
    while m < PLAN_SEEDS:
        if m < 0:
            st.q_iter[0] = st.q_meas[0]
            st.q_iter[1] = st.q_meas[1]
            st.q_iter[2] = st.q_meas[2]
        else:
            st.q_iter[0] = cfg.plan_k0_q24
            st.q_iter[1] = ((PI_Q24 * m) >> 2) - PI_Q24
            st.q_iter[2] = cfg.module_len_q24
        res = _plan_descend(cfg, st)
        if best < 0 or res < best:
            best = res
            st.q_star[0] = st.q_iter[0]
            st.q_star[1] = st.q_iter[1]
            st.q_star[2] = st.q_iter[2]
        m += 1
    if cfg.flange and st.strategy == STRATEGY_BIPARTITE:
        _nearest_branch(st)


def _nearest_branch(st: AgentState) -> None:
    """A Bipartite plan chained at the flanges on the branch nearest the leader's own phi.

    In the flange frames (k, phi) and (-k, phi + pi) are one module shape, and the family
    (k, phi), (-k, -phi) maps onto itself under that change, so both q* reach the target with
    the same arm. They differ on the way there: phase 1 sweeps phi from q_0 to q*, and at
    phi = +-pi/2 the family is a planar arc whose bends add up at the base, at 0 and pi an
    S whose bends cancel. With d = wrap(phi* - phi_N), |wrap(d + pi)| = pi - |d|: q* flips
    when 2 |d| > pi, so the sweep is at most pi/2 (docs/dynamic_control.md, "Bipartite
    plans on the nearest branch"). Q24 rad, Q24 1/m; phi* stays in (-pi, pi].
    """
    d = wrap_angle_q24(st.q_star[1] - st.q_meas[1])
    if 2 * abs_sat(d) > PI_Q24:
        st.q_star[0] = sat32(-st.q_star[0])
        st.q_star[1] = wrap_angle_q24(st.q_star[1] + PI_Q24)


def leader_phase1(cfg: AgentConfig, st: AgentState) -> int:
    """Leader phase 1: 1 and st.q_dot = g (q* - q_N) while it runs, else 0 (phase 2 = law).

    g = K for the planner, c for the Formation warm start (its followers' branches do not
    depend on the path, so the leader may move as fast as they follow).

    q*: for Formation the leader's own reference configuration IK_pos(p_ref_N) nearest
    phi = 0 (warm start, default law, needs its reference), and for a flange Formation
    leader with the min-jerk path the solution of the flange chain's model from there
    (_plan_descend once, when armed: the references' configuration puts that chain's tip
    0.2-0.5 m off the target on a long arm, and phase 2 would start with that error, a jump
    in the leader's rate); for Consensus/Bipartite with
    cfg.plan the planner's solution (plan_leader, solved when armed); otherwise no phase 1.
    It ends (for good, until re-armed) once |(q* - q_N) (N L, 1, 1/L)| <= WARM_DONE and the
    tracker is within WARM_SETTLE_M of the family model's tip at q_N or q_N has stayed
    within WARM_DONE for WARM_DWELL_S.
    """
    if not st.warm:
        return 0
    own = 3 * (cfg.modules - 1)
    if st.strategy == STRATEGY_FORMATION:
        if not st.p_ref_fresh[cfg.modules - 1]:
            return 0
        planned = cfg.flange and cfg.plan_steps
        if st.warm == 2 or not planned:
            st.ik_in[0] = st.p_ref[own]
            st.ik_in[1] = st.p_ref[own + 1]
            st.ik_in[2] = st.p_ref[own + 2]
            cc_ik_position_q24(st.ik_in, 0, st.q_star)
        if st.warm == 2 and planned:  # the flange chain's q*, from the reference's
            st.q_iter[0] = st.q_star[0]
            st.q_iter[1] = st.q_star[1]
            st.q_iter[2] = st.q_star[2]
            _plan_descend(cfg, st)
            st.q_star[0] = st.q_iter[0]
            st.q_star[1] = st.q_iter[1]
            st.q_star[2] = st.q_iter[2]
        if st.warm == 2 and cfg.plan_steps:  # the min-jerk path starts here
            st.q_start[0] = st.q_meas[0]
            st.q_start[1] = st.q_meas[1]
            st.q_start[2] = st.q_meas[2]
            st.plan_count = 0
    elif not cfg.plan:
        st.warm = 0
        return 0
    elif st.warm == 2:
        plan_leader(cfg, st)
        if cfg.plan_steps:  # the min-jerk path starts here
            st.q_start[0] = st.q_meas[0]
            st.q_start[1] = st.q_meas[1]
            st.q_start[2] = st.q_meas[2]
            st.plan_count = 0
    st.warm = 1
    q = st.q_meas
    _family_model(cfg, st, q[0], q[1], q[2])
    nk = (cfg.arm_len_q24 * (st.q_star[0] - q[0]) + _R24) >> 24
    nphi = wrap_angle_q24(st.q_star[1] - q[1])
    ns = (cfg.inv_len_q24 * (st.q_star[2] - q[2]) + _R24) >> 24
    dist_sq = nk * nk + nphi * nphi + ns * ns
    mx = st.tip[0] - st.tip_model[0]
    my = st.tip[1] - st.tip_model[1]
    mz = st.tip[2] - st.tip_model[2]
    miss_sq = mx * mx + my * my + mz * mz
    near = dist_sq <= cfg.warm_done_sq
    if cfg.plan_steps and 0 <= st.plan_count < cfg.plan_steps:
        near = False  # the min-jerk path runs to its end
    settled = miss_sq <= cfg.warm_settle_sq or st.warm_count >= cfg.warm_steps
    if near and settled:
        st.warm = 0
        return 0
    st.warm_count = st.warm_count + 1 if near else 0
    if cfg.plan_steps:
        _min_jerk_rates(cfg, st)
    elif st.strategy == STRATEGY_FORMATION:
        _toward_q_star(st, cfg.coupling_q24)
    else:
        _toward_q_star(st, cfg.leader_gain_q24)
    return 1


def agent_step(cfg: AgentConfig, st: AgentState) -> None:
    """One kinematic period: st.q_meas and received data -> st.q_dot, st.q_cmd (module doc).

    The leader term enters only while the tracker and the target are fresh; without them the
    leader keeps following the consensus (it 'holds' its correction).
    """
    cc_tip_q24(st.q_meas[0], st.q_meas[1], st.q_meas[2], st.p_own)
    collaborative_velocity(cfg, st)
    leader = 1 if (cfg.is_leader and st.tip_fresh and st.target_fresh) else 0
    st.leader_active = leader
    st.free[0] = 1
    st.free[1] = 1
    st.free[2] = 1
    formation = st.strategy == STRATEGY_FORMATION
    if cfg.law == LAW_PAPER:
        paper_rates(cfg, st, leader)
    elif formation and not cfg.is_leader:
        formation_follower_rates(cfg, st)
        limit_rates(cfg, st)
    elif cfg.follower_ik and not cfg.is_leader:
        consensus_ik_rates(cfg, st)
        limit_rates(cfg, st)
    else:
        if cfg.is_leader:
            _rearm_warm_start(cfg, st)
            if cfg.bias_w_q24:
                update_tip_bias(cfg, st)
        if not (leader and leader_phase1(cfg, st)):
            default_rates(cfg, st, leader)
            if _pushed_out(cfg, st):
                default_rates(cfg, st, leader)
        limit_rates(cfg, st)
    integrate(cfg, st)


def _check_positive(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name}: expected a number, got {value!r}")
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name}: must be finite and > 0, got {value!r}")
