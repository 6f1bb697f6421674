"""The C receive checks (firmware/c/rx_check.c) against the Python firmware (firmware/rx_check.py,
issue 15): the compact const tables hil_sim/cimage.py builds from the Python (the action of
every 11-bit ID through the C's range lookup, every slot's constants and codec), the sizes for
N_MAX = 64 (slots, store bytes, ranges, codecs, timeouts of every node), slot_of, and
rx_checker_receive on long random streams for nodes of 3, 5 and 64 module arms (base module,
middle, leader, the host and the plant; classic and FD arm bus and the HIL bus; default and
custom timeouts and counter jumps; a node clock that wraps past 2^32 us): valid frames of every
slot with their counters advancing, gaps, big jumps, repeats of older frames, corrupted bytes,
wrong DLCs and short buffers, valid CRCs over out-of-range values, unknown, extended and
foreign IDs, the node's own IDs, frames of modules beyond N, the other bus's frames and time
passing beyond every timeout. After every frame the return code and the whole state
(counts, accepted, lost, last_slot, every slot's time, counter, valid flag, losses, sequence
and raw values: the C's stored frame bytes unpacked) are equal, and receive wrote no const
struct; so are fresh, age_us, rejected and copy_slot (SOFTARM_C_SAMPLES
sets the stream length: 10^4 -> 2000 frames per node, 15 nodes). And the same checksum as the
Python over the stream of tests/c/sanitize_rx_check.c (random checkers and frame layouts)
under AddressSanitizer and UBSan, and the same driver's preemption run: a timer signal playing
the receive interrupt lands in the middle of the task's copies, and copy_slot never returns a
torn sample where a copy without the sequence lock does.

The C's counters and clock are 32-bit: the Python's unbounded ints are compared modulo 2^32
(rx_check.h); float32 raw values as their bit patterns (codec.h). Where the C firmware cannot
be built the tests skip with the reason; under CI=true they fail instead.
"""

from __future__ import annotations

import os
import random
from pathlib import Path

import pytest
from c_checks import run_driver
from test_c_codec import Stream, c_raw, random_codec

from firmware import codec, e2e, frames, rx_check
from firmware.codec import TxFrame
from firmware.rx_check import RxChecker
from hil_sim import cfirmware
from hil_sim.cimage import CheckerImage, Image, id_ranges, layout, signal_bytes

