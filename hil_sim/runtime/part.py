"""What the node and the plant runtimes share: periodic tasks, receive sources, a frame handler,
and two ways to run them.

A :class:`Part` has ``tasks`` (name -> :class:`~hil_sim.runtime.deadline.Periodic`, in arm
time), ``sources`` (its buses, :class:`~hil_sim.runtime.pump.RxSource`) and ``handle(tag,
message)``. ``run(stop)`` runs it alone in the calling thread: one receive thread per source
fills a queue, and the part's :class:`~hil_sim.runtime.deadline.DeadlineLoop` hands the frames
to ``handle`` while it waits for the next deadline (a process per part, or a thread). A
:class:`~hil_sim.runtime.cooperative.Cooperative` executor instead runs the tasks of several
parts in one thread and polls their sources (no receive threads).
"""

from __future__ import annotations

import queue
import threading

import can

from hil_sim.runtime.deadline import NS_PER_S, DeadlineLoop, Periodic
from hil_sim.runtime.pump import RxPump, RxSource
from hil_sim.runtime.timebase import TimeBase

#: what the waker puts into a part's inbox when the part must stop
WAKE: tuple[str, None] = ("wake", None)
#: how often the waker looks at the stop event [s]
WAKE_POLL_S: float = 0.05


class Part:
    """Base of NodeRuntime and PlantRuntime (see module doc); subclasses set ``tasks``,
    ``sources``, ``buses`` and implement ``handle``."""

    timebase: TimeBase
    tasks: dict[str, Periodic]
    sources: list[RxSource]
    buses: list[can.BusABC]

    def handle(self, tag: str, msg: can.Message) -> None:
        """One received frame (``tag`` names the bus it came from)."""
        raise NotImplementedError

    def run(self, stop: threading.Event, duration_s: float | None = None) -> None:
        """Run alone until ``stop`` is set (or ``duration_s`` of arm time elapsed).

        The loop waits for frames in a blocking ``get`` with a timeout; when ``stop`` is set
        (by a signal handler), a waker thread puts ``WAKE`` into the inbox, so the loop sees
        the stop at once even if that ``get`` does not come back by itself (a part under
        SIGTERM once waited there for more than 8 s, on a loaded machine)."""
        inbox: queue.SimpleQueue = queue.SimpleQueue()
        pumps = [RxPump(src, inbox) for src in self.sources]
        scale = self.timebase.scale
        done = threading.Event()

        def waker() -> None:
            while not (stop.wait(WAKE_POLL_S) or done.is_set()):
                pass
            inbox.put(WAKE)

        threading.Thread(target=waker, daemon=True, name="waker").start()

        def wait(timeout_s: float) -> None:
            try:
                item = inbox.get(timeout=timeout_s * scale)
            except queue.Empty:
                return
            while item is not WAKE:
                self.handle(*item)
                try:
                    item = inbox.get_nowait()
                except queue.Empty:
                    return

        loop = DeadlineLoop(list(self.tasks.values()), wait, self.timebase.now_ns)
        until = None if duration_s is None else \
            self.timebase.now_ns() + int(duration_s * NS_PER_S)
        try:
            loop.run(stop, until)
        finally:
            done.set()
            for pump in pumps:
                pump.stop()

    def close(self) -> None:
        """Shut the part's buses down."""
        for bus in self.buses:
            try:
                bus.shutdown()
            except (can.CanError, OSError):
                pass
