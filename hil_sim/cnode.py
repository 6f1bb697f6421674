"""The C firmware (firmware/c/node.c) as a drop-in for :class:`firmware.node.ModuleNode`.

``CModuleNode(cfg, arm_port, hil_port)`` takes the Python node's arguments and offers what its
drivers use (the receive handlers, the tasks, ``note_overrun``, and the state the loops
record: ``state``, ``stale_neighbours``, ``fault_flags``, ``agent.q_cmd``, the receive
counters). At boot a Python node is built from the same configuration and its whole image
(configuration, frame tables, initial state) is copied into one ``struct module_node``, as a
generator would write the const image of an MCU; from then on the C runs alone. Every frame the
C sends lands in an outbox (hil_sim/c/sim_port.c) that is drained, in order, into the Python
port right after the call that sent it, so the buses see what the Python node would send.

The clock: ``now_us`` is handed to the C modulo 2^32 (its free-running 32-bit counter).
"""

from __future__ import annotations

from typing import Any

from firmware.node import ModuleNode, NodeConfig
from firmware.port import NullPort, TxPort
from hil_sim import cfirmware
from hil_sim.cimage import Image

U32 = 0xFFFFFFFF
#: C fields without a Python attribute of the same form (set by hand below)
ALIASES: dict[str, str | None] = {"is_signed": "signed", "arm_port": None, "hil_port": None,
                                  "rx_store": None, "pose_measured_valid": None,
                                  "pose_measured_us": None}


class _RxCounters:
    """A receive checker's counters, read from the C (what the loops report)."""

    def __init__(self, rx: Any, lib: Any) -> None:
        self._rx = rx
        self._lib = lib

    @property
    def counts(self) -> list[int]:
        return list(self._rx.counts)

    @property
    def accepted(self) -> int:
        return int(self._rx.accepted)

    @property
    def lost(self) -> int:
        return int(self._rx.lost)

    def rejected(self) -> int:
        return int(self._lib.rx_checker_rejected(self._rx))


class _AgentView:
    """The agent's commanded configuration, read from the C."""

    def __init__(self, agent: Any) -> None:
        self._agent = agent

    @property
    def q_cmd(self) -> list[int]:
        return list(self._agent.q_cmd)


class CModuleNode:
    """Module ``cfg.index``'s firmware in C (see the module docstring)."""

    def __init__(self, cfg: NodeConfig, arm_port: TxPort, hil_port: TxPort,
                 core: tuple[Any, Any] | None = None) -> None:
        lib, ffi = core if core is not None else cfirmware.load()
        self._lib = lib
        self._ffi = ffi
        self.cfg = cfg
        self.arm_port = arm_port
        self.hil_port = hil_port
        image = ModuleNode(cfg, NullPort(), NullPort())
        node = ffi.new("struct module_node *")
        cfirmware.copy_to_c(ffi, node, image, ALIASES)
        self._image = Image((lib, ffi), ffi.addressof(node, "rx_store"))
        self._arm_image = self._image.checker("arm_rx", image.arm_rx,
                                              ffi.addressof(node, "arm_rx"))
        self._hil_image = self._image.checker("hil_rx", image.hil_rx,
                                              ffi.addressof(node, "hil_rx"))
        for name in ("tx_tip", "tx_status", "tx_pressure"):
            getattr(node, name).codec = self._image.codec(getattr(image, name).codec)
        node.pose_measured_valid = 1 if image.pose_measured_us >= 0 else 0
        node.pose_measured_us = max(image.pose_measured_us, 0) & U32
        self._arm_box = ffi.new("struct sim_outbox *")
        self._hil_box = ffi.new("struct sim_outbox *")
        send = ffi.addressof(lib, "sim_outbox_send")
        node.arm_port.can_send = send
        node.arm_port.ctx = self._arm_box
        node.hil_port.can_send = send
        node.hil_port.ctx = self._hil_box
        self._node = node
        self.agent = _AgentView(node.agent)
        self.arm_rx = _RxCounters(ffi.addressof(node.arm_rx), lib)
        self.hil_rx = _RxCounters(ffi.addressof(node.hil_rx), lib)

    def _drain(self, box: Any, port: TxPort) -> None:
        count = box.count
        if count:
            box.count = 0
            buffer = self._ffi.buffer
            for k in range(count):
                length = box.length[k]
                port.send(box.can_id[k], bytearray(buffer(box.data[k], length)), length)

    # --- what the drivers call ----------------------------------------------------------
    def on_arm_frame(self, can_id: int, dlc: int, data: bytes | bytearray, now_us: int) -> int:
        """One arm-bus frame into the C receive path; its rx_check code."""
        return self._lib.node_on_arm_frame(self._node, can_id & U32, dlc,
                                           self._ffi.from_buffer("uint8_t[]", data), len(data),
                                           now_us & U32)

    def on_hil_frame(self, can_id: int, dlc: int, data: bytes | bytearray, now_us: int) -> int:
        """One sensor frame into the C receive path; its rx_check code."""
        return self._lib.node_on_hil_frame(self._node, can_id & U32, dlc,
                                           self._ffi.from_buffer("uint8_t[]", data), len(data),
                                           now_us & U32)

    def kinematic_task(self, now_us: int) -> None:
        """The C kinematic task; its tip frame goes out on the arm port."""
        self._lib.node_kinematic_task(self._node, now_us & U32)
        self._drain(self._arm_box, self.arm_port)

    def dynamic_task(self, now_us: int) -> None:
        """The C dynamic task; its pressure frame goes out on the HIL port."""
        self._lib.node_dynamic_task(self._node, now_us & U32)
        self._drain(self._hil_box, self.hil_port)

    def status_task(self, now_us: int) -> None:
        """The C heartbeat; its status frame goes out on the arm port."""
        self._lib.node_status_task(self._node, now_us & U32)
        self._drain(self._arm_box, self.arm_port)

    def note_overrun(self) -> None:
        """A task started after its deadline."""
        self._lib.node_note_overrun(self._node)

    # --- what the loops record ----------------------------------------------------------
    @property
    def state(self) -> int:
        return int(self._node.state)

    @property
    def stale_neighbours(self) -> int:
        return int(self._node.stale_neighbours)

    @property
    def fault_flags(self) -> int:
        return int(self._lib.node_fault_flags(self._node))

    @property
    def sensor_rejected(self) -> int:
        return int(self._node.sensor_rejected)

    @property
    def overruns(self) -> int:
        return int(self._node.overruns)

    def state_differences(self, reference: ModuleNode) -> list[str]:
        """Where this node's whole C state differs from the Python node ``reference`` (every
        field of struct module_node against the attribute of the same name; empty: equal)."""
        node = self._node
        diffs = cfirmware.differences(self._ffi, node, reference, ALIASES)
        diffs += self._arm_image.differences(reference.arm_rx, "arm_rx.")
        diffs += self._hil_image.differences(reference.hil_rx, "hil_rx.")
        measured = reference.pose_measured_us
        if (node.pose_measured_valid, node.pose_measured_us) != \
                (int(measured >= 0), max(measured, 0) & U32):
            diffs.append(f"pose_measured_us: C {node.pose_measured_us} (valid "
                         f"{node.pose_measured_valid}) != {measured}")
        return diffs
