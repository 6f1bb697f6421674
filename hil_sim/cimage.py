"""The C firmware's image of Python firmware objects: its const data and its state, and the
conversions between the C's compact storage and the Python's attributes.

The C keeps apart what never changes (firmware/c/rx_check.h, codec.h, node.h): the receive
tables (ID ranges, the per-slot constants), one frame codec per layout, the configuration
are const structs the state reaches through pointers (flash on an MCU), and the state keeps
only what changes, in its own formats (a slot's frame bytes where the Python keeps its
unpacked raw values). :class:`Image` builds those const structs from the Python objects with
``ffi.new``, each once (codecs by layout), and names every one in :attr:`Image.objects`, as
a generator of an MCU's initialisers would; :class:`CheckerImage` copies a Python
``RxChecker``'s state into the C and compares the C's state and tables with the Python's.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from firmware.codec import FrameCodec
from firmware.rx_check import RxChecker
from hil_sim import cfirmware

U32 = 0xFFFFFFFF
#: C field -> Python attribute where the names differ
ALIASES: dict[str, str | None] = {"is_signed": "signed"}
_LAYOUT = ("start", "size", "signed", "is_float", "wraps", "shift", "fw_frac_bits", "raw_min",
           "raw_max")
#: unpacked frames remembered per checker (a cache of the comparisons, cleared when full)
_MEMO_MAX = 1 << 14


def layout(fc: FrameCodec) -> tuple:
    """What the C's struct frame_codec holds of ``fc``: frames with equal layouts share one."""
    n = fc.n_signals
    return (fc.length, n) + tuple(tuple(int(v) for v in getattr(fc, name)[:n])
                                  for name in _LAYOUT)


