"""Receive path of one node: every check a frame passes before its data reaches a control law.

API (all state preallocated in ``__init__``; ``receive`` allocates nothing)::

    rx = RxChecker(frames.arm_bus(n), "MODULE_03")           # once, at init
    code = rx.receive(can_id, dlc, data, now_us)              # per received frame
    if code > 0:                     # accepted: code is the kind (frames.KIND_*)
        slot = rx.last_slot          # rx.slot_module[slot]: sender's module index (0 = global)
        raw = rx.raw[slot]           # decoded raw signal ints, index = signal index of the frame
        rx.codecs[slot].to_fixed(raw, fx)                     # -> Q24 / Q30 / kPa Q16 values
    elif code == IGNORED: ...        # known frame this node does not consume (not an error)
    else: ...                        # rejected: code is one of the REJ_* values (< 0)
    rx.fresh(slot, now_us)           # data age check: False if never received or too old
    counter = rx.copy_slot(slot, mine)  # a task's consistent copy of raw[slot] (see below)

Arguments: ``can_id`` SocketCAN style (bit 31 = CAN_EFF_FLAG for 29-bit IDs, which this
protocol never uses), ``dlc`` = number of data bytes (python-can ``msg.dlc``; 16 for an FD tip
frame), ``data`` = the payload buffer (at least ``dlc`` bytes are read, never more),
``now_us`` = receive time [us] on the node's monotonic clock (int).

Checks, in order (each rejection increments ``counts[-code]``; ``counts[0]`` counts IGNORED):

1. ``REJ_UNKNOWN_ID``: the ID is not allocated by the protocol (or is extended).
2. ``REJ_WRONG_SENDER``: the ID is one this node transmits itself (another node sends with
   our ID), or it belongs to a module index > N (a node that is not part of this arm).
3. ``IGNORED``: a known frame the node is not a DBC receiver of (e.g. other modules' status),
   or one that several nodes send (AddrGrant, AddrClaim: firmware/addressing.py's frames).
4. ``REJ_DLC``: length differs from the frame definition (or the buffer is shorter).
5. ``REJ_CRC``: E2E profile 1 CRC with data ID = CAN ID does not match.
6. ``REJ_RANGE``: a signal outside its declared range (counter 15, undefined enum code,
   pressure above the limit, non-finite or out-of-range float32).
7. Alive counter against the last accepted frame of this slot, if that one is still fresh:
   delta 0 -> ``REJ_REPEATED``; delta 1 -> ok; delta 2..max_delta -> ok, delta - 1 frames
   added to ``lost`` (and ``slot_lost``); larger deltas (out-of-order, duplicates of older
   frames, big jumps) -> ``REJ_WRONG_SEQUENCE`` without resynchronising. When the slot is
   stale (or never received) any valid counter is accepted as a fresh start, so a sender that
   restarted recovers after one timeout.

Timeouts (data age): per slot, default ``DEFAULT_TIMEOUT_CYCLES`` x the frame's cycle time;
override per kind with ``timeouts_us={frames.KIND_MODULE_TIP: 25_000, ...}``.

Preemption (task and priority model): on the MCU ``receive`` runs in the bus's CAN receive
interrupt (the arm and the HIL receive interrupts at one priority, never nested; one checker per
bus, so they share nothing) and preempts the 1 kHz and 100 Hz tasks that read the slots.
``receive`` is the only writer of its checker. A task that read ``raw[slot]`` element by element
while the interrupt rewrote it would get a torn sample (half of one frame, half of the next), so
the hand-off is a sequence lock per slot: ``slot_seq[slot]`` is incremented before the slot's
raw values, counter, time and valid flag are written and again after (odd while a write is in
progress; a 32-bit counter that wraps as the C's ``uint32_t``), and ``copy_slot(slot, dest)``
copies ``raw[slot]`` into the task's own buffer and returns the slot's alive counter of the same
frame, retrying while the sequence was odd or changed during the copy. The writer is never
preempted by a reader, so the retry ends (never call ``copy_slot`` from a context that preempts
``receive``). In sequential Python it copies once. The other fields a task reads (``counts``,
``accepted``, ``lost``, ``slot_lost``, ``slot_time_us``, ``slot_valid``) are single words, each
consistent by itself; call ``fresh`` before ``copy_slot`` (a frame landing in between only makes
the copy newer). The C twin is firmware/c/rx_check.{h,c}.
"""

from __future__ import annotations

from array import array

from firmware import e2e, frames
from firmware.codec import FrameCodec
from firmware.frames import Bus

