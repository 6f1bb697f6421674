"""Modelled CAN bus in simulated time, behind python-can's ``BusABC`` interface.

One :class:`SimBus` is the medium of one channel (the arm bus, the HIL I/O channel). Each node
attaches with :meth:`SimBus.attach` and gets its own :class:`SimNodeBus`, a ``can.BusABC``: the
node's code calls ``send(msg)`` and ``recv(timeout=0)`` exactly as on a real python-can bus.
Everything runs on the :class:`~hil_sim.scheduler.Scheduler`; there are no threads.

Arbitrated mode (default, a real CAN bus):

- Frame duration = the exact bit count of host/bus/bitlen.py (stuff bits included, SOF to the end of
  the 3-bit intermission) at ``bitrate`` (and ``data_bitrate`` for the BRS phase of CAN FD
  frames), rounded to the ns; computed at ``send`` and cached by frame content.
- When the bus is idle and frames are pending, arbitration picks the frame with the lowest
  arbitration key among the head frames of every node's transmit queue: lower identifier wins;
  for equal 11 leading bits a base frame beats an extended one and a data frame a remote one
  (the real bitwise arbitration). Frames queued at the same nanosecond all take part (sends by
  tasks at time t are queued before the bus arbitrates at t, see scheduler ordering). Two nodes
  with the same ID: the node attached first wins (a real bus would see a bit error).
- Transmit queue per node: ``"priority"`` (mailboxes: the node offers its lowest pending ID)
  or ``"fifo"`` (a single queue: the oldest frame blocks the others, priority inversion);
  optional size (``send`` raises ``can.CanOperationError`` when full).
- End of frame (end of intermission): the frame is delivered to every OTHER attached node (and
  back to the sender if ``receive_own_messages``, with ``is_rx`` False), then the next
  arbitration starts at once (the intermission is part of the frame length).
- Faults (hil_sim/faults.py): an attempt destroyed by ``ErrorFrames`` or ``BitCorruption(mode=
  "bus")`` occupies the bus for the bits sent so far plus an error frame (6 flag + 8 delimiter +
  3 intermission bits), then the frame re-enters arbitration (automatic retransmission, no
  retry limit, no bus-off). ``Duplicate``: error in the last EOF bit, receivers already took the
  frame, the transmitter retransmits (14 extra bit times). Loss, latency and receiver
  corruption act per receiver at delivery. ``Babbler`` adds a transmitter.

Ideal mode (``arbitration=False``): a point-to-point channel without contention or bit timing
(the HIL I/O channel, which stands for each module's own ADC/DAC wiring): ``send`` delivers at
``now + latency_s`` to every other node, in send order; no busy time is accounted. Loss,
latency, corruption and duplicates still apply. Its typed path, ``SimNodeBus.send_data(can_id,
data)`` with receivers attached with a ``data_callback(can_id, dlc, data)``, hands a classic
frame to the receivers without a ``can.Message`` where no fault, latency, tap or echo can act
on it (same order, same counts; anywhere else it is a ``send``): the plant and the modules'
sensor and valve frames, a dozen per simulated millisecond, take it.

Delivered messages: one ``can.Message`` per frame, shared by all receivers and the tap, with
``timestamp`` = end of frame [s of simulated global time], ``channel`` = the channel name,
``is_rx`` True. Treat received messages as read-only. A receiver whose delivery a fault delays
or corrupts gets its own copy stamped with its delivery time. ``send`` copies the caller's
message, so the caller may reuse and modify it immediately.

Receiving: ``recv`` never blocks (simulated time cannot pass inside a call): it returns the
oldest pending frame that passes the python-can filters, or None, whatever ``timeout``. With
``rx_callback`` every delivered frame is instead passed to ``rx_callback(msg)`` at delivery time
(a receive interrupt). ``send_periodic`` is not available (use ``Scheduler.every``).

Units: bitrates [bit/s] (int), times [ns] (int) unless a name ends in ``_s`` [s].
"""

from __future__ import annotations

import heapq
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import can
from can.typechecking import CanFilters

from hil_sim.clock import NS_PER_S, s_to_ns
from hil_sim.faults import ERROR_FRAME_BITS, Babbler, FaultPlan, FrameFaults
from hil_sim.scheduler import ORDER_BUS, Scheduler, SimNode
from host.bus import bitlen

#: a typed receive: ``(can_id, dlc, data)`` of a classic data frame (SimNodeBus.send_data)
DataCallback = Callable[[int, int, bytes], Any]


