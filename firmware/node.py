"""One module's firmware: receive checks, the kinematic agent, the dynamic controller, frames.

The node is driven from outside, exactly as an MCU's interrupts and timers drive it:

    node = ModuleNode(NodeConfig(modules=5, index=2), arm_port, hil_port)
    node.on_arm_frame(can_id, dlc, data, now_us)   # CAN receive interrupt, arm bus
    node.on_hil_frame(can_id, dlc, data, now_us)   # sensor ADC / HIL channel
    node.kinematic_task(now_us)                    # 100 Hz timer: tip frame + agent step
    node.dynamic_task(now_us)                      # 1 kHz timer: IK + PID -> pressures
    node.status_task(now_us)                       # 10 Hz timer: heartbeat

``now_us`` is the node's own monotonic clock [us] (int). Every task allocates nothing.

States (firmware/frames.py STATE_*): INIT until the first valid sensor sample (then the
command is resynchronised to the measured configuration: a restarted node rejoins without a
jump); STOPPED (host mode STOP or no host command yet: chambers at the bias pressure);
RUNNING (mode START: the laws run); HOLD (mode HOLD, or the host command went stale: the
configuration reference is frozen, the dynamic loop keeps holding it); FAULT (the sensor went
stale: the last pressure command is kept, nothing integrates, until fresh samples return;
a fault shorter than ``resync_after_ms`` resumes where it stopped, a longer one first
resynchronises the command to the measurement, as at start).
A leader whose tracker or target is stale leaves its correction out (it holds the tip where
the consensus takes it) and raises TRACKER_STALE; a stale neighbour is left out of the law and
counted in the status frame. Sensor samples that fail a plausibility check (quaternion not of
unit norm, chord beyond 2 s_max) are rejected and counted like malformed frames.

Contexts and what each owns (the C twin, firmware/c/node.c, runs them as interrupts: the CAN
receive interrupt preempts both tasks, the 1 kHz dynamic task preempts the 100 Hz kinematic
task, and the status task runs at the kinematic task's priority; docs/porting.md):

- receive (``on_arm_frame``, ``on_hil_frame``): the receive checkers' slots (each behind its
  sequence number, read with ``copy_slot``), the commanded mode, strategy and graph
  (``cmd_*``, behind ``cmd_seq``), the adopted target (``target_seq``) and references
  (``ref_seq``), FAULT_CONFIG (``flags_rx``), its own scratch ``fx_rx``;
- dynamic task: the dynamic state, gravity, the pressure frame, ``fx_dyn``;
- kinematic and status tasks: the agent state (strategy and graph copied from ``cmd_*`` at the
  start of each period), the tip and status frames, ``flags_kin``, ``fx_kin``, and the
  configuration reference ``u_ref``, double-buffered: the task writes the back buffer and then
  flips ``u_ref_front`` (one word), the dynamic task reads the front one; with the gravity
  law (``NodeConfig.dynamic_law``) also ``grav`` (GravityFeed: every module's tip, the O(N)
  feed-forward, and its g_plan and G, published with u_ref under the same front index);
- the measurement (``_measure``: pose sample -> q_meas, u_meas, FAULT_SENSOR in ``flags_meas``)
  is run by whichever task first sees a new sample, with the dynamic task masked (a critical
  section of the C port); the kinematic task copies what it uses (``kin_pose_p``,
  ``kin_q_meas``) inside it. A resynchronisation asks the dynamic task to clear its state
  (``dyn_reset_request``) instead of clearing it from the kinematic task.
- latched flags cross contexts as counters: PRESSURE_SATURATED while the dynamic state's
  ``saturated_steps`` differs from what the last heartbeat saw, LOOP_OVERRUN likewise for
  ``overruns``.

In Python every context runs to completion in one thread, so nothing is ever torn here; the
ownership is what makes the C twin safe, and the two stay one design.

HostCommand is acted on at once when its CommandCheck (a CRC-16 over its values) matches;
HostTarget and FormationRef_i take effect once two consecutive frames of their ID carry the
same values (firmware/command_guard.py): a corrupted frame that passes the 8-bit CRC is not
acted on. A confirmed target beyond the arm's reach (N s_max from the
base) or further from the adopted one than ``target_step_max_m`` per host period since that
one was last sent, and a confirmed reference tip
further than s_max from its module's base, are rejected and counted with the rejected frames.
"""

from __future__ import annotations

import math

from firmware import commands, frames, params
from firmware.agent import (
    FAMILY_FRAMES,
    PLAN_AUTO_N,
    AgentConfig,
    AgentState,
    FlangeAgentConfig,
    agent_step,
    edge_weight_q24,
    next_neighbour,
)
from firmware.cc_kinematics import cc_ik_q24, cc_tip_q24
from firmware.codec import TxFrame
from firmware.command_guard import (
    adopt_pending,
    confirm_raw,
    drop_pending,
    guard_state,
    matches_adopted,
    target_plausible_q24,
)
from firmware.dynamic_control import DynamicConfig, DynamicState, cc_strain_q24, dyn_step
from firmware.e2e import command_check
from firmware.fixmath import isqrt_u64, q24_from_float
from firmware.gravity_control import GravityConfig, GravityState, grav_step
from firmware.gravity_load import (
    GravityLoadConfig,
    GravityLoadState,
    gravity_feedforward,
    plan_chain_tip,
)
from firmware.linalg3 import quat_xyz_to_rot_q30
from firmware.port import TxPort
from firmware.rx_check import RxChecker

FAULT_NEIGHBOUR_STALE = 1 << 0
FAULT_TRACKER_STALE = 1 << 1
FAULT_COMMAND_STALE = 1 << 2
FAULT_LOOP_OVERRUN = 1 << 3
FAULT_PRESSURE_SATURATED = 1 << 4
FAULT_TIP_SATURATED = 1 << 5
FAULT_SENSOR = 1 << 6
FAULT_CONFIG = 1 << 7