IGNORED: int = 0
REJ_UNKNOWN_ID: int = -1
REJ_WRONG_SENDER: int = -2
REJ_DLC: int = -3
REJ_CRC: int = -4
REJ_RANGE: int = -5
REJ_REPEATED: int = -6
REJ_WRONG_SEQUENCE: int = -7
N_CODES: int = 8  #: counts[] has one entry per code 0, -1, ..., -7
#: counts index -> name
REASON_NAMES: tuple[str, ...] = ("IGNORED", "UNKNOWN_ID", "WRONG_SENDER", "DLC", "CRC",
                                 "RANGE", "REPEATED", "WRONG_SEQUENCE")

DEFAULT_TIMEOUT_CYCLES: int = 3  #: stale after 3 missed cycles by default
DEFAULT_MAX_DELTA: int = 7  #: counter jumps up to 7 are losses, larger ones wrong sequence
CAN_EFF_FLAG: int = 1 << 31
ID_SPACE: int = 0x800  #: 11-bit identifiers
COUNTER_MODULUS: int = e2e.COUNTER_MAX + 1
SEQ_MASK: int = 0xFFFFFFFF  #: slot sequences are 32-bit counters, as the C's uint32_t
_ACT_UNKNOWN: int = -1
_ACT_WRONG_SENDER: int = -2
_ACT_IGNORE: int = -3


