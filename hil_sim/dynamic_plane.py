"""The modules' 1 kHz dynamic tasks of the closed loop's fast path, run late in C batches.

With the direct HIL link (hil_sim/hil_link.py) a module's dynamic task touches only its own
node and its row of the plant's pressure command, and it takes its clock as an argument. So it
need not run at its own instant: it may run at any later point before the next event that
reads or changes that node or the plant, with its own instant's clock. :class:`DynamicPlane`
keeps each module's task grid as the scheduler would (the same activation times: the node
clock's grid point plus its next jitter draw, drawn when the previous activation runs, in the
same order as the node's other tasks draw theirs) without an event per activation, and runs
the activations that are due in one C call (``hil_link_dynamic_batch``) at the points where
the order matters:

- the plant step at t: the activations before t, and one at t exactly if the scheduler would
  have run it first (its activation was scheduled before the plant step's: by the instant
  that drew it, and at the same instant, by the order the two ran in then);
- the node's kinematic and status tasks, a restart, the loop's record at t: the activations
  before t (each of those was scheduled a period or more earlier than an activation at t, so
  it runs first);
- an arm-bus frame delivered at t, and the end of the run: every activation up to t (bus
  events run after tasks of the same nanosecond).

tests/test_dynamic_plane.py: the same arm-bus log, plant state, pressures and counters as the
scheduler's events, over runs long enough for the rare same-nanosecond ties.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from hil_sim import cfirmware
from hil_sim.clock import PPB
from hil_sim.hil_link import HilLink, LinkedSlot
from hil_sim.scheduler import Scheduler

U32 = 0xFFFFFFFF


class _Grid:
    """One module's dynamic-task grid: the next activation's time and how it was drawn."""

    __slots__ = ("clock", "k", "next_ns", "drawn_at", "before_plant", "runs")

    def __init__(self, clock: Any, k: int, next_ns: int, drawn_at: int) -> None:
        self.clock = clock
        self.k = k
        self.next_ns = next_ns  #: the next activation [global ns]
        self.drawn_at = drawn_at  #: the instant the scheduler would have scheduled it [ns]
        #: whether what drew next_ns ran before the plant step of its instant (at the start:
        #: the module's tasks are scheduled before the plant's)
        self.before_plant = True
        self.runs = 0


class DynamicPlane:
    """Every module's dynamic task of ``link``'s slots, every ``period_ns`` of its clock from
    local ``phase_ns`` (see the module docstring); the plant steps every ``plant_ns`` from 0."""

    def __init__(self, sched: Scheduler, link: HilLink, slots: Sequence[LinkedSlot],
                 period_ns: int, plant_ns: int, phase_ns: int = 0) -> None:
        lib, ffi = cfirmware.load()
        self._batch = lib.hil_link_dynamic_batch
        self._sched = sched
        self._link = link
        self.period_ns = period_ns
        self.phase_ns = phase_ns
        self.plant_ns = plant_ns
        self._grids: list[_Grid] = []
        #: activations that fell on a plant step's nanosecond: [run before it, after it]
        self.plant_ties = [0, 0]
        n = len(slots)
        self._capacity = 4 * n
        self._index = ffi.new("int32_t[]", self._capacity)
        self._now_us = ffi.new("uint32_t[]", self._capacity)
        self._plant_us = ffi.new("uint32_t[]", self._capacity)
        self._sent = ffi.new("int32_t[]", self._capacity)
        self._slots = list(slots)

    def add(self, slot: LinkedSlot) -> None:
        """Start ``slot``'s grid now, as Scheduler.every would (its first jitter draw now)."""
        clock = slot.sim_node.clock
        now = self._sched.now
        local_now = clock.to_local(now)
        k = -((self.phase_ns - local_now) // self.period_ns) if local_now > self.phase_ns else 0
        first = clock.to_global(self.phase_ns + k * self.period_ns) + clock.jitter()
        self._grids.append(_Grid(clock, k, max(first, now), now))

    @property
    def runs(self) -> list[int]:
        """Activations run so far, per module."""
        return [grid.runs for grid in self._grids]

    def catch_up(self, t_ns: int, inclusive: bool) -> None:
        """Run every activation before ``t_ns`` [ns] (and at it, if ``inclusive``)."""
        self._run_due(t_ns, 1 if inclusive else 0)

    def before_plant_step(self) -> None:
        """Run what the scheduler would have run before the plant step now."""
        self._run_due(self._sched.now, 2)

    def _run_due(self, t_ns: int, tie: int) -> None:
        """tie: 0 an activation at t_ns waits, 1 it runs, 2 the plant step's rule."""
        count = 0
        index, now_us, plant_us = self._index, self._now_us, self._plant_us
        plant_drawn = max(t_ns - self.plant_ns, 0)  # when the plant step at t_ns was scheduled
        period, phase = self.period_ns, self.phase_ns
        for i, grid in enumerate(self._grids):
            while True:
                d = grid.next_ns
                if d > t_ns:
                    break
                before_plant = False
                if d == t_ns:
                    if tie == 0:
                        break
                    if tie == 2:
                        drawn = grid.drawn_at
                        if not (drawn < plant_drawn
                                or (drawn == plant_drawn and grid.before_plant)):
                            self.plant_ties[1] += 1
                            break  # scheduled after the plant step: runs after it
                        self.plant_ties[0] += 1
                        before_plant = True
                if count == self._capacity:
                    self._flush(count)
                    count = 0
                clock = grid.clock
                index[count] = i
                now_us[count] = (clock.to_local(d) // 1000) & U32
                plant_us[count] = (d // 1000) & U32
                count += 1
                grid.runs += 1
                # the next activation, as Task._fire draws it when this one runs
                grid.k = k = grid.k + 1
                nxt = phase + k * period
                nxt = clock.offset_ns - ((-nxt * PPB) // clock._rate)
                if clock.jitter_ns:
                    nxt += int(clock._rng.random() * clock._span)
                grid.next_ns = nxt if nxt >= d else d
                grid.drawn_at = d
                grid.before_plant = before_plant
        if count:
            self._flush(count)

    def _flush(self, count: int) -> None:
        link = self._link
        self._batch(link.c_nodes, link.c_outboxes, count, self._index, self._now_us,
                    link.plant_io.c_plant_io, self._plant_us, self._sent)
        sent, index = self._sent, self._index
        for k in range(count):
            if sent[k]:
                link.count_command(index[k], sent[k])

    def wrap(self, fn: Callable[[], None]) -> Callable[[], None]:
        """``fn`` (a task of a node, or the loop's record) with the activations before its
        instant run first."""
        sched = self._sched

        def run() -> None:
            self._run_due(sched.now, 0)
            fn()

        return run