class RxGroup(Protocol):
    """Receivers whose frames one call hands over (SimNodeBus.join_rx_group): the bus sets
    ``pending[member]`` for each receiver of a frame, then calls ``flush``."""

    pending: Any  # indexable by member, item assignment of 1

    def flush(self, m: can.Message) -> None: ...

TX_QUEUE_KINDS: tuple[str, ...] = ("priority", "fifo")
DUPLICATE_EXTRA_BITS: int = ERROR_FRAME_BITS - 3  #: error at the last EOF bit: no IFS before it
_CACHE_LIMIT: int = 1 << 16  #: duration cache entries before it is cleared


class NodeStats:
    """Frame counters of one node on one channel."""

    __slots__ = ("tx_frames", "tx_errors", "tx_dropped", "rx_frames", "rx_lost",
                 "rx_corrupted", "rx_overflow")

    def __init__(self) -> None:
        self.tx_frames = 0  #: frames transmitted completely (duplicates' re-sends included)
        self.tx_errors = 0  #: attempts ended by an error frame (each one is retransmitted)
        self.tx_dropped = 0  #: frames never sent: queue cleared at dropout, sent while down,
        #: queue full, or sender powered off in the middle of the frame
        self.rx_frames = 0  #: frames delivered to the node (queued or given to rx_callback)
        self.rx_lost = 0  #: frames a loss fault took from this receiver
        self.rx_corrupted = 0  #: frames delivered with payload bits flipped
        self.rx_overflow = 0  #: frames dropped because the receive queue was full

    def as_dict(self) -> dict[str, int]:
        """The counters by name."""
        return {name: getattr(self, name) for name in self.__slots__}


