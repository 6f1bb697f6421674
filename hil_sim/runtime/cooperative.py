"""Every part of a ``virtual``-bus launch in ONE thread: a cooperative wall-clock executor.

python-can's ``virtual`` bus lives in one process, so the parts share the GIL: as threads (one
per node, one for the plant, plus receive threads) they take turns at the interpreter's
switch interval, and the plant thread missed 30-85 % of its 2 ms steps on this project's
shared 2-core machine. Here instead one thread runs the periodic tasks of every part on their
deadlines (earliest first, the same :func:`~hil_sim.runtime.deadline.start_task` rules:
overruns counted and skipped, the plant catching up) and, after every task and between
deadlines, polls every part's buses and hands each frame to its part at once (a frame sent by
a task reaches its receivers before the next task starts: the sensor-to-valve delay is the
executor's own latency). This is what an RTOS does with several tasks on one core; the nodes
keep separate firmware state, bus instances and clocks.

Parts come and go while it runs (``add`` / ``remove``, thread-safe: applied by the executor
between tasks), for the dropout tests. Frames sent by other threads (the host commander) are
delivered at the next poll (at most ``idle_s`` later).

The executor keeps, per part, the wall-clock time spent in its tasks and in polling its buses
(``busy_ns``): what each part costs on this machine, which the calibration
(hil_sim/runtime/calibrate.py) reads after a run on a stepped clock.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from time import perf_counter_ns

from hil_sim.runtime.deadline import NS_PER_S, Periodic, next_deadline, start_task
from hil_sim.runtime.part import Part
from hil_sim.runtime.timebase import TimeBase


class Cooperative:
    """Runs several :class:`~hil_sim.runtime.part.Part` in one thread (see module doc)."""

    def __init__(self, timebase: TimeBase, idle_s: float = 1e-3) -> None:
        if not 0 < idle_s <= 0.1:
            raise ValueError(f"idle_s: must be in (0, 0.1] s, got {idle_s!r}")
        self.timebase = timebase
        self.idle_s = idle_s
        self.parts: dict[str, Part] = {}
        self.tasks: list[Periodic] = []
        self._requests: queue.SimpleQueue[Callable[[], None]] = queue.SimpleQueue()
        self.owner: dict[int, str] = {}  # id(task) -> name of its part
        self.busy_ns: dict[str, int] = {}  # part name -> wall time in its tasks and polls [ns]
        self.polls = 0
        self.frames = 0
        self.cpu_s = 0.0  # CPU time of the executor thread [s]
        self.wall_s = 0.0  # its wall-clock run time [s]

    # --- parts (any thread) ---------------------------------------------------------------
    def add(self, name: str, part: Part) -> threading.Event:
        """Start ``part`` under ``name`` (its deadlines count from when it is added).
        Returns an event set once it runs."""
        done = threading.Event()

        def request() -> None:
            self._add(name, part)
            done.set()

        self._requests.put(request)
        return done

    def remove(self, name: str, then: Callable[[Part], None] | None = None) -> threading.Event:
        """Stop running the part ``name``; ``then(part)`` runs in the executor after it left.
        Returns an event set once done."""
        done = threading.Event()

        def request() -> None:
            part = self.parts.pop(name, None)
            if part is not None:
                ids = {id(t) for t in part.tasks.values()}
                self.tasks = [t for t in self.tasks if id(t) not in ids]
                for task_id in ids:
                    self.owner.pop(task_id, None)
                if then is not None:
                    then(part)
            done.set()

        self._requests.put(request)
        return done

    def _add(self, name: str, part: Part) -> None:
        if name in self.parts:
            raise ValueError(f"part {name!r} is already running")
        now = self.timebase.now_ns()
        for task in part.tasks.values():
            task.next_ns = now + task.phase_ns
        self.parts[name] = part
        self.busy_ns.setdefault(name, 0)
        for task in part.tasks.values():
            self.owner[id(task)] = name
        self.tasks.extend(part.tasks.values())

    def _serve_requests(self) -> None:
        while True:
            try:
                request = self._requests.get_nowait()
            except queue.Empty:
                return
            request()

    # --- the loop (one thread) ------------------------------------------------------------
    def _deliver(self) -> None:
        """Poll every part's buses until no frame is left (handling one may send others)."""
        busy = self.busy_ns
        while True:
            self.polls += 1
            handed = 0
            for name, part in self.parts.items():
                t0 = perf_counter_ns()
                handle = part.handle
                for source in part.sources:
                    handed += source.poll(handle)
                busy[name] += perf_counter_ns() - t0
            if not handed:
                return
            self.frames += handed

    def run(self, stop: threading.Event, until_ns: int | None = None) -> None:
        """Run until ``stop`` is set (or arm time reaches ``until_ns``)."""
        cpu0, wall0 = time.thread_time(), time.monotonic()
        try:
            self._loop(stop, until_ns)
        finally:
            self.cpu_s += time.thread_time() - cpu0
            self.wall_s += time.monotonic() - wall0

    def _loop(self, stop: threading.Event, until_ns: int | None) -> None:
        clock = self.timebase.now_ns
        idle_ns = int(self.idle_s * NS_PER_S)
        while not stop.is_set():
            self._serve_requests()
            self._deliver()
            now = clock()
            if until_ns is not None and now >= until_ns:
                return
            if not self.tasks:
                self.timebase.sleep(self.idle_s)
                continue
            task = min(self.tasks, key=next_deadline)
            if now < task.next_ns:
                wait_ns = min(task.next_ns - now, idle_ns)
                if until_ns is not None:
                    wait_ns = min(wait_ns, until_ns - now)
                self.timebase.sleep(wait_ns / NS_PER_S)
                continue
            t0 = perf_counter_ns()
            start_task(task, now, clock)
            self.busy_ns[self.owner[id(task)]] += perf_counter_ns() - t0
