"""Firmware receive path (firmware/rx_check.py): fuzz, sender, counter and age checks."""

from __future__ import annotations

import random
from collections import Counter

import pytest

from firmware import commands, e2e, frames
from firmware.codec import FrameCodec, TxFrame
from firmware.rx_check import (
    IGNORED,
    REASON_NAMES,
    REJ_CRC,
    REJ_DLC,
    REJ_RANGE,
    REJ_REPEATED,
    REJ_UNKNOWN_ID,
    REJ_WRONG_SENDER,
    REJ_WRONG_SEQUENCE,
    RxChecker,
)

N = 8
BUS = frames.arm_bus(N)
LEADER = frames.module_node(N)
FRAME = {fr.name: fr for fr in BUS.frames}
TIP_US = frames.KINEMATIC_PERIOD_MS * 1000


def crc8_bitwise(data: bytes, init: int, xorout: int) -> int:
    """Bitwise CRC-8 poly 0x1D (independent of firmware/e2e.py's table)."""
    crc = init
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ xorout


def _crc_ok_reference(can_id: int, data: bytes, length: int) -> bool:
    plain = bytes([can_id & 0xFF, can_id >> 8]) + bytes(data[1:length])
    return data[0] == crc8_bitwise(plain, 0, 0)


def _random_valid(rng: random.Random, tx: TxFrame) -> bytes:
    raw = [0] * tx.codec.n_signals
    for k in range(2, tx.codec.n_signals):
        raw[k] = rng.randint(tx.codec.raw_min[k], tx.codec.raw_max[k])
    tx.pack(raw)
    return bytes(tx.buf)


