"""Fault injection on a live python-can bus: :class:`FaultyBus` wraps ANY ``can.BusABC``.

The same fault objects as the simulated bus (hil_sim/faults.py) drive it, from a
:class:`~hil_sim.faults.FaultPlan`:

- ``rx`` plan: faults on the frames this node RECEIVES: ``IidLoss`` / ``GilbertElliottLoss``
  (dropped), ``Latency`` (held in a delivery queue and released by monotonic time inside
  ``recv``; ``keep_order`` as in the simulation), ``BitCorruption(mode="receiver")`` (payload
  bits flipped), ``Duplicate`` (delivered twice).
- ``tx`` plan: the same faults on the frames this node SENDS, before they reach the wire: lost
  frames are not sent, delayed frames are sent by one background thread at their release time,
  corrupted frames go out with flipped bits (their E2E CRC-8 no longer matches), duplicates
  are sent twice.

Times: fault windows (``start_s`` / ``end_s``) and delays count from the creation of the
wrapper [s, monotonic clock], in arm time: with ``time_scale`` S > 1 (the arm runs S times
slower than the wall clock, hil_sim/runtime/timebase.py) a 5 ms latency holds a frame for 5 * S
wall milliseconds; ``recv``'s timeout stays wall-clock. A delayed received frame's
``timestamp`` is shifted by its delay (same clock as the wrapped bus's timestamps). Scope:
``ids`` and ``receivers`` (matched against ``node``) work as in the simulation; ``senders``
cannot be tested on a live bus, and faults that need the wire (``ErrorFrames``,
``BitCorruption(mode="bus")``, ``Babbler``) raise ValueError. Faults that are not frame faults
(dropouts, sensor and tracker faults) are ignored here.

Threads: ``recv`` is meant for one consumer thread (as python-can's Notifier does); ``send`` may
be called from any thread.
"""

from __future__ import annotations

import heapq
import threading
import time
from typing import Any

import can

from hil_sim.faults import FaultPlan, FrameFaults

NS_PER_S: int = 1_000_000_000


