"""The closed loop's arm-bus deliveries to the C firmware, one C call per frame.

On the arm bus every module hears every frame: through the ports' receive callbacks, each
delivery is a chain of Python calls (the port's callback, the module's slot, its clock, the C
node's binding) around one C call. :class:`ArmFanOut` joins the module ports of a closed loop
with the C firmware into one receive group of the simulated bus
(:meth:`hil_sim.simbus.SimNodeBus.join_rx_group`): the bus still decides who receives a frame
(route, acceptance, power state, faults' per-receiver plans) and counts it, marks the group's
receivers, and flushes them with one call of ``arm_fanout_deliver`` (hil_sim/c/arm_fanout.c)
before the next receiver outside the group and at the end, so every module gets the frame in
port order at its own clock, as through the callbacks (tests/test_arm_fanout.py).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import can

from hil_sim import cfirmware
from hil_sim.scheduler import Scheduler, SimNode
from hil_sim.simbus import SimNodeBus


class FanOutSlot(Protocol):
    """What the fan-out needs of one module's slot (hil_sim/closed_loop.py's ModuleSlot)."""

    sim_node: SimNode
    arm_port: SimNodeBus
    firmware: Any  # a hil_sim.cnode.CModuleNode: c_node


class ArmFanOut:
    """The receive group of ``slots``' arm ports (see the module docstring)."""

    def __init__(self, sched: Scheduler, slots: Sequence[FanOutSlot]) -> None:
        lib, ffi = cfirmware.load()
        self._deliver = lib.arm_fanout_deliver
        self._ffi = ffi
        self.slots = list(slots)
        n = len(self.slots)
        self._n = n
        self._nodes = ffi.new("struct module_node *[]", n)
        #: receivers marked by the bus for the frame being delivered (uint8 per member)
        self.pending = ffi.new("uint8_t[]", n)
        self._offset = ffi.new("int64_t[]", [s.sim_node.clock.offset_ns for s in self.slots])
        self._drift = ffi.new("int64_t[]", [s.sim_node.clock.drift_ppb for s in self.slots])
        self._sched = sched
        self.refresh()
        for k, slot in enumerate(self.slots):
            slot.arm_port.join_rx_group(self, k)

    def refresh(self) -> None:
        """Take each slot's current firmware (after a restart)."""
        for k, slot in enumerate(self.slots):
            self._nodes[k] = slot.firmware.c_node

    def flush(self, m: can.Message) -> None:
        """Hand ``m`` to every marked receiver, in member order, at its clock now."""
        data = m.data
        self._deliver(self._nodes, self.pending, self._n, self._offset, self._drift,
                      self._sched.now, m.arbitration_id & 0xFFFFFFFF, m.dlc,
                      self._ffi.from_buffer("uint8_t[]", data), len(data))