def test_fuzz_100k_frames() -> None:
    """Random IDs/DLCs/payloads, valid IDs with wrong DLC, bit flips, replays, bad ranges."""
    rng = random.Random(20261212)
    rx = RxChecker(BUS, LEADER)
    txs = [TxFrame(fr) for fr in BUS.frames]
    known_ids = [fr.can_id for fr in BUS.frames]
    sent: list[tuple[int, bytes]] = []
    tally: Counter[int] = Counter()
    flipped_accepted = 0
    now = 0
    fed = 0
    while fed < 100_000:
        now += rng.randrange(0, 2 * TIP_US // N)
        case = rng.random()
        flipped = False
        if case < 0.25:  # anything: random ID (sometimes extended or negative), DLC, payload
            can_id = rng.choice((rng.randrange(0x800), rng.randrange(1 << 29) | (1 << 31),
                                 rng.randrange(0x800, 1 << 29), -1))
            dlc = rng.randrange(0, 16)
            data = bytes(rng.randrange(256) for _ in range(dlc))
        elif case < 0.45:  # a known ID with random length and payload
            can_id = rng.choice(known_ids)
            dlc = rng.choice((0, 1, 7, 8, 8, 8, 9, 12, 16))
            data = bytes(rng.randrange(256) for _ in range(dlc))
        elif case < 0.9:  # a genuine frame, often damaged
            tx = rng.choice(txs)
            can_id, data, dlc = tx.can_id, _random_valid(rng, tx), tx.length
            sent.append((can_id, data))
            what = rng.random()
            if what < 0.3:
                buf = bytearray(data)
                for bit in rng.sample(range(8 * dlc), rng.choice((1, 2))):
                    buf[bit >> 3] ^= 1 << (bit & 7)
                data, flipped = bytes(buf), True
            elif what < 0.4:
                dlc = rng.choice((0, 1, 2, 3, 4, 5, 6, 7))  # short frame, the same bytes
                data = data[:dlc]
            elif what < 0.45:
                data = data + b"\x00"  # one byte too many
                dlc = len(data)
        elif case < 0.97 and sent:  # replay of an older genuine frame (repeated / out of order)
            can_id, data = sent[rng.randrange(max(0, len(sent) - 5), len(sent))]
            dlc = len(data)
        else:  # a valid CRC over an out-of-range field (counter 15, bad enum, N = 0)
            fr = rng.choice((FRAME["HostCommand"], FRAME["ModuleTip_03"]))
            buf = bytearray(rng.randrange(256) for _ in range(8))
            if rng.random() < 0.5:
                buf[1] |= 0x0F  # counter 15
            else:
                buf[1] = (buf[1] & 0x0F) | 0x30  # HostCommand.Mode = 3 (tip: any bits valid)
            buf[0] = e2e.p01_crc(buf, 8, fr.can_id)
            can_id, data, dlc = fr.can_id, bytes(buf), 8
        code = rx.receive(can_id, dlc, data, now)
        fed += 1
        tally[code] += 1
        if code > 0:
            fr = next(f for f in BUS.frames if f.can_id == can_id)
            assert dlc == fr.length == len(data)
            assert _crc_ok_reference(can_id, data, dlc)
            assert LEADER in fr.receivers and fr.sender != LEADER
            assert code == fr.kind and rx.slot_id[rx.last_slot] == can_id
            assert list(rx.raw[rx.last_slot]) == _unpacked(fr, data)
            flipped_accepted += flipped
        else:
            assert code >= -7, code
    assert sum(tally.values()) == rx.accepted + sum(rx.counts) == fed
    assert flipped_accepted == 0
    for k, name in enumerate(REASON_NAMES):
        assert rx.counts[k] == tally[-k], name
        assert rx.counts[k] > 0, f"reason {name} never exercised"
    assert rx.accepted == sum(v for c, v in tally.items() if c > 0) > 1000
    assert rx.rejected() == sum(rx.counts[1:])


def _unpacked(fr: frames.Frame, data: bytes) -> list[int]:
    out = [0] * len(fr.signals)
    FrameCodec(fr).unpack(data, out)
    return out


def test_unknown_ids_are_ignored_and_counted() -> None:
    rx = RxChecker(BUS, frames.module_node(2))
    frame = bytes(8)
    known = {fr.can_id for fr in frames.arm_bus(frames.MAX_MODULES).frames}
    unknown = [i for i in range(0x800) if i not in known]
    for can_id in unknown:
        assert rx.receive(can_id, 8, frame, 0) == REJ_UNKNOWN_ID
    assert rx.receive(0x101 | (1 << 31), 8, frame, 0) == REJ_UNKNOWN_ID  # extended ID
    assert rx.counts[-REJ_UNKNOWN_ID] == len(unknown) + 1 == rx.rejected()
    assert rx.accepted == 0 and not any(rx.slot_valid)


def _tip(module: int, bus: frames.Bus = BUS) -> TxFrame:
    return TxFrame(next(f for f in bus.frames if f.kind == frames.KIND_MODULE_TIP
                        and f.module == module))


def test_wrong_sender_never_reaches_the_consumer() -> None:
    node = frames.module_node(3)
    rx = RxChecker(frames.arm_bus(3), node)
    own = _tip(3, frames.arm_bus(3))  # another node transmitting with module 3's ID
    own.encode([0, 0, 1000, 2000, 3000])
    assert rx.receive(own.can_id, 8, own.buf, 0) == REJ_WRONG_SENDER
    stranger = _tip(5, frames.arm_bus(8))  # module 5 is not part of a 3-module arm
    stranger.encode([0, 0, 1000, 2000, 3000])
    assert rx.receive(stranger.can_id, 8, stranger.buf, 0) == REJ_WRONG_SENDER
    status = TxFrame(next(f for f in frames.arm_bus(3).frames if f.name == "ModuleStatus_03"))
    status.pack([0, 0, 1, 0, 0, 0, 0, 0, 0])
    assert rx.receive(status.can_id, 8, status.buf, 0) == REJ_WRONG_SENDER
    assert rx.counts[-REJ_WRONG_SENDER] == 3 and rx.accepted == 0 and not any(rx.slot_valid)
    other_status = TxFrame(next(f for f in frames.arm_bus(3).frames
                                if f.name == "ModuleStatus_01"))
    other_status.pack([0, 0, 1, 0, 0, 0, 0, 0, 0])
    assert rx.receive(other_status.can_id, 8, other_status.buf, 0) == IGNORED
    assert rx.counts[0] == 1 and rx.rejected() == 3


def test_counter_checks_repeated_lost_out_of_order() -> None:
    rx = RxChecker(BUS, LEADER)
    tx = _tip(2)
    slot = rx.slot_of(frames.KIND_MODULE_TIP, 2)
    now = 0
    frames_sent = []
    for k in range(20):
        tx.encode([0, 0, 100 * k, 0, 0])
        frames_sent.append(bytes(tx.buf))
    for k in range(4):  # counters 0..3
        now += TIP_US
        assert rx.receive(tx.can_id, 8, frames_sent[k], now) == frames.KIND_MODULE_TIP
    now += TIP_US
    assert rx.receive(tx.can_id, 8, frames_sent[3], now) == REJ_REPEATED  # stale counter
    assert rx.raw[slot][2] == codec_raw(300) and rx.slot_time_us[slot] == now - TIP_US
    assert rx.receive(tx.can_id, 8, frames_sent[1], now) == REJ_WRONG_SEQUENCE  # older one
    assert rx.raw[slot][2] == codec_raw(300)
    assert rx.receive(tx.can_id, 8, frames_sent[6], now) == frames.KIND_MODULE_TIP  # 4, 5 lost
    assert rx.lost == 2 and rx.slot_lost[slot] == 2 and rx.raw[slot][2] == codec_raw(600)
    assert rx.receive(tx.can_id, 8, frames_sent[5], now) == REJ_WRONG_SEQUENCE  # late arrival
    assert rx.receive(tx.can_id, 8, frames_sent[15], now) == REJ_WRONG_SEQUENCE  # jump of 9
    assert rx.counts[-REJ_REPEATED] == 1 and rx.counts[-REJ_WRONG_SEQUENCE] == 3
    # counter wrap 14 -> 0 is in sequence
    for k in range(7, 17):
        now += TIP_US
        assert rx.receive(tx.can_id, 8, frames_sent[k], now) == frames.KIND_MODULE_TIP
    assert rx.slot_counter[slot] == 16 % 15 and rx.lost == 2


def codec_raw(fx: int) -> int:
    return (fx + 64) >> 7


def test_data_age_and_fresh_start_after_timeout() -> None:
    rx = RxChecker(BUS, LEADER, timeouts_us={frames.KIND_MODULE_TIP: 25_000})
    tx = _tip(1)
    slot = rx.slot_of(frames.KIND_MODULE_TIP, 1)
    assert not rx.fresh(slot, 0) and rx.age_us(slot, 0) == -1
    tx.encode([0, 0, 1, 2, 3])
    first = bytes(tx.buf)
    assert rx.receive(tx.can_id, 8, first, 1_000) == frames.KIND_MODULE_TIP
    assert rx.fresh(slot, 26_000) and not rx.fresh(slot, 26_001)
    assert rx.age_us(slot, 26_001) == 25_001
    for _ in range(11):  # a sender that restarts its counter far away
        tx.encode([0, 0, 1, 2, 3])
    assert rx.receive(tx.can_id, 8, tx.buf, 20_000) == REJ_WRONG_SEQUENCE
    assert rx.receive(tx.can_id, 8, tx.buf, 27_000) == frames.KIND_MODULE_TIP  # stale: resync
    # the same counter repeated forever never refreshes the age
    for t in range(30_000, 60_000, 10_000):
        assert rx.receive(tx.can_id, 8, tx.buf, t) == REJ_REPEATED
    assert not rx.fresh(slot, 60_000)
    default = RxChecker(BUS, LEADER)
    status_timeout = default.slot_timeout_us[default.slot_of(frames.KIND_HOST_COMMAND)]
    assert status_timeout == 3 * frames.HOST_PERIOD_MS * 1000


def test_dlc_crc_range_rejections() -> None:
    rx = RxChecker(BUS, LEADER)
    cmd = TxFrame(FRAME["HostCommand"])
    check = e2e.command_check(commands.MODE_START, commands.STRATEGY_FORMATION,
                              commands.GRAPH_PATH, N, cmd.can_id)
    cmd.pack([0, 0, commands.MODE_START, commands.STRATEGY_FORMATION, commands.GRAPH_PATH, N,
              0, check])
    good = bytes(cmd.buf)
    assert rx.receive(cmd.can_id, 7, good[:7], 0) == REJ_DLC
    assert rx.receive(cmd.can_id, 8, good[:7], 0) == REJ_DLC  # buffer shorter than the DLC
    assert rx.receive(cmd.can_id, 8, bytes([good[0] ^ 1]) + good[1:], 0) == REJ_CRC
    bad = bytearray(good)
    bad[1] |= 0x30  # Mode 3 is undefined
    bad[0] = e2e.p01_crc(bad, 8, cmd.can_id)
    assert rx.receive(cmd.can_id, 8, bad, 0) == REJ_RANGE
    bad = bytearray(good)
    bad[2] &= 0x03
    bad[3] &= 0xFE  # ModuleCount 0
    bad[0] = e2e.p01_crc(bad, 8, cmd.can_id)
    assert rx.receive(cmd.can_id, 8, bad, 0) == REJ_RANGE
    assert rx.receive(cmd.can_id, 8, good, 0) == frames.KIND_HOST_COMMAND
    raw = rx.raw[rx.last_slot]
    assert raw[2:] == [commands.MODE_START, commands.STRATEGY_FORMATION, commands.GRAPH_PATH, N,
                       0, check]
    assert [rx.counts[-c] for c in (REJ_DLC, REJ_CRC, REJ_RANGE)] == [2, 1, 2]


def test_hil_bus_node_receives_only_its_sensors() -> None:
    hil = frames.hil_bus(4)
    rx = RxChecker(hil, frames.module_node(2))
    kinds = sorted((rx.slot_kind[s], rx.slot_module[s]) for s in range(rx.n_slots))
    assert kinds == [(frames.KIND_HIL_TIP_POSITION, 2), (frames.KIND_HIL_TIP_ORIENTATION, 2),
                     (frames.KIND_HIL_GRAVITY, 2)]
    plant = RxChecker(hil, frames.PLANT)
    assert plant.n_slots == 4
    for fr in hil.frames:
        tx = TxFrame(fr)
        tx.pack([0] * len(fr.signals))
        code = rx.receive(fr.can_id, 8, tx.buf, 0)
        if fr.module == 2 and fr.sender == frames.PLANT:
            assert code == fr.kind
        elif fr.module == 2:
            assert code == REJ_WRONG_SENDER  # its own pressure command ID
        else:
            assert code == IGNORED


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"node": "MODULE_09"}, "node"),
    ({"max_delta": 14}, "max_delta"),
    ({"timeouts_us": {frames.KIND_MODULE_TIP: 0}}, "timeouts_us"),
])
def test_bad_configuration_names_the_field(kwargs: dict[str, object], field: str) -> None:
    args = {"node": LEADER, **kwargs}
    with pytest.raises(ValueError, match=field):
        RxChecker(BUS, **args)  # type: ignore[arg-type]