@dataclass(frozen=True)
class BusStats:
    """Snapshot of a channel's statistics (:meth:`SimBus.stats`)."""

    channel: str
    elapsed_s: float  #: simulated time since the bus was created [s]
    busy_s: float  #: time the wire carried frames or error frames [s]
    load: float  #: busy_s / elapsed_s (0 in ideal mode)
    frames: int  #: frames completed (delivered)
    error_frames: int  #: error frames (destroyed attempts and duplicate-causing errors)
    per_id: dict[int, int]  #: completed frames per arbitration ID
    nodes: dict[str, dict[str, int]]  #: NodeStats.as_dict() per attached node

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (IDs as ``"0x123"`` strings)."""
        return {"channel": self.channel, "elapsed_s": self.elapsed_s, "busy_s": self.busy_s,
                "load": self.load, "frames": self.frames, "error_frames": self.error_frames,
                "per_id": {f"0x{k:03X}": v for k, v in sorted(self.per_id.items())},
                "nodes": self.nodes}


def arbitration_key(can_id: int, extended: bool, remote: bool) -> int:
    """Integer whose order is the CAN arbitration order (lower wins): the bits ID[11], RTR/SRR,
    IDE, ID extension[18], RTR as sent on the wire."""
    if extended:
        return ((can_id >> 18) << 21) | (3 << 19) | ((can_id & 0x3FFFF) << 1) | int(remote)
    return (can_id << 21) | (int(remote) << 20)


class SimNodeBus(can.BusABC):
    """One node's port on a :class:`SimBus` (create with :meth:`SimBus.attach`)."""

    def __init__(self, medium: SimBus, name: str, node: SimNode | None, *, tx_queue: str,
                 tx_queue_size: int | None, rx_queue_size: int | None,
                 receive_own_messages: bool, rx_callback: Callable[[can.Message], Any] | None,
                 can_filters: CanFilters | None, accept_ids: frozenset[int] | None = None,
                 data_callback: DataCallback | None = None) -> None:
        self._medium = medium
        self.name: str = name
        self.node: SimNode | None = node
        self.channel_info = f"SimBus channel {medium.channel!r}, node {name!r}"
        self.stats = NodeStats()
        self.receive_own_messages = receive_own_messages
        self._fifo = tx_queue == "fifo"
        self._txq: Any = deque() if self._fifo else []
        self._tx_limit = tx_queue_size or 0
        self._rx: deque[can.Message] = deque()
        self._rx_limit = rx_queue_size or 0
        if data_callback is not None and rx_callback is None:
            def rx_callback(m: can.Message) -> Any:
                return data_callback(m.arbitration_id, m.dlc, m.data)
        self._rx_callback = rx_callback
        self._data_callback = data_callback
        self._accept = accept_ids
        self._up = node.up if node is not None else True
        self._rx_group: RxGroup | None = None
        self._rx_member = 0
        super().__init__(channel=medium.channel, can_filters=can_filters)
        self._can_protocol = can.CanProtocol.CAN_FD if medium.fd else can.CanProtocol.CAN_20

    def join_rx_group(self, group: RxGroup, member: int) -> None:
        """Deliver this port's frames through ``group`` (its receiver ``member``) instead of
        its receive callback: the bus counts each frame and marks ``group.pending[member]``,
        then calls ``group.flush(m)`` before the next receiver outside the group and at the
        end of the frame's delivery (hil_sim/arm_fanout.py)."""
        self._rx_group = group
        self._rx_member = member

    # --- python-can interface ---------------------------------------------------------------
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Queue a copy of ``msg`` for transmission (``timeout`` is ignored: never blocks)."""
        self._medium._send(self, msg)

    def send_data(self, can_id: int, data: bytes) -> None:
        """Send a classic data frame with 11-bit ID ``can_id`` and payload ``data`` (0..8
        bytes, not modified afterwards) without a ``can.Message``: the typed path of the HIL
        channel. On an ideal channel with no frame faults, no latency, no tap and no echo of
        own frames, the frame reaches the receivers' ``data_callback`` (a ``can.Message``
        for a receiver without one) at once, in the order and with the counts of
        :meth:`send`; anywhere else it is sent as a ``can.Message`` by :meth:`send`."""
        self._medium._send_data(self, can_id, data)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        rx = self._rx
        return (rx.popleft() if rx else None), False

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """Oldest pending received frame passing the filters, or None (never blocks)."""
        rx = self._rx
        filters = self._filters
        while rx:
            msg = rx.popleft()
            if filters is None or self._matches_filters(msg):
                return msg
        return None

    def __iter__(self) -> Iterator[can.Message]:
        """The frames pending now (stops when none is left, unlike a real bus)."""
        while (msg := self.recv()) is not None:
            yield msg

    def _send_periodic_internal(self, *args: Any, **kwargs: Any) -> Any:
        raise NotImplementedError("send_periodic: not available in simulated time; "
                                  "schedule a task with Scheduler.every")

    def shutdown(self) -> None:
        """Detach from the medium (pending frames are discarded)."""
        if not self._is_shutdown:
            self._medium._detach(self)
        super().shutdown()

    # --- simulation ---------------------------------------------------------------------------
    @property
    def rx_pending(self) -> int:
        """Received frames waiting for ``recv``."""
        return len(self._rx)

    @property
    def tx_pending(self) -> int:
        """Frames waiting in the transmit queue (the one being sent not included)."""
        return len(self._txq)

    def _on_down(self, node: SimNode) -> None:
        self._up = False
        self.stats.tx_dropped += len(self._txq)
        self._txq.clear()
        self._rx.clear()

    def _on_up(self, node: SimNode) -> None:
        self._up = True


class SimBus:
    """The medium of one simulated CAN channel (see module doc)."""

    def __init__(self, sched: Scheduler, channel: str = "arm", *, bitrate: int = 1_000_000,
                 data_bitrate: int | None = None, fd: bool = False, arbitration: bool = True,
                 latency_s: float = 0.0, faults: FaultPlan | None = None,
                 tap: Callable[[can.Message], Any] | None = None,
                 tap_error_frames: bool = False, copy_on_send: bool = True) -> None:
        """``sched``: the run's scheduler. ``channel``: name (Message.channel, fault scope).
        ``bitrate`` [bit/s] nominal; ``data_bitrate`` [bit/s] for CAN FD BRS frames; ``fd``:
        the bus accepts CAN FD frames. ``arbitration`` False: ideal point-to-point channel with
        delivery after ``latency_s`` [s]. ``faults``: the run's FaultPlan (frame faults and
        babblers scoped to this channel act here). ``tap(msg)``: sees every completed frame
        (and, with ``tap_error_frames``, an ``is_error_frame`` message per error frame).
        ``copy_on_send`` False: ``send`` takes ownership of the caller's Message instead of
        copying it (saves ~1 us per frame; the caller must not touch a sent Message again, the
        bus sets its timestamp, channel and is_rx)."""
        if not isinstance(bitrate, int) or bitrate <= 0:
            raise ValueError(f"bitrate: must be a positive int [bit/s], got {bitrate!r}")
        if data_bitrate is not None:
            if not isinstance(data_bitrate, int) or data_bitrate <= 0:
                raise ValueError(f"data_bitrate: must be a positive int [bit/s], "
                                 f"got {data_bitrate!r}")
            if not fd:
                raise ValueError("data_bitrate: only a CAN FD bus (fd=True) has a data bitrate")
        if not channel or not isinstance(channel, str):
            raise ValueError(f"channel: must be a non-empty name, got {channel!r}")
        if latency_s and arbitration:
            raise ValueError("latency_s: only for the ideal channel (arbitration=False); "
                             "use a Latency fault on an arbitrated bus")
        self.sched = sched
        self.channel = channel
        self.bitrate = bitrate
        self.data_bitrate = data_bitrate
        self.fd = fd
        self.arbitration = arbitration
        self.latency_ns = s_to_ns(latency_s, "latency_s")
        if self.latency_ns < 0:
            raise ValueError(f"latency_s: must be >= 0, got {latency_s!r}")
        self.tap = tap
        self.tap_error_frames = tap_error_frames
        self.copy_on_send = copy_on_send
        self.t0 = sched.now
        self.busy_ns = 0  #: wire time of frames and error frames [ns]
        self.frames = 0
        self.error_frames = 0
        self.per_id: dict[int, int] = {}
        self.ports: list[SimNodeBus] = []  #: every port, in attach order (babblers included)
        self._node_stats: dict[str, NodeStats] = {}  # kept after a port's shutdown
        self._listeners: list[SimNodeBus] = []
        self._routes: dict[int, tuple[SimNodeBus, ...]] = {}  # ID -> accepting listeners
        self._busy = False
        self._arb_scheduled = False
        self._cur: tuple[Any, ...] | None = None
        self._cur_port: SimNodeBus | None = None
        self._err_ns = 0
        self._seq = 0
        self._cache: dict[tuple[Any, ...], tuple[int, int]] = {}
        self._classic_bits: Any = None  # frame_bits_classic in C (use_c_timing), or None
        self._bit_ns = NS_PER_S / bitrate
        self._faults: FrameFaults | None = None
        if faults is not None:
            ff = faults.frame_faults(channel)
            if ff.routes or ff.attempts or ff.duplicates:
                self._faults = ff
            if ff.attempts and not arbitration:
                raise ValueError(f"faults: ErrorFrames / BitCorruption(mode='bus') need an "
                                 f"arbitrated bus; channel {channel!r} is ideal")
            for b in faults.babblers(channel):
                self._add_babbler(b)
        self._end_frame_ref = self._end_frame
        self._end_error_ref = self._end_error
        self._arbitrate_ref = self._arbitrate

    # --- nodes ------------------------------------------------------------------------------
    def attach(self, node: SimNode | str, *, tx_queue: str = "priority",
               tx_queue_size: int | None = None, rx_queue_size: int | None = None,
               receive_own_messages: bool = False,
               rx_callback: Callable[[can.Message], Any] | None = None,
               can_filters: CanFilters | None = None,
               accept_ids: Iterable[int] | None = None,
               data_callback: DataCallback | None = None) -> SimNodeBus:
        """A ``can.BusABC`` port for ``node`` (a SimNode, or a name: the node is created on the
        scheduler if it does not exist). ``tx_queue``: "priority" or "fifo"; sizes: None =
        unbounded (a full receive queue drops the new frame and counts rx_overflow).
        ``accept_ids``: the controller's hardware acceptance filter: only frames with these
        IDs reach the node (None = all); frames filtered out are not counted, cost nothing,
        and are not seen by loss faults. ``can_filters``: python-can software filters applied
        in ``recv`` (the node still counts the frame as received). ``data_callback(can_id,
        dlc, data)``: the typed receive of :meth:`SimNodeBus.send_data` (without an
        ``rx_callback`` it also takes every frame that comes as a ``can.Message``)."""
        if isinstance(node, str):
            node = self.sched.nodes.get(node) or self.sched.add_node(node)
        if tx_queue not in TX_QUEUE_KINDS:
            raise ValueError(f"tx_queue: must be one of {TX_QUEUE_KINDS}, got {tx_queue!r}")
        for name, size in (("tx_queue_size", tx_queue_size), ("rx_queue_size", rx_queue_size)):
            if size is not None and (not isinstance(size, int) or size < 1):
                raise ValueError(f"{name}: must be None or an int >= 1, got {size!r}")
        if any(p.name == node.name for p in self.ports):
            raise ValueError(f"node: {node.name!r} is already attached to channel "
                             f"{self.channel!r} (or a Babbler fault uses that name)")
        accept = None if accept_ids is None else frozenset(accept_ids)
        port = SimNodeBus(self, node.name, node, tx_queue=tx_queue, tx_queue_size=tx_queue_size,
                          rx_queue_size=rx_queue_size, receive_own_messages=receive_own_messages,
                          rx_callback=rx_callback, can_filters=can_filters, accept_ids=accept,
                          data_callback=data_callback)
        node.on_down.insert(0, port._on_down)
        node.on_up.insert(0, port._on_up)
        self.ports.append(port)
        self._listeners.append(port)
        self._routes.clear()
        # a node that re-attaches after shutdown keeps counting in the same NodeStats
        port.stats = self._node_stats.setdefault(port.name, port.stats)
        return port

    def _detach(self, port: SimNodeBus) -> None:
        if port in self.ports:
            self.ports.remove(port)
        if port in self._listeners:
            self._listeners.remove(port)
        self._routes.clear()
        port._txq.clear()
        if port.node is not None:
            port.node.on_down.remove(port._on_down)
            port.node.on_up.remove(port._on_up)

    def port(self, name: str) -> SimNodeBus:
        """The attached port of node ``name``."""
        for p in self.ports:
            if p.name == name:
                return p
        raise ValueError(f"node: {name!r} is not attached to channel {self.channel!r}")

    # --- timing -------------------------------------------------------------------------------
    def use_c_timing(self, core: tuple[Any, Any]) -> None:
        """Time classic data frames with the C's frame_bits_classic (hil_sim/c/frame_bits.c,
        equal to host/bus/bitlen.py: tests/test_bus_bitlen.py) from the (lib, ffi) of
        hil_sim.cfirmware; remote and CAN FD frames, and frames bitlen refuses, stay
        bitlen's."""
        lib, ffi = core
        stuff = ffi.new("int32_t *")

        def classic_bits(can_id: int, extended: bool, data: bytes) -> int:
            return int(lib.frame_bits_classic(can_id, extended, 0, len(data),
                                              ffi.from_buffer("uint8_t[]", data), len(data),
                                              stuff))

        self._classic_bits = classic_bits

    def frame_timing(self, msg: can.Message) -> tuple[int, int]:
        """(duration [ns], total bits) of ``msg`` on this bus, from host/bus/bitlen.py (cached;
        classic data frames in C after use_c_timing)."""
        key = (msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.is_fd,
               msg.bitrate_switch, msg.dlc, bytes(msg.data))
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        if msg.is_fd and not self.fd:
            raise ValueError(f"msg.is_fd: channel {self.channel!r} is a classic CAN bus")
        classic = self._classic_bits
        br = self.bitrate
        if (classic is not None and not (msg.is_fd or msg.is_remote_frame or msg.bitrate_switch)
                and len(msg.data) <= 8
                and 0 <= msg.arbitration_id < (1 << (29 if msg.is_extended_id else 11))):
            total = classic(msg.arbitration_id, msg.is_extended_id, key[6])  # the data bytes
            dur = (total * NS_PER_S + br // 2) // br
        else:
            length = bitlen.message_length(msg)
            total = length.total_bits
            if length.data_bits:
                dbr = self.data_bitrate
                if dbr is None:
                    raise ValueError(f"data_bitrate: channel {self.channel!r} has none, needed "
                                     "for a CAN FD frame with bitrate_switch")
                den = br * dbr
                dur = (length.nominal_bits * NS_PER_S * dbr + length.data_bits * NS_PER_S * br
                       + den // 2) // den
            else:
                dur = (length.nominal_bits * NS_PER_S + br // 2) // br
        if len(self._cache) >= _CACHE_LIMIT:
            self._cache.clear()
        hit = self._cache[key] = (dur, total)
        return hit

    # --- transmit path --------------------------------------------------------------------------
    def _send(self, port: SimNodeBus, msg: can.Message) -> None:
        if port._is_shutdown:
            raise can.CanOperationError(f"send: port {port.name!r} is shut down")
        if not port._up:
            port.stats.tx_dropped += 1
            return
        if self.copy_on_send:
            m = can.Message(0.0, msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame,
                            False, self.channel, msg.dlc, bytearray(msg.data), msg.is_fd, True,
                            msg.bitrate_switch, msg.error_state_indicator)
        else:
            m = msg
            m.channel = self.channel
            m.is_rx = True
        if not self.arbitration:
            if msg.is_fd and not self.fd:
                raise ValueError(f"msg.is_fd: channel {self.channel!r} is a classic CAN bus")
            self._ideal_send(port, m)
            return
        dur, bits = self.frame_timing(m)
        q = port._txq
        if port._tx_limit and len(q) >= port._tx_limit:
            port.stats.tx_dropped += 1
            raise can.CanOperationError(f"send: transmit queue of {port.name!r} is full")
        self._seq += 1
        entry = (arbitration_key(m.arbitration_id, m.is_extended_id, m.is_remote_frame),
                 self._seq, m, dur, bits)
        if port._fifo:
            q.append(entry)
        else:
            heapq.heappush(q, entry)
        if not self._busy and not self._arb_scheduled:
            self._arb_scheduled = True
            self.sched.post(self.sched.now, self._arbitrate_ref)

    def _arbitrate(self) -> None:
        self._arb_scheduled = False
        best = None
        best_port = None
        for p in self.ports:
            q = p._txq
            if q and (best is None or q[0][0] < best[0]):
                best = q[0]
                best_port = p
        if best is None:
            self._busy = False
            return
        assert best_port is not None
        if best_port._fifo:
            best_port._txq.popleft()
        else:
            heapq.heappop(best_port._txq)
        self._busy = True
        self._cur = best
        self._cur_port = best_port
        now = self.sched.now
        dur = best[3]
        ff = self._faults
        if ff is not None and ff.attempts:
            m = best[2]
            err_bit = ff.attempt(now, m.arbitration_id, best_port.name, best[4])
            if err_bit >= 0:
                self._err_ns = dur * err_bit // best[4] + round(ERROR_FRAME_BITS * self._bit_ns)
                self.sched.post(now + self._err_ns, self._end_error_ref)
                return
        self.sched.post(now + dur, self._end_frame_ref)

    def _requeue(self, port: SimNodeBus, entry: tuple[Any, ...]) -> None:
        if not port._up or port not in self.ports:
            port.stats.tx_dropped += 1
        elif port._fifo:
            port._txq.appendleft(entry)
        else:
            heapq.heappush(port._txq, entry)

    def _end_error(self) -> None:
        entry, port = self._cur, self._cur_port
        assert entry is not None and port is not None
        self.busy_ns += self._err_ns
        self.error_frames += 1
        port.stats.tx_errors += 1
        self._requeue(port, entry)
        self._tap_error()
        self._arbitrate()

    def _tap_error(self) -> None:
        if self.tap is not None and self.tap_error_frames:
            self.tap(can.Message(timestamp=self.sched.now / NS_PER_S, is_error_frame=True,
                                 channel=self.channel, is_extended_id=False))

    def _end_frame(self) -> None:
        entry, port = self._cur, self._cur_port
        assert entry is not None and port is not None
        now = self.sched.now
        self.busy_ns += entry[3]
        if not port._up or port._is_shutdown:  # sender powered off inside its frame
            port.stats.tx_dropped += 1
            self.error_frames += 1
            self._tap_error()
            self._arbitrate()
            return
        m = entry[2]
        m.timestamp = now / NS_PER_S
        self.frames += 1
        can_id = m.arbitration_id
        self.per_id[can_id] = self.per_id.get(can_id, 0) + 1
        port.stats.tx_frames += 1
        ff = self._faults
        dup = ff is not None and ff.duplicates and ff.duplicate(now, can_id, port.name)
        self._deliver(m, port, now)
        if dup:
            self.error_frames += 1
            port.stats.tx_errors += 1
            self._requeue(port, entry)
            self._tap_error()
            extra = round(DUPLICATE_EXTRA_BITS * self._bit_ns)
            self.busy_ns += extra
            self.sched.post(now + extra, self._arbitrate_ref)
            return
        self._arbitrate()

    def _send_data(self, port: SimNodeBus, can_id: int, data: bytes) -> None:
        """SimNodeBus.send_data: _send, _ideal_send, _deliver and _put in one, where no
        fault, latency, tap or echo can act on the frame."""
        if (self.arbitration or self._faults is not None or self.latency_ns
                or self.tap is not None or port.receive_own_messages or len(data) > 8):
            port.send(can.Message(arbitration_id=can_id, is_extended_id=False, data=data))
            return
        if port._is_shutdown:
            raise can.CanOperationError(f"send: port {port.name!r} is shut down")
        if not port._up:
            port.stats.tx_dropped += 1
            return
        self.frames += 1
        self.per_id[can_id] = self.per_id.get(can_id, 0) + 1
        port.stats.tx_frames += 1
        ports = self._routes.get(can_id)
        if ports is None:
            ports = self._receivers(can_id)
        message = None
        for p in ports:
            if p is port or not p._up:
                continue
            callback = p._data_callback
            if callback is not None:
                p.stats.rx_frames += 1
                callback(can_id, len(data), data)
                continue
            if message is None:
                message = can.Message(self.sched.now / NS_PER_S, can_id, False, False, False,
                                      self.channel, len(data), bytearray(data), False, True)
            self._put((p,), message, None)

    def direct_receiver(self, port: SimNodeBus, can_id: int) -> SimNodeBus | None:
        """The one port that a typed frame (:meth:`SimNodeBus.send_data`) from ``port`` with
        ``can_id`` reaches at once, through its ``data_callback``, now; None where the frame
        would take any other way (arbitration, faults, latency, tap, echo, no or several
        receivers, one without a data callback, a port down or shut down). A caller that
        carries such frames itself counts each with :meth:`count_direct`, so that the
        channel's counters stay the bus's."""
        if (self.arbitration or self._faults is not None or self.latency_ns
                or self.tap is not None or port.receive_own_messages or port._is_shutdown
                or not port._up):
            return None
        ports = [p for p in self._receivers(can_id) if p is not port]
        if len(ports) != 1 or ports[0]._data_callback is None or not ports[0]._up:
            return None
        return ports[0]

    def count_direct(self, port: SimNodeBus, can_id: int, receiver: SimNodeBus,
                     frames: int = 1) -> None:
        """Count ``frames`` typed frames with ``can_id`` that the caller carried from ``port``
        to ``receiver`` (:meth:`direct_receiver`) as :meth:`_send_data` counts them."""
        self.frames += frames
        self.per_id[can_id] = self.per_id.get(can_id, 0) + frames
        port.stats.tx_frames += frames
        receiver.stats.rx_frames += frames

    def _ideal_send(self, port: SimNodeBus, m: can.Message) -> None:
        now = self.sched.now
        t = now + self.latency_ns
        m.timestamp = t / NS_PER_S
        self.frames += 1
        can_id = m.arbitration_id
        self.per_id[can_id] = self.per_id.get(can_id, 0) + 1
        port.stats.tx_frames += 1
        if t == now:
            self._ideal_deliver(m, port)
        else:
            self.sched.post(t, self._ideal_deliver, (m, port))

    def _ideal_deliver(self, m: can.Message, port: SimNodeBus) -> None:
        now = self.sched.now
        ff = self._faults
        dup = ff is not None and ff.duplicates and ff.duplicate(now, m.arbitration_id, port.name)
        self._deliver(m, port, now)
        if dup:
            self._deliver(m, port, now)

    # --- receive path ---------------------------------------------------------------------------
    def _deliver(self, m: can.Message, sender: SimNodeBus, now: int) -> None:
        ff = self._faults
        can_id = m.arbitration_id
        if ff is not None and ff.routes:
            ports = self._routes.get(can_id) or self._receivers(can_id)
            rx = [p for p in ports if p is not sender and p._up]
            plan = ff.route(now, can_id, sender.name, m.data, [p.name for p in rx])
            if plan is not None:
                self._deliver_planned(m, rx, plan, now)
                self._finish(m, sender)
                return
        ports = self._routes.get(can_id)
        if ports is None:
            ports = self._receivers(can_id)
        self._put(ports, m, sender)
        self._finish(m, sender)

    def _receivers(self, can_id: int) -> tuple[SimNodeBus, ...]:
        """Listeners whose acceptance filter passes ``can_id`` (cached per ID)."""
        ports = self._routes[can_id] = tuple(
            p for p in self._listeners if p._accept is None or can_id in p._accept)
        return ports

    def _finish(self, m: can.Message, sender: SimNodeBus) -> None:
        if sender.receive_own_messages and sender._up:
            own = _copy(m, m.data, m.timestamp)
            own.is_rx = False
            self._put((sender,), own, None)
        if self.tap is not None:
            self.tap(m)

    def _deliver_planned(self, m: can.Message, rx: Sequence[SimNodeBus],
                         plan: Sequence[tuple[int, bytearray | None] | None], now: int) -> None:
        for p, action in zip(rx, plan, strict=True):
            if action is None:
                p.stats.rx_lost += 1
                continue
            release, payload = action
            if payload is not None:
                p.stats.rx_corrupted += 1
            if release == now and payload is None:
                self._put((p,), m, None)
                continue
            copy = _copy(m, m.data if payload is None else payload, release / NS_PER_S)
            if release == now:
                self._put((p,), copy, None)
            else:
                self.sched.post(release, self._late, (p, copy))

    def _late(self, p: SimNodeBus, m: can.Message) -> None:
        if p in self._listeners:
            self._put((p,), m, None)

    @staticmethod
    def _put(ports: Sequence[SimNodeBus], m: can.Message, sender: SimNodeBus | None) -> None:
        """Hand ``m`` to each port of ``ports`` that is up, ``sender`` excepted: to its receive
        group (SimNodeBus.join_rx_group, flushed in port order), else its receive callback,
        else its queue (counted as an overflow when the queue is full)."""
        group = None
        for p in ports:
            if p is sender or not p._up:
                continue
            member_of = p._rx_group
            if member_of is not None:
                if group is not member_of:
                    if group is not None:
                        group.flush(m)
                    group = member_of
                p.stats.rx_frames += 1
                member_of.pending[p._rx_member] = 1
                continue
            if group is not None:
                group.flush(m)
                group = None
            cb = p._rx_callback
            if cb is not None:
                p.stats.rx_frames += 1
                cb(m)
            elif p._rx_limit and len(p._rx) >= p._rx_limit:
                p.stats.rx_overflow += 1
            else:
                p.stats.rx_frames += 1
                p._rx.append(m)
        if group is not None:
            group.flush(m)

    # --- babblers -------------------------------------------------------------------------------
    def _add_babbler(self, b: Babbler) -> None:
        if not self.arbitration:
            raise ValueError(f"faults: Babbler needs an arbitrated bus; channel "
                             f"{self.channel!r} is ideal")
        if b.node in self._node_stats:
            raise ValueError(f"faults: Babbler node name {b.node!r} is used twice")
        port = SimNodeBus(self, b.node, None, tx_queue="priority", tx_queue_size=None,
                          rx_queue_size=None, receive_own_messages=False, rx_callback=None,
                          can_filters=None)  # transmits only: not in _listeners
        self.ports.append(port)
        self._node_stats[port.name] = port.stats
        period = max(1, round(NS_PER_S / b.rate_hz))
        start = max(s_to_ns(b.start_s, "start_s"), self.sched.now)
        end = None if b.end_s == float("inf") else s_to_ns(b.end_s, "end_s")
        msg = can.Message(arbitration_id=b.can_id, data=b.data, is_extended_id=False)

        def tick() -> None:
            now = self.sched.now
            if (end is not None and now >= end) or port._is_shutdown:
                return
            if not port._txq:  # at most one pending (plus the one on the wire)
                self._send(port, msg)
            self.sched.post(now + period, tick, (), ORDER_BUS - 1)

        self.sched.post(start, tick, (), ORDER_BUS - 1)

    def shutdown(self) -> None:
        """Shut down every port (attached nodes and babblers); statistics stay readable."""
        for p in list(self.ports):
            p.shutdown()

    # --- statistics -------------------------------------------------------------------------
    @property
    def idle(self) -> bool:
        """True if no frame is on the wire and none is pending."""
        return not self._busy and not any(p._txq for p in self.ports)

    def stats(self) -> BusStats:
        """Statistics since the bus was created."""
        elapsed = self.sched.now - self.t0
        return BusStats(self.channel, elapsed / NS_PER_S, self.busy_ns / NS_PER_S,
                        self.busy_ns / elapsed if elapsed > 0 else 0.0, self.frames,
                        self.error_frames, dict(self.per_id),
                        {name: st.as_dict() for name, st in self._node_stats.items()})


def _copy(m: can.Message, data: bytes | bytearray, timestamp: float) -> can.Message:
    return can.Message(timestamp, m.arbitration_id, m.is_extended_id, m.is_remote_frame, False,
                       m.channel, m.dlc, bytearray(data), m.is_fd, True, m.bitrate_switch,
                       m.error_state_indicator)


class DataTxPort:
    """firmware.port.TxPort on a SimNodeBus through its typed path (:meth:`SimNodeBus.send_data`:
    classic frames, no ``can.Message`` where nothing can act on the frame)."""

    def __init__(self, port: SimNodeBus) -> None:
        self.port = port

    def send(self, can_id: int, data: bytearray, length: int) -> bool:
        self.port.send_data(can_id, bytes(data[:length]))
        return True
