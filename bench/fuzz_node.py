"""Fuzz one module's firmware with corrupted frames (not a test; tests/test_firmware_fuzz.py
runs a slice of it).

The leader of a 3-module arm (firmware/node.py) gets the traffic of a running arm: every
kinematic period (10 ms) its pose, orientation and gravity samples, the two neighbours' tip
frames and the tracker's pose; every host period (100 ms) HostCommand, HostTarget and the
three FormationRef frames, the host changing its target once (ramped). Each frame is
corrupted with probability ``--p-corrupt``: 1 to 8 random bits of its 8 bytes flipped. The
run counts the exceptions (there must be none), the corrupted frames the receive checks passed
(the CRC-8 lets about 2^-8 of them through), and the corrupted command values the node acted
on: a mode, strategy, graph, target or reference tip other than the host's. It checks every
kinematic period that the commanded configuration stays within its limits and moves at most
the rate limit of one period while the node runs.

    python3 bench/fuzz_node.py [--frames 1000000] [--p-corrupt 0.2] [--seed 1]
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from firmware import commands, frames  # noqa: E402
from firmware.codec import FrameCodec, TxFrame  # noqa: E402
from firmware.fixmath import PI_Q24  # noqa: E402
from firmware.node import ModuleNode, NodeConfig  # noqa: E402
from firmware.params import MODULE_LENGTH_M  # noqa: E402
from host.nodes.commander import HostCommander  # noqa: E402
from host.nodes.plant_io import PlantIO  # noqa: E402
from host.nodes.tracker import TipTracker  # noqa: E402
from host.plant.sensors import SensorReadings  # noqa: E402
from host.reference.kinematics import position, rotation, tip_position  # noqa: E402

N = 3
Q24 = 1 << 24
KIND_NAMES = {frames.KIND_HOST_COMMAND: "HostCommand", frames.KIND_HOST_TARGET: "HostTarget",
              frames.KIND_FORMATION_REF: "FormationRef", frames.KIND_MODULE_TIP: "ModuleTip",
              frames.KIND_TRACKER_POSITION: "TrackerPosition",
              frames.KIND_TRACKER_ORIENTATION: "TrackerOrientation",
              frames.KIND_HIL_TIP_POSITION: "HilTipPosition",
              frames.KIND_HIL_TIP_ORIENTATION: "HilTipOrientation",
              frames.KIND_HIL_GRAVITY: "HilGravity"}
TARGETS = (np.array([0.0723, -0.175, 0.574]), np.array([0.05, -0.25, 0.55]))
REFS = np.array([[0.01, -0.02, 0.2], [0.012, -0.018, 0.201], [-0.05, 0.04, 0.19]])


@dataclass
class FuzzStats:
    """What one fuzz run saw (counts of frames unless named otherwise)."""

    frames: int = 0
    corrupted: int = 0
    exceptions: int = 0
    corrupted_passed: dict[str, int] = field(default_factory=dict)  # by kind
    corrupted_command_frames: int = 0  # HostCommand, HostTarget, FormationRef, corrupted
    commands_adopted_corrupted: int = 0  # a value the host never sent, acted on
    commands_rejected: int = 0  # the node's own count (check, plausibility)
    limit_violations: int = 0  # q_cmd outside its box
    rate_violations: int = 0  # q_cmd moved further than one period's rate limit
    periods_running: int = 0
    wall_s: float = 0.0


def corrupt(data: bytes, rng: random.Random) -> bytes:
    """``data`` with 1..8 distinct random bits flipped."""
    buf = bytearray(data)
    for bit in rng.sample(range(8 * len(buf)), rng.randint(1, 8)):
        buf[bit // 8] ^= 1 << (bit % 8)
    return bytes(buf)


class Arm:
    """The true traffic around the leader: sensors, neighbours, tracker, host."""

    def __init__(self) -> None:
        self.q = np.tile([1.0, 0.25, MODULE_LENGTH_M], (N, 1))
        self.io = PlantIO(N)
        self.tracker = TipTracker(N)
        self.host = HostCommander(N)
        self.host.set(mode="start", strategy="consensus", graph="star")
        self.host.set_target(TARGETS[0])
        self.host.set_references(REFS)
        bus = frames.arm_bus(N)
        self.tips = [TxFrame(next(f for f in bus.frames if f.name == f"ModuleTip_{j:02d}"))
                     for j in (1, 2)]
        rot, pos = rotation(self.q), position(self.q)
        self.readings = SensorReadings(0.0, rot, pos, np.tile([0.0, 0.0, 9.81], (N, 1)),
                                       np.eye(3), tip_position(self.q), 0.0, True, True, True,
                                       np.zeros((N, 3)), False)
        self.tip_fx = [[0, 0, *(round(v * Q24) for v in position(self.q[j]))] for j in (0, 1)]

    def sensor_frames(self) -> list[tuple[bool, int, bytes]]:
        """The leader's pose, orientation and gravity frames of one sample (HIL channel)."""
        r = self.readings
        return [(True, f.can_id, bytes(f.buf)) for f in self.io.pose_frames(r)
                + self.io.gravity_frames(r) if f.can_id & 0xFF == N]

    def kinematic_frames(self) -> list[tuple[bool, int, bytes]]:
        """Neighbour tips and the tracker's pose of one kinematic period (arm bus)."""
        out = []
        for tx, fx in zip(self.tips, self.tip_fx, strict=True):
            tx.encode(fx)
            out.append((False, tx.can_id, bytes(tx.buf)))
        r = self.readings
        out += [(False, f.can_id, bytes(f.buf))
                for f in self.tracker.encode(r.tracker_pos, r.tracker_rot)]
        return out

    def host_frames(self) -> list[tuple[bool, int, bytes]]:
        """HostCommand, HostTarget and the FormationRef frames of one host period."""
        return [(False, f.can_id, bytes(f.buf)) for f in self.host.frames()]