# --- the hand-off to the tasks: copy_slot and the slot's sequence lock ---------------------

def _tip_frames(module: int, count: int) -> tuple[TxFrame, list[bytes]]:
    """Module ``module``'s tip frames with counters 0, 1, ... and payloads 1000 k + 1, 2, 3."""
    tx = _tip(module)
    sent = []
    for k in range(count):
        tx.pack([0, 0, 1000 * k + 1, 1000 * k + 2, 1000 * k + 3])
        sent.append(bytes(tx.buf))
    return tx, sent


def test_copy_slot_gives_the_slot_and_its_counter_and_the_sequence_counts_writes() -> None:
    rx = RxChecker(BUS, LEADER)
    rng = random.Random(5)
    txs = [TxFrame(fr) for fr in BUS.frames]
    dest = [-7] * 9
    writes = [0] * rx.n_slots
    now = 0
    for _ in range(3000):
        now += rng.randrange(0, 2000)
        tx = rng.choice(txs)
        data = bytearray(_random_valid(rng, tx)) if rng.random() < 0.8 else bytearray(8)
        if rng.random() < 0.1:
            data[rng.randrange(len(data))] ^= 0x10
        code = rx.receive(tx.can_id, tx.length, data, now)
        if code > 0:
            writes[rx.last_slot] += 1
        assert list(rx.slot_seq) == [2 * w for w in writes]  # even: no write in progress
        slot = rng.randrange(rx.n_slots)
        n = rx.codecs[slot].n_signals
        dest[:] = [-7] * 9
        assert rx.copy_slot(slot, dest) == rx.slot_counter[slot]
        assert dest[:n] == rx.raw[slot] and dest[n:] == [-7] * (9 - n)
    assert min(writes) > 0 and rx.accepted == sum(writes)