#: SOFTARM_C_SAMPLES / 5 frames per node (10^4 -> 2000, 10^5 -> 20000)
SAMPLES = int(os.environ.get("SOFTARM_C_SAMPLES", "10000"))
FRAMES = max(500, SAMPLES // 5)
#: rounds of the sanitizer driver's stream checked against the Python
STREAM_ROUNDS = max(2000, SAMPLES)
#: timer interrupts of the driver's preemption run (50 us apart)
PREEMPT_INTERRUPTS = 20000
U32 = 0xFFFFFFFF
U64 = (1 << 64) - 1
TIP = frames.KIND_MODULE_TIP


def bus_of(name: str, n: int) -> frames.Bus:
    if name == "hil":
        return frames.hil_bus(n)
    return frames.arm_bus(n, fd=name == "arm_fd")


#: (bus, N, node, timeouts_us, max_delta, the node clock at the start [us])
NODES = [
    ("arm", 3, "MODULE_01", None, 7, 0),
    ("arm", 3, "MODULE_02", None, 7, 123_456_789),
    ("arm", 3, "MODULE_03", {TIP: 25_000}, 7, (1 << 32) - 2_000_000),
    ("arm_fd", 3, "MODULE_03", None, 3, 0),
    ("hil", 3, "MODULE_02", None, 7, (1 << 32) - 1_000_000),
    ("arm", 5, "MODULE_01", {frames.KIND_FORMATION_REF: 150_000}, 13, 0),
    ("arm", 5, "MODULE_03", None, 1, 5_000_000_000),
    ("arm_fd", 5, "MODULE_05", {TIP: 15_000, frames.KIND_HOST_COMMAND: 1_000_000}, 7, 0),
    ("hil", 5, "MODULE_05", {frames.KIND_HIL_TIP_POSITION: 2_500}, 7, 0),
    ("arm", 64, "MODULE_01", None, 7, 0),
    ("arm_fd", 64, "MODULE_32", None, 7, (1 << 32) - 3_000_000),
    ("arm", 64, "MODULE_64", {TIP: 40_000, frames.KIND_TRACKER_POSITION: 20_000}, 5, 0),
    ("arm", 64, frames.HOST, None, 7, 0),
    ("hil", 64, frames.PLANT, None, 7, 0),
    ("hil", 64, "MODULE_64", None, 7, 0),
]


def node_id(node: tuple) -> str:
    bus, n, name, timeouts, delta, t0 = node
    return f"{bus}-{n}-{name}" + ("-timeouts" if timeouts else "") + f"-delta{delta}" + \
        (f"-t{t0}" if t0 else "")


def c_checker(core, rx: RxChecker) -> CheckerImage:
    """The C checker of the Python checker: its struct rx_checker, const tables and codecs
    and a slot store of its own (hil_sim/cimage.py), the Python's state copied in."""
    _, ffi = core
    image = Image(core)
    return image.checker("rx", rx, ffi.new("struct rx_checker *"))


def tables(core, c: CheckerImage) -> bytes:
    """Every byte of the C checker's const structs (tables, slot tables, codecs)."""
    _, ffi = core
    return b"".join(bytes(ffi.buffer(obj)) for _, obj, const in c.image.objects if const)


# --- the frame stream -----------------------------------------------------------------------

def valid_raw(r: random.Random, fc: codec.FrameCodec) -> list[int]:
    """Raw values within every signal's range (float32: the pattern of an in-range value)."""
    raw = [0] * fc.n_signals
    for k in range(2, fc.n_signals):
        value = r.choice((r.randint(fc.raw_min[k], fc.raw_max[k]), fc.raw_min[k],
                          fc.raw_max[k]))
        raw[k] = codec.fixed_to_f32(value, fc.fw_frac_bits[k]) if fc.is_float[k] else value
    return raw


class FrameSource:
    """Random frames for one node: (can_id, dlc, data, now_us) and the kind of case."""

    def __init__(self, bus_name: str, n: int, rx: RxChecker, t0: int, seed: str) -> None:
        self.r = random.Random(seed)
        bus = bus_of(bus_name, n)
        self.mine = [TxFrame(fr) for fr in bus.frames if fr.can_id in rx.slot_id]
        self.own = [TxFrame(fr) for fr in bus.frames if fr.sender == rx.node]
        self.others = [TxFrame(fr) for fr in bus.frames if fr.can_id not in rx.slot_id
                       and fr.sender != rx.node]
        wide = bus_of(bus_name, frames.MAX_MODULES)
        self.strangers = [TxFrame(fr) for fr in wide.frames if fr.module > n]
        foreign = frames.hil_bus(n) if bus_name != "hil" else frames.arm_bus(n, fd=True)
        self.foreign = [TxFrame(fr) for fr in foreign.frames]
        self.allocated = {fr.can_id for fr in wide.frames}
        self.history: list[tuple[int, bytes]] = []
        self.now = t0
        self.longest = max(rx.slot_timeout_us)
        #: mean time between frames: every slot is seen about four times per shortest timeout
        self.step = max(2, min(rx.slot_timeout_us) // (2 * rx.n_slots))
        self.shortest = min(rx.slot_timeout_us)

    def send(self, tx: TxFrame, gap: int = 1) -> bytes:
        """A valid frame of tx, ``gap`` counter steps after the last one sent."""
        for _ in range(gap):
            tx.pack(valid_raw(self.r, tx.codec))
        return bytes(tx.buf)

    def next(self) -> tuple[str, int, int, bytes]:
        r = self.r
        self.now += r.randrange(self.step) if r.random() < 0.9 else r.randrange(self.shortest)
        u = r.random()
        if u < 0.03:  # silence beyond every timeout, then a frame
            self.now += self.longest + r.randrange(1, 1_000_000)
        if u < 0.5:
            tx = r.choice(self.mine)
            gap = 1 if r.random() < 0.85 else r.choice((2, 3, 5, 7, 8, 9, 13, 14, 15))
            data = self.send(tx, gap)
            self.history.append((tx.can_id, data))
            return "valid", tx.can_id, tx.length, data
        if u < 0.6 and self.history:  # the last or an older frame again
            can_id, data = self.history[-r.choice((1, 1, 2, 3, 8))
                                        if len(self.history) > 8 else -1]
            return "repeat", can_id, len(data), data
        if u < 0.68:  # corrupted bytes
            tx = r.choice(self.mine)
            buf = bytearray(self.send(tx))
            for bit in r.sample(range(8 * len(buf)), r.choice((1, 1, 2, 3))):
                buf[bit >> 3] ^= 1 << (bit & 7)
            return "corrupt", tx.can_id, tx.length, bytes(buf)
        if u < 0.74:  # wrong DLC, short buffer, one byte too many
            tx = r.choice(self.mine)
            data = self.send(tx)
            what = r.random()
            if what < 0.4:
                return "dlc", tx.can_id, r.choice((0, 1, 7, 8, 9, 15, 16, 64)), data
            if what < 0.7:
                return "short", tx.can_id, tx.length, data[:r.randrange(tx.length)]
            return "long", tx.can_id, tx.length + 1, data + b"\x00"
        if u < 0.8:  # a valid CRC over random values (out of range or not)
            tx = r.choice(self.mine)
            buf = bytearray(r.randbytes(tx.length))
            if r.random() < 0.5:
                buf[1] |= 0x0F  # counter 15
            e2e.protect(buf, tx.length, tx.can_id, e2e.counter_of(buf))
            return "range", tx.can_id, tx.length, bytes(buf)
        if u < 0.85:  # unknown, extended and out-of-range IDs
            can_id = r.choice((r.randrange(0x800), r.randrange(0x800, 1 << 29),
                               r.randrange(1 << 29) | (1 << 31), U32))
            if can_id < 0x800 and can_id in self.allocated:
                can_id = 0x7FF
            return "unknown", can_id, 8, r.randbytes(8)
        if u < 0.89:  # the node's own frames (another node sends with its ID)
            tx = r.choice(self.own)
            return "own", tx.can_id, tx.length, self.send(tx)
        if u < 0.93 and self.others:  # frames the node does not receive
            tx = r.choice(self.others)
            return "other", tx.can_id, tx.length, self.send(tx)
        if u < 0.96 and self.strangers:  # modules beyond N
            tx = r.choice(self.strangers)
            return "stranger", tx.can_id, tx.length, self.send(tx)
        tx = r.choice(self.foreign)  # the other bus's frames
        return "foreign", tx.can_id, tx.length, self.send(tx)


def first_difference(core, node: tuple, count: int) -> str | None:
    """Feed ``count`` frames to the Python and the C checker of ``node``; the first
    difference found, or None (after checking that the stream produced every case, every
    rejection reason, accepted frames and losses where max_delta allows them)."""
    lib, ffi = core
    bus_name, n, name, timeouts, max_delta, t0 = node
    rx = RxChecker(bus_of(bus_name, n), name, timeouts_us=timeouts, max_delta=max_delta)
    c = c_checker(core, rx)
    crx, store = c.c_rx, c.image.store
    before = tables(core, c)
    src = FrameSource(bus_name, n, rx, t0, node_id(node))
    r = random.Random(node_id(node) + "/slots")
    width = lib.CODEC_SIGNALS_MAX
    dest = ffi.new("int32_t[]", width)
    mine = [0] * width
    seen = set()
    for step in range(count):
        case, can_id, dlc, data = src.next()
        seen.add(case)
        now = src.now
        code = rx.receive(can_id, dlc, data, now)
        ccode = lib.rx_checker_receive(crx, store, can_id & U32, dlc,
                                       ffi.from_buffer("uint8_t[]", data), len(data), now & U32)
        where = f"frame {step} ({case}, ID {can_id:#x}, DLC {dlc}, t {now})"
        if ccode != code:
            return f"{where}: C returned {ccode}, the Python {code}"
        if c.state() != c.python_state(rx):
            return f"{where}: the states differ"
        if lib.rx_checker_rejected(crx) != rx.rejected() & U32:
            return f"{where}: rejected() differs"
        slots = [rx.last_slot, r.randrange(rx.n_slots)]
        if step % 97 == 0:
            slots += range(rx.n_slots)
        for slot in slots:
            if slot < 0:
                continue
            if (bool(lib.rx_checker_fresh(crx, store, slot, now & U32)), lib.rx_checker_age_us(
                    crx, store, slot, now & U32)) != (rx.fresh(slot, now), rx.age_us(slot, now)):
                return f"{where}: fresh / age_us of slot {slot} differ"
        slot = slots[1]
        fc = rx.codecs[slot]
        counter = rx.copy_slot(slot, mine)
        ccounter = lib.rx_checker_copy_slot(crx, store, slot, dest)
        if (ccounter, list(dest)[:fc.n_signals]) != (counter, c_raw(fc, mine[:fc.n_signals])) \
                or mine[:fc.n_signals] != rx.raw[slot] or counter != rx.slot_counter[slot]:
            return f"{where}: copy_slot of slot {slot} differs"
    if tables(core, c) != before:
        return "receive changed the tables"
    rejected = {k for k in range(1, rx_check.N_CODES) if rx.counts[k]}
    assert rx.accepted > count // 5 and (rx.lost > 0) == (max_delta > 1), (rx.accepted,
                                                                           rx.lost)
    assert rejected == set(range(1, rx_check.N_CODES)), rx.counts
    assert seen >= {"valid", "repeat", "corrupt", "dlc", "short", "range", "unknown", "own",
                    "foreign"}, seen
    return None


@pytest.mark.parametrize("node", NODES, ids=node_id)
def test_c_receive_is_bit_exact_over_a_random_stream(core, node: tuple):
    assert first_difference(core, node, FRAMES) is None


def test_the_tables_and_slot_of_are_the_pythons(core):
    """The C's compact tables give the Python's for every node: the action of every 11-bit
    ID through the C's range lookup (RxChecker.id_action), n_modules, max_delta, n_slots,
    every slot's ID, kind, module and timeout, its codec (the const codec of its layout is
    byte for byte the one copy_to_c makes of the Python codec) and room for its signals; and
    slot_of gives the Python's slot for every kind and module index. Receive never writes
    the const structs (first_difference checks that too)."""
    lib, _ = core
    for node in NODES:
        bus_name, n, name, timeouts, max_delta, _ = node
        rx = RxChecker(bus_of(bus_name, n), name, timeouts_us=timeouts, max_delta=max_delta)
        c = c_checker(core, rx)
        assert c.table_differences(rx) == [], node_id(node)
        assert c.differences(rx) == [], node_id(node)
        for kind in range(-1, frames.KIND_COUNT + 1):
            for module in range(-1, frames.MAX_MODULES + 2):
                assert lib.rx_checker_slot_of(c.c_rx, kind, module) == rx.slot_of(kind, module)


def test_the_table_check_sees_a_difference(core):
    """table_differences is not vacuous: one range's action, a slot's timeout or a codec's
    limit changed in the C is caught."""
    rx = RxChecker(frames.arm_bus(5), "MODULE_02")
    for change in ("range", "timeout", "codec"):
        c = c_checker(core, rx)
        if change == "range":
            c.tables.ranges[3].action = -3 if c.tables.ranges[3].action != -3 else -2
        elif change == "timeout":
            c.image.slot_tables.timeouts_us[0] += 1
        else:
            c.image.slot_tables.codecs[0].raw_max[2] -= 1
        assert c.table_differences(rx), change


def test_the_sizes_hold_every_node_of_the_largest_arm(core):
    """RX_SLOTS_MAX is the most slots of any node on any bus of a 64-module arm (the leader on
    the arm bus: 2 N + 3); RX_STORE_SLOTS and RX_STORE_BYTES are the most slots and frame
    bytes of a module's two checkers (the leader's, on the FD arm bus); RX_RANGES_MAX,
    RX_CODECS_MAX and RX_TIMEOUTS_MAX hold every node of arms of 1 to 64 modules (sampled:
    the first, second, middle, second-to-last and last module, the host, the tracker and the
    plant); RX_ID_SPACE and the codes are the Python's."""
    lib, _ = core
    most = {}
    for bus in (frames.arm_bus(64), frames.arm_bus(64, fd=True), frames.hil_bus(64)):
        for node in bus.nodes:
            most[(bus.name, node)] = RxChecker(bus, node).n_slots
    assert max(most.values()) == lib.RX_SLOTS_MAX == 2 * lib.RX_MODULES_MAX + 3 == \
        most[("softarm", "MODULE_64")] == most[("softarm_fd", "MODULE_64")]
    assert most[("softarm", frames.HOST)] == 130 and most[("softarm", "MODULE_01")] == 128
    assert most[("hil_io", frames.PLANT)] == 64 and most[("hil_io", "MODULE_01")] == 3
    assert lib.RX_MODULES_MAX == frames.MAX_MODULES
    store = {"slots": 0, "bytes": 0, "ranges": 0, "codecs": 0, "timeouts": 0}
    for n in (1, 2, 3, 5, 17, 63, 64):
        tip = frames.KIND_MODULE_TIP
        for fd in (False, True):
            arm, hil = frames.arm_bus(n, fd=fd), frames.hil_bus(n)
            for i in sorted({1, min(2, n), (n + 1) // 2, max(1, n - 1), n}):
                me = frames.module_node(i)
                pair = [RxChecker(arm, me, timeouts_us={tip: 20_000}), RxChecker(hil, me)]
                slots = [(rx, slot) for rx in pair for slot in range(rx.n_slots)]
                used = {"slots": len(slots),
                        "bytes": sum(signal_bytes(rx.codecs[k]) for rx, k in slots),
                        "ranges": max(len(id_ranges(rx.id_action)) for rx in pair),
                        "codecs": len({layout(rx.codecs[k]) for rx, k in slots}),
                        "timeouts": len({rx.slot_timeout_us[k] for rx, k in slots})}
                store = {key: max(store[key], used[key]) for key in store}
            for node in (frames.HOST, frames.TRACKER, frames.PLANT):
                for bus in (arm, hil):
                    if node in bus.nodes:
                        rx = RxChecker(bus, node)
                        assert len(id_ranges(rx.id_action)) <= lib.RX_RANGES_MAX
                        assert sum(map(signal_bytes, rx.codecs)) <= lib.RX_STORE_BYTES
    assert (store["slots"], store["bytes"]) == (lib.RX_STORE_SLOTS, lib.RX_STORE_BYTES) == \
        (2 * 64 + 3 + 3, 63 * 14 + 68 * 8 + 3 * 8)
    assert store["ranges"] == 16 <= lib.RX_RANGES_MAX
    assert store["codecs"] <= lib.RX_CODECS_MAX and store["timeouts"] <= lib.RX_TIMEOUTS_MAX
    assert (lib.RX_ID_SPACE, lib.RX_N_CODES, lib.RX_COUNTER_MODULUS, lib.RX_DEFAULT_MAX_DELTA,
            lib.RX_DEFAULT_TIMEOUT_CYCLES) == (rx_check.ID_SPACE, rx_check.N_CODES,
                                               rx_check.COUNTER_MODULUS,
                                               rx_check.DEFAULT_MAX_DELTA,
                                               rx_check.DEFAULT_TIMEOUT_CYCLES)
    for name in ("IGNORED", "REJ_UNKNOWN_ID", "REJ_WRONG_SENDER", "REJ_DLC", "REJ_CRC",
                 "REJ_RANGE", "REJ_REPEATED", "REJ_WRONG_SEQUENCE"):
        assert getattr(lib, f"RX_{name}") == getattr(rx_check, name)
    for name in ("UNKNOWN", "WRONG_SENDER", "IGNORE"):
        assert getattr(lib, f"RX_ACT_{name}") == getattr(rx_check, f"_ACT_{name}")


def test_ages_across_the_clock_wrap_and_beyond_2_31_us(core):
    """The 32-bit clock: an age across the wrap is the Python's; from 2^31 us age_us
    saturates at INT32_MAX (documented) and a slot never received has age -1."""
    lib, ffi = core
    rx = RxChecker(frames.arm_bus(3), "MODULE_03")
    c = c_checker(core, rx)
    crx, store = c.c_rx, c.image.store
    tx = TxFrame(next(fr for fr in frames.arm_bus(3).frames if fr.name == "ModuleTip_01"))
    tx.pack([0, 0, 1, 2, 3])
    slot = rx.slot_of(TIP, 1)
    t = (1 << 32) - 5
    assert lib.rx_checker_age_us(crx, store, slot, 0) == -1 == rx.age_us(slot, 0)
    assert rx.receive(tx.can_id, 8, tx.buf, t) == TIP == lib.rx_checker_receive(
        crx, store, tx.can_id, 8, ffi.from_buffer("uint8_t[]", tx.buf), 8, t & U32)
    for age in (0, 4, 5, 6, 30_000, 30_001, (1 << 31) - 1):
        now = t + age
        assert lib.rx_checker_age_us(crx, store, slot, now & U32) == rx.age_us(slot, now) == age
        assert lib.rx_checker_fresh(crx, store, slot, now & U32) == rx.fresh(slot, now)
    for age in (1 << 31, (1 << 32) - 1):
        assert lib.rx_checker_age_us(crx, store, slot, (t + age) & U32) == (1 << 31) - 1
        assert not lib.rx_checker_fresh(crx, store, slot, (t + age) & U32)


def test_the_slot_sequence_wraps_at_2_32_in_both(core):
    lib, ffi = core
    rx = RxChecker(frames.hil_bus(3), "MODULE_01")
    slot = rx.slot_of(frames.KIND_HIL_GRAVITY, 1)
    rx.slot_seq[slot] = (1 << 32) - 2
    c = c_checker(core, rx)
    tx = TxFrame(next(fr for fr in frames.hil_bus(3).frames if fr.name == "HilGravity_01"))
    for t in (0, 1000):
        tx.pack([0, 0, 7, -8, 9])
        assert rx.receive(tx.can_id, 8, tx.buf, t) == lib.rx_checker_receive(
            c.c_rx, c.image.store, tx.can_id, 8, ffi.from_buffer("uint8_t[]", tx.buf), 8, t)
        assert c.state() == c.python_state(rx)
    assert rx.slot_seq[slot] == c.image.store.slot_seq[c.first + slot] == 2


def test_the_check_sees_a_difference(core, monkeypatch):
    """The stream comparison is not vacuous: a Python checker whose timeouts are one
    millisecond longer, that counts a repeated frame as out of sequence, or whose copy_slot
    returns the next counter is caught."""
    node = NODES[0]
    fresh = RxChecker.fresh
    monkeypatch.setattr(RxChecker, "fresh", lambda self, slot, now: fresh(self, slot,
                                                                       now - 1000))
    assert first_difference(core, node, 2000) is not None
    monkeypatch.undo()
    reject = RxChecker._reject
    monkeypatch.setattr(RxChecker, "_reject", lambda self, code: reject(
        self, rx_check.REJ_WRONG_SEQUENCE if code == rx_check.REJ_REPEATED else code))
    assert first_difference(core, node, 2000) is not None
    monkeypatch.undo()
    copy = RxChecker.copy_slot
    monkeypatch.setattr(RxChecker, "copy_slot", lambda self, slot, dest: copy(self, slot, dest)
                        + 1)
    assert first_difference(core, node, 50) is not None


# --- the sanitizer driver -----------------------------------------------------------------

#: IDs random_checker gives a random action (the C's tables hold them as ID ranges)
RANDOM_ACTIONS = 12


def random_checker(g: Stream) -> RxChecker:
    """random_checker() of tests/c/sanitize_rx_check.c: up to 8 slots of random frame
    layouts, random ID actions, timeouts, kinds and counter jumps."""
    rx = RxChecker.__new__(RxChecker)
    rx.node = "random"
    rx.n_modules = 1 + g.u64() % 64
    rx.max_delta = 1 + g.u64() % 13
    rx.id_action = [rx_check._ACT_UNKNOWN] * rx_check.ID_SPACE
    for _ in range(RANDOM_ACTIONS):
        can_id = g.u64() % 0x800
        rx.id_action[can_id] = -3 + g.u64() % 3
    n = rx.n_slots = 1 + g.u64() % 8
    rx.codecs, rx.slot_kind, rx.slot_module, rx.slot_id, rx.slot_timeout_us = [], [], [], [], []
    for slot in range(n):
        can_id = g.u64() % 0x800
        rx.codecs.append(random_codec(g, can_id))
        rx.slot_kind.append(1 + g.u64() % 11)
        rx.slot_module.append(g.u64() % 65)
        rx.slot_id.append(can_id)
        rx.slot_timeout_us.append(1 + g.u64() % 50_000)
        rx.id_action[can_id] = slot
    rx.raw = [[0] * fc.n_signals for fc in rx.codecs]
    rx.slot_time_us, rx.slot_counter, rx.slot_lost, rx.slot_seq = [0] * n, [0] * n, [0] * n, \
        [0] * n
    rx.slot_valid = [False] * n
    rx._scratch = [0] * 8
    rx.counts = [0] * rx_check.N_CODES
    rx.accepted = rx.lost = 0
    rx.last_slot = -1
    return rx


def rx_stream_checksum(rounds: int) -> int:
    """tests/c/sanitize_rx_check.c's checksum computed with the Python firmware."""
    g = Stream()
    rx = random_checker(g)
    n = rx.n_slots
    now = (1 << 32) - 1 - 3_000_000  # the C's clock wraps after 3 s
    tx_counter = [14] * n
    last = (0, 0, b"")
    total = 0
    dest = [0] * 8
    for _ in range(rounds):
        choice = g.u64() % 16
        now += g.u64() % 5000
        if choice == 15:
            now += 50_000 + g.u64() % 100_000
        buf = bytearray(16)
        if choice <= 8 or choice == 15:
            slot = g.u64() % n
            fc = rx.codecs[slot]
            steps = 1 + g.u64() % 14 if g.u64() % 8 == 0 else 1
            tx_counter[slot] = (tx_counter[slot] + steps) % 15
            raw = [0] * fc.n_signals
            for k in range(2, fc.n_signals):
                value = fc.raw_min[k] + g.u64() % (fc.raw_max[k] - fc.raw_min[k] + 1)
                raw[k] = codec.fixed_to_f32(value, fc.fw_frac_bits[k]) if fc.is_float[k] \
                    else value
            can_id, dlc = fc.can_id, fc.length
            fc.pack(raw, buf, tx_counter[slot])
            data_len = dlc
            mutation = g.u64() % 10
            if mutation == 0:
                bit = g.u64() % (8 * dlc)
                buf[bit >> 3] ^= 1 << (bit & 7)
            elif mutation == 1:
                dlc = g.u64() % 17
                data_len = 16
            elif mutation == 2:
                data_len = g.u64() % (dlc + 1)
            data = bytes(buf[:data_len])
        elif choice <= 10:
            can_id, dlc, data = last
        elif choice <= 12:
            can_id = g.u64() % 0x1000
            if g.u64() % 4 == 0:
                can_id |= 1 << 31
            dlc = g.u64() % 17
            data = bytes(g.u64() & 0xFF for _ in range(16))
        else:
            slot = g.u64() % n
            can_id, dlc = rx.slot_id[slot], rx.codecs[slot].length
            buf[:] = bytes(g.u64() & 0xFF for _ in range(16))
            e2e.protect(buf, dlc, can_id, g.u64() % 16)
            data = bytes(buf[:dlc])
        last = (can_id, dlc, data)
        total += rx.receive(can_id, dlc, data, now) + rx.accepted + rx.lost + rx.rejected() + \
            rx.last_slot
        slot = g.u64() % n
        fc = rx.codecs[slot]
        total += rx.fresh(slot, now) + rx.age_us(slot, now)
        total += rx.copy_slot(slot, dest) + sum(c_raw(fc, dest[:fc.n_signals]))
        total += rx.slot_lost[slot] + rx.slot_seq[slot] + (rx.slot_time_us[slot] & U32) + \
            rx.slot_counter[slot] + rx.slot_valid[slot]
    return total & U64


def test_the_stream_runs_clean_under_the_sanitizers_with_the_python_checksum(tmp_path: Path):
    out = run_driver("sanitize_rx_check", tmp_path, str(STREAM_ROUNDS))
    assert int(out) == rx_stream_checksum(STREAM_ROUNDS)


def test_a_timer_interrupt_mid_copy_never_tears_copy_slot(tmp_path: Path):
    """The driver's preemption run: SIGALRM every 50 us plays the receive interrupt (a frame
    whose three values and counter all follow from one sequence number), the main loop plays
    the task. Copies the interrupt overlapped are many; copy_slot returned no torn sample
    among them, while the same loop copying without the lock (slowed so that it is hit as
    often) got torn samples."""
    out = run_driver("sanitize_rx_check", tmp_path, "preempt", str(PREEMPT_INTERRUPTS))
    interrupts, overlapped, torn, naive_torn = map(int, out.split())
    assert interrupts >= PREEMPT_INTERRUPTS and overlapped > 100, out
    assert torn == 0 and naive_torn > 0, out


def test_the_preemption_run_sees_a_copy_slot_that_does_not_retry(tmp_path: Path):
    """The preemption run is not vacuous: with copy_slot's check of the sequence after the
    copy taken out of a copy of the C sources, the same run gets torn samples."""
    mutant = tmp_path / "c"
    mutant.mkdir()
    for path in [*cfirmware.sources(), *cfirmware.headers()]:
        (mutant / path.name).write_text(path.read_text())
    source = (mutant / "rx_check.c").read_text()
    assert source.count("if (*seq == begin) {") == 1
    (mutant / "rx_check.c").write_text(source.replace("if (*seq == begin) {", "if (1) {"))
    out = run_driver("sanitize_rx_check", tmp_path, "preempt", str(PREEMPT_INTERRUPTS),
                     c_dir=mutant)
    interrupts, overlapped, torn, _ = map(int, out.split())
    assert interrupts >= PREEMPT_INTERRUPTS and torn > 0, out