class SentValues:
    """Every target and reference tip [Q24 m] the host has sent, decoded as a node does."""

    def __init__(self) -> None:
        bus = frames.arm_bus(N)
        self.codecs = {f.can_id: FrameCodec(f) for f in bus.frames
                       if f.kind in (frames.KIND_HOST_TARGET, frames.KIND_FORMATION_REF)}
        self.target_id = next(f.can_id for f in bus.frames
                              if f.kind == frames.KIND_HOST_TARGET)
        self.command_ids = set(self.codecs) | {frames.ID_HOST_COMMAND}
        self.targets: set[tuple[int, ...]] = set()
        self.refs: set[tuple[int, ...]] = set()
        self.raw = [0] * 8
        self.fx = [0] * 8

    def note(self, can_id: int, data: bytes) -> None:
        """Record the value of one true (uncorrupted) host frame."""
        codec = self.codecs.get(can_id)
        if codec is None:
            return
        codec.unpack(data, self.raw)
        codec.to_fixed(self.raw, self.fx)
        (self.targets if can_id == self.target_id else self.refs).add(tuple(self.fx[2:5]))


def fuzz(n_frames: int, p_corrupt: float = 0.2, seed: int = 1) -> FuzzStats:
    """Feed ``n_frames`` frames (each corrupted with probability ``p_corrupt``) to the leader
    node of a 3-module arm and count what it did with them (see the module docstring)."""
    rng = random.Random(seed)
    node = ModuleNode(NodeConfig(modules=N, index=N), _Null(), _Null())
    cfg = node.cfg.agent
    arm = Arm()
    sent = SentValues()
    stats = FuzzStats()
    step_limit = [r * cfg.dt_q24 // Q24 + 2 for r in cfg.rate_max_q24]
    prev_q, prev_running = list(node.agent.q_cmd), False
    t0 = time.perf_counter()
    period = 0
    while stats.frames < n_frames:
        now = period * 10_000
        if period == 300:
            arm.host.set_target(TARGETS[1])
        batch = arm.sensor_frames() + arm.kinematic_frames()
        if period % 10 == 0:
            batch += arm.host_frames()
        for hil, can_id, data in batch:
            if stats.frames >= n_frames:
                break
            stats.frames += 1
            if not hil:
                sent.note(can_id, data)
            bad = rng.random() < p_corrupt
            if bad:
                data = corrupt(data, rng)
                stats.corrupted += 1
            try:
                code = (node.on_hil_frame if hil else node.on_arm_frame)(can_id, 8, data, now)
            except Exception:  # noqa: BLE001 - the fuzz counts every exception
                stats.exceptions += 1
                continue
            if bad and code > 0:
                name = KIND_NAMES.get(code, str(code))
                stats.corrupted_passed[name] = stats.corrupted_passed.get(name, 0) + 1
            if bad and not hil and can_id in sent.command_ids:
                stats.corrupted_command_frames += 1
            if _adopted_a_value_never_sent(node, sent):
                stats.commands_adopted_corrupted += 1
                _reset_to_true(node, sent)
        try:
            node.kinematic_task(now)
            node.dynamic_task(now)
        except Exception:  # noqa: BLE001
            stats.exceptions += 1
        q = node.agent.q_cmd
        running = node.state == frames.STATE_RUNNING
        if not (abs(q[0]) <= cfg.k_max_q24 and cfg.s_min_q24 <= q[2] <= cfg.s_max_q24):
            stats.limit_violations += 1
        if running and prev_running:
            stats.periods_running += 1
            dphi = (q[1] - prev_q[1] + PI_Q24) % (2 * PI_Q24) - PI_Q24
            moved = (abs(q[0] - prev_q[0]), abs(dphi), abs(q[2] - prev_q[2]))
            if any(m > lim for m, lim in zip(moved, step_limit, strict=True)):
                stats.rate_violations += 1
        prev_q, prev_running = list(q), running
        period += 1
    stats.commands_rejected = node.command_rejected
    stats.wall_s = time.perf_counter() - t0
    return stats


class _Null:
    def send(self, can_id: int, data: bytearray, length: int) -> bool:
        return True


#: (mode, strategy, graph) a node may hold: its boot values, and the host's command
COMMANDED = {(commands.MODE_STOP, commands.STRATEGY_CONSENSUS, commands.GRAPH_LEADER_STAR),
             (commands.MODE_START, commands.STRATEGY_CONSENSUS, commands.GRAPH_LEADER_STAR)}


def _adopted_a_value_never_sent(node: ModuleNode, sent: SentValues) -> bool:
    """The node acts on a mode, strategy, graph, target or reference the host never sent."""
    if (node.mode, node.cmd_strategy, node.cmd_graph) not in COMMANDED:
        return True
    if node.target_valid and tuple(node.target_q24) not in sent.targets:
        return True
    return any(node.ref_valid[j] and tuple(node.ref_q24[3 * j:3 * j + 3]) not in sent.refs
               for j in range(N))


def _reset_to_true(node: ModuleNode, sent: SentValues) -> None:
    """After a counted adoption of a corrupted value: back to values the host sent, so that
    the next one is counted on its own."""
    node.mode = commands.MODE_START
    node.cmd_strategy = commands.STRATEGY_CONSENSUS
    node.cmd_graph = commands.GRAPH_LEADER_STAR
    if tuple(node.target_q24) not in sent.targets:
        node.target_q24[:] = next(iter(sent.targets))
    for j in range(N):
        if tuple(node.ref_q24[3 * j:3 * j + 3]) not in sent.refs:
            node.ref_q24[3 * j:3 * j + 3] = next(iter(sent.refs))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1_000_000, help="frames to feed")
    ap.add_argument("--p-corrupt", type=float, default=0.2,
                    help="probability that a frame is corrupted, 0..1")
    ap.add_argument("--seed", type=int, default=1, help="seed of the corruptions")
    args = ap.parse_args()
    stats = fuzz(args.frames, args.p_corrupt, args.seed)
    passed = sum(stats.corrupted_passed.values())
    print(json.dumps(asdict(stats), indent=1))
    print(f"{stats.frames} frames, {stats.corrupted} corrupted, {passed} of them passed the "
          f"receive checks ({passed / max(stats.corrupted, 1):.3%}); corrupted command values "
          f"acted on: {stats.commands_adopted_corrupted} of {stats.corrupted_command_frames} "
          f"corrupted command frames; exceptions {stats.exceptions}; limit / rate violations "
          f"{stats.limit_violations} / {stats.rate_violations} in {stats.periods_running} "
          f"running periods; {stats.wall_s:.0f} s")
    return 0 if not (stats.exceptions or stats.commands_adopted_corrupted
                     or stats.limit_violations or stats.rate_violations) else 1


if __name__ == "__main__":
    raise SystemExit(main())
