"""Allocation-free firmware steps: after warm-up, the steps leave the heap as they found it."""

from __future__ import annotations

import gc
import sys
import tracemalloc

import pytest

from firmware import agent as ag
from firmware import commands
from firmware.dynamic_control import DynamicConfig, DynamicState, cc_strain_q24, dyn_step

Q24 = 1 << 24


def make_leader(strategy: int) -> tuple[ag.AgentConfig, ag.AgentState]:
    cfg = ag.AgentConfig(modules=3, index=3)
    st = ag.AgentState(3)
    st.strategy = strategy
    st.graph = commands.GRAPH_LEADER_STAR
    st.q_meas[:] = [int(0.8 * Q24), int(0.3 * Q24), int(0.21 * Q24)]
    st.q_cmd[:] = st.q_meas
    st.nbr_p[:] = [int(v * Q24) for v in (0.01, -0.02, 0.2, 0.012, -0.018, 0.201, 0, 0, 0)]
    st.nbr_fresh[:] = [1, 1, 0]
    st.p_ref[:] = [int(v * Q24) for v in (0.01, -0.02, 0.2, 0.012, -0.018, 0.201, 0.02, 0, 0.2)]
    st.tip[:] = [int(0.05 * Q24), int(-0.1 * Q24), int(0.6 * Q24)]
    st.tip_fresh = 1
    st.target[:] = [int(0.07 * Q24), int(-0.17 * Q24), int(0.57 * Q24)]
    st.target_fresh = 1
    return cfg, st


def control_steps(count: int, cfg, st, dcfg, dst, u_ref, u_meas, grav) -> None:
    """One kinematic step per ten dynamic steps (100 Hz / 1 kHz), as a node runs them."""
    for n in range(count):
        if n % 10 == 0:
            ag.agent_step(cfg, st)
            st.q_meas[0] = st.q_cmd[0]  # feed the command back as a measurement
            cc_strain_q24(st.q_cmd[0], st.q_cmd[1], st.q_cmd[2], dcfg.inv_length_q24, u_ref)
        dyn_step(dcfg, dst, u_ref, u_meas, grav)


def measure(count: int, strategy: int) -> tuple[int, int]:
    """(change of sys.getallocatedblocks(), tracemalloc peak [B]) over ``count`` steps, each
    measured on its own (tracemalloc allocates for itself while it traces)."""
    cfg, st = make_leader(strategy)
    dcfg = DynamicConfig(modules=3, index=3)
    dst = DynamicState()
    u_ref = [0, 0, 0]
    u_meas = [int(0.1 * Q24), 0, int(0.01 * Q24)]
    grav = [0, 0, int(9.81 * Q24)]
    control_steps(2000, cfg, st, dcfg, dst, u_ref, u_meas, grav)  # warm-up
    gc.collect()
    gc.disable()
    try:
        before = sys.getallocatedblocks()
        control_steps(count, cfg, st, dcfg, dst, u_ref, u_meas, grav)
        after = sys.getallocatedblocks()
        tracemalloc.start()
        control_steps(count, cfg, st, dcfg, dst, u_ref, u_meas, grav)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    finally:
        gc.enable()
    return after - before, peak


