"""Receiving: what a part reads from which bus, and the threads that move it to the loop.

A firmware node is single-threaded, like an MCU whose receive interrupt only fills a mailbox.
An :class:`RxSource` is one bus of a part with a tag (``"arm"``, ``"hil"``) and the IDs it
ignores (``drop_ids``: the receiver's own IDs, since udp_multicast loops a socket's own
datagrams back; error frames are ignored too); ``tag=None`` drains a bus nobody reads (a
python-can virtual bus queues every frame for every instance). Two ways to receive:

- :class:`RxPump`, one thread per source, puts ``(tag, message)`` into the part's queue, and
  the part's deadline loop takes them out while it waits for its next deadline (a part in its
  own thread or process);
- :meth:`RxSource.poll` drains the bus without blocking and hands each frame to a handler
  (every part in one thread: hil_sim/runtime/cooperative.py).
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable

import can

from host.nodes.canport import BusTxPort


class RxSource:
    """One bus of a part: its tag and the IDs it ignores (see module doc)."""

    def __init__(self, bus: can.BusABC, tag: str | None,
                 drop_ids: frozenset[int] = frozenset()) -> None:
        self.bus = bus
        self.tag = tag
        self.drop_ids = drop_ids
        self.received = 0

    def poll(self, handler: Callable[[str, can.Message], None]) -> int:
        """Hand every frame waiting on the bus to ``handler(tag, message)`` without blocking;
        the number of frames handed over."""
        bus, drop, tag = self.bus, self.drop_ids, self.tag
        handed = 0
        while True:
            try:
                msg = bus.recv(timeout=0.0)
            except (can.CanError, OSError, ValueError):
                return handed
            if msg is None:
                return handed
            if msg.is_error_frame or msg.arbitration_id in drop:
                continue
            self.received += 1
            if tag is not None:
                handler(tag, msg)
                handed += 1


class RxPump:
    """One receive thread for ``source`` into ``out`` (see module doc); ``stop()`` ends it."""

    def __init__(self, source: RxSource, out: queue.SimpleQueue | None,
                 poll_s: float = 0.05) -> None:
        self.source = source
        self.out = out
        self.poll_s = poll_s
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True, name=f"rx-{source.tag}")
        self.thread.start()

    def _run(self) -> None:
        src, out, stop = self.source, self.out, self._stop
        bus, drop = src.bus, src.drop_ids
        while not stop.is_set():
            try:
                msg = bus.recv(timeout=self.poll_s)
            except (can.CanError, OSError, ValueError):
                if stop.is_set():
                    return
                continue
            if msg is None or msg.is_error_frame or msg.arbitration_id in drop:
                continue
            src.received += 1
            if out is not None and src.tag is not None:
                out.put((src.tag, msg))

    def stop(self) -> None:
        """End the thread (within one poll period)."""
        self._stop.set()
        self.thread.join(timeout=2.0)


class SafeTxPort(BusTxPort):
    """BusTxPort that reports a full transmit queue as False (counted) instead of raising."""

    def __init__(self, bus: can.BusABC, fd: bool) -> None:
        super().__init__(bus, fd)
        self.errors = 0

    def send(self, can_id: int, data: bytearray, length: int) -> bool:
        """Queue one frame; False (and ``errors`` + 1) if the bus refused it."""
        try:
            return super().send(can_id, data, length)
        except (can.CanError, OSError):
            self.errors += 1
            return False
