"""Receive threads: move frames from python-can buses into one queue for the loop's thread.

A firmware node is single-threaded, like an MCU whose receive interrupt only fills a mailbox:
one :class:`RxPump` thread per bus puts ``(tag, message)`` into a shared queue, and the
node's deadline loop takes them out while it waits for its next deadline. Frames with one of
``drop_ids`` (the receiver's own IDs: udp_multicast loops a socket's own datagrams back) and
error frames are not queued; ``tag=None`` drains a bus nobody reads (a python-can virtual bus
queues every frame for every instance).
"""

from __future__ import annotations

import queue
import threading

import can

from hil_sim.closed_loop import BusTxPort


class RxPump:
    """One receive thread for ``bus`` (see module doc); ``stop()`` ends it."""

    def __init__(self, bus: can.BusABC, out: queue.SimpleQueue | None, tag: str | None,
                 drop_ids: frozenset[int] = frozenset(), poll_s: float = 0.05) -> None:
        self.bus = bus
        self.out = out
        self.tag = tag
        self.drop_ids = drop_ids
        self.poll_s = poll_s
        self.received = 0
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True, name=f"rx-{tag}")
        self.thread.start()

    def _run(self) -> None:
        bus, out, stop, drop = self.bus, self.out, self._stop, self.drop_ids
        while not stop.is_set():
            try:
                msg = bus.recv(timeout=self.poll_s)
            except (can.CanError, OSError, ValueError):
                if stop.is_set():
                    return
                continue
            if msg is None or msg.is_error_frame or msg.arbitration_id in drop:
                continue
            self.received += 1
            if out is not None:
                out.put((self.tag, msg))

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
