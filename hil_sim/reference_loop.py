"""Kinematic closed-loop simulator (float64): N agents, no plant dynamics, no bus.

Each kinematic period dt every module computes qdot_i with ``host.reference.laws.law_rates``
from its measured q_i, the neighbours' tip positions it last received, and (leader) the
tracker's world tip pose; then commands q_cmd += dt qdot, clamped to the configuration box.
Optional non-idealities: a first-order lag of the achieved q behind q_cmd (time constant
``lag_tau`` [s]) and i.i.d. loss of each received neighbour frame (``loss``; the receiver holds
the last value). This is the float reference the firmware's closed loop is compared with.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike

from firmware import params
from firmware.commands import LAW_NAMES
from hil_sim.settling import settle_time
from host.reference.kinematics import F64, chain, chain_frames, kinematics, position, wrap_angle
from host.reference.laws import (
    LawConfig,
    TipBias,
    branch_hints,
    clamp_configuration,
    default_config,
    family_model,
    formation_ramp_fraction,
    formation_warm_start,
    law_rates,
    min_jerk_leader_rate,
    paper_config,
    plan_chain_tip,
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


def _target_and_formation(target: ArrayLike, strategy: str, p_ref: ArrayLike | None, n: int
                          ) -> tuple[F64, F64 | None, F64 | None, F64]:
    """(target (3,) [m], Formation's references p_ref (N, 3) [m] and z_ij = p_ref_i - p_ref_j
    (N, N, 3), or None for the other strategies, the branch hints (N,)) of a run; ValueError
    naming a bad target or p_ref."""
    tgt = np.asarray(target, dtype=np.float64)
    if tgt.shape != (3,) or not np.all(np.isfinite(tgt)):
        raise ValueError(f"target must be 3 finite values, got {target!r}")
    if strategy != "formation":
        return tgt, None, None, np.zeros(n)
    if p_ref is None:
        raise ValueError("p_ref must be given for strategy 'formation'")
    pr = np.asarray(p_ref, dtype=np.float64)
    if pr.shape != (n, 3):
        raise ValueError(f"p_ref must have shape ({n}, 3), got {pr.shape}")
    return tgt, pr, pr[:, None, :] - pr[None, :, :], branch_hints(pr)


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
    tgt, pr, z, hints = _target_and_formation(target, strategy, p_ref, n)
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


#: the consensus coupling c [1/s] of the plant loop's default kinematic layer (the laws'
#: default is 5/s): with c = 5/s the followers' plans excite the hanging 8-module arm's
#: first mode (0.6 Hz) and the leader's loop through the tracker does not settle in 20 s
PLANT_COUPLING: float = 2.0
#: the long-arm options of the firmware's gravity law (firmware/node.py
#: GRAVITY_AGENT_DEFAULTS, GRAVITY_LONG_ARM_DEFAULTS from LONG_ARM_N modules)
PLAN_S_PER_MODULE: float = 0.75
TIP_BIAS_TAU_S: float = 2.0
LONG_ARM_N: int = 10


def plant_law_config(strategy: str, n: int) -> LawConfig:
    """The plant loop's default kinematic layer for n modules, the firmware's with the gravity
    law: the flange family model, coupling PLANT_COUPLING, the min-jerk planned leader, the
    followers in configuration space and, from LONG_ARM_N modules, the leader's tip bias."""
    return replace(default_config(strategy), family_frames="flange", coupling=PLANT_COUPLING,
                   plan_s_per_module=PLAN_S_PER_MODULE, follower_ik=True,
                   tip_bias_tau_s=TIP_BIAS_TAU_S if n >= LONG_ARM_N else 0.0)


@dataclass
class PlantLoopResult:
    """Outcome of a float reference run with the plant: t [s] (every kinematic period), tip
    error [m], the plant's CC fit q (steps, N, 3) in the flange frames, the plans q_cmd
    (steps, N, 3), the chamber pressures [Pa] at the end, saturated steps per module."""

    t: F64
    err: F64
    q: F64
    q_cmd: F64
    pressures: F64
    saturated_steps: F64

    @property
    def final_error(self) -> float:
        """Tip error [m] at the end of the run."""
        return float(self.err[-1])

    def time_to(self, tol: float) -> float:
        """First time [s] after which the error stays below tol [m]; inf if never."""
        return settle_time(self.t, self.err, tol)