class FaultyBus(can.BusABC):
    """A ``can.BusABC`` that injects faults into a wrapped bus's traffic (see module doc)."""

    def __init__(self, bus: can.BusABC, rx: FaultPlan | None = None,
                 tx: FaultPlan | None = None, *, node: str = "live",
                 channel: str | None = None, own_bus: bool = True, time_scale: float = 1.0,
                 **kwargs: Any) -> None:
        """``bus``: the wrapped bus. ``rx`` / ``tx``: fault plans for received / sent frames.
        ``node``: this node's name (matched by ``receivers`` scopes, names the random streams).
        ``channel``: name matched by the faults' ``channel`` scope (default: the wrapped bus's
        ``channel_info``). ``own_bus``: shut the wrapped bus down with the wrapper.
        ``time_scale``: wall seconds per second of fault time (see module doc)."""
        if not isinstance(bus, can.BusABC):
            raise ValueError(f"bus: must be a can.BusABC, got {type(bus).__name__}")
        self.bus = bus
        self.node = node
        self.own_bus = own_bus
        self.channel_info = f"FaultyBus({bus.channel_info})"
        name = channel if channel is not None else str(bus.channel_info)
        self._rx = self._engine(rx, name, "rx")
        self._tx = self._engine(tx, name, "tx")
        self._t0 = time.monotonic_ns()
        self._scale_milli = round(time_scale * 1000)
        if not 1000 <= self._scale_milli <= 1_000_000:
            raise ValueError(f"time_scale: must be in [1, 1000], got {time_scale!r}")
        self._rx_heap: list[tuple[int, int, can.Message]] = []  # (release ns, seq, msg)
        self._tx_heap: list[tuple[int, int, can.Message]] = []
        self._seq = 0
        self._cond = threading.Condition()
        self._worker: threading.Thread | None = None
        self._closing = False
        #: counters: rx_frames (delivered), rx_lost, rx_corrupted, rx_duplicated, rx_delayed,
        #: tx_frames (handed to the wrapped bus), tx_lost, tx_corrupted, tx_duplicated,
        #: tx_delayed, tx_discarded (delayed sends pending at shutdown)
        self.stats: dict[str, int] = dict.fromkeys(
            ("rx_frames", "rx_lost", "rx_corrupted", "rx_duplicated", "rx_delayed",
             "tx_frames", "tx_lost", "tx_corrupted", "tx_duplicated", "tx_delayed",
             "tx_discarded"), 0)
        super().__init__(channel=bus.channel_info, **kwargs)
        self._can_protocol = bus.protocol

    def _engine(self, plan: FaultPlan | None, channel: str, direction: str) -> FrameFaults | None:
        if plan is None:
            return None
        bad = plan.live_unsupported()
        if bad:
            raise ValueError(f"{direction}: {bad[0]} needs the simulated bus (hil_sim.simbus)")
        engine = plan.frame_faults(channel, f"live-{direction}:{self.node}", live=True)
        return engine if (engine.routes or engine.duplicates) else None

    def _now(self) -> int:
        """Fault time since creation [ns] (wall time / time_scale)."""
        return (time.monotonic_ns() - self._t0) * 1000 // self._scale_milli

    def _wall_s(self, fault_ns: int) -> float:
        """The wall-clock seconds of ``fault_ns`` nanoseconds of fault time."""
        return fault_ns * self._scale_milli / 1000 / NS_PER_S

    def _apply(self, engine: FrameFaults, msg: can.Message, kind: str
               ) -> list[tuple[int, can.Message]]:
        """(release ns since t0, message) list for one frame (empty: lost)."""
        now = self._now()
        copies = 2 if engine.duplicates and engine.duplicate(now, msg.arbitration_id,
                                                             None) else 1
        if copies == 2:
            self.stats[f"{kind}_duplicated"] += 1
        plan = engine.route(now, msg.arbitration_id, None, msg.data, (self.node,)) \
            if engine.routes else None
        if plan is None:
            return [(now, msg)] * copies
        action = plan[0]
        if action is None:
            self.stats[f"{kind}_lost"] += 1
            return []
        release, payload = action
        if payload is not None:
            self.stats[f"{kind}_corrupted"] += 1
        if release > now:
            self.stats[f"{kind}_delayed"] += 1
        if payload is not None or release > now:
            msg = _copy(msg, payload if payload is not None else msg.data)
            if msg.timestamp:
                msg.timestamp += self._wall_s(release - now)
        if copies == 1:
            return [(release, msg)]
        return [(release, msg), (release, _copy(msg, msg.data))]

    # --- receive --------------------------------------------------------------------------
    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        heap = self._rx_heap
        engine = self._rx
        deadline = None if timeout is None else \
            self._now() + int(timeout * NS_PER_S * 1000 // self._scale_milli)
        while True:
            now = self._now()
            if heap and heap[0][0] <= now:
                self.stats["rx_frames"] += 1
                return heapq.heappop(heap)[2], False
            until = deadline
            if heap and (until is None or heap[0][0] < until):
                until = heap[0][0]
            wait = None if until is None else self._wall_s(max(0, until - now))
            msg = self.bus.recv(timeout=wait)
            if msg is not None:
                if engine is None:
                    self.stats["rx_frames"] += 1
                    return msg, False
                for release, m in self._apply(engine, msg, "rx"):
                    self._seq += 1
                    heapq.heappush(heap, (release, self._seq, m))
                continue
            if deadline is not None and self._now() >= deadline and not (
                    heap and heap[0][0] <= self._now()):
                return None, False

    # --- transmit ---------------------------------------------------------------------------
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send ``msg`` through the tx faults (a delayed frame is sent later by a thread)."""
        engine = self._tx
        if engine is None:
            self.bus.send(msg, timeout)
            self.stats["tx_frames"] += 1
            return
        now = self._now()
        for release, m in self._apply(engine, msg, "tx"):
            if release <= now:
                self.bus.send(m, timeout)
                self.stats["tx_frames"] += 1
            else:
                with self._cond:
                    self._seq += 1
                    heapq.heappush(self._tx_heap, (release, self._seq, _copy(m, m.data)))
                    if self._worker is None:
                        self._worker = threading.Thread(target=self._send_loop, daemon=True,
                                                        name=f"FaultyBus-tx-{self.node}")
                        self._worker.start()
                    self._cond.notify()

    def _send_loop(self) -> None:
        heap = self._tx_heap
        with self._cond:
            while not self._closing:
                now = self._now()
                if heap and heap[0][0] <= now:
                    msg = heapq.heappop(heap)[2]
                    self._cond.release()
                    try:
                        self.bus.send(msg)
                        self.stats["tx_frames"] += 1
                    except can.CanError:
                        self.stats["tx_lost"] += 1
                    finally:
                        self._cond.acquire()
                    continue
                wait = self._wall_s(heap[0][0] - now) if heap else None
                self._cond.wait(wait)

    def shutdown(self) -> None:
        """Stop the send thread (pending delayed sends are discarded), then the wrapped bus."""
        if self._is_shutdown:
            return
        with self._cond:
            self._closing = True
            self.stats["tx_discarded"] += len(self._tx_heap)
            self._tx_heap.clear()
            self._cond.notify_all()
        if self._worker is not None:
            self._worker.join(timeout=1.0)
        super().shutdown()
        if self.own_bus:
            self.bus.shutdown()


def _copy(m: can.Message, data: bytes | bytearray) -> can.Message:
    return can.Message(m.timestamp, m.arbitration_id, m.is_extended_id, m.is_remote_frame,
                       m.is_error_frame, m.channel, m.dlc, bytearray(data), m.is_fd, m.is_rx,
                       m.bitrate_switch, m.error_state_indicator)