class RxChecker:
    """Receive checks and per-frame data slots of one node on one bus (see module doc)."""

    def __init__(self, bus: Bus, node: str, timeouts_us: dict[int, int] | None = None,
                 max_delta: int = DEFAULT_MAX_DELTA) -> None:
        if node not in bus.nodes:
            raise ValueError(f"node {node!r} is not a node of bus {bus.name!r}")
        if not 1 <= max_delta < COUNTER_MODULUS - 1:
            raise ValueError(f"max_delta must be in 1..{COUNTER_MODULUS - 2}, got {max_delta}")
        timeouts_us = timeouts_us or {}
        for kind, t in timeouts_us.items():
            if not 0 < kind < frames.KIND_COUNT or not isinstance(t, int) or t <= 0:
                raise ValueError(f"timeouts_us: bad entry {kind!r}: {t!r} "
                                 "(kind code -> positive int microseconds)")
        self.node: str = node
        self.n_modules: int = bus.n_modules
        self.max_delta: int = max_delta
        hil = bus.name == frames.HIL_BUS_NAME
        self.id_action: list[int] = [_ACT_UNKNOWN] * ID_SPACE
        for can_id in range(ID_SPACE):
            kind, module = frames.decode_id(can_id, hil)
            if kind and module > bus.n_modules:
                self.id_action[can_id] = _ACT_WRONG_SENDER
        # frames that several nodes send (the chain-addressing frames) are no slot of any
        # node: firmware/addressing.py checks and consumes them itself
        subscribed = [fr for fr in bus.frames
                      if node in fr.receivers and fr.sender != node and not fr.senders]
        for fr in bus.frames:
            if fr.senders:
                self.id_action[fr.can_id] = _ACT_IGNORE
            elif fr.sender == node:
                self.id_action[fr.can_id] = _ACT_WRONG_SENDER
            elif node not in fr.receivers:
                self.id_action[fr.can_id] = _ACT_IGNORE
        n = len(subscribed)
        self.n_slots: int = n
        self.codecs: list[FrameCodec] = [FrameCodec(fr) for fr in subscribed]
        self.slot_kind: list[int] = [fr.kind for fr in subscribed]
        self.slot_module: list[int] = [fr.module for fr in subscribed]
        self.slot_id: list[int] = [fr.can_id for fr in subscribed]
        self.raw: list[list[int]] = [[0] * len(fr.signals) for fr in subscribed]
        self.slot_time_us: list[int] = [0] * n
        self.slot_counter: list[int] = [0] * n
        self.slot_valid: list[bool] = [False] * n
        self.slot_lost: list[int] = [0] * n
        #: odd while receive writes the slot (copy_slot); an array of machine words, so that
        #: incrementing it allocates nothing that stays (a list would hold a new int object
        #: from 257 on)
        self.slot_seq: array[int] = array("L", [0] * n)
        self.slot_timeout_us: list[int] = [
            timeouts_us.get(fr.kind, DEFAULT_TIMEOUT_CYCLES * fr.cycle_ms * 1000)
            for fr in subscribed]
        for slot, fr in enumerate(subscribed):
            self.id_action[fr.can_id] = slot
        self._scratch: list[int] = [0] * max(len(fr.signals) for fr in bus.frames)
        self.counts: list[int] = [0] * N_CODES
        self.accepted: int = 0
        self.lost: int = 0
        self.last_slot: int = -1

    def slot_of(self, kind: int, module: int = 0) -> int:
        """Slot index of (kind, module index), or -1 if this node does not receive it."""
        for slot in range(self.n_slots):
            if self.slot_kind[slot] == kind and self.slot_module[slot] == module:
                return slot
        return -1

    def _reject(self, code: int) -> int:
        self.counts[-code] += 1
        return code

    def receive(self, can_id: int, dlc: int, data: bytes | bytearray, now_us: int) -> int:
        """Check one frame; kind code (> 0) if accepted, IGNORED, or a REJ_* code (< 0)."""
        if can_id < 0 or can_id >= ID_SPACE:
            return self._reject(REJ_UNKNOWN_ID)
        slot = self.id_action[can_id]
        if slot < 0:
            if slot == _ACT_IGNORE:
                self.counts[0] += 1
                return IGNORED
            if slot == _ACT_WRONG_SENDER:
                return self._reject(REJ_WRONG_SENDER)
            return self._reject(REJ_UNKNOWN_ID)
        codec = self.codecs[slot]
        if dlc != codec.length or len(data) < dlc:
            return self._reject(REJ_DLC)
        if not e2e.crc_ok(data, dlc, can_id):
            return self._reject(REJ_CRC)
        scratch = self._scratch
        codec.unpack(data, scratch)
        if not codec.in_range(scratch):
            return self._reject(REJ_RANGE)
        counter = scratch[1]
        if self.fresh(slot, now_us):
            delta = counter - self.slot_counter[slot]
            if delta < 0:
                delta += COUNTER_MODULUS
            if delta == 0:
                return self._reject(REJ_REPEATED)
            if delta > self.max_delta:
                return self._reject(REJ_WRONG_SEQUENCE)
            self.lost += delta - 1
            self.slot_lost[slot] += delta - 1
        seq = self.slot_seq
        seq[slot] = (seq[slot] + 1) & SEQ_MASK  # odd: the slot is being written
        dest = self.raw[slot]
        k = 0
        while k < codec.n_signals:
            dest[k] = scratch[k]
            k += 1
        self.slot_counter[slot] = counter
        self.slot_time_us[slot] = now_us
        self.slot_valid[slot] = True
        seq[slot] = (seq[slot] + 1) & SEQ_MASK  # even: the slot is consistent again
        self.accepted += 1
        self.last_slot = slot
        return self.slot_kind[slot]

    def copy_slot(self, slot: int, dest: list[int]) -> int:
        """Copy ``raw[slot]`` into ``dest`` (the task's own buffer, at least as long) and
        return the slot's alive counter of the same frame, consistent under preemption by
        ``receive``: retried while the slot's sequence was odd or changed during the copy."""
        seq = self.slot_seq
        src = self.raw[slot]
        n = self.codecs[slot].n_signals
        while True:
            begin = seq[slot]
            if begin & 1 == 0:
                k = 0
                while k < n:
                    dest[k] = src[k]
                    k += 1
                counter = self.slot_counter[slot]
                if seq[slot] == begin:
                    return counter

    def fresh(self, slot: int, now_us: int) -> bool:
        """True if the slot holds data no older than its timeout."""
        return self.slot_valid[slot] and now_us - self.slot_time_us[slot] <= \
            self.slot_timeout_us[slot]

    def age_us(self, slot: int, now_us: int) -> int:
        """Age [us] of the slot's data, -1 if nothing was ever accepted."""
        if not self.slot_valid[slot]:
            return -1
        return now_us - self.slot_time_us[slot]

    def rejected(self) -> int:
        """Total rejected frames (every REJ_* reason, unknown IDs included; not IGNORED)."""
        total = 0
        k = 1
        while k < N_CODES:
            total += self.counts[k]
            k += 1
        return total

    def carry_from(self, old: RxChecker) -> None:
        """Take over ``old``'s received data and counters (a run-time topology change, not a
        receive path: it allocates): every slot of this checker whose CAN ID ``old`` also
        received keeps its raw values, alive counter, time, validity, losses and sequence;
        the totals (counts, accepted, lost) carry on. Slots ``old`` did not have start empty."""
        for slot in range(self.n_slots):
            src = old.id_action[self.slot_id[slot]]
            if src < 0 or old.slot_id[src] != self.slot_id[slot]:
                continue
            self.raw[slot][:] = old.raw[src]
            self.slot_time_us[slot] = old.slot_time_us[src]
            self.slot_counter[slot] = old.slot_counter[src]
            self.slot_valid[slot] = old.slot_valid[src]
            self.slot_lost[slot] = old.slot_lost[src]
            self.slot_seq[slot] = old.slot_seq[src]
        self.counts[:] = old.counts
        self.accepted = old.accepted
        self.lost = old.lost