#: the dynamic laws a node runs (NodeConfig.dynamic_law): eq. (14) as in the paper, or the
#: gravity-compensated law of issue 18 (docs/dynamic_control.md, "Long arms")
DYNAMIC_LAWS: tuple[str, ...] = ("eq14", "gravity")
#: the arm's mounting, i.e. the gravity g0 in the base frame {S_0} the gravity law assumes
#: (until module 1's base IMU is broadcast; docs/dynamic_control.md, "Porting", item 5)
MOUNTINGS: dict[str, float] = {"hanging": 1.0, "upright": -1.0, "none": 0.0}
#: the kinematic options the gravity law brings (a physical long arm, docs/dynamic_control.md):
#: the leader's family model chained at the flanges, a consensus coupling [1/s] that does not
#: excite the hanging arm's first mode and the followers in configuration space; [agent]
#: settings override them
GRAVITY_AGENT_DEFAULTS: dict[str, object] = {"family_frames": "flange", "coupling": 2.0,
                                             "follower_ik": True}
#: ... and from LONG_ARM_N modules on the leader's phase 1 (plan or Formation warm start)
#: along the min-jerk path, and its loop on its model with the tip bias (below that the
#: tracker loop is stable and faster: docs/dynamic_control.md, "The kinematic layer on 12 and
#: 16 modules")
GRAVITY_LONG_ARM_DEFAULTS: dict[str, object] = {"plan_s_per_module": 0.75,
                                                "tip_bias_tau_s": 2.0}
LONG_ARM_N: int = PLAN_AUTO_N


class NodeConfig:
    """Configuration of one module's firmware (floats converted by the parts at init)."""

    def __init__(
        self,
        *,
        modules: int,
        index: int,
        fd: bool = False,
        kinematic_hz: float = 100.0,
        agent: dict | None = None,
        dynamic: dict | None = None,
        timeouts_us: dict[int, int] | None = None,
        feedback: str = "planned",
        resync_after_ms: float = 200.0,
        target_step_max_m: float = commands.TARGET_STEP_MAX_M,
        boot_count: int = 0,
        hot_join: bool = False,
        dynamic_law: str = "eq14",
        gravity: dict | None = None,
        mounting: str = "hanging",
    ) -> None:
        """feedback: "planned" (default) runs the laws on the commanded configuration q_bar,
        the kinematic layer planning the dynamic layer's reference as in the paper's SoRoSim
        validation, and shares p(q_bar); only the leader's tracker error closes the loop
        through the real arm. "measured" runs them on the sensed q and shares the measured
        local tip (the consensus then sees the dynamic layer's lag). resync_after_ms [ms]:
        a sensor fault at least this long resynchronises the command to the measurement when
        samples return (shorter ones resume the plan and keep the integrators: the pressures
        were held meanwhile, so the arm stayed near its plan). target_step_max_m [m]: a new
        target further than this from the adopted one is rejected (the host ramps).
        boot_count: this power-on's number, as the boot code read and stepped it in
        non-volatile memory (sent as ModuleStatus.BootCount, mod 16); a topology change keeps
        it (no restart). hot_join: the module powers on into a running arm (an added or a
        replacement module): until its first RUNNING period it sends no pressure command, so
        its valves keep what they hold (instead of the bias: no pressure step on joining).
        dynamic_law: "eq14" (default, the paper's (14): ``dynamic`` are its DynamicConfig
        settings) or "gravity" (the gravity-compensated law, firmware/gravity_load.py once per
        kinematic period and firmware/gravity_control.py at the dynamic rate; ``gravity`` are
        its GravityConfig settings, ``dynamic``'s rate_hz its rate). The gravity law also
        sets the agent's GRAVITY_AGENT_DEFAULTS (``agent`` overrides them) and makes the
        leader share its planned tip on the leader-star graph (with eq. (14) it shares its
        measured one). mounting: "hanging", "upright" or "none", the gravity g0 in {S_0} that
        the gravity law chains along the plan (+-g or 0 along z). ``agent`` holds AgentConfig's
        settings and family_frames, the frames of the leader's family model: "convention"
        (default) or "flange" (agent.FlangeAgentConfig, the physical arm's flange chain)."""
        if feedback not in ("planned", "measured"):
            raise ValueError(f"feedback: must be 'planned' or 'measured', got {feedback!r}")
        self.planned = feedback == "planned"
        _check_positive("kinematic_hz", kinematic_hz)
        _check_positive("resync_after_ms", resync_after_ms)
        _check_positive("target_step_max_m", target_step_max_m)
        if isinstance(boot_count, bool) or not isinstance(boot_count, int) or boot_count < 0:
            raise ValueError(f"boot_count: must be an integer >= 0, got {boot_count!r}")
        self.boot_count = boot_count
        if not isinstance(hot_join, bool):
            raise ValueError(f"hot_join: must be true or false, got {hot_join!r}")
        self.hot_join = hot_join
        if dynamic_law not in DYNAMIC_LAWS:
            raise ValueError(f"dynamic_law: must be one of {DYNAMIC_LAWS}, got {dynamic_law!r}")
        if mounting not in MOUNTINGS:
            raise ValueError(f"mounting: must be one of {tuple(MOUNTINGS)}, got {mounting!r}")
        if gravity and dynamic_law != "gravity":
            raise ValueError(f"gravity: settings of the gravity law, but dynamic_law is "
                             f"{dynamic_law!r}")
        #: 1 if the gravity-compensated law runs (0: eq. (14))
        self.gravity_law = 1 if dynamic_law == "gravity" else 0
        #: everything but N, for the configuration of another topology (for_modules)
        self.options = dict(index=index, fd=fd, kinematic_hz=kinematic_hz, agent=agent,
                            dynamic=dynamic, timeouts_us=timeouts_us, feedback=feedback,
                            resync_after_ms=resync_after_ms,
                            target_step_max_m=target_step_max_m, boot_count=boot_count,
                            hot_join=hot_join, dynamic_law=dynamic_law, gravity=gravity,
                            mounting=mounting)
        self.resync_after_us = int(resync_after_ms * 1000)
        self.target_step_max_q24 = round(target_step_max_m * (1 << 24))
        defaults = GRAVITY_AGENT_DEFAULTS if self.gravity_law else {}
        if self.gravity_law and modules >= LONG_ARM_N:
            defaults = defaults | GRAVITY_LONG_ARM_DEFAULTS
        agent_options = defaults | (agent or {})
        family_frames = agent_options.pop("family_frames", FAMILY_FRAMES[0])
        if family_frames not in FAMILY_FRAMES:
            raise ValueError(f"agent.family_frames: must be one of {FAMILY_FRAMES}, "
                             f"got {family_frames!r}")
        if not self.gravity_law and agent_options.get("tip_bias_tau_s", 0.0):
            raise ValueError("agent.tip_bias_tau_s: needs dynamic_law 'gravity' (the leader "
                             "chains every module's broadcast tip, which only the gravity law "
                             "gathers), got dynamic_law 'eq14'")
        agent_cls = FlangeAgentConfig if family_frames == "flange" else AgentConfig
        self.agent = agent_cls(modules=modules, index=index, rate_hz=kinematic_hz,
                               **agent_options)
        self.dynamic = DynamicConfig(modules=modules, index=index, **(dynamic or {}))
        #: the gravity law's 1 kHz step and kinematic-period feed-forward (None: eq. (14))
        self.grav: GravityConfig | None = None
        self.grav_load: GravityLoadConfig | None = None
        if self.gravity_law:
            self.grav = GravityConfig(rate_hz=(dynamic or {}).get("rate_hz", 1000.0),
                                      **(gravity or {}))
            self.grav_load = GravityLoadConfig(modules=modules, index=index)
        #: g0, the gravity in {S_0} [Q24 m/s^2] of the mounting
        self.g0_q24 = [0, 0, q24_from_float(MOUNTINGS[mounting] * params.GRAVITY_M_S2,
                                            "mounting")]
        self.modules = modules
        self.index = index
        self.fd = fd
        # a neighbour's tip is stale after two missed kinematic periods (one lost frame is
        # tolerated; a dropped node is flagged within three periods)
        tip_timeout = int(2_000_000 / kinematic_hz)
        self.timeouts_us = {frames.KIND_MODULE_TIP: tip_timeout, **(timeouts_us or {})}
        self.chord_max_q24 = 2 * self.agent.s_max_q24
        self.reach_q24 = modules * self.agent.s_max_q24  #: no tip is further from the base

    def for_modules(self, modules: int) -> NodeConfig:
        """This module's configuration in an arm of ``modules`` modules (same index and
        options): Gamma_i = N - i, the role and the leader's scalings follow N."""
        return NodeConfig(modules=modules, **self.options)


