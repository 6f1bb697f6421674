"""The closed loop's HIL channel as direct C calls, where the bus could not act on its frames.

With the C firmware and the C plant I/O (hil_sim/cplant_io.py), the sensor frames of a plant
step and the pressure command of a dynamic task are C bytes produced by one C function and
consumed by another. On an ideal HIL channel (no fault, latency, tap or echo; every frame ID
with exactly one receiver, which takes typed frames) the simulated bus would hand each frame
over at once, unchanged (:meth:`hil_sim.simbus.SimBus.direct_receiver`), so :class:`HilLink`
makes that hand-over in C (hil_sim/c/hil_link.c): one call per plant step delivers every
module's pose frames, one call per dynamic task runs it and delivers its command. The frames,
their order, the receivers' clocks and the channel's counters are the bus's
(tests/test_hil_link.py: the same arm-bus log, node states and counters as through the bus).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol

from firmware import frames
from hil_sim import cfirmware
from hil_sim.cplant_io import CPlantIO
from hil_sim.scheduler import SimNode
from hil_sim.simbus import SimBus, SimNodeBus
from host.plant.sensors import SensorReadings


class LinkedSlot(Protocol):
    """What the link needs of one module's slot (hil_sim/closed_loop.py's ModuleSlot)."""

    sim_node: SimNode
    firmware: Any  # a hil_sim.cnode.CModuleNode: c_node, hil_outbox


def _sensor_ids(index: int) -> tuple[int, int, int]:
    """Module ``index``'s (1-based) position, orientation and gravity frame IDs."""
    return (frames.ID_BASE_HIL_TIP_POSITION + index, frames.ID_BASE_HIL_TIP_ORIENTATION + index,
            frames.ID_BASE_HIL_GRAVITY + index)


class HilLink:
    """Direct C delivery on the HIL channel ``hil`` between the plant's port and the modules'
    (see the module docstring); :meth:`build` returns None where the bus must carry them."""

    def __init__(self, hil: SimBus, plant_port: SimNodeBus, plant_io: CPlantIO,
                 slots: Sequence[LinkedSlot], module_ports: Sequence[SimNodeBus],
                 ffi: Any) -> None:
        """Use :meth:`build`, which checks that every frame has a direct receiver."""
        self.hil = hil
        self.plant_port = plant_port
        self.plant_io = plant_io
        self.slots = list(slots)
        n = len(self.slots)
        self._nodes = ffi.new("struct module_node *[]", n)
        self._outboxes: list[Any] = [None] * n
        clocks = [slot.sim_node.clock for slot in self.slots]
        self._offset = ffi.new("int64_t[]", [c.offset_ns for c in clocks])
        self._drift = ffi.new("int64_t[]", [c.drift_ppb for c in clocks])
        #: the modules' clocks for the C (hil_sim/c/node_clock.h)
        self._clocks = ffi.new("struct hil_clocks *", {"offset_ns": self._offset,
                                                       "drift_ppb": self._drift})
        self.refresh()
        ids = [_sensor_ids(i) for i in range(1, n + 1)]
        self._pose_ids = [fid for pos, rot, _ in ids for fid in (pos, rot)]
        self._gravity_ids = [grav for _, _, grav in ids]
        self._module_stats = [port.stats for port in module_ports]
        self._command = [(port, frames.ID_BASE_HIL_PRESSURE_CMD + i)
                         for i, port in enumerate(module_ports, start=1)]

    @classmethod
    def build(cls, hil: SimBus, plant_port: SimNodeBus, plant_io: CPlantIO,
              slots: Sequence[LinkedSlot], module_ports: Sequence[SimNodeBus], ffi: Any
              ) -> HilLink | None:
        """The link, if every sensor frame (plant -> module i's ``module_ports[i - 1]``) and
        every pressure command (module i -> plant) has a direct receiver on ``hil``; else
        None (the bus carries them)."""
        for i, port in enumerate(module_ports, start=1):
            if any(hil.direct_receiver(plant_port, fid) is not port for fid in _sensor_ids(i)):
                return None
            if hil.direct_receiver(port, frames.ID_BASE_HIL_PRESSURE_CMD + i) is not plant_port:
                return None
        return cls(hil, plant_port, plant_io, slots, module_ports, ffi)

    def refresh(self) -> None:
        """Take each slot's current firmware (after a restart)."""
        for i, slot in enumerate(self.slots):
            self._nodes[i] = slot.firmware.c_node
            self._outboxes[i] = slot.firmware.hil_outbox

    def sensor_frames(self, readings: SensorReadings, gravity: bool) -> None:
        """A plant step's frames to every module at its clock now: the poses, and the gravity
        frames if ``gravity``."""
        now = self.hil.sched.now
        self.plant_io.pose_to_nodes(readings, self._nodes, self._clocks, now)
        self._count(self._pose_ids, 2)
        if gravity:
            self.plant_io.gravity_to_nodes(readings, self._nodes, self._clocks, now)
            self._count(self._gravity_ids, 1)

    def _count(self, ids: list[int], per_module: int) -> None:
        """Count the sensor frames ``ids`` just carried, ``per_module`` to each module, as
        :meth:`hil_sim.simbus.SimBus.count_direct` would one by one."""
        hil = self.hil
        per_id = hil.per_id
        for fid in ids:
            per_id[fid] = per_id.get(fid, 0) + 1
        hil.frames += len(ids)
        self.plant_port.stats.tx_frames += len(ids)
        for stats in self._module_stats:
            stats.rx_frames += per_module

    def dynamic_runner(self, index: int) -> Callable[[], None]:
        """Module ``index``'s (1-based) dynamic task as the scheduler's callback: the C task at
        the module's clock, its command handed in C (hil_link_dynamic_to_plant) to the plant
        at the plant's clock, which is global time [us]; both clocks read in C. The node and
        its outbox are looked up at each call (a restart replaces them: :meth:`refresh`)."""
        i = index - 1
        lib, _ = cfirmware.load()
        call = lib.hil_link_dynamic_to_plant
        nodes, outboxes, io = self._nodes, self._outboxes, self.plant_io.c_plant_io
        clocks = self._clocks
        sched = self.hil.sched
        port, cid = self._command[i]
        count, plant_port = self.hil.count_direct, self.plant_port

        def run() -> None:
            sent = call(nodes[i], outboxes[i], clocks, i, sched.now, io)
            if sent:
                count(port, cid, plant_port, sent)

        return run
