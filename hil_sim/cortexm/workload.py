"""One module's control period, recorded from a closed-loop run, to replay on a core.

``record(arm)`` runs the simulated-time closed loop (hil_sim/closed_loop.py) with the C firmware
in every module, and from module ``arm.index``'s first kinematic task at or after
``arm.record_at_s`` takes a snapshot of its whole C state and records every call the
simulation makes into it (frames received on either bus, the kinematic, dynamic and status
tasks, with their arguments and clock) up to, not including, its next kinematic task: one
100 Hz period. The arm: N modules, the strategy and law asked for, its target the tip of a
uniform planar arc of total bend ``bend_rad`` (a configuration every strategy can hold; the
formation's references are that arc's local tips), hanging.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from firmware import params
from hil_sim import closed_loop
from hil_sim.cnode import CModuleNode
from host.reference import kinematics

U32 = 0xFFFFFFFF


@dataclass(frozen=True)
class Arm:
    """Which period to record: the arm, the recorded module (1..N), when."""

    modules: int
    index: int
    strategy: str = "consensus"
    law: str = "default"
    graph: str = "star"
    bend_rad: float = 1.0
    phi_rad: float = 0.4
    record_at_s: float = 0.5
    gravity: str = "hanging"
    #: the leader's planner (AgentConfig plan): None = the firmware's default
    plan: bool | None = None

    @classmethod
    def reachable(cls, modules: int, index: int, **fields: object) -> Arm:
        """An arm whose target the HostTarget frame can carry (+-8 m): the 1-rad arc up to
        32 modules, beyond a planar 4-rad arc (a longer arm's nearly straight tip is farther)."""
        if modules > 32:
            fields = {"bend_rad": 4.0, "phi_rad": 0.0, **fields}
        return cls(modules=modules, index=index, **fields)  # type: ignore[arg-type]

    def loop_config(self) -> closed_loop.LoopConfig:
        """The closed loop that produces the period."""
        n = self.modules
        s = params.MODULE_LENGTH_M
        q = np.tile([self.bend_rad / (n * s), self.phi_rad, s], (n, 1))
        tip = kinematics.tip_position(q)
        p_ref = kinematics.position(q) if self.strategy == "formation" else None
        return closed_loop.LoopConfig(
            modules=n, strategy=self.strategy, law=self.law, graph=self.graph,
            target=tuple(float(v) for v in tip), p_ref=p_ref,
            duration_s=self.record_at_s + 0.0201, gravity=self.gravity, firmware="c",
            agent={} if self.plan is None else {"plan": self.plan})


@dataclass(frozen=True)
class Call:
    """One call into the firmware: the function of firmware/c/node.h and its arguments."""

    function: str
    now_us: int
    can_id: int = 0
    dlc: int = 0
    data: bytes = b""


@dataclass
class Period:
    """The recorded module at the period's start (``node``: its C state restored to the
    snapshot) and the calls of the period, in order."""

    arm: Arm
    node: CModuleNode
    snapshot: bytes
    calls: list[Call] = field(default_factory=list)

    def restore(self) -> None:
        """Put the node back to the period's start."""
        ffi = self.node._ffi
        ffi.memmove(self.node._node, self.snapshot, len(self.snapshot))

    def replay_on_host(self) -> list[tuple[int, int, bytes]]:
        """Replay the calls on the host build from the snapshot; the frames sent, in order,
        as (port 0 = arm / 1 = HIL, can_id, data)."""
        self.restore()
        sent: list[tuple[int, int, bytes]] = []
        node = self.node
        saved = node.arm_port, node.hil_port
        node.arm_port = _Capture(0, sent)
        node.hil_port = _Capture(1, sent)
        try:
            for call in self.calls:
                _call_host(node, call)
        finally:
            node.arm_port, node.hil_port = saved
        return sent


class _Capture:
    def __init__(self, port: int, sent: list[tuple[int, int, bytes]]) -> None:
        self.port = port
        self.sent = sent

    def send(self, can_id: int, data: bytearray, length: int) -> bool:
        self.sent.append((self.port, can_id, bytes(data[:length])))
        return True


def _call_host(node: CModuleNode, call: Call) -> None:
    if call.function == "node_on_arm_frame":
        node.on_arm_frame(call.can_id, call.dlc, call.data, call.now_us)
    elif call.function == "node_on_hil_frame":
        node.on_hil_frame(call.can_id, call.dlc, call.data, call.now_us)
    elif call.function == "node_kinematic_task":
        node.kinematic_task(call.now_us)
    elif call.function == "node_dynamic_task":
        node.dynamic_task(call.now_us)
    elif call.function == "node_status_task":
        node.status_task(call.now_us)
    else:
        raise ValueError(f"unknown call {call.function!r}")


class _Recorder:
    """Module ``index``'s C node inside the loop, recording one period from ``at_us``."""

    def __init__(self, node: CModuleNode, at_us: int) -> None:
        self.node = node
        self.at_us = at_us
        self.snapshot: bytes | None = None
        self.calls: list[Call] = []
        self.done = False

    def __getattr__(self, name: str) -> Any:
        return getattr(self.node, name)

    def _note(self, call: Call) -> None:
        if self.snapshot is not None and not self.done:
            self.calls.append(call)

    def on_arm_frame(self, can_id: int, dlc: int, data: Any, now_us: int) -> int:
        self._note(Call("node_on_arm_frame", now_us & U32, can_id, dlc, bytes(data)))
        return self.node.on_arm_frame(can_id, dlc, data, now_us)

    def on_hil_frame(self, can_id: int, dlc: int, data: Any, now_us: int) -> int:
        self._note(Call("node_on_hil_frame", now_us & U32, can_id, dlc, bytes(data)))
        return self.node.on_hil_frame(can_id, dlc, data, now_us)

    def kinematic_task(self, now_us: int) -> None:
        if self.snapshot is None and now_us >= self.at_us:
            ffi = self.node._ffi
            self.snapshot = bytes(ffi.buffer(self.node._node))
        elif self.snapshot is not None:
            self.done = True
        self._note(Call("node_kinematic_task", now_us & U32))
        self.node.kinematic_task(now_us)

    def dynamic_task(self, now_us: int) -> None:
        self._note(Call("node_dynamic_task", now_us & U32))
        self.node.dynamic_task(now_us)

    def status_task(self, now_us: int) -> None:
        self._note(Call("node_status_task", now_us & U32))
        self.node.status_task(now_us)


def record(arm: Arm) -> Period:
    """Run ``arm``'s closed loop and return the recorded period (ValueError if the run ended
    before one whole period was recorded)."""
    if not 1 <= arm.index <= arm.modules:
        raise ValueError(f"index: must be in 1..{arm.modules}, got {arm.index}")
    cfg = arm.loop_config()
    recorders: list[_Recorder] = []
    make_node = closed_loop.make_node

    def boot(firmware: str, node_cfg: Any, arm_port: Any, hil_port: Any,
             topologies: Any = ()) -> Any:
        node = make_node(firmware, node_cfg, arm_port, hil_port, topologies)
        if node_cfg.index != arm.index:
            return node
        recorder = _Recorder(node, round(arm.record_at_s * 1e6))
        recorders.append(recorder)
        return recorder

    closed_loop.make_node = boot
    try:
        # through the simulated bus: the recorder sees the node's calls only where the loop
        # makes them through the node's methods (the direct HIL link calls the C itself)
        closed_loop.ClosedLoop(dataclasses.replace(cfg), direct_hil=False).run()
    finally:
        closed_loop.make_node = make_node
    recorder = recorders[0]
    if recorder.snapshot is None or not recorder.done:
        raise ValueError(f"the run ended before a whole period from {arm.record_at_s} s")
    period = Period(arm, recorder.node, recorder.snapshot, recorder.calls)
    period.restore()
    return period