class InterruptedBuffer(list):
    """A task's buffer: writing element ``at`` lets the receive interrupt ``isr`` land (once),
    as it may between any two instructions of the copy on the MCU."""

    def __init__(self, n: int, at: int, isr) -> None:
        super().__init__([0] * n)
        self.at = at
        self.isr = isr
        self.writes = 0

    def __setitem__(self, k, value) -> None:
        super().__setitem__(k, value)
        self.writes += 1
        if k == self.at and self.isr is not None:
            isr, self.isr = self.isr, None
            isr()


def _naive_copy(rx: RxChecker, slot: int, dest: list[int]) -> int:
    """The hand-off without the sequence lock: element by element, then the counter."""
    k = 0
    while k < rx.codecs[slot].n_signals:
        dest[k] = rx.raw[slot][k]
        k += 1
    return rx.slot_counter[slot]


@pytest.mark.parametrize("at", range(5))
def test_a_frame_landing_mid_copy_makes_copy_slot_retry_not_tear(at: int) -> None:
    rx = RxChecker(BUS, LEADER)
    tx, sent = _tip_frames(2, 3)
    slot = rx.slot_of(frames.KIND_MODULE_TIP, 2)
    assert rx.receive(tx.can_id, 8, sent[0], 0) == frames.KIND_MODULE_TIP
    old = list(rx.raw[slot])

    def isr() -> None:  # the next frame arrives while the task copies
        assert rx.receive(tx.can_id, 8, sent[1], 1000) == frames.KIND_MODULE_TIP

    # without the lock the task gets the old frame's first values and the new frame's last
    # (or the old values with the new counter)
    torn = InterruptedBuffer(5, at, isr)
    counter = _naive_copy(rx, slot, torn)
    new = list(rx.raw[slot])
    assert (list(torn), counter) not in ((old, 0), (new, 1))
    assert torn[2:at + 1] == old[2:at + 1] and torn[at + 1:] == new[at + 1:]
    # with it, the copy that saw the sequence change is done again: a sample of one frame
    assert rx.receive(tx.can_id, 8, sent[2], 2000) == frames.KIND_MODULE_TIP
    newest = list(rx.raw[slot])
    seq = rx.slot_seq[slot]

    def isr_again() -> None:
        tx.pack([0, 0, 7, 8, 9])
        assert rx.receive(tx.can_id, 8, tx.buf, 3000) == frames.KIND_MODULE_TIP

    dest = InterruptedBuffer(5, at, isr_again)
    assert rx.copy_slot(slot, dest) == 3 == rx.slot_counter[slot]
    assert list(dest) == list(rx.raw[slot]) == [rx.raw[slot][0], 3, 7, 8, 9] != newest
    assert dest.writes == 10 and rx.slot_seq[slot] == seq + 2  # two passes, one write


