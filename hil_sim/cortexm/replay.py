"""A recorded period (hil_sim/cortexm/workload.py) as a node image on a core, replayed call by
call: each call's instructions and stack depth, the frames it sent, and the node's final
state compared byte for byte with the host build's (both as target memory images).

The image: the node's structs as initialised data (hil_sim/cortexm/image.py), its ports on the
emulator's outboxes (hil_sim/cortexm/c/emu_port.c). The host build's final state is written as
an image too and linked the same way, so the two ``node`` objects have one layout and are
compared as bytes, padding included (both zero).
"""

from __future__ import annotations

import bisect
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hil_sim import cfirmware
from hil_sim.cortexm import image, toolchain
from hil_sim.cortexm.cycles import EXCEPTION_CYCLES
from hil_sim.cortexm.emulator import Emulator
from hil_sim.cortexm.workload import Call, Period

#: what the harness calls (kept by the linker)
ENTRY_POINTS: tuple[str, ...] = ("node_on_arm_frame", "node_on_hil_frame", "node_kinematic_task",
                                 "node_dynamic_task", "node_status_task", "node", "emu_arm_box",
                                 "emu_hil_box", "emu_frame", "emu_dynamic_masked")
#: the period's tasks that the load counts, K and D (beside the receive handlers, node_on_*;
#: the 10 Hz status task, a heartbeat, is left out as in K + 10 D + R)
PERIOD_FUNCTIONS = ("node_kinematic_task", "node_dynamic_task")
PORT_OVERRIDES = {"node.arm_port": "{sim_outbox_send, &emu_arm_box}",
                  "node.hil_port": "{sim_outbox_send, &emu_hil_box}"}
PREAMBLE = ('#include "sim_port.h"\n'
            "extern struct sim_outbox emu_arm_box;\nextern struct sim_outbox emu_hil_box;")


def node_objects(node: Any) -> list[tuple[str, Any, bool]]:
    """The C objects of a CModuleNode's image: its own list where it has one."""
    objects = getattr(node, "c_objects", None)
    return objects() if objects is not None else [("node", node._node, False)]


def write_image(node: Any, path: Path) -> Path:
    """The C source of ``node``'s current state as a target image, written to ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(image.c_source(node._ffi, node_objects(node), PORT_OVERRIDES,
                                   preamble=PREAMBLE))
    return path


@dataclass(frozen=True)
class CallCost:
    """One call on the core: instructions executed, clock cycles (M0+ cycle model, None on
    other cores) and deepest stack [bytes]."""

    function: str
    instructions: int
    stack_bytes: int
    cycles: int | None = None


class NodeOnCore:
    """A node image loaded on an emulated core, driven as its interrupts would drive it."""

    def __init__(self, elf: Path, key: str) -> None:
        self.emu = Emulator(elf, key)
        self.node = self.emu.address("node")
        self.frame = self.emu.address("emu_frame")
        self.boxes = (self.emu.address("emu_arm_box"), self.emu.address("emu_hil_box"))
        _, ffi = cfirmware.load()
        self._box_offsets = tuple(ffi.offsetof("struct sim_outbox", name)
                                  for name in ("can_id", "length", "data"))
        data = dict(ffi.typeof("struct sim_outbox").fields)["data"]
        self._frame_bytes = ffi.sizeof(data.type.item)

    def args(self, call: Call) -> tuple[int, ...]:
        """The call's arguments (a frame's bytes written to the receive buffer first)."""
        if call.function in ("node_on_arm_frame", "node_on_hil_frame"):
            self.emu.uc.mem_write(self.frame, call.data)
            return (self.node, call.can_id, call.dlc, self.frame, len(call.data), call.now_us)
        return (self.node, call.now_us)

    def call(self, call: Call) -> CallCost:
        """Run one call to its end."""
        self.emu.call(call.function, *self.args(call))
        return CallCost(call.function, self.emu.instructions, self.emu.stack_bytes,
                        self.emu.cycles)

    def drain(self) -> list[tuple[int, int, bytes]]:
        """The frames in both outboxes, as (port, can_id, data), emptied."""
        sent = []
        off_id, off_len, off_data = self._box_offsets
        read = self.emu.read_u32
        for port, box in enumerate(self.boxes):
            count = read(box)
            for k in range(count):
                length = read(box + off_len + 4 * k)
                data = bytes(self.emu.uc.mem_read(box + off_data + self._frame_bytes * k,
                                                  length))
                sent.append((port, read(box + off_id + 4 * k), data))
            self.emu.uc.mem_write(box, bytes(4))
        return sent

    def state(self) -> bytes:
        """The node's bytes."""
        return self.emu.read("node")


@dataclass
class Replay:
    """A period replayed on a core beside the host build."""

    costs: list[CallCost]
    sent: list[tuple[int, int, bytes]]
    host_sent: list[tuple[int, int, bytes]]
    state_equal: bool

    @property
    def matches_host(self) -> bool:
        return self.state_equal and self.sent == self.host_sent


