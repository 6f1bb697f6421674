"""The ONE deterministic discrete-event scheduler of the simulated-time closed loop.

Time is an integer number of nanoseconds of simulated global time (``Scheduler.now``), starting
at 0. Everything that happens in a simulated run is an event on one heap: periodic tasks of the
nodes (each on its node's own :class:`~hil_sim.clock.NodeClock`), one-shot events, the buses'
end-of-frame and delivery events (hil_sim/simbus.py) and the fault windows (hil_sim/faults.py).

Ordering (reproducible runs): events run by ``(time, order, seq)``: earlier time first; at the
same nanosecond, ``ORDER_TASK`` events (tasks, one-shots, fault windows) before ``ORDER_BUS``
events (end of frame, delivery, arbitration); ties within a class in the order they were
scheduled (``seq``, a global insertion counter). There is no wall clock and no randomness here,
so the same inputs always give the same event sequence.

Nodes: :meth:`Scheduler.add_node` creates a :class:`SimNode` (name, clock, up/down state).
A node that is down (node dropout, hil_sim/faults.py) has its tasks skipped (the task grid keeps
running, so a restarted node resumes on its own grid) and its bus ports clear their queues;
callbacks registered in ``SimNode.on_down`` / ``SimNode.on_up`` tell the node's code.

Callbacks are plain callables ``fn(*args)``; they read the time from ``Scheduler.now`` [ns] (or
``node.local_ns()`` / ``node.local_us()`` for the node's own clock).
"""

from __future__ import annotations

import heapq
from collections.abc import Callable
from typing import Any

from hil_sim.clock import NS_PER_S, PPB, NodeClock

ORDER_TASK: int = 0  #: tasks, one-shot events, fault windows
ORDER_BUS: int = 1  #: bus events (end of frame, delivery): after tasks of the same ns

#: a scheduled event: [time_ns, order, seq, fn or None (cancelled), args]
Event = list


class SimNode:
    """One node (MCU, plant, tracker, host, logger) of a simulated run."""

    __slots__ = ("name", "index", "clock", "up", "on_down", "on_up", "_sched")

    def __init__(self, sched: Scheduler, name: str, index: int, clock: NodeClock) -> None:
        self.name: str = name
        self.index: int = index  #: 0, 1, ... in order of ``add_node`` (the deterministic order)
        self.clock: NodeClock = clock
        self.up: bool = True
        #: callables ``fn(node)`` run when the node goes down / comes back up
        self.on_down: list[Callable[[SimNode], None]] = []
        self.on_up: list[Callable[[SimNode], None]] = []
        self._sched = sched

    def local_ns(self) -> int:
        """The node's local clock now [ns]."""
        return self.clock.to_local(self._sched.now)

    def local_us(self) -> int:
        """The node's local clock now [us] (floor), e.g. ``now_us`` of firmware/rx_check.py."""
        return self.clock.to_local(self._sched.now) // 1000

    def set_down(self) -> None:
        """Power the node off: its tasks are skipped, listeners (bus ports first) are told."""
        if self.up:
            self.up = False
            for fn in self.on_down:
                fn(self)

    def set_up(self) -> None:
        """Power the node back on (a restart): ``on_up`` callbacks reinitialise its code."""
        if not self.up:
            self.up = True
            for fn in self.on_up:
                fn(self)

    def __repr__(self) -> str:
        return f"SimNode({self.name!r}, up={self.up})"