def _planned_gravity(u_own: F64, u_bus: F64, g0: F64) -> tuple[F64, F64]:
    """Every module's gravity feed-forward inputs, from its own plan u_own[i] and the strains
    u_bus (N, 3) reconstructed from the tips the bus carries: the gravity vector in each
    module's base flange frame along the chain of the proximal modules' tips (N, 3) [m/s^2],
    from g0 in {S_0} (the base module's IMU), and G_i (N, 3, 3) with the distal first moment
    from the distal modules' tips (``host.reference.dynamics``)."""
    from host.reference import dynamics

    mass = dynamics.module_mass()
    rot, _, _ = dynamics.strain_geometry(u_bus)
    n = u_bus.shape[0]
    g_b = np.empty((n, 3))
    g = np.asarray(g0, dtype=np.float64).copy()
    for i in range(n):
        g_b[i] = g
        g = rot[i].T @ g
    h, m = dynamics.distal_moments(u_bus, mass)
    return g_b, dynamics.gravity_matrix(u_own, h[1:], m[1:], mass)


class FixedPointGravityLaw:
    """The ported fixed-point pieces (firmware/gravity_load.py, firmware/gravity_control.py)
    behind GravityLaw's interface, one instance per arm: ``feedforward`` per kinematic period,
    ``step`` per dynamic period; inputs quantised to Q24 as the firmware receives them."""

    def __init__(self, n: int, cfg: object, rate_hz: float) -> None:
        from firmware.gravity_control import GravityConfig, GravityState
        from firmware.gravity_load import GravityLoadConfig, GravityLoadState
        from host.reference import dynamics

        if not isinstance(cfg, dynamics.GravityLawConfig):
            raise ValueError(f"cfg must be a GravityLawConfig, got {type(cfg).__name__}")
        if cfg.sky_power != 0.0:
            raise ValueError("the fixed-point law has no sky_power (c is the same everywhere)")
        self.n = n
        self.cfg = GravityConfig(
            rate_hz=rate_hz, kp_scale=cfg.kp_scale, kd_s=cfg.kd_s, kd_axial_s=cfg.kd_axial_s,
            ki_per_s=cfg.ki_per_s, derivative_cutoff_hz=cfg.derivative_cutoff_hz,
            kd_sky_s=cfg.kd_sky_s, sky_cutoff_hz=cfg.sky_cutoff_hz, sky_own=cfg.sky_own,
            integral_limit_nm=cfg.integral_limit_nm, integral_limit_n=cfg.integral_limit_n)
        self.states = [GravityState() for _ in range(n)]
        self.load_cfg = [GravityLoadConfig(modules=n, index=i + 1) for i in range(n)]
        self.load_states = [GravityLoadState() for _ in range(n)]
        self.g_plan = [[0, 0, 0] for _ in range(n)]
        self.gmat = [[0] * 9 for _ in range(n)]

    @property
    def saturated_steps(self) -> F64:
        """Steps with a chamber at its limit, per module."""
        return np.array([st.saturated_steps for st in self.states], dtype=np.float64)

    def feedforward(self, u_ref: F64, p_bus: F64, g0: F64) -> None:
        """Every module's gravity_feedforward from the bus tips p_bus (N, 3) [m], its plan
        u_ref[i] and the base gravity g0 [m/s^2]."""
        from firmware.gravity_load import gravity_feedforward

        tips = _q24(p_bus)
        g0q = _q24(g0)
        for i in range(self.n):
            st = self.load_states[i]
            gravity_feedforward(self.load_cfg[i], st, tips, _q24(u_ref[i]), g0q)
            self.g_plan[i][:] = st.g_plan_q24
            self.gmat[i][:] = st.gmat_q16

    def step(self, u_ref: F64, u_meas: F64, g_imu: F64) -> F64:
        """Every module's grav_step -> absolute chamber pressures (N, 3) [Pa]."""
        from firmware.gravity_control import grav_step

        out = np.empty((self.n, 3))
        for i in range(self.n):
            st = self.states[i]
            grav_step(self.cfg, st, _q24(u_ref[i]), _q24(u_meas[i]), _q24(g_imu[i]),
                      self.g_plan[i], self.gmat[i])
            out[i] = np.array(st.pressure_kpa_q16) * (1e3 / 65536.0)
        return out


def _q24(x: ArrayLike) -> list[int]:
    """Values (any shape, flattened) -> Q24 integers."""
    return [round(float(v) * 16777216.0) for v in np.ravel(x)]


