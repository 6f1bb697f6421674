"""An in-process CAN bus for parts that share one process: python-can interface ``local``.

python-can's ``virtual`` interface deep-copies every frame into a locked queue of every bus on
the channel and applies each receiver's filters only when it reads, so a frame costs a deep
copy and a queue round trip per bus on the channel, wanted or not: on the HIL I/O channel of
an in-process launch, where each module's bus takes only its own few IDs, that is almost all
of the launch's time (``softarm calibrate``: docs/runtime.md). :class:`LocalBus` is the same
bus without that cost:

- a receiver's ``can_filters`` are applied when a frame is sent, as a CAN controller's
  acceptance filter drops a frame before it reaches the mailbox: a bus gets a copy only of
  the frames it accepts (which buses accept an ID is worked out once, then looked up);
- the copy is a new :class:`can.Message` with the frame's fields (its data a new bytearray),
  stamped with the send time (``preserve_timestamps``: the sender's), ``channel`` and
  ``is_rx`` as the virtual bus sets them: a receiver may change its copy (the bus logger
  re-stamps it) without touching another's;
- each bus's mailbox is a deque: a non-blocking ``recv`` (timeout 0: the cooperative
  executor's polls) takes no lock; a blocking one (python-can's Notifier thread) waits on the
  bus's condition, which a sender notifies only while a reader waits; a reader still
  waiting when the bus shuts down gets ``CanOperationError`` (the bus is closed).

Everything else is python-can's ``BusABC``: every tool that takes a bus takes this one
(``can.Bus(interface="local", channel=...)``; the project registers the interface as a
python-can entry point, pyproject.toml). It does not cross processes (a channel is a name in
this process). ``receive_own_messages`` as in the virtual bus.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any

import can

#: the buses of each channel name in this process (a new tuple at each join and leave, so a
#: sender iterates over the buses of the moment while another thread opens or closes one)
_CHANNELS: dict[str, tuple[LocalBus, ...]] = {}
#: per channel, the buses that accept each (ID, extended) seen so far: the acceptance filters
#: evaluated once per ID, dropped whenever a bus joins, leaves or changes its filters
_ROUTES: dict[str, dict[tuple[int, bool], tuple[LocalBus, ...]]] = {}
_CHANNELS_LOCK = threading.Lock()


class LocalBus(can.BusABC):
    """One bus on an in-process channel (see the module doc)."""

    def __init__(self, channel: Any = "local", can_filters: can.typechecking.CanFilters | None
                 = None, receive_own_messages: bool = False, preserve_timestamps: bool = False,
                 **kwargs: Any) -> None:
        self.channel_info = f"local channel {channel!r}"
        self.receive_own_messages = receive_own_messages
        self.preserve_timestamps = preserve_timestamps
        self._mailbox: deque[can.Message] = deque()
        self._ready = threading.Condition(threading.Lock())
        self._waiting = 0
        self._open = True
        self.channel = str(channel)
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)
        with _CHANNELS_LOCK:
            _CHANNELS[self.channel] = (*_CHANNELS.get(self.channel, ()), self)
            _ROUTES.pop(self.channel, None)

    def _check_open(self) -> None:
        if not self._open:
            raise can.CanOperationError("Cannot operate on a closed bus")

    def _apply_filters(self, filters: can.typechecking.CanFilters | None) -> None:
        """New filters (BusABC.set_filters): the channel's routes are worked out again."""
        _ROUTES.pop(self.channel, None)

    def _accepts(self, msg: can.Message) -> bool:
        """Whether this bus's filters let ``msg`` in (all pass without filters)."""
        filters = self._filters
        if not filters:
            return True
        can_id = msg.arbitration_id
        for f in filters:
            if "extended" in f and f["extended"] != msg.is_extended_id:
                continue
            if (can_id ^ f["can_id"]) & f["can_mask"] == 0:
                return True
        return False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """A copy of ``msg`` into the mailbox of every other bus on the channel that accepts it
        (and this one's with ``receive_own_messages``)."""
        self._check_open()
        stamp = msg.timestamp if self.preserve_timestamps else time.time()
        channel = self.channel
        routes = _ROUTES.get(channel)
        if routes is None:
            routes = _ROUTES[channel] = {}
        key = (msg.arbitration_id, msg.is_extended_id)
        peers = routes.get(key)
        if peers is None:
            peers = routes[key] = tuple(bus for bus in _CHANNELS[channel] if bus._accepts(msg))
        for peer in peers:
            own = peer is self
            if own and not self.receive_own_messages:
                continue
            peer._mailbox.append(can.Message(
                timestamp=stamp, arbitration_id=msg.arbitration_id,
                is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                is_error_frame=msg.is_error_frame, channel=self.channel, dlc=msg.dlc,
                data=bytearray(msg.data), is_fd=msg.is_fd, is_rx=not own,
                bitrate_switch=msg.bitrate_switch,
                error_state_indicator=msg.error_state_indicator))
            if peer._waiting:
                with peer._ready:
                    peer._ready.notify()

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The oldest frame, waiting up to ``timeout`` [s] (None: forever); a poll (timeout 0)
        takes it straight from the mailbox, without BusABC.recv's timing loop and its
        per-frame debug log record (the cooperative executor polls every bus each round)."""
        if timeout is not None and timeout <= 0.0:
            self._check_open()
            mailbox = self._mailbox
            return mailbox.popleft() if mailbox else None
        return super().recv(timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        """The oldest frame of the mailbox, waiting up to ``timeout`` [s] (None: forever) for
        one; the frames are filtered already (the second element: True)."""
        self._check_open()
        mailbox = self._mailbox
        if mailbox:
            return mailbox.popleft(), True
        if timeout is not None and timeout <= 0.0:
            return None, True
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._ready:
            self._waiting += 1  # before looking, so a sender that appends after sees it
            try:
                while not mailbox:
                    left = None if deadline is None else deadline - time.monotonic()
                    if left is not None and left <= 0.0 or not self._open:
                        return None, True
                    self._ready.wait(left)
                return mailbox.popleft(), True
            finally:
                self._waiting -= 1

    def shutdown(self) -> None:
        """Leave the channel; a reader waiting on this bus wakes (and learns it closed)."""
        super().shutdown()
        if self._open:
            self._open = False
            with _CHANNELS_LOCK:
                rest = tuple(bus for bus in _CHANNELS[self.channel] if bus is not self)
                if rest:
                    _CHANNELS[self.channel] = rest
                else:
                    del _CHANNELS[self.channel]
                _ROUTES.pop(self.channel, None)
            with self._ready:
                self._ready.notify_all()