class GravityFeed:
    """The gravity law's kinematic-period data of one node (sized for N modules at init): the
    local tips every module broadcasts (3 N, Q24 m, module order; held while a frame is late;
    straight modules until the first arrive), the feed-forward's scratch, and its outputs
    g_plan (Q24 m/s^2) and G (row-major, Q16 kg m / kg), double-buffered with u_ref (the
    same front index ``u_ref_front`` publishes all three)."""

    __slots__ = ("tips_q24", "load", "g_plan_buf", "gmat_buf")

    def __init__(self, modules: int, length_q24: int) -> None:
        self.tips_q24 = [0] * (3 * modules)
        j = 0
        while j < modules:
            self.tips_q24[3 * j + 2] = length_q24
            j += 1
        self.load = GravityLoadState()
        self.g_plan_buf = ([0, 0, 0], [0, 0, 0])
        self.gmat_buf = ([0] * 9, [0] * 9)


class ModuleNode:
    """The firmware of module ``cfg.index`` (see the module docstring)."""

    def __init__(self, cfg: NodeConfig, arm_port: TxPort, hil_port: TxPort) -> None:
        n = cfg.modules
        i = cfg.index
        me = frames.module_node(i)
        self.cfg = cfg
        self.arm_port = arm_port
        self.hil_port = hil_port
        arm = frames.arm_bus(n, fd=cfg.fd)
        hil = frames.hil_bus(n)
        self.arm_rx = RxChecker(arm, me, timeouts_us=cfg.timeouts_us)
        self.hil_rx = RxChecker(hil, me, timeouts_us=cfg.timeouts_us)
        by_name = {f.name: f for f in arm.frames}
        hil_by_name = {f.name: f for f in hil.frames}
        self.tx_tip = TxFrame(by_name[f"ModuleTip_{i:02d}"])
        self.tx_status = TxFrame(by_name[f"ModuleStatus_{i:02d}"])
        self.tx_pressure = TxFrame(hil_by_name[f"HilPressureCmd_{i:02d}"])
        self.tip_fx = [0] * self.tx_tip.codec.n_signals
        self.status_raw = [0] * self.tx_status.codec.n_signals
        self.pressure_fx = [0] * self.tx_pressure.codec.n_signals
        # decoded fixed-point values of one received frame: one buffer per context
        self.fx_rx = [0] * 8
        self.fx_kin = [0] * 8
        self.fx_dyn = [0] * 8
        self.raw_kin = [0] * 8  # a received slot's raw values, copied by the task (copy_slot)
        self.raw_dyn = [0] * 8
        # receive slots (-1: this node does not receive that frame)
        self.slot_command = self.arm_rx.slot_of(frames.KIND_HOST_COMMAND)
        self.slot_target = self.arm_rx.slot_of(frames.KIND_HOST_TARGET)
        self.slot_tracker_pos = self.arm_rx.slot_of(frames.KIND_TRACKER_POSITION)
        self.slot_tracker_rot = self.arm_rx.slot_of(frames.KIND_TRACKER_ORIENTATION)
        self.slot_tip = [self.arm_rx.slot_of(frames.KIND_MODULE_TIP, j) for j in range(1, n + 1)]
        self.slot_ref = [self.arm_rx.slot_of(frames.KIND_FORMATION_REF, j)
                         for j in range(1, n + 1)]
        self.slot_pose_pos = self.hil_rx.slot_of(frames.KIND_HIL_TIP_POSITION, i)
        self.slot_pose_rot = self.hil_rx.slot_of(frames.KIND_HIL_TIP_ORIENTATION, i)
        self.slot_gravity = self.hil_rx.slot_of(frames.KIND_HIL_GRAVITY, i)
        # module -> slot of its tip frame, in agent order (0-based module j - 1)
        self.agent = AgentState(n)
        # the dynamic law's state: eq. (14)'s, or the gravity law's (both reset() and count
        # saturated_steps) with its kinematic-period feed-forward (grav, None for eq. (14))
        self.dyn: DynamicState | GravityState = GravityState() if cfg.gravity_law \
            else DynamicState()
        self.grav: GravityFeed | None = GravityFeed(n, cfg.agent.module_len_q24) \
            if cfg.gravity_law else None
        self.state = frames.STATE_INIT
        # the host's command as received (receive context), published under cmd_seq
        self.mode = commands.MODE_STOP
        self.cmd_strategy = self.agent.strategy
        self.cmd_graph = self.agent.graph
        self.cmd_seq = 0
        self.flags_rx = 0  # FAULT_CONFIG
        self.flags_meas = 0  # FAULT_SENSOR
        self.flags_kin = 0  # NEIGHBOUR_STALE, TRACKER_STALE, COMMAND_STALE, TIP_SATURATED
        self.sensor_rejected = 0
        self.overruns = 0
        self.overruns_seen = 0  # overruns at the last heartbeat
        self.saturated_seen = 0  # dyn.saturated_steps at the last heartbeat
        self.stale_neighbours = 0
        self.phi_hint = 0
        self.pose_p = [0, 0, 0]
        self.tip_p = [0, 0, 0]  # planned local tip (feedback "planned")
        self.pose_rot = [1 << 30, 0, 0, 0, 1 << 30, 0, 0, 0, 1 << 30]
        self.pose_counter = -1  # counter of the last sample turned into q_meas
        self.pose_measured_us = -1  # when the last sample was turned into q_meas [us]
        self.fault_since_us = 0  # when the node last entered FAULT [us]
        self.gravity = [0, 0, round(params.GRAVITY_M_S2 * (1 << 24))]
        self.q_meas = [0, 0, 0]
        self.u_meas = [0, 0, 0]
        self.kin_pose_p = [0, 0, 0]  # the kinematic task's copies of the measurement
        self.kin_q_meas = [0, 0, 0]
        self.u_ref_buf = ([0, 0, 0], [0, 0, 0])  # front: u_ref_buf[u_ref_front]
        self.u_ref_front = 0
        self.dyn_reset_request = 0
        self.tracker_counter = -1
        self.synced = 0  # 1 once q_cmd has been set from a measurement
        # confirmed commands (firmware/command_guard.py): the target, the formation reference
        # tips
        self.target_guard = guard_state(3)
        self.ref_guard = [guard_state(3) for _ in range(n)]
        self.target_q24 = [0, 0, 0]  # the adopted target [Q24 m], published under target_seq
        self.target_valid = 0
        self.target_seq = 0
        self.target_unseen = 0  # valid HostTarget frames since the adopted target was sent
        self.candidate_q24 = [0, 0, 0]
        self.ref_q24 = [0] * (3 * n)  # the adopted reference local tips [Q24 m]
        self.ref_valid = [0] * n
        self.ref_seq = [0] * n
        self.command_rejected = 0
        # the topology (HostCommand ModuleCount, TopologyVersion): the adopted version, the
        # pair seen once (receive context), and the request the kinematic task carries out
        self.topo_version = 0
        self.topo_pending = 0
        self.topo_pending_n = 0
        self.topo_pending_version = 0
        self.topo_request = 0
        self.topo_changes = 0  #: topology changes carried out since boot
        self.has_run = 0  # 1 once a kinematic period ran the laws (cfg.hot_join)

    # --- receive ---------------------------------------------------------------------------
    def on_arm_frame(self, can_id: int, dlc: int, data: bytes | bytearray, now_us: int) -> int:
        """Check and store one arm-bus frame; returns the rx_check code."""
        rx = self.arm_rx
        code = rx.receive(can_id, dlc, data, now_us)
        if code == frames.KIND_HOST_COMMAND:
            self._on_command(rx.raw[self.slot_command])
        elif code == frames.KIND_HOST_TARGET:
            self._on_target(rx.raw[self.slot_target])
        elif code == frames.KIND_FORMATION_REF:
            self._on_reference(rx.last_slot)
        return code

    def _on_command(self, raw: list[int]) -> None:
        """A valid HostCommand frame: acted on at once if its CommandCheck matches."""
        if raw[7] != command_check(raw[2], raw[3], raw[4], raw[5], self.arm_rx.slot_id[
                self.slot_command]):
            self.command_rejected += 1
            return
        self.cmd_seq += 1
        self.mode = raw[2]
        self.cmd_strategy = raw[3]
        self.cmd_graph = raw[4]
        self.cmd_seq += 1
        if raw[6] == self.topo_version:
            self.topo_pending = 0
            self.flags_rx = FAULT_CONFIG if raw[5] != self.cfg.modules else 0
            return
        # a new topology: carried out once two consecutive commands announce the same pair
        # (the version is outside CommandCheck; the confirmation guards it instead)
        self.flags_rx = 0
        if self.topo_pending and self.topo_pending_n == raw[5] and \
                self.topo_pending_version == raw[6]:
            self.topo_pending = 0
            self.topo_request = 1
            return
        self.topo_pending_n = raw[5]
        self.topo_pending_version = raw[6]
        self.topo_pending = 1

    def _on_target(self, raw: list[int]) -> None:
        """A valid HostTarget frame: confirmed, plausible targets are adopted."""
        guard = self.target_guard
        if matches_adopted(raw, 2, 3, guard):
            self.target_unseen = 0
        else:
            self.target_unseen += 1
        if not confirm_raw(raw, 2, 3, guard):
            return
        fx = self.fx_rx
        self.arm_rx.codecs[self.slot_target].to_fixed(raw, fx)
        cand = self.candidate_q24
        cand[0] = fx[2]
        cand[1] = fx[3]
        cand[2] = fx[4]
        # the target may have moved one step per host period since the adopted one was last
        # seen (a lost or rejected frame of a ramp costs no more than a step)
        step = self.cfg.target_step_max_q24 * self.target_unseen
        if not target_plausible_q24(cand, self.cfg.reach_q24, self.target_q24,
                                    self.target_valid, step):
            drop_pending(guard, 3)
            self.command_rejected += 1
            return
        adopt_pending(guard, 3)
        self.target_unseen = 0
        self.target_seq += 1
        self.target_q24[0] = cand[0]
        self.target_q24[1] = cand[1]
        self.target_q24[2] = cand[2]
        self.target_valid = 1
        self.target_seq += 1

    def _on_reference(self, slot: int) -> None:
        """A valid FormationRef_j frame: confirmed reference tips no further from the module's
        base than its longest arc (s_max) are adopted."""
        j = self.arm_rx.slot_module[slot] - 1
        guard = self.ref_guard[j]
        raw = self.arm_rx.raw[slot]
        if not confirm_raw(raw, 2, 3, guard):
            return
        fx = self.fx_rx
        self.arm_rx.codecs[slot].to_fixed(raw, fx)
        if isqrt_u64(fx[2] * fx[2] + fx[3] * fx[3] + fx[4] * fx[4]) > self.cfg.agent.s_max_q24:
            drop_pending(guard, 3)
            self.command_rejected += 1
            return
        adopt_pending(guard, 3)
        self.ref_seq[j] += 1
        self.ref_q24[3 * j] = fx[2]
        self.ref_q24[3 * j + 1] = fx[3]
        self.ref_q24[3 * j + 2] = fx[4]
        self.ref_valid[j] = 1
        self.ref_seq[j] += 1

    def on_hil_frame(self, can_id: int, dlc: int, data: bytes | bytearray, now_us: int) -> int:
        """Check and store one sensor (HIL channel) frame; returns the rx_check code."""
        return self.hil_rx.receive(can_id, dlc, data, now_us)

    # --- measurement -----------------------------------------------------------------------
    def _measure(self, now_us: int, fx: list[int], raw: list[int]) -> int:
        """Fresh, paired, plausible pose sample -> q_meas and u_meas; 1 if measured now.

        Runs with the dynamic task masked (C: a critical section of the port); ``fx`` and
        ``raw`` are the calling context's scratch."""
        rx = self.hil_rx
        pos = self.slot_pose_pos
        rot = self.slot_pose_rot
        if not (rx.fresh(pos, now_us) and rx.fresh(rot, now_us)):
            self.flags_meas = FAULT_SENSOR
            return 0
        # both halves are copied before anything is decided or stored (the receive interrupt
        # may land a frame between the copies: their counters then differ, as if it had come
        # before this call, and no half of a sample reaches the state)
        counter = rx.copy_slot(pos, raw)
        rx.codecs[pos].to_fixed(raw, fx)
        x = fx[2]
        y = fx[3]
        z = fx[4]
        if rx.copy_slot(rot, raw) != counter:
            # halves of different samples (the other half is on its way): the last paired
            # sample stands while it is no older than the pose frames' timeout
            if self.pose_measured_us >= 0 and \
                    now_us - self.pose_measured_us <= rx.slot_timeout_us[pos]:
                return 1
            return 0
        if counter == self.pose_counter:
            return 1  # already measured this sample
        self.pose_p[0] = x
        self.pose_p[1] = y
        self.pose_p[2] = z
        rx.codecs[rot].to_fixed(raw, fx)
        bad = quat_xyz_to_rot_q30(fx[2], fx[3], fx[4], self.pose_rot)
        p = self.pose_p
        chord = isqrt_u64(p[0] * p[0] + p[1] * p[1] + p[2] * p[2])
        if bad or chord > self.cfg.chord_max_q24 or p[2] <= 0:
            self.sensor_rejected += 1
            self.pose_counter = counter
            self.flags_meas = FAULT_SENSOR
            return 0
        # the branch (k, phi) / (-k, phi + pi) nearest the command, so that the agent's rates
        # (computed at q_meas) and its integrated command share one representation
        hint = self.agent.q_cmd[1] if self.synced else self.phi_hint
        cc_ik_q24(p, self.pose_rot, hint, self.q_meas)
        self.phi_hint = self.q_meas[1]
        cc_strain_q24(self.q_meas[0], self.q_meas[1], self.q_meas[2],
                      self.cfg.dynamic.inv_length_q24, self.u_meas)
        self.pose_counter = counter
        self.pose_measured_us = now_us
        self.flags_meas = 0
        if not self.synced:
            self._resync()
        return 1

    def _resync(self) -> None:
        """Command := measurement (start and restart); the dynamic task is asked to clear its
        integrators before its next step."""
        st = self.agent
        st.q_cmd[0] = self.q_meas[0]
        st.q_cmd[1] = self.q_meas[1]
        st.q_cmd[2] = self.q_meas[2]
        self._update_reference()
        self.dyn_reset_request = 1
        self.synced = 1

    def _update_reference(self) -> None:
        """u_ref of q_cmd into the back buffer, then published (one word)."""
        q = self.agent.q_cmd
        back = 1 - self.u_ref_front
        cc_strain_q24(q[0], q[1], q[2], self.cfg.dynamic.inv_length_q24, self.u_ref_buf[back])
        grav = self.grav
        if grav is not None:
            # the gravity law's feed-forward at the new plan, from the last tips received
            # (O(N): the kinematic period's, or once at a resynchronisation)
            gravity_feedforward(self.cfg.grav_load, grav.load, grav.tips_q24,
                                self.u_ref_buf[back], self.cfg.g0_q24)
            g = grav.g_plan_buf[back]
            g[0] = grav.load.g_plan_q24[0]
            g[1] = grav.load.g_plan_q24[1]
            g[2] = grav.load.g_plan_q24[2]
            gm = grav.gmat_buf[back]
            j = 0
            while j < 9:
                gm[j] = grav.load.gmat_q16[j]
                j += 1
        self.u_ref_front = back

    @property
    def u_ref(self) -> list[int]:
        """The published configuration reference (strain, Q24) the dynamic task follows."""
        return self.u_ref_buf[self.u_ref_front]

    @property
    def fault_flags(self) -> int:
        """ModuleStatus.FaultFlags: every context's flags, and the latched ones since the last
        heartbeat."""
        flags = self.flags_rx | self.flags_meas | self.flags_kin
        if self.dyn.saturated_steps != self.saturated_seen:
            flags |= FAULT_PRESSURE_SATURATED
        if self.overruns != self.overruns_seen:
            flags |= FAULT_LOOP_OVERRUN
        return flags

    # --- tasks ----------------------------------------------------------------------------
    def _take_command(self) -> int:
        """The host's strategy and graph into the agent, consistently; returns the mode."""
        while True:
            seq = self.cmd_seq
            mode = self.mode
            strategy = self.cmd_strategy
            graph = self.cmd_graph
            if seq & 1 == 0 and seq == self.cmd_seq:
                break
        self.agent.strategy = strategy
        self.agent.graph = graph
        return mode

    def kinematic_task(self, now_us: int) -> None:
        """Kinematic period: measure, send the local tip frame, run the agent."""
        if self.topo_request:
            self._change_topology()
        mode = self._take_command()
        measured = self._measure(now_us, self.fx_kin, self.raw_kin)
        j = 0
        while j < 3:  # still inside the measurement's critical section
            self.kin_pose_p[j] = self.pose_p[j]
            self.kin_q_meas[j] = self.q_meas[j]
            j += 1
        if not self.synced:
            self.state = frames.STATE_INIT
            return
        st = self.agent
        if measured and self.state != frames.STATE_RUNNING and self.state != frames.STATE_HOLD \
                and (self.state != frames.STATE_FAULT
                     or now_us - self.fault_since_us >= self.cfg.resync_after_us):
            self._resync()  # stopped or long fault: the plan starts from where the module is
        if measured:
            fx = self.tip_fx
            if self.cfg.planned:
                st.q_meas[0] = st.q_cmd[0]
                st.q_meas[1] = st.q_cmd[1]
                st.q_meas[2] = st.q_cmd[2]
            # the leader on the leader-star graph shares its measured tip with eq. (14), whose
            # leader has no integral; the gravity law's leader realises its plan and shares it
            if self.cfg.planned and not (self.cfg.agent.is_leader and not self.cfg.gravity_law
                                         and st.graph == commands.GRAPH_LEADER_STAR):
                cc_tip_q24(st.q_cmd[0], st.q_cmd[1], st.q_cmd[2], self.tip_p)
                fx[2] = self.tip_p[0]
                fx[3] = self.tip_p[1]
                fx[4] = self.tip_p[2]
            else:
                if not self.cfg.planned:
                    st.q_meas[0] = self.kin_q_meas[0]
                    st.q_meas[1] = self.kin_q_meas[1]
                    st.q_meas[2] = self.kin_q_meas[2]
                fx[2] = self.kin_pose_p[0]
                fx[3] = self.kin_pose_p[1]
                fx[4] = self.kin_pose_p[2]
            if self.tx_tip.encode(fx):
                self.flags_kin |= FAULT_TIP_SATURATED
            self.arm_port.send(self.tx_tip.can_id, self.tx_tip.buf, self.tx_tip.length)
        self._gather(now_us)
        command_fresh = self.slot_command >= 0 and self.arm_rx.fresh(self.slot_command, now_us)
        if not command_fresh:
            self.flags_kin |= FAULT_COMMAND_STALE
        else:
            self.flags_kin &= ~FAULT_COMMAND_STALE
        if not measured or self.flags_rx & FAULT_CONFIG:
            if self.state != frames.STATE_FAULT:
                self.fault_since_us = now_us
            self.state = frames.STATE_FAULT
        elif not command_fresh:
            self.state = frames.STATE_HOLD if mode == commands.MODE_START else self.state
            if self.state == frames.STATE_INIT:
                self.state = frames.STATE_STOPPED
        elif mode == commands.MODE_START:
            self.state = frames.STATE_RUNNING
            self.has_run = 1
            agent_step(self.cfg.agent, self.agent)
            self._update_reference()
        elif mode == commands.MODE_HOLD:
            self.state = frames.STATE_HOLD
        else:
            self.state = frames.STATE_STOPPED

    def _change_topology(self) -> None:
        """Carry out the announced topology (kinematic context, between two periods; this is
        a reconfiguration, not a control step, and allocates): N, Gamma_i = N - i and the role
        follow the announced N; the index, the command, the agent's plan and integration
        remainders, the received data, the tx frames' alive counters and the boot count stay.
        The integrals are rescaled so that Gamma_i K_I int(e) dt, the load they command,
        is the same before and after (no pressure step). A module whose index is beyond the
        announced N is not part of that arm: it raises FAULT_CONFIG and keeps its topology."""
        self.topo_request = 0
        n = self.topo_pending_n
        if self.cfg.index > n:
            self.flags_rx = FAULT_CONFIG
            return
        self.topo_version = self.topo_pending_version
        if n == self.cfg.modules:
            return
        old_cfg = self.cfg
        cfg = old_cfg.for_modules(n)
        me = frames.module_node(cfg.index)
        rx = RxChecker(frames.arm_bus(n, fd=cfg.fd), me, timeouts_us=cfg.timeouts_us)
        rx.carry_from(self.arm_rx)
        self.cfg = cfg
        self.arm_rx = rx
        self.slot_command = rx.slot_of(frames.KIND_HOST_COMMAND)
        self.slot_target = rx.slot_of(frames.KIND_HOST_TARGET)
        self.slot_tracker_pos = rx.slot_of(frames.KIND_TRACKER_POSITION)
        self.slot_tracker_rot = rx.slot_of(frames.KIND_TRACKER_ORIENTATION)
        self.slot_tip = [rx.slot_of(frames.KIND_MODULE_TIP, j) for j in range(1, n + 1)]
        self.slot_ref = [rx.slot_of(frames.KIND_FORMATION_REF, j) for j in range(1, n + 1)]
        self.agent = _agent_for(self.agent, n)
        keep = min(n, old_cfg.modules)
        self.ref_guard = self.ref_guard[:keep] + [guard_state(3) for _ in range(n - keep)]
        self.ref_q24 = self.ref_q24[:3 * keep] + [0] * (3 * (n - keep))
        self.ref_valid = self.ref_valid[:keep] + [0] * (n - keep)
        self.ref_seq = self.ref_seq[:keep] + [0] * (n - keep)
        if self.grav is not None:
            # the gravity law has no Gamma_i: its integrals carry over as they are; the tips
            # of the modules both arms have are kept, an added one starts straight
            grav = GravityFeed(n, cfg.agent.module_len_q24)
            grav.tips_q24[:3 * keep] = self.grav.tips_q24[:3 * keep]
            grav.g_plan_buf = self.grav.g_plan_buf
            grav.gmat_buf = self.grav.gmat_buf
            self.grav = grav
        else:
            _rescale_integrals(self.dyn, old_cfg.dynamic, cfg.dynamic)
        self.flags_rx = 0
        self.topo_changes += 1

    def _take_target(self) -> int:
        """The adopted target into the agent, consistently; returns target_valid."""
        st = self.agent
        while True:
            seq = self.target_seq
            valid = self.target_valid
            st.target[0] = self.target_q24[0]
            st.target[1] = self.target_q24[1]
            st.target[2] = self.target_q24[2]
            if seq & 1 == 0 and seq == self.target_seq:
                return valid

    def _take_reference(self, j: int) -> int:
        """Module j + 1's adopted reference into the agent, consistently; returns ref_valid."""
        st = self.agent
        while True:
            seq = self.ref_seq[j]
            valid = self.ref_valid[j]
            st.p_ref[3 * j] = self.ref_q24[3 * j]
            st.p_ref[3 * j + 1] = self.ref_q24[3 * j + 1]
            st.p_ref[3 * j + 2] = self.ref_q24[3 * j + 2]
            if seq & 1 == 0 and seq == self.ref_seq[j]:
                return valid

    def _gather_reference(self, j: int, now_us: int) -> None:
        """Module j + 1's adopted reference into the agent if its frame is fresh and valid."""
        slot = self.slot_ref[j]
        if slot >= 0 and self.arm_rx.fresh(slot, now_us) and self.ref_valid[j]:
            if self._take_reference(j):
                self.agent.p_ref_fresh[j] = 1

    def _gather_all_tips(self, now_us: int) -> None:
        """The gravity law: every other module's fresh tip into grav.tips_q24 (a late one
        keeps its last value). Every module receives every ModuleTip frame already."""
        grav = self.grav
        rx = self.arm_rx
        fx = self.fx_kin
        raw = self.raw_kin
        own = self.cfg.index - 1
        j = 0
        while j < self.cfg.modules:
            slot = self.slot_tip[j]
            if j != own and slot >= 0 and rx.fresh(slot, now_us):
                rx.copy_slot(slot, raw)
                rx.codecs[slot].to_fixed(raw, fx)
                grav.tips_q24[3 * j] = fx[2]
                grav.tips_q24[3 * j + 1] = fx[3]
                grav.tips_q24[3 * j + 2] = fx[4]
            j += 1

    def _gather(self, now_us: int) -> None:
        """Copy fresh neighbour tips, references, tracker and target into the agent (and,
        with the gravity law, every module's tip into grav.tips_q24)."""
        rx = self.arm_rx
        st = self.agent
        cfg = self.cfg
        fx = self.fx_kin
        raw = self.raw_kin
        stale = 0
        # the neighbours only (the graph's degree, not N): no law reads another module's tip
        k = next_neighbour(cfg.agent, st.graph, 0)
        while k <= cfg.modules:
            j = k - 1
            slot = self.slot_tip[j]
            fresh = 0
            if slot >= 0 and rx.fresh(slot, now_us):
                rx.copy_slot(slot, raw)
                rx.codecs[slot].to_fixed(raw, fx)
                st.nbr_p[3 * j] = fx[2]
                st.nbr_p[3 * j + 1] = fx[3]
                st.nbr_p[3 * j + 2] = fx[4]
                fresh = 1
            elif slot >= 0:
                stale += 1
            st.nbr_fresh[j] = fresh
            self._gather_reference(j, now_us)
            k = next_neighbour(cfg.agent, st.graph, k)
        # references: the leader's family model reads every module's, a follower its own
        if cfg.agent.is_leader:
            j = 0
            while j < cfg.modules - 1:
                if edge_weight_q24(cfg.agent, st.graph, j + 1) == 0:
                    self._gather_reference(j, now_us)
                j += 1
        self._gather_reference(cfg.agent.index - 1, now_us)
        if self.grav is not None:
            self._gather_all_tips(now_us)
            if cfg.agent.is_leader and cfg.agent.bias_w_q24:
                # the arm its plans describe, the own plan's tip included (agent: the bias)
                own = 3 * (cfg.modules - 1)
                cc_tip_q24(st.q_cmd[0], st.q_cmd[1], st.q_cmd[2], self.tip_p)
                self.grav.tips_q24[own] = self.tip_p[0]
                self.grav.tips_q24[own + 1] = self.tip_p[1]
                self.grav.tips_q24[own + 2] = self.tip_p[2]
                plan_chain_tip(self.grav.tips_q24, cfg.modules, self.grav.load, st.plan_tip)
                st.plan_tip_fresh = 1
        self.stale_neighbours = stale
        if stale:
            self.flags_kin |= FAULT_NEIGHBOUR_STALE
        else:
            self.flags_kin &= ~FAULT_NEIGHBOUR_STALE
        if not cfg.agent.is_leader:
            return
        st.target_fresh = 0
        if self.slot_target >= 0 and rx.fresh(self.slot_target, now_us) and self.target_valid:
            st.target_fresh = self._take_target()
        pos = self.slot_tracker_pos
        rot = self.slot_tracker_rot
        st.tip_fresh = 0
        if rx.fresh(pos, now_us) and rx.fresh(rot, now_us):
            # both halves are copied before anything is decided or stored: a tracker frame
            # that the receive interrupt lands between the two copies makes their counters
            # differ (as if it had come before this task), never half a sample in the state
            counter = rx.copy_slot(pos, raw)
            rx.codecs[pos].to_fixed(raw, fx)
            x = fx[2]
            y = fx[3]
            z = fx[4]
            if rx.copy_slot(rot, raw) == counter:
                self.tracker_counter = counter
                st.tip[0] = x
                st.tip[1] = y
                st.tip[2] = z
                rx.codecs[rot].to_fixed(raw, fx)
                if quat_xyz_to_rot_q30(fx[2], fx[3], fx[4], st.tip_rot) == 0:
                    st.tip_fresh = 1
            elif self.tracker_counter >= 0:
                st.tip_fresh = 1  # halves of different samples: the last matched pair holds
        if st.tip_fresh:
            self.flags_kin &= ~FAULT_TRACKER_STALE
        else:
            self.flags_kin |= FAULT_TRACKER_STALE

    def dynamic_task(self, now_us: int) -> None:
        """Dynamic period: measure, PID (14) -> chamber pressures on the HIL/DAC channel."""
        fx = self.fx_dyn
        if self.slot_gravity >= 0 and self.hil_rx.fresh(self.slot_gravity, now_us):
            self.hil_rx.copy_slot(self.slot_gravity, self.raw_dyn)
            self.hil_rx.codecs[self.slot_gravity].to_fixed(self.raw_dyn, fx)
            self.gravity[0] = fx[2]
            self.gravity[1] = fx[3]
            self.gravity[2] = fx[4]
        measured = self._measure(now_us, fx, self.raw_dyn)
        if self.dyn_reset_request:
            self.dyn.reset()
            self.dyn_reset_request = 0
        out = self.pressure_fx
        if not self.synced:
            return
        if self.cfg.hot_join and not self.has_run:
            self.dyn.reset()
            return  # joining a running arm: the valves keep what they hold
        if self.state == frames.STATE_STOPPED or self.state == frames.STATE_INIT:
            bias = self.cfg.dynamic.p_bias_q16
            out[2] = bias
            out[3] = bias
            out[4] = bias
            self.dyn.reset()
        elif measured:
            front = self.u_ref_front
            if self.grav is not None:
                grav_step(self.cfg.grav, self.dyn, self.u_ref_buf[front], self.u_meas,
                          self.gravity, self.grav.g_plan_buf[front], self.grav.gmat_buf[front])
            else:
                dyn_step(self.cfg.dynamic, self.dyn, self.u_ref_buf[front], self.u_meas,
                         self.gravity)
            out[2] = self.dyn.pressure_kpa_q16[0]
            out[3] = self.dyn.pressure_kpa_q16[1]
            out[4] = self.dyn.pressure_kpa_q16[2]
        # no fresh measurement: the last command is repeated (nothing integrates)
        self.tx_pressure.encode(out)
        self.hil_port.send(self.tx_pressure.can_id, self.tx_pressure.buf, self.tx_pressure.length)

    def status_task(self, now_us: int) -> None:
        """Heartbeat: state, fault flags, stale neighbours, rejected / lost / overruns."""
        raw = self.status_raw
        raw[2] = self.state
        raw[3] = self.fault_flags & 0xFF
        raw[4] = self.stale_neighbours
        raw[5] = self.arm_rx.rejected() + self.hil_rx.rejected() + self.sensor_rejected + \
            self.command_rejected
        raw[6] = self.arm_rx.lost + self.hil_rx.lost
        raw[7] = self.overruns
        raw[8] = self.cfg.boot_count
        self.tx_status.pack(raw)
        self.arm_port.send(self.tx_status.can_id, self.tx_status.buf, self.tx_status.length)
        self.flags_kin &= ~FAULT_TIP_SATURATED
        self.overruns_seen = raw[7]
        self.saturated_seen = self.dyn.saturated_steps

    def note_overrun(self) -> None:
        """Called by the runtime when a task started after its deadline."""
        self.overruns += 1