def test_a_rejected_frame_mid_copy_needs_no_retry() -> None:
    rx = RxChecker(BUS, LEADER)
    tx, sent = _tip_frames(2, 2)
    slot = rx.slot_of(frames.KIND_MODULE_TIP, 2)
    assert rx.receive(tx.can_id, 8, sent[1], 0) == frames.KIND_MODULE_TIP

    def isr() -> None:  # a repeated and a corrupted frame never touch the slot
        assert rx.receive(tx.can_id, 8, sent[1], 500) == REJ_REPEATED
        assert rx.receive(tx.can_id, 8, bytes([sent[1][0] ^ 1]) + sent[1][1:], 600) == REJ_CRC

    dest = InterruptedBuffer(5, 3, isr)
    assert rx.copy_slot(slot, dest) == 1 and list(dest) == rx.raw[slot]
    assert dest.writes == 5 and rx.slot_seq[slot] == 2


class WriterInProgress(list):
    """slot_seq as a reader on another core would see it while the writer is mid-frame: each
    read of the sequence lets the writer take one more of its ``steps``."""

    def __init__(self, values: list[int], steps: list) -> None:
        super().__init__(values)
        self.steps = steps
        self.reads = 0

    def __getitem__(self, k):
        self.reads += 1
        value = super().__getitem__(k)
        if self.steps:
            self.steps.pop(0)()
        return value


