"""Run-time topology in the Python firmware (issue 19): the host announces N with a topology
version in HostCommand; a module carries out a new (N, version) pair once two consecutive
commands carry it, re-deriving Gamma_i = N - i and its role without a restart: its index,
command, boot count and the integral load Gamma_i K_I int(e) dt carry across."""

from __future__ import annotations

from firmware import commands, e2e, frames
from firmware.codec import FrameCodec, TxFrame
from firmware.node import FAULT_CONFIG, ModuleNode, NodeConfig


class Port:
    """Keeps the last frame sent on each ID."""

    def __init__(self) -> None:
        self.sent: dict[int, bytes] = {}

    def send(self, can_id: int, data: bytearray, length: int) -> bool:
        self.sent[can_id] = bytes(data[:length])
        return True


def command(node: ModuleNode, tx: TxFrame, modules: int, version: int) -> None:
    """One valid HostCommand (START, consensus, star) announcing (modules, version)."""
    raw = [0] * tx.codec.n_signals
    raw[2:7] = [commands.MODE_START, 0, commands.GRAPH_LEADER_STAR, modules, version]
    raw[7] = e2e.command_check(commands.MODE_START, 0, commands.GRAPH_LEADER_STAR, modules,
                               tx.can_id)
    tx.pack(raw)
    assert node.on_arm_frame(tx.can_id, tx.length, tx.buf, 0) == frames.KIND_HOST_COMMAND


def node_of(modules: int, index: int, boot_count: int = 3) -> tuple[ModuleNode, Port, TxFrame]:
    port = Port()
    node = ModuleNode(NodeConfig(modules=modules, index=index, boot_count=boot_count), port,
                      Port())
    tx = TxFrame(next(f for f in frames.arm_bus(modules).frames if f.name == "HostCommand"))
    return node, port, tx


def boot_count_sent(node: ModuleNode, port: Port) -> int:
    node.status_task(0)
    status = node.tx_status
    raw = [0] * status.codec.n_signals
    FrameCodec(next(f for f in frames.arm_bus(node.cfg.modules).frames
                    if f.can_id == status.can_id)).unpack(port.sent[status.can_id], raw)
    return raw[8]


def test_the_leader_becomes_a_follower_on_the_second_announcement():
    node, port, tx = node_of(5, 5)
    node.agent.q_cmd[:] = [123456, -654321, 3_500_000]
    assert node.cfg.agent.is_leader and node.cfg.dynamic.gamma == 0
    command(node, tx, 6, 1)
    node.kinematic_task(0)
    assert node.cfg.modules == 5 and node.flags_rx == 0  # one frame: pending, no FAULT_CONFIG
    command(node, tx, 6, 1)
    node.kinematic_task(10_000)
    assert node.cfg.modules == 6 and node.cfg.index == 5 and node.topo_version == 1
    assert not node.cfg.agent.is_leader and node.cfg.dynamic.gamma == 1
    assert node.agent.q_cmd == [123456, -654321, 3_500_000]
    assert len(node.slot_tip) == 6 and node.slot_tip[5] >= 0  # hears the new leader's tip
    assert node.topo_changes == 1 and boot_count_sent(node, port) == 3


def test_an_unconfirmed_or_inconsistent_announcement_changes_nothing():
    node, _, tx = node_of(5, 3)
    command(node, tx, 6, 1)
    command(node, tx, 4, 2)  # another pair: the first is dropped, this one pending
    node.kinematic_task(0)
    assert node.cfg.modules == 5 and node.topo_changes == 0
    command(node, tx, 6, 0)  # another N under the adopted version: inconsistent
    assert node.flags_rx == FAULT_CONFIG
    command(node, tx, 5, 0)
    assert node.flags_rx == 0


def test_a_module_beyond_the_announced_n_keeps_its_topology_and_flags_it():
    node, _, tx = node_of(5, 5)
    command(node, tx, 4, 1)
    command(node, tx, 4, 1)
    node.kinematic_task(0)
    assert node.cfg.modules == 5 and node.flags_rx == FAULT_CONFIG


def test_the_integral_load_carries_across_a_change_of_gamma():
    node, _, tx = node_of(5, 2)
    node.dyn.integral_q30[:] = [1 << 26, -(1 << 25), 12345]
    load = [g * v for g, v in zip(node.cfg.dynamic.gamma_ki_q8, node.dyn.integral_q30,
                                  strict=True)]
    command(node, tx, 6, 7)
    command(node, tx, 6, 7)
    node.kinematic_task(0)
    assert node.cfg.dynamic.gamma == 4
    after = [g * v for g, v in zip(node.cfg.dynamic.gamma_ki_q8, node.dyn.integral_q30,
                                   strict=True)]
    for a, b, g in zip(load, after, node.cfg.dynamic.gamma_ki_q8, strict=True):
        assert abs(a - b) <= g  # equal to within one LSB of the rescaled integral
    assert load != [0, 0, 0]


def test_a_follower_that_becomes_the_leader_drops_its_integral():
    node, _, tx = node_of(5, 4)
    node.dyn.integral_q30[:] = [1 << 26, 1 << 26, 1 << 26]
    command(node, tx, 4, 1)
    command(node, tx, 4, 1)
    node.kinematic_task(0)
    assert node.cfg.agent.is_leader and node.cfg.dynamic.gamma == 0
    assert node.dyn.integral_q30 == [0, 0, 0]


def test_a_formation_followers_reference_ramp_carries_across_a_change():
    """The ramp of a long arm's Formation follower (agent.py _formation_ramp) goes on where it
    was, as the C node keeps it (firmware/c/node.c change_topology resets only the step's
    intermediates)."""
    node, _, tx = node_of(11, 4)
    node.agent.ramp_from[:] = [1000, -2000, 3000]
    node.agent.ramp_d[:] = [40_000, 50_000, -60_000]
    node.agent.ramp_next = 17
    command(node, tx, 12, 1)
    command(node, tx, 12, 1)
    node._change_topology()
    assert node.cfg.modules == 12 and node.topo_changes == 1
    assert node.agent.ramp_from == [1000, -2000, 3000]
    assert node.agent.ramp_d == [40_000, 50_000, -60_000] and node.agent.ramp_next == 17
