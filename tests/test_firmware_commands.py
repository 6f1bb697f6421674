"""Commands a module acts on only when checked, confirmed and plausible (issue 14): a
HostCommand whose CommandCheck (CRC-16) does not match, and a HostTarget or FormationRef that
one corrupted frame carries, are not acted on; a target out of reach or too far from the
adopted one is rejected and counted; the host ramps its target changes so that the leader
adopts every step."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from firmware import commands, e2e, frames
from firmware.codec import TxFrame
from firmware.command_guard import adopt_pending, confirm_raw, guard_state
from firmware.node import ModuleNode, NodeConfig
from host.nodes.commander import CONFIRM_FRAMES, HostCommander
from host.nodes.packing import to_q24

N = 3
Q24 = float(1 << 24)


class Port:
    def send(self, can_id: int, data: bytearray, length: int) -> bool:
        return True


def frame(name: str) -> TxFrame:
    return TxFrame(next(f for f in frames.arm_bus(N).frames if f.name == name))


def send_vector(node: ModuleNode, tx: TxFrame, vec_m, now_us: int = 0) -> int:
    fx = [0] * 5
    fx[2:5] = to_q24(np.asarray(vec_m, dtype=float))
    tx.encode(fx)
    return node.on_arm_frame(tx.can_id, tx.length, tx.buf, now_us)


def send_command(node: ModuleNode, tx: TxFrame, mode: int, strategy: int = 0,
                 graph: int = commands.GRAPH_LEADER_STAR, modules: int = N,
                 check: int | None = None) -> int:
    """One HostCommand frame; ``check`` None: the CommandCheck of these values."""
    raw = [0] * tx.codec.n_signals
    raw[2:6] = [mode, strategy, graph, modules]
    raw[7] = e2e.command_check(mode, strategy, graph, modules, tx.can_id) if check is None \
        else check
    tx.pack(raw)
    return node.on_arm_frame(tx.can_id, tx.length, tx.buf, 0)


def test_a_value_is_adopted_on_its_second_consecutive_frame_only():
    state = guard_state(2)
    assert confirm_raw([0, 0, 5, 6], 2, 2, state) == 0  # pending
    assert confirm_raw([0, 0, 7, 8], 2, 2, state) == 0  # another value: pending replaced
    assert confirm_raw([0, 0, 5, 6], 2, 2, state) == 0
    assert confirm_raw([0, 0, 5, 6], 2, 2, state) == 1
    adopt_pending(state, 2)
    assert state[:3] == [5, 6, 1]
    assert confirm_raw([0, 0, 9, 9], 2, 2, state) == 0  # pending ...
    assert confirm_raw([0, 0, 5, 6], 2, 2, state) == 0  # ... dropped by the adopted value
    assert confirm_raw([0, 0, 9, 9], 2, 2, state) == 0
    assert state[:3] == [5, 6, 1]


def test_a_host_command_is_acted_on_at_once_only_with_its_check():
    node = ModuleNode(NodeConfig(modules=N, index=N), Port(), Port())
    cmd = frame("HostCommand")
    assert send_command(node, cmd, commands.MODE_START) == frames.KIND_HOST_COMMAND
    assert node.mode == commands.MODE_START  # one frame: a restarted module rejoins at once
    stop_check = e2e.command_check(commands.MODE_STOP, 0, commands.GRAPH_LEADER_STAR, N,
                                   cmd.can_id)
    # a corruption that passes the CRC-8: other values under the old check
    for mode, strategy in ((commands.MODE_STOP, 0), (commands.MODE_START, 1)):
        assert send_command(node, cmd, mode, strategy, check=stop_check ^ 0x0100) == \
            frames.KIND_HOST_COMMAND
    assert node.mode == commands.MODE_START and node.cmd_strategy == 0
    assert node.command_rejected == 2
    send_command(node, cmd, commands.MODE_STOP)
    assert node.mode == commands.MODE_STOP


def test_targets_confirmed_plausible_or_rejected_and_counted():
    node = ModuleNode(NodeConfig(modules=N, index=N), Port(), Port())
    tx = frame("HostTarget")
    good = np.array([0.05, -0.1, 0.6])
    send_vector(node, tx, good)
    assert not node.target_valid
    send_vector(node, tx, good)
    assert node.target_valid
    assert np.allclose(np.array(node.target_q24) / Q24, good, atol=2e-4)
    for bogus in ([0.05, -0.1, 0.64], [0.05, 0.3, 0.6]):  # 4 cm: adoptable; 40 cm: too far
        send_vector(node, tx, good)
        send_vector(node, tx, bogus)  # one corrupted frame between good ones
        send_vector(node, tx, good)
        assert np.allclose(np.array(node.target_q24) / Q24, good, atol=2e-4)
    rejected = node.command_rejected
    send_vector(node, tx, [0.05, 0.3, 0.6])
    send_vector(node, tx, [0.05, 0.3, 0.6])  # confirmed, but 40 cm from the adopted target
    assert node.command_rejected == rejected + 1
    assert np.allclose(np.array(node.target_q24) / Q24, good, atol=2e-4)
    near = good + [0.0, 0.0, 0.04]
    send_vector(node, tx, near)
    send_vector(node, tx, near)
    assert np.allclose(np.array(node.target_q24) / Q24, near, atol=2e-4)
    node.status_task(0)
    assert node.status_raw[5] >= node.command_rejected == rejected + 1


def test_a_first_target_out_of_reach_is_rejected():
    node = ModuleNode(NodeConfig(modules=N, index=N), Port(), Port())
    tx = frame("HostTarget")
    reach = N * node.cfg.agent.s_max_q24 / Q24
    far = [0.0, 0.0, reach + 0.01]
    send_vector(node, tx, far)
    send_vector(node, tx, far)
    assert not node.target_valid and node.command_rejected == 1


def test_a_reference_beyond_a_modules_longest_arc_is_rejected():
    node = ModuleNode(NodeConfig(modules=N, index=1), Port(), Port())
    tx = frame("FormationRef_02")
    s_max = node.cfg.agent.s_max_q24 / Q24
    send_vector(node, tx, [0.0, 0.0, s_max + 0.01])
    send_vector(node, tx, [0.0, 0.0, s_max + 0.01])
    assert node.ref_valid[1] == 0 and node.command_rejected == 1
    send_vector(node, tx, [0.01, -0.02, 0.2])
    assert node.ref_valid[1] == 0  # one frame
    send_vector(node, tx, [0.01, -0.02, 0.2])
    assert node.ref_valid[1] == 1
    assert np.allclose(np.array(node.ref_q24[3:6]) / Q24, [0.01, -0.02, 0.2], atol=2e-4)


@pytest.mark.parametrize("goal", [(0.05, -0.4, 0.5), (-0.3, 0.3, 0.55)])
def test_the_host_ramps_a_target_change_and_the_leader_adopts_every_step(goal):
    node = ModuleNode(NodeConfig(modules=N, index=N), Port(), Port())
    host = HostCommander(N)
    host.set_target(np.array([0.05, -0.1, 0.6]))
    sent = []
    for period in range(100):
        if period == 5:
            host.set_target(np.array(goal))
        for f in host.frames():
            node.on_arm_frame(f.can_id, f.length, f.buf, period * 100_000)
        sent.append(tuple(host.target))
    steps = np.linalg.norm(np.diff(np.array(sent), axis=0), axis=1)
    assert 0 < steps.max() <= 0.9 * commands.TARGET_STEP_MAX_M + 1e-12
    runs = [len(list(group)) for _, group in itertools.groupby(sent)]
    assert min(runs) >= CONFIRM_FRAMES  # every value goes out in two frames at least
    assert node.command_rejected == 0
    assert np.allclose(np.array(node.target_q24) / Q24, goal, atol=2e-4)


@pytest.mark.parametrize("loss", [0.1, 0.3])
def test_the_leader_follows_a_ramp_through_lost_frames(loss: float):
    import random

    node = ModuleNode(NodeConfig(modules=N, index=N), Port(), Port())
    host = HostCommander(N)
    host.set_target(np.array([0.05, -0.1, 0.6]))
    goal = (-0.3, 0.3, 0.55)
    rng = random.Random(int(loss * 100))
    for period in range(200):
        if period == 5:
            host.set_target(np.array(goal))
        for f in host.frames():
            if f.can_id == frames.ID_HOST_TARGET and rng.random() < loss:
                continue  # lost
            node.on_arm_frame(f.can_id, f.length, f.buf, period * 100_000)
    assert np.allclose(np.array(node.target_q24) / Q24, goal, atol=2e-4)
