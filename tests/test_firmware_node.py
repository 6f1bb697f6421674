"""One module's firmware node fed frame by frame: states, checks, counters, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from firmware import frames
from firmware.node import FAULT_NEIGHBOUR_STALE, FAULT_SENSOR, ModuleNode, NodeConfig
from host.nodes.commander import HostCommander
from host.nodes.plant_io import PlantIO
from host.nodes.tracker import TipTracker
from host.plant.sensors import SensorReadings
from host.reference.kinematics import position, rotation

N = 3
Q24 = float(1 << 24)


class CapturePort:
    """A TxPort that keeps every frame sent."""

    def __init__(self) -> None:
        self.sent: list[tuple[int, bytes]] = []

    def send(self, can_id: int, data: bytearray, length: int) -> bool:
        self.sent.append((can_id, bytes(data[:length])))
        return True

    def last(self, can_id: int) -> bytes | None:
        for cid, data in reversed(self.sent):
            if cid == can_id:
                return data
        return None


def readings(q: np.ndarray) -> SensorReadings:
    rot, pos = rotation(q), position(q)
    grav = np.tile([0.0, 0.0, 9.81], (N, 1))
    return SensorReadings(time_s=0.0, module_rot=rot, module_pos=pos, imu_gravity=grav,
                          tracker_rot=np.eye(3), tracker_pos=np.array([0.0, 0.0, 0.6]),
                          tracker_time_s=0.0, module_fresh=True, imu_fresh=True,
                          tracker_fresh=True, pressures_Pa=np.zeros((N, 3)), clamped=False)


class Rig:
    """Module `index` of a 3-module arm, with the plant I/O and host encoders around it."""

    def __init__(self, index: int = 2, hot_join: bool = False) -> None:
        self.arm = CapturePort()
        self.hil = CapturePort()
        self.node = ModuleNode(NodeConfig(modules=N, index=index, hot_join=hot_join), self.arm,
                               self.hil)
        self.io = PlantIO(N)
        self.host = HostCommander(N)
        self.tracker = TipTracker(N)
        self.now_us = 0
        self.q = np.tile([0.5, 0.3, 0.21], (N, 1))
        from firmware.codec import TxFrame

        bus = frames.arm_bus(N)
        self.tips = {j: TxFrame(next(f for f in bus.frames if f.name == f"ModuleTip_{j:02d}"))
                     for j in range(1, N + 1)}

    def sensors(self) -> None:
        r = readings(self.q)
        for f in self.io.pose_frames(r) + self.io.gravity_frames(r):
            self.node.on_hil_frame(f.can_id, f.length, f.buf, self.now_us)

    def command(self, mode: str = "start") -> None:
        self.host.set(mode=mode)
        self.host.set_target(np.array([0.05, -0.1, 0.6]))
        for f in self.host.frames():
            self.node.on_arm_frame(f.can_id, f.length, f.buf, self.now_us)

    def neighbours(self, modules=(1, 3)) -> None:
        for j in modules:
            tx = self.tips[j]
            tx.encode([0, 0, int(0.01 * Q24), int(-0.02 * Q24), int(0.2 * Q24)])
            self.node.on_arm_frame(tx.can_id, tx.length, tx.buf, self.now_us)

    def period(self, mode: str = "start") -> None:
        self.sensors()
        self.neighbours()
        self.command(mode)
        self.node.kinematic_task(self.now_us)
        self.node.dynamic_task(self.now_us)
        self.now_us += 10_000


def test_node_syncs_from_its_sensor_then_runs_and_sends_its_frames():
    rig = Rig()
    rig.node.kinematic_task(0)
    assert rig.node.state == frames.STATE_INIT  # no sensor yet: nothing sent, nothing runs
    assert rig.arm.sent == []
    for _ in range(3):
        rig.period(mode="stop")
    assert rig.node.state == frames.STATE_STOPPED
    q_cmd = np.array(rig.node.agent.q_cmd) / Q24
    assert np.allclose(q_cmd, rig.q[1], atol=2e-4)  # the plan follows the measurement (the
    # quaternion signals are 2**-16: 1.5e-5 rad)
    pressures = rig.hil.last(frames.ID_BASE_HIL_PRESSURE_CMD + 2)
    assert pressures is not None
    for _ in range(3):
        rig.period()
    assert rig.node.state == frames.STATE_RUNNING
    assert rig.arm.last(frames.ID_BASE_MODULE_TIP + 2) is not None
    assert rig.hil.last(frames.ID_BASE_HIL_PRESSURE_CMD + 2) is not None
    rig.node.status_task(rig.now_us)
    assert rig.arm.last(frames.ID_BASE_MODULE_STATUS + 2) is not None


def test_a_module_joining_a_running_arm_sends_no_pressure_before_it_runs():
    rig = Rig(hot_join=True)
    for _ in range(3):
        rig.period(mode="stop")
    assert rig.node.state == frames.STATE_STOPPED
    assert rig.hil.last(frames.ID_BASE_HIL_PRESSURE_CMD + 2) is None  # the valves hold
    rig.period()
    assert rig.node.state == frames.STATE_RUNNING
    assert rig.hil.last(frames.ID_BASE_HIL_PRESSURE_CMD + 2) is not None


def test_implausible_sensor_samples_are_rejected_counted_and_never_used():
    rig = Rig()
    for _ in range(3):
        rig.period()
    q_before = list(rig.node.q_meas)
    rig.q = np.tile([0.5, 0.3, 0.9], (N, 1))  # a 0.9 m module: beyond 2 s_max
    rig.sensors()
    rig.node.kinematic_task(rig.now_us)
    assert rig.node.sensor_rejected >= 1
    assert rig.node.q_meas == q_before
    assert rig.node.fault_flags & FAULT_SENSOR


def test_a_sample_whose_halves_arrive_apart_keeps_the_module_running():
    """Position of sample k+1 in, orientation still of sample k: the last paired sample
    stands (no FAULT, no resynchronisation of the plan) until the pose timeout."""
    rig = Rig()
    for _ in range(5):
        rig.period()
    assert rig.node.state == frames.STATE_RUNNING
    rig.sensors()  # sample k, both halves
    rig.node.dynamic_task(rig.now_us)
    q_cmd = list(rig.node.agent.q_cmd)
    position = rig.io.pose_frames(readings(rig.q))[2]  # sample k + 1: module 2's position
    assert position.can_id == frames.ID_BASE_HIL_TIP_POSITION + 2
    rig.now_us += 500
    rig.node.on_hil_frame(position.can_id, position.length, position.buf, rig.now_us)
    rig.neighbours()
    rig.command()
    rig.now_us += 500
    rig.node.kinematic_task(rig.now_us)
    assert rig.node.state == frames.STATE_RUNNING
    assert not rig.node.fault_flags & FAULT_SENSOR
    moved = np.abs(np.array(rig.node.agent.q_cmd) - np.array(q_cmd)) / Q24
    assert moved.max() < 0.05  # the agent stepped on from its plan, not reset to a new sync
    # the other half never comes: once the last pair is older than the pose timeout, FAULT
    rig.now_us += rig.node.hil_rx.slot_timeout_us[rig.node.slot_pose_pos] + 1
    rig.node.kinematic_task(rig.now_us)
    assert rig.node.state == frames.STATE_FAULT


def _sensor_gap(rig: Rig, gap_us: int) -> None:
    """No sensor frame for gap_us (kinematic ticks every 10 ms see the fault)."""
    end = rig.now_us + gap_us
    while rig.now_us < end:
        rig.neighbours()
        rig.command()
        rig.node.kinematic_task(rig.now_us)
        rig.node.dynamic_task(rig.now_us)
        rig.now_us += 10_000


@pytest.mark.parametrize(("gap_ms", "resyncs"), [(40, False), (400, True)])
def test_short_sensor_fault_resumes_the_plan_long_one_resyncs(gap_ms: int, resyncs: bool):
    """A sensor outage shorter than resync_after_ms (200 ms) resumes the plan and keeps the
    PID's integrators; a longer one resynchronises the command to the measurement."""
    rig = Rig()
    for _ in range(20):
        rig.period()
    node = rig.node
    assert node.state == frames.STATE_RUNNING and node.dyn.primed
    _sensor_gap(rig, gap_ms * 1000)
    assert node.state == frames.STATE_FAULT
    q_plan = list(node.agent.q_cmd)  # frozen during the fault
    integral = list(node.dyn.integral_q30)
    assert any(integral)
    rig.sensors()
    rig.neighbours()
    rig.command()
    node.kinematic_task(rig.now_us)
    assert node.state == frames.STATE_RUNNING
    # cleared only by a resync, by the dynamic task (it owns its state) before its next step
    assert node.dyn.integral_q30 == integral
    assert node.dyn_reset_request == int(resyncs)
    node.dynamic_task(rig.now_us)
    assert (abs(node.dyn.integral_q30[0]) < abs(integral[0]) // 100) == resyncs
    q_meas = np.array(node.q_meas) / Q24
    q_cmd = np.array(node.agent.q_cmd) / Q24
    step = np.abs(q_cmd - np.array(q_plan) / Q24).max()
    if resyncs:
        assert np.abs(q_cmd - q_meas).max() < 0.05  # restarted from the measurement
    else:
        assert step < 0.05  # one agent step on from the frozen plan


def test_malformed_frames_are_rejected_by_reason_and_state_is_untouched():
    rig = Rig()
    for _ in range(3):
        rig.period()
    cmd = list(rig.node.agent.q_cmd)
    bad_crc = bytearray(8)
    bad_crc[0] = 0x55
    codes = [
        rig.node.on_arm_frame(frames.ID_BASE_MODULE_TIP + 1, 8, bad_crc, rig.now_us),
        rig.node.on_arm_frame(frames.ID_BASE_MODULE_TIP + 1, 5, bytes(5), rig.now_us),
        rig.node.on_arm_frame(0x7FF, 8, bytes(8), rig.now_us),
        rig.node.on_arm_frame(frames.ID_BASE_MODULE_TIP + 2, 8, bytes(8), rig.now_us),  # own ID
        rig.node.on_hil_frame(frames.ID_BASE_HIL_TIP_POSITION + 2, 8, bad_crc, rig.now_us),
    ]
    assert all(c < 0 for c in codes)
    assert rig.node.arm_rx.rejected() == 4 and rig.node.hil_rx.rejected() == 1
    assert rig.node.agent.q_cmd == cmd


def test_stale_neighbour_is_flagged_and_left_out():
    rig = Rig()
    rig.host.set(graph="path")  # the middle module's neighbours: modules 1 and 3
    for _ in range(3):
        rig.period()
    for _ in range(4):  # module 3 goes silent
        rig.sensors()
        rig.neighbours(modules=(1,))
        rig.command()
        rig.node.kinematic_task(rig.now_us)
        rig.now_us += 10_000
    assert rig.node.stale_neighbours == 1
    assert rig.node.fault_flags & FAULT_NEIGHBOUR_STALE
    assert rig.node.agent.nbr_fresh[2] == 0 and rig.node.agent.nbr_fresh[0] == 1


def test_stale_host_command_holds_the_plan():
    rig = Rig()
    for _ in range(3):
        rig.period()
    held = None
    for step in range(60):  # 600 ms without host frames: command stale after 3 cycles
        rig.sensors()
        rig.neighbours()
        rig.node.kinematic_task(rig.now_us)
        rig.now_us += 10_000
        if step == 35:
            assert rig.node.state == frames.STATE_HOLD
            held = list(rig.node.agent.q_cmd)
    assert rig.node.state == frames.STATE_HOLD
    assert rig.node.agent.q_cmd == held  # frozen while the host is silent


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"modules": 0, "index": 1}, "modules"),
    ({"modules": 3, "index": 4}, "index"),
    ({"modules": 3, "index": 1, "kinematic_hz": float("nan")}, "kinematic_hz"),
    ({"modules": 3, "index": 1, "feedback": "sometimes"}, "feedback"),
    ({"modules": 3, "index": 1, "agent": {"coupling": -1.0}}, "coupling"),
    ({"modules": 3, "index": 1, "agent": {"k_max": float("inf")}}, "k_max"),
])
def test_bad_node_configuration_names_the_field(kwargs: dict, field: str):
    with pytest.raises(ValueError, match=field):
        NodeConfig(**kwargs)