def build(period: Period, key: str, folder: Path, name: str) -> Path:
    """The ELF of ``period``'s node at the period's start, for TARGETS[key]."""
    period.restore()
    return toolchain.link(key, write_image(period.node, folder / f"{name}.c"), ENTRY_POINTS)


def leader_image(modules: int, key: str, folder: Path, options: tuple[str, ...] = ()) -> Path:
    """The ELF of a freshly booted leader (module N) of a ``modules``-module arm on the
    classic bus, for TARGETS[key]: the image whose flash (.text + .rodata) and module state
    (``node``) bench/cortexm_table.py reports. Its code is what the entry points reach and its
    const data the configuration's layout (the leader has the most receive slots), neither
    its state's values: a recorded period's image has the same sizes, without a closed-loop
    run to record it. ``options``: the firmware's build options (toolchain.firmware_library);
    the image holds the boot topology only."""
    from firmware.node import NodeConfig
    from firmware.port import NullPort
    from hil_sim.cnode import CModuleNode
    node = CModuleNode(NodeConfig(modules=modules, index=modules), NullPort(), NullPort())
    suffix = "".join(f"_{o.lstrip('-D').split('=')[0].lower()}" for o in options)
    return toolchain.link(key, write_image(node, folder / f"leader_{modules}{suffix}.c"),
                          ENTRY_POINTS, options=options)


def replay(period: Period, key: str, folder: Path, name: str) -> Replay:
    """Replay ``period`` on TARGETS[key] and on the host; their frames and final states."""
    core = NodeOnCore(build(period, key, folder, name), key)
    costs, sent = [], []
    for call in period.calls:
        costs.append(core.call(call))
        sent += core.drain()
    host_sent = period.replay_on_host()  # leaves the host node in its final state
    expected = toolchain.link(key, write_image(period.node, folder / f"{name}_expected.c"),
                              ENTRY_POINTS)
    expected_state = Emulator(expected, key).read("node")
    period.restore()
    return Replay(costs, sent, host_sent, core.state() == expected_state)


@dataclass(frozen=True)
class PeriodCost:
    """One recorded period on a core: instructions of the kinematic task (K), of one dynamic
    task (mean and most; ten per period), of the period's receive handlers (R), the deepest
    stack of any one call [bytes], and on the M0+ the clock cycles of those calls (each an
    interrupt: its entry and return, cycles.EXCEPTION_CYCLES, added; None elsewhere)."""

    kinematic: int
    dynamic_mean: float
    dynamic_max: int
    receive: int
    stack_bytes: int
    cycles: int | None = None

    @property
    def control(self) -> float:
        """The control computation of the period: K + 10 D."""
        return self.kinematic + 10 * self.dynamic_mean

    @property
    def instructions(self) -> float:
        """Every instruction of the period: K + 10 D + R."""
        return self.control + self.receive


def period_cost(period: Period, key: str, folder: Path, name: str) -> PeriodCost:
    """Replay ``period`` on TARGETS[key] (RuntimeError if it differs from the host build) and
    sum its costs."""
    result = replay(period, key, folder, name)
    if not result.matches_host:
        raise RuntimeError(f"{key}, {name}: the core's frames or state differ from the host's")
    dynamic = [c.instructions for c in result.costs if c.function == "node_dynamic_task"]
    kept = [c for c in result.costs if c.function in PERIOD_FUNCTIONS
            or c.function.startswith("node_on_")]
    cycles = None
    if all(c.cycles is not None for c in kept):
        cycles = sum(c.cycles + EXCEPTION_CYCLES for c in kept)  # type: ignore[operator]
    return PeriodCost(
        sum(c.instructions for c in result.costs if c.function == "node_kinematic_task"),
        sum(dynamic) / len(dynamic), max(dynamic),
        sum(c.instructions for c in result.costs if c.function.startswith("node_on_")),
        max(c.stack_bytes for c in result.costs), cycles)


def function_profile(period: Period, key: str, folder: Path, function: str
                     ) -> tuple[int, Counter[str]]:
    """Instructions of every call of ``function`` in ``period`` on TARGETS[key], in all, and
    by the firmware (or libgcc) function they ran in (each translated block attributed to
    the symbol it starts in)."""
    core = NodeOnCore(build(period, key, folder, f"profile_{key}"), key)
    starts = sorted((sym.address, name) for name, sym in core.emu.image.symbols.items()
                    if sym.is_function)
    addresses = [address for address, _ in starts]
    shares: Counter[str] = Counter()
    for call in period.calls:
        core.emu.blocks.clear()
        core.call(call)
        if call.function != function:
            continue
        for address, runs in core.emu.blocks.items():
            name = starts[bisect.bisect_right(addresses, address) - 1][1]
            shares[name] += runs * core.emu.block_instructions(address)
    return sum(shares.values()), shares