def test_copy_slot_waits_while_the_sequence_is_odd() -> None:
    rx = RxChecker(BUS, LEADER)
    tx, sent = _tip_frames(4, 2)
    slot = rx.slot_of(frames.KIND_MODULE_TIP, 4)
    assert rx.receive(tx.can_id, 8, sent[0], 0) == frames.KIND_MODULE_TIP
    target = [0] * 5
    rx.codecs[slot].unpack(sent[1], target)
    raw = rx.raw[slot]

    def bump() -> None:
        list.__setitem__(seq, slot, list.__getitem__(seq, slot) + 1)

    def write(k: int):
        return lambda: raw.__setitem__(k, target[k])

    # the writer has made the sequence odd and written nothing yet; it writes one element
    # per read of the sequence, then the counter, then makes the sequence even again
    steps = [write(k) for k in range(5)] + [lambda: rx.slot_counter.__setitem__(slot, 1), bump]
    seq = WriterInProgress(rx.slot_seq, steps)
    rx.slot_seq = seq
    bump()
    dest = [0] * 5
    assert rx.copy_slot(slot, dest) == 1 and dest == target and raw == target
    assert seq.reads > 7 and seq[slot] % 2 == 0 and not seq.steps


def test_the_slot_sequence_wraps_as_a_32_bit_counter() -> None:
    """slot_seq is the C's uint32_t: from 2^32 - 2 one accepted frame takes it to 0 (and an
    odd value never shows after receive returns)."""
    rx = RxChecker(BUS, LEADER)
    tx, sent = _tip_frames(1, 2)
    slot = rx.slot_of(frames.KIND_MODULE_TIP, 1)
    rx.slot_seq[slot] = (1 << 32) - 2
    assert rx.receive(tx.can_id, 8, sent[0], 0) == frames.KIND_MODULE_TIP
    assert rx.slot_seq[slot] == 0 and rx.copy_slot(slot, [0] * 5) == 0
    assert rx.receive(tx.can_id, 8, sent[1], 10) == frames.KIND_MODULE_TIP
    assert rx.slot_seq[slot] == 2