#: the agent's fields a topology change carries over as they are (the per-module arrays are
#: carried module by module; the scratch is rebuilt)
_AGENT_CARRIED: tuple[str, ...] = (
    "strategy", "graph", "q_cmd", "q_meas", "tip", "tip_rot", "tip_fresh", "target",
    "target_fresh", "q_rem", "warm", "warm_count", "seen", "q_star", "q_start", "plan_count",
    "bias", "bias_rate", "ramp_from", "ramp_d", "ramp_next",
)
_AGENT_PER_MODULE: tuple[str, ...] = ("nbr_p", "nbr_fresh", "p_ref", "p_ref_fresh")


def _agent_for(old: AgentState, modules: int) -> AgentState:
    """A copy of ``old`` sized for ``modules`` modules: the modules both arms have keep their
    data, added ones start with none (not fresh)."""
    st = AgentState(modules)
    for name in _AGENT_CARRIED:
        value = getattr(old, name)
        setattr(st, name, list(value) if isinstance(value, list) else value)
    for name in _AGENT_PER_MODULE:
        src = getattr(old, name)
        dst = getattr(st, name)
        keep = min(len(src), len(dst))
        dst[:keep] = src[:keep]
    return st


def _rescale_integrals(st: DynamicState, old: DynamicConfig, new: DynamicConfig) -> None:
    """int(e) dt per axis scaled by Gamma K_I old / new (rounded), clamped to the new bound, so
    that the integral load Gamma_i K_I int(e) dt carries across a change of Gamma_i. A module
    that becomes the leader (Gamma_N = 0) has no integral: its integral load is dropped."""
    c = 0
    while c < 3:
        if new.gamma_ki_q8[c] == 0:
            st.integral_q30[c] = 0
        else:
            num = st.integral_q30[c] * old.gamma_ki_q8[c]
            den = new.gamma_ki_q8[c]
            q = (abs(num) + den // 2) // den
            st.integral_q30[c] = max(-new.integral_limit_q30[c],
                                     min(new.integral_limit_q30[c], q if num >= 0 else -q))
        c += 1


def _check_positive(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name}: expected a number, got {value!r}")
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name}: must be finite and > 0, got {value!r}")