class Task:
    """A periodic task: ``fn(*args)`` at local times ``phase + k * period`` of its node's clock,
    each activation delayed by the clock's jitter. Skipped (not run) while its node is down."""

    __slots__ = ("sched", "node", "period_ns", "phase_ns", "fn", "args", "k", "active",
                 "runs", "skipped", "_fire_ref")

    def __init__(self, sched: Scheduler, node: SimNode | None, period_ns: int, phase_ns: int,
                 fn: Callable[..., Any], args: tuple[Any, ...]) -> None:
        self.sched = sched
        self.node = node
        self.period_ns = period_ns
        self.phase_ns = phase_ns
        self.fn = fn
        self.args = args
        self.k: int = 0  #: index of the next activation
        self.active: bool = True
        self.runs: int = 0  #: activations run
        self.skipped: int = 0  #: activations skipped because the node was down
        self._fire_ref = self._fire

    def _time_of(self, k: int) -> int:
        local = self.phase_ns + k * self.period_ns
        if self.node is None:
            return local
        clock = self.node.clock
        return clock.to_global(local) + clock.jitter()

    def _fire(self) -> None:
        if not self.active:
            return
        node = self.node
        if node is None or node.up:
            self.runs += 1
            self.fn(*self.args)
        else:
            self.skipped += 1
        if not self.active:  # cancelled by its own callback
            return
        self.k = k = self.k + 1
        sched = self.sched
        # _time_of(k) inline (one activation per task and period: the loop's busiest path)
        t = self.phase_ns + k * self.period_ns
        if node is not None:
            clock = node.clock
            t = clock.offset_ns - ((-t * PPB) // clock._rate)
            if clock.jitter_ns:
                t += int(clock._rng.random() * clock._span)
        if t < sched.now:  # jitter of the previous activation exceeded a period
            t = sched.now
        sched._seq += 1
        heapq.heappush(sched._heap, [t, ORDER_TASK, sched._seq, self._fire_ref, ()])

    def cancel(self) -> None:
        """Stop the task (its pending activation becomes a no-op)."""
        self.active = False


class Scheduler:
    """Deterministic discrete-event scheduler in integer nanoseconds (see module doc)."""

    def __init__(self) -> None:
        self.now: int = 0  #: simulated global time [ns]
        self.events_run: int = 0  #: events executed so far (cancelled ones not counted)
        self._heap: list[Event] = []
        self._seq: int = 0
        self._stopped: bool = False
        self.nodes: dict[str, SimNode] = {}

    @property
    def now_s(self) -> float:
        """Simulated global time [s]."""
        return self.now / NS_PER_S

    # --- nodes ------------------------------------------------------------------------------
    def add_node(self, name: str, clock: NodeClock | None = None) -> SimNode:
        """Register node ``name`` (unique) with its clock (default: ideal, = global time)."""
        if not name or not isinstance(name, str):
            raise ValueError(f"name: a node needs a non-empty string name, got {name!r}")
        if name in self.nodes:
            raise ValueError(f"name: node {name!r} already exists")
        node = SimNode(self, name, len(self.nodes), clock if clock is not None else NodeClock())
        self.nodes[name] = node
        return node

    def node(self, name: str) -> SimNode:
        """The node called ``name``; ValueError if there is none."""
        try:
            return self.nodes[name]
        except KeyError:
            known = sorted(self.nodes)
            raise ValueError(f"node: no node named {name!r} (known: {known})") from None

    # --- events -----------------------------------------------------------------------------
    def at(self, t_ns: int, fn: Callable[..., Any], *args: Any, order: int = ORDER_TASK) -> Event:
        """Run ``fn(*args)`` at global time ``t_ns`` [ns] (>= now). Returns a handle for
        :meth:`cancel`."""
        if t_ns < self.now:
            raise ValueError(f"t_ns: {t_ns} ns is in the past (now = {self.now} ns)")
        self._seq += 1
        ev = [t_ns, order, self._seq, fn, args]
        heapq.heappush(self._heap, ev)
        return ev

    def after(self, dt_ns: int, fn: Callable[..., Any], *args: Any,
              order: int = ORDER_TASK) -> Event:
        """Run ``fn(*args)`` ``dt_ns`` [ns] (>= 0) from now."""
        if dt_ns < 0:
            raise ValueError(f"dt_ns: must be >= 0, got {dt_ns}")
        return self.at(self.now + dt_ns, fn, *args, order=order)

    def post(self, t_ns: int, fn: Callable[..., Any], args: tuple[Any, ...] = (),
             order: int = ORDER_BUS) -> None:
        """Unchecked fast :meth:`at` for the bus models' per-frame events (``t_ns`` >= now)."""
        self._seq += 1
        heapq.heappush(self._heap, [t_ns, order, self._seq, fn, args])

    @staticmethod
    def cancel(event: Event) -> None:
        """Cancel a pending event returned by :meth:`at` / :meth:`after` (no-op if it ran)."""
        event[3] = None

    def every(self, period_ns: int, fn: Callable[..., Any], *args: Any,
              node: SimNode | None = None, phase_ns: int = 0) -> Task:
        """Periodic task ``fn(*args)`` every ``period_ns`` [ns] of ``node``'s local clock
        (global time if ``node`` is None), first at local time ``phase_ns`` (>= 0), or at the
        first grid point not in the past if the node's clock is already beyond it."""
        if not isinstance(period_ns, int) or period_ns <= 0:
            raise ValueError(f"period_ns: must be a positive int [ns], got {period_ns!r}")
        if not isinstance(phase_ns, int) or phase_ns < 0:
            raise ValueError(f"phase_ns: must be an int >= 0 [ns], got {phase_ns!r}")
        task = Task(self, node, period_ns, phase_ns, fn, args)
        local_now = self.now if node is None else node.clock.to_local(self.now)
        if local_now > phase_ns:  # skip grid points already past
            task.k = -((phase_ns - local_now) // period_ns)
        t = max(task._time_of(task.k), self.now)
        self._seq += 1
        heapq.heappush(self._heap, [t, ORDER_TASK, self._seq, task._fire_ref, ()])
        return task

    # --- running ----------------------------------------------------------------------------
    def run_until(self, t_ns: int) -> int:
        """Run every event with time <= ``t_ns``, then set ``now = t_ns`` (unless stopped).
        Returns the number of events run."""
        heap = self._heap
        pop = heapq.heappop
        self._stopped = False
        n = 0
        while heap and heap[0][0] <= t_ns:
            ev = pop(heap)
            fn = ev[3]
            if fn is None:
                continue
            self.now = ev[0]
            fn(*ev[4])
            n += 1
            if self._stopped:
                self.events_run += n
                return n
        if t_ns > self.now:
            self.now = t_ns
        self.events_run += n
        return n

    def run_for(self, dt_ns: int) -> int:
        """:meth:`run_until` ``now + dt_ns``."""
        return self.run_until(self.now + dt_ns)

    def stop(self) -> None:
        """Make the running :meth:`run_until` return after the current event."""
        self._stopped = True

    def pending(self) -> int:
        """Number of events on the heap (cancelled ones included until they are popped)."""
        return len(self._heap)