def signal_bytes(fc: FrameCodec) -> int:
    """Bytes of a frame that hold its signals: what the receive store keeps of it (8 for a
    classic frame of the protocol, 14 for the FD tip frame's 16)."""
    return max((fc.start[k] + fc.size[k] + 7) // 8 for k in range(fc.n_signals))


def id_ranges(id_action: Sequence[int]) -> list[tuple[int, int, int]]:
    """RxChecker.id_action (one entry per 11-bit ID) as the C's ID ranges: (first ID, last ID,
    action) sorted by ID, for every ID whose action is not RX_ACT_UNKNOWN (-1); consecutive
    IDs share a range if they have the same action, or consecutive slots (the range's action
    is then its first ID's slot)."""
    out: list[tuple[int, int, int]] = []
    for can_id, action in enumerate(id_action):
        if action == -1:
            continue
        if out:
            first, last, a = out[-1]
            if last == can_id - 1 and (action == a < 0 or
                                       0 <= a and action == a + can_id - first):
                out[-1] = (first, can_id, a)
                continue
        out.append((can_id, can_id, action))
    return out


def frame_bytes(fc: FrameCodec, raw: Sequence[int], length: int) -> bytes:
    """``length`` bytes whose unpack by ``fc`` gives ``raw`` (every signal, the E2E header
    included; the bits of no signal 0): how the C stores a slot whose raw values the Python
    holds."""
    word = 0
    for k in range(fc.n_signals):
        word |= (raw[k] & ((1 << fc.size[k]) - 1)) << fc.start[k]  # Intel: bit b of the frame
    return word.to_bytes(length, "little")


class SlotLayout:
    """One struct rx_slot_tables of an :class:`Image` being filled: the checkers' slots laid
    out one after the other (store indices and frame bytes), and the codec and timeout
    indices its slots use."""

    def __init__(self, tables: Any) -> None:
        self.tables = tables
        self.codecs: list[tuple] = []
        self.timeouts: list[int] = []
        self.slots = 0
        self.bytes = 0


class Image:
    """The const structs of one C image (and the receive store its checkers share), each
    allocated once and kept alive here; :attr:`objects` lists them as (C identifier, cdata
    pointer to the struct, is_const) in the order they were made."""

    def __init__(self, core: tuple[Any, Any], store: Any = None) -> None:
        """``store``: the struct rx_store the checkers use (a node's own); by default one
        allocated here, listed as the object ``rx_store``."""
        self.lib, self.ffi = core
        self.objects: list[tuple[str, Any, bool]] = []
        self.store = store if store is not None else self.new("rx_store", "struct rx_store *",
                                                              const=False)
        self.layout = self.new_layout("rx_slot_tables")
        self.slot_tables = self.layout.tables
        self._codecs: dict[tuple, Any] = {}

    def new(self, name: str, ctype: str, const: bool = True) -> Any:
        """A zeroed struct ``ctype`` (a pointer type) listed as ``name``."""
        obj = self.ffi.new(ctype)
        self.objects.append((name, obj, const))
        return obj

    def new_layout(self, name: str) -> SlotLayout:
        """Another struct rx_slot_tables, listed as ``name``, for a set of checkers' slots
        laid out from store index 0 (a topology's: hil_sim/cnode.py)."""
        return SlotLayout(self.new(name, "struct rx_slot_tables *"))

    def codec(self, fc: FrameCodec) -> Any:
        """The const struct frame_codec of ``fc``'s layout (one per layout)."""
        key = layout(fc)
        obj = self._codecs.get(key)
        if obj is None:
            obj = self._codecs[key] = self.new(f"codec_{len(self._codecs)}",
                                               "struct frame_codec *")
            cfirmware.copy_to_c(self.ffi, obj, fc, ALIASES)
        return obj

    def _index(self, table: list, value: Any, limit: int, what: str) -> int:
        if value not in table:
            if len(table) == limit:
                raise ValueError(f"more than {limit} {what} in one C image")
            table.append(value)
        return table.index(value)

    def lay_out(self, name: str, rx: RxChecker, slots: SlotLayout) -> int:
        """The Python checker ``rx``'s slot constants next in ``slots`` (``name`` for the
        errors); returns the store index of its slot 0."""
        lib = self.lib
        first = slots.slots
        if first + rx.n_slots > lib.RX_STORE_SLOTS:
            raise ValueError(f"{name}: slots {first} + {rx.n_slots}: beyond the C's "
                             "RX_STORE_SLOTS")
        st = slots.tables
        at = slots.bytes
        for slot in range(rx.n_slots):
            s = first + slot
            fc = rx.codecs[slot]
            self.codec(fc)
            st.slot_id[s] = rx.slot_id[slot]
            st.slot_kind[s] = rx.slot_kind[slot]
            st.slot_module[s] = rx.slot_module[slot]
            code = self._index(slots.codecs, layout(fc), lib.RX_CODECS_MAX, "codecs")
            st.codecs[code] = self._codecs[layout(fc)]
            st.slot_codec[s] = code
            timeout = self._index(slots.timeouts, rx.slot_timeout_us[slot],
                                  lib.RX_TIMEOUTS_MAX, "timeouts")
            st.timeouts_us[timeout] = rx.slot_timeout_us[slot]
            st.slot_timeout[s] = timeout
            st.slot_data[s] = at
            at += signal_bytes(fc)
        if at > lib.RX_STORE_BYTES:
            raise ValueError(f"{name}: {at} bytes of frames beyond the C's RX_STORE_BYTES")
        st.slot_data[first + rx.n_slots] = at
        slots.slots += rx.n_slots
        slots.bytes = at
        return first

    def tables(self, name: str, rx: RxChecker, slots: SlotLayout | None = None) -> Any:
        """``name``_tables, the struct rx_tables of the Python checker ``rx``, its slots laid
        out next in ``slots`` (by default the image's first rx_slot_tables)."""
        slots = slots or self.layout
        ranges = id_ranges(rx.id_action)
        if len(ranges) > self.lib.RX_RANGES_MAX:
            raise ValueError(f"{name}: {len(ranges)} ID ranges: beyond the C's RX_RANGES_MAX")
        tables = self.new(f"{name}_tables", "struct rx_tables *")
        tables.slots = slots.tables
        tables.n_modules = rx.n_modules
        tables.max_delta = rx.max_delta
        tables.n_slots = rx.n_slots
        tables.first = self.lay_out(name, rx, slots)
        tables.n_ranges = len(ranges)
        for k, (first_id, last_id, action) in enumerate(ranges):
            tables.ranges[k] = {"first_id": first_id, "last_id": last_id, "action": action}
        return tables

    def checker(self, name: str, rx: RxChecker, c_rx: Any) -> CheckerImage:
        """Build ``name``_tables for the Python checker ``rx`` (its slots next in the image's
        slot tables and store), point the struct rx_checker ``c_rx`` at them and copy the
        Python's state into ``c_rx`` and the store."""
        tables = self.tables(name, rx)
        c_rx.tables = tables
        checker = CheckerImage(self, tables, c_rx, rx.codecs)
        checker.load(rx)
        return checker


class CheckerImage:
    """One C checker of an :class:`Image`: its struct rx_checker, its tables and its slots of
    the store, and the conversions to and from the Python checker's attributes."""

    def __init__(self, image: Image, tables: Any, c_rx: Any, codecs: Sequence[FrameCodec]
                 ) -> None:
        self.image = image
        self.tables = tables
        self.c_rx = c_rx
        self.codecs = list(codecs)
        self.first = int(tables.first)
        self.n_slots = int(tables.n_slots)
        #: the slot tables of these tables (the image's first, or a topology's)
        self.slot_tables = st = tables.slots
        self.at = [int(st.slot_data[self.first + slot]) for slot in range(self.n_slots + 1)]
        self._memo: dict[tuple[int, bytes], list[int]] = {}

    def load(self, rx: RxChecker) -> None:
        """The Python checker's state into the C (counters modulo 2^32, raw values as the
        frame bytes they unpack from)."""
        c, store, first = self.c_rx, self.image.store, self.first
        c.counts[0:len(rx.counts)] = [v & U32 for v in rx.counts]
        c.accepted = rx.accepted & U32
        c.lost = rx.lost & U32
        c.last_slot = rx.last_slot
        for slot in range(self.n_slots):
            s = first + slot
            store.slot_time_us[s] = rx.slot_time_us[slot] & U32
            store.slot_seq[s] = rx.slot_seq[slot] & U32
            store.slot_lost[s] = rx.slot_lost[slot] & U32
            store.slot_valid[s] = int(rx.slot_valid[slot])
            a, b = self.at[slot], self.at[slot + 1]
            store.data[a:b] = list(frame_bytes(self.codecs[slot], rx.raw[slot], b - a))

    def raw(self) -> list[list[int]]:
        """Each slot's raw values as the Python holds them (RxChecker.raw), unpacked from the
        C's stored frame bytes."""
        ffi = self.image.ffi
        data = bytes(ffi.buffer(self.image.store.data))
        if len(self._memo) > _MEMO_MAX:
            self._memo.clear()
        out = []
        for slot, fc in enumerate(self.codecs):
            key = (slot, data[self.at[slot]:self.at[slot + 1]])
            row = self._memo.get(key)
            if row is None:
                row = self._memo[key] = [0] * fc.n_signals
                fc.unpack(key[1], row)
            out.append(row)
        return out

    def state(self) -> dict[str, Any]:
        """The C checker's state as the Python's attributes of the same names."""
        ffi, store = self.image.ffi, self.image.store
        c, first, n = self.c_rx, self.first, self.n_slots
        raw = self.raw()
        return {"counts": list(c.counts), "accepted": int(c.accepted), "lost": int(c.lost),
                "last_slot": int(c.last_slot),
                "slot_time_us": ffi.unpack(store.slot_time_us + first, n),
                "slot_counter": [row[1] for row in raw],
                "slot_valid": ffi.unpack(store.slot_valid + first, n),
                "slot_lost": ffi.unpack(store.slot_lost + first, n),
                "slot_seq": ffi.unpack(store.slot_seq + first, n), "raw": raw}

    @staticmethod
    def python_state(rx: RxChecker) -> dict[str, Any]:
        """The Python checker's state in the C's ranges (32-bit counters and clock)."""
        return {"counts": [v & U32 for v in rx.counts], "accepted": rx.accepted & U32,
                "lost": rx.lost & U32, "last_slot": rx.last_slot,
                "slot_time_us": [t & U32 for t in rx.slot_time_us],
                "slot_counter": list(rx.slot_counter),
                "slot_valid": [int(v) for v in rx.slot_valid],
                "slot_lost": [v & U32 for v in rx.slot_lost],
                "slot_seq": [v & U32 for v in rx.slot_seq], "raw": [list(r) for r in rx.raw]}

    def differences(self, rx: RxChecker, where: str = "") -> list[str]:
        """Where the C checker's state differs from the Python checker's (every state
        attribute of RxChecker; empty: equal)."""
        mine, theirs = self.state(), self.python_state(rx)
        out = []
        for name, value in theirs.items():
            if mine[name] == value:
                continue
            if isinstance(value, list) and len(value) == len(mine[name]):
                out += [f"{where}{name}[{k}]: C {c} != {p}"
                        for k, (c, p) in enumerate(zip(mine[name], value, strict=True)) if c != p]
            else:
                out.append(f"{where}{name}: C {mine[name]} != {value}")
        return out

    def table_differences(self, rx: RxChecker, where: str = "") -> list[str]:
        """Where the C checker's tables differ from the Python checker's: the action of every
        11-bit ID (RxChecker.id_action, through the C's lookup), n_modules, max_delta,
        n_slots, and every slot's ID, kind, module, timeout and codec (the C's const codec
        against one copied from the Python codec), and room for its signals in the store."""
        lib, ffi = self.image.lib, self.image.ffi
        c = self.c_rx
        out = [f"{where}id_action[{can_id:#x}]: C {lib.rx_checker_action(c, can_id)} != {a}"
               for can_id, a in enumerate(rx.id_action)
               if lib.rx_checker_action(c, can_id) != a]
        t = self.tables
        for name in ("n_modules", "max_delta", "n_slots"):
            if getattr(t, name) != getattr(rx, name):
                out.append(f"{where}{name}: C {getattr(t, name)} != {getattr(rx, name)}")
        for slot in range(min(self.n_slots, rx.n_slots)):
            got = (lib.rx_checker_slot_id(c, slot), lib.rx_checker_slot_module(c, slot),
                   self.slot_tables.slot_kind[self.first + slot],
                   lib.rx_checker_timeout_us(c, slot))
            want = (rx.slot_id[slot], rx.slot_module[slot], rx.slot_kind[slot],
                    rx.slot_timeout_us[slot])
            if got != want:
                out.append(f"{where}slot {slot} (id, module, kind, timeout): C {got} != {want}")
            one = ffi.new("struct frame_codec *")
            cfirmware.copy_to_c(ffi, one, rx.codecs[slot], ALIASES)
            if bytes(ffi.buffer(lib.rx_checker_codec(c, slot))) != bytes(ffi.buffer(one)):
                out.append(f"{where}codecs[{slot}]: the C codec is not the Python's")
            if self.at[slot + 1] - self.at[slot] < signal_bytes(rx.codecs[slot]):
                out.append(f"{where}slot {slot}: no room for its signals in the store")
        return out