def in_fresh_interpreter(expression: str):
    """Evaluate ``expression`` (using this module as ``t``) in a new Python process, so that
    no other test's garbage is finalised inside the measured window."""
    import json
    import pathlib
    import subprocess

    root = pathlib.Path(__file__).resolve().parents[1]
    code = ("import json, sys; sys.path.insert(0, 'tests'); import test_firmware_alloc as t; "
            f"print(json.dumps({expression}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=root, timeout=300, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_ten_thousand_steps_leave_allocated_blocks_unchanged():
    deltas = in_fresh_interpreter("[t.measure(10000, t.commands.STRATEGY_CONSENSUS)[0], "
                                  "t.measure(2000, t.commands.STRATEGY_FORMATION)[0]]")
    assert all(abs(d) <= 2 for d in deltas), deltas


def test_tracemalloc_peak_is_bounded_and_independent_of_the_step_count():
    _, peak_short = measure(1000, commands.STRATEGY_CONSENSUS)
    _, peak_long = measure(10000, commands.STRATEGY_CONSENSUS)
    print(f"tracemalloc peak: {peak_short} B over 1,000 steps, {peak_long} B over 10,000")
    assert peak_long < 16384  # transient int objects only, never a growing structure
    assert peak_long <= peak_short + 512


class CountingPort:
    """A TxPort that only counts (allocates nothing)."""

    def __init__(self) -> None:
        self.frames = 0

    def send(self, can_id: int, data: bytearray, length: int) -> bool:
        self.frames += 1
        return True


def node_rig(dynamic_law: str = "eq14", index: int = 3, strategy: str = "consensus"):
    """A 3-module node (default the leader) running ``dynamic_law`` and 15 frames of every kind
    it receives (counters 0..14; the host commands ``strategy``)."""
    import numpy as np

    from firmware import frames
    from firmware.codec import TxFrame
    from firmware.node import ModuleNode, NodeConfig
    from host.nodes.commander import HostCommander
    from host.nodes.plant_io import PlantIO
    from host.nodes.tracker import TipTracker
    from host.plant.sensors import SensorReadings
    from host.reference.kinematics import position, rotation

    n = 3
    node = ModuleNode(NodeConfig(modules=n, index=index, dynamic_law=dynamic_law),
                      CountingPort(), CountingPort())
    q = np.tile([0.5, 0.3, 0.21], (n, 1))
    rot, pos = rotation(q), position(q)
    r = SensorReadings(0.0, rot, pos, np.tile([0.0, 0.0, 9.81], (n, 1)), np.eye(3),
                       np.array([0.0, 0.0, 0.6]), 0.0, True, True, True, np.zeros((n, 3)), False)
    io, host, tracker = PlantIO(n), HostCommander(n), TipTracker(n)
    host.set(mode="start", strategy=strategy)
    host.set_target(np.array([0.05, -0.1, 0.6]))
    bus = frames.arm_bus(n)
    tips = [TxFrame(next(f for f in bus.frames if f.name == f"ModuleTip_{j:02d}"))
            for j in range(1, n + 1) if j != index]
    hil, arm_fast, arm_slow = [], [], []
    for _ in range(15):
        hil.append([(f.can_id, bytes(f.buf)) for f in io.pose_frames(r) + io.gravity_frames(r)
                    if f.can_id & 0xFF == index])
        fast = [(f.can_id, bytes(f.buf)) for f in tracker.encode(np.array([0.0, 0.0, 0.6]),
                                                                  np.eye(3))]
        for tx in tips:
            tx.encode([0, 0, 100000, -200000, 3400000])
            fast.append((tx.can_id, bytes(tx.buf)))
        arm_fast.append(fast)
        arm_slow.append([(f.can_id, bytes(f.buf)) for f in host.frames()])
    return node, hil, arm_fast, arm_slow


def node_steps(node, hil, arm_fast, arm_slow, start_ms: int, count: int) -> None:
    """count ms of one node: sensor frames + dynamic task every ms, arm frames + kinematic task
    every 10 ms, host frames + status every 100 ms."""
    ms = start_ms
    while ms < start_ms + count:
        now = ms * 1000
        for can_id, data in hil[ms % 15]:
            node.on_hil_frame(can_id, 8, data, now)
        node.dynamic_task(now)
        if ms % 10 == 0:
            for can_id, data in arm_fast[(ms // 10) % 15]:
                node.on_arm_frame(can_id, 8, data, now)
            node.kinematic_task(now)
        if ms % 100 == 0:
            for can_id, data in arm_slow[(ms // 100) % 15]:
                node.on_arm_frame(can_id, 8, data, now)
            node.status_task(now)
        ms += 1


def node_allocation_delta(dynamic_law: str = "eq14", index: int = 3,
                          strategy: str = "consensus") -> int:
    """Blocks allocated over 10,000 ms of a whole node after warm-up (see the test)."""
    from firmware import frames

    node, hil, arm_fast, arm_slow = node_rig(dynamic_law, index, strategy)
    # warm-up: synced, RUNNING, and past the leader's one-off phase changes (the commands are
    # adopted on their second frame, 100 ms after the first)
    node_steps(node, hil, arm_fast, arm_slow, 0, 4000)
    assert node.state == frames.STATE_RUNNING
    assert node.arm_rx.rejected() == 0 and node.hil_rx.rejected() == 0
    gc.collect()
    gc.disable()
    try:
        before = sys.getallocatedblocks()
        node_steps(node, hil, arm_fast, arm_slow, 4000, 10000)
        after = sys.getallocatedblocks()
    finally:
        gc.enable()
    assert node.arm_rx.rejected() == 0 and node.hil_rx.rejected() == 0
    return after - before


@pytest.mark.parametrize(("dynamic_law", "index", "strategy"), [
    ("eq14", 3, "consensus"), ("gravity", 3, "consensus"), ("gravity", 3, "bipartite"),
    ("gravity", 1, "consensus")])
def test_a_whole_node_with_its_frames_allocates_nothing_after_warm_up(dynamic_law: str,
                                                                     index: int,
                                                                     strategy: str):
    """eq. (14)'s leader, and the gravity law's leader (its flange family model: Consensus's
    closed form, Bipartite's recursion) and base module (every tip gathered, the
    feed-forward each kinematic period, grav_step each ms). Every int field is a heap
    object in CPython unless its value is a cached small one (-5..256): fields that hover
    near 0 (the base module's tilt rate, its strain rates) move the count by a few blocks
    either way without growing with the steps (measured: -3..3 over 2,000 to 10,000 ms);
    the gravity state has more of them than eq. (14)'s."""
    delta = in_fresh_interpreter(
        f"t.node_allocation_delta({dynamic_law!r}, {index}, {strategy!r})")
    assert abs(delta) <= (2 if dynamic_law == "eq14" else 4), delta