def simulate_plant_loop(
    n: int,
    strategy: str,
    target: ArrayLike,
    *,
    duration: float = 20.0,
    law_cfg: object | None = None,
    p_ref: ArrayLike | None = None,
    kinematic_dt: float = 0.01,
    dynamic_dt: float = 0.001,
    plant_kernel: str = "numpy",
    gravity: str = "hanging",
    stop_error: float = 0.0,
    leader_measured: bool = False,
    kin_cfg: LawConfig | None = None,
    imu_period_ms: int = 1,
    command_delay_ms: int = 0,
    dynamic: str = "float",
) -> PlantLoopResult:
    """The float64 reference of the whole cascade on the plant, without a bus (ideal frames).

    Plant (host/plant, GVS, 1 ms steps, pose sensors in the flange frames, ideal sensors;
    plant_kernel "numpy" or "c"; gravity "hanging" or "upright"), starting at its static
    equilibrium at the bias pressure (straight). Every kinematic period (kinematic_dt [s], a
    multiple of 1 ms) the agents run ``host.reference.laws.law_rates`` on their plans q_cmd
    (NodeConfig feedback "planned") with kin_cfg (default: ``plant_law_config``, the
    firmware's with the gravity law); the tips the
    modules broadcast are p(q_cmd), the leader's its measured tip instead if
    leader_measured (as the firmware does on the leader-star graph); the leader's tracker
    is the plant's tip pose. In the same period each module computes its gravity
    feed-forward G_i and its planned base gravity from the broadcast tips
    (``_planned_gravity``; g0 from the base module's IMU). Every dynamic period (dynamic_dt
    [s]) the gravity-compensated law (host.reference.dynamics.GravityLaw, law_cfg a
    GravityLawConfig, default its defaults) turns the plans, the measured strains and the
    IMUs into chamber pressures. Non-idealities: the IMU sample is held for imu_period_ms
    [ms] (the HIL channel sends gravity at 100 Hz: 10), the pressure command reaches the
    valves command_delay_ms [ms] late. dynamic "fixed" runs the firmware's fixed-point port
    of the law instead (FixedPointGravityLaw: firmware/gravity_load.py and
    gravity_control.py). stop_error [m]: stop once the error stayed below it for 2 s (0:
    never).
    """
    from host.plant.integrator import IntegratorParams
    from host.plant.plant import Plant, PlantConfig
    from host.plant.rod import HANGING, UPRIGHT, RodParams
    from host.plant.sensors import SensorConfig, fit_cc
    from host.reference import dynamics

    plant_dt = 0.001
    ratio_k = int(round(kinematic_dt / plant_dt))
    ratio_d = int(round(dynamic_dt / plant_dt))
    if ratio_k < 1 or ratio_d < 1 or abs(ratio_k * plant_dt - kinematic_dt) > 1e-12 or \
            abs(ratio_d * plant_dt - dynamic_dt) > 1e-12:
        raise ValueError(f"kinematic_dt and dynamic_dt must be multiples of {plant_dt} s, "
                         f"got {kinematic_dt}, {dynamic_dt}")
    if not duration > 0.0:
        raise ValueError(f"duration must be > 0, got {duration}")
    if dynamic not in ("float", "fixed"):
        raise ValueError(f"dynamic must be 'float' or 'fixed', got {dynamic!r}")
    if not isinstance(imu_period_ms, int) or imu_period_ms < 1:
        raise ValueError(f"imu_period_ms must be an integer >= 1, got {imu_period_ms!r}")
    if not isinstance(command_delay_ms, int) or command_delay_ms < 0:
        raise ValueError(f"command_delay_ms must be an integer >= 0, got {command_delay_ms!r}")
    grav = {"hanging": HANGING, "upright": UPRIGHT}.get(gravity)
    if grav is None:
        raise ValueError(f"gravity must be 'hanging' or 'upright', got {gravity!r}")
    cfg_law = law_cfg if law_cfg is not None else dynamics.GravityLawConfig()
    if not isinstance(cfg_law, dynamics.GravityLawConfig):
        raise ValueError(f"law_cfg must be a GravityLawConfig, got {type(cfg_law).__name__}")
    config = replace(kin_cfg if kin_cfg is not None else plant_law_config(strategy, n),
                     strategy=strategy)
    tgt, pr, z, hints = _target_and_formation(target, strategy, p_ref, n)
    plant = Plant(PlantConfig(n_modules=n, rod=RodParams(gravity_m_s2=grav),
                              integrator=IntegratorParams(dt_s=plant_dt),
                              sensors=SensorConfig(frames="material"), kernel=plant_kernel))
    r = plant.reset(equilibrium=True)
    phi_hint = np.zeros(n)
    q_meas = fit_cc(r.module_rot, r.module_pos, phi_hint)
    q_cmd = q_meas.copy()
    law = dynamics.GravityLaw(n, cfg_law, rate_hz=1.0 / dynamic_dt)
    fixed = FixedPointGravityLaw(n, cfg_law, 1.0 / dynamic_dt) if dynamic == "fixed" else None
    q_plan = None
    if strategy == "formation":
        q_plan = formation_warm_start(pr)
    elif plans(config, n):
        q_plan, _ = plan_leader(config, n, tgt, q_cmd[-1])
    near_steps = 0
    q_start = q_cmd[-1].copy()  # where the planned leader's min-jerk path starts
    bias = TipBias(config.tip_bias_tau_s, kinematic_dt) \
        if config.tip_bias_tau_s > 0.0 and strategy != "formation" else None
    steps = int(round(duration / plant_dt))
    hold = int(round(2.0 / kinematic_dt))
    t_hist, e_hist, q_hist, c_hist = [], [], [], []
    u_ref = dynamics.strain_from_q(q_cmd)
    g_b, gmat = _planned_gravity(u_ref, u_ref, r.imu_gravity[0])
    if fixed is not None:
        fixed.feedforward(u_ref, position(q_cmd), r.imu_gravity[0])
    p = np.full((n, 3), params.P_BIAS_PA)
    pending = deque([p] * command_delay_ms)  # commands on their way to the valves
    g_imu = r.imu_gravity
    for step in range(steps):
        if step % ratio_k == 0:
            tip = r.tracker_pos
            t_hist.append(step * plant_dt)
            e_hist.append(float(np.linalg.norm(tip - tgt)))
            q_hist.append(q_meas.copy())
            c_hist.append(q_cmd.copy())
            if stop_error > 0.0 and len(e_hist) > hold and max(e_hist[-hold:]) < stop_error:
                break
            p_bus = position(q_cmd)
            if config.graph == "star" and leader_measured:
                p_bus[-1] = r.module_pos[-1]  # the leader shares its measured tip
            p_rx = np.broadcast_to(p_bus, (n, n, 3)).copy()
            _, tip_model = family_model(config, q_cmd[-1], n, None if z is None else z[-1],
                                        hints[:-1])
            tip_used = tip
            if bias is not None:  # the leader's loop on its model (LawConfig.tip_bias_tau_s)
                bias.update(tip, plan_chain_tip(q_cmd))
                tip_used = bias.tip(tip_model)
            z_used = z
            if z is not None and config.plan_s_per_module > 0.0:
                # the followers ramp their offsets along the leader's path (the leader's
                # family model keeps the references' own)
                z_used = z.copy()
                z_used[:-1] *= formation_ramp_fraction(config, n, step * plant_dt)
            qdot = law_rates(config, q_cmd, p_rx, tip_used, r.tracker_rot, tgt, z_used, hints)
            if q_plan is not None:
                rate = None
                if config.plan_s_per_module > 0.0:
                    rate = min_jerk_leader_rate(config, q_cmd[-1], q_start, q_plan, n,
                                                step * plant_dt)
                if rate is None:
                    miss = float(np.linalg.norm(tip - tip_model))
                    rate, near = planned_leader_rate(config, q_cmd[-1], q_plan, n, miss,
                                                     near_steps, kinematic_dt)
                    near_steps = near_steps + 1 if near else 0
                if rate is None:
                    q_plan = None
                else:
                    qdot[-1] = saturate_rates(rate[None], config.rate_max)[0]
            q_cmd = clamp_configuration(config, q_cmd + kinematic_dt * qdot)
            u_ref = dynamics.strain_from_q(q_cmd)
            if fixed is not None:
                fixed.feedforward(u_ref, p_bus, r.imu_gravity[0])
            else:
                g_b, gmat = _planned_gravity(u_ref, dynamics.strain_from_tip(p_bus),
                                             r.imu_gravity[0])
        if step % ratio_d == 0:
            q_meas = fit_cc(r.module_rot, r.module_pos, q_meas[:, 1])
            u_meas = dynamics.strain_from_q(q_meas)
            p = (fixed.step(u_ref, u_meas, g_imu) if fixed is not None
                 else law.step(u_ref, u_meas, g_b, gmat, g_imu))
        pending.append(p)
        r = plant.step(pending.popleft())
        if (step + 1) % imu_period_ms == 0:
            g_imu = r.imu_gravity
    return PlantLoopResult(t=np.array(t_hist), err=np.array(e_hist), q=np.array(q_hist),
                           q_cmd=np.array(c_hist), pressures=p,
                           saturated_steps=(fixed if fixed is not None else law)
                           .saturated_steps.astype(np.float64))
