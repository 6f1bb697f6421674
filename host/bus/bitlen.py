"""Exact on-the-wire length of CAN frames: the ONE frame-bit-length function of the project.

The simulated bus, the log report and the static schedulability analysis all use this module, so
that "bus load" means the same thing everywhere.

Classic CAN (ISO 11898-1, CAN 2.0A/B data and remote frames). The transmitted bits are built
exactly, SOF to IFS:

    base (11-bit ID):  SOF ID[11] RTR IDE r0 DLC[4] DATA[8n] CRC[15] | TAIL
    extended (29-bit): SOF ID[11] SRR IDE ID[18] RTR r1 r0 DLC[4] DATA[8n] CRC[15] | TAIL
    TAIL:              CRCdel ACK ACKdel EOF[7] IFS[3]  (13 bits)

The CRC-15 (polynomial 0x4599, initial value 0) is computed over the unstuffed bits SOF..DATA.
Bit stuffing (after five equal consecutive bits, insert one complementary bit, which itself starts
the next run) applies from SOF to the last CRC bit; the 13-bit tail (CRC delimiter to the end of
the 3-bit intermission) is never stuffed. The worst case over all identifiers and payloads is
``g + 8n + 13 + floor((g + 8n - 1) / 4)`` bits with g = 34 (base) or 54 (extended), i.e.
55 + 10n and 80 + 10n (Davis et al. 2007, Tindell & Burns 1994).

CAN FD (ISO 11898-1:2015 FD frames, FDF = 1):

    base:     SOF ID[11] RRS IDE FDF res BRS ESI DLC[4] DATA[8n] | SBC[4] CRC[17|21] | TAIL
    extended: SOF ID[11] SRR IDE ID[18] RRS FDF res BRS ESI DLC[4] DATA[8n] | SBC CRC | TAIL

Dynamic stuffing applies from SOF to the last data bit; a stuff condition reached on the last data
bit is served by the first fixed stuff bit (no extra dynamic bit). The stuff-count field (3-bit Gray
code of the dynamic stuff count mod 8 plus parity) and the CRC (CRC-17 up to 16 data bytes, CRC-21
above) carry fixed stuff bits: one before the stuff count and one after every 4 bits thereafter,
6 bits with CRC-17 and 7 with CRC-21. The length of an FD frame therefore does not depend on the
CRC value, which is not computed here.

Bit-rate switch: with BRS = 1 the bits from ESI to the last CRC bit (stuff bits included) are sent
at the data bitrate, everything else at the arbitration (nominal) bitrate. The real switch happens
at the sample points of BRS and of the CRC delimiter; counting both of those bits wholly at the
(slower) nominal rate makes the duration a bound that is tight to within one data bit.

Units: lengths in bits (int), durations in seconds (float), bitrates in bit/s.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

#: CAN FD payload lengths that a DLC can express [bytes].
FD_LENGTHS: tuple[int, ...] = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)

#: Fixed (never stuffed) tail of every frame: CRC delimiter, ACK slot, ACK delimiter, 7 EOF, 3 IFS.
TAIL_BITS: int = 13

CRC15_POLY: int = 0x4599
STUFF_RUN: int = 5

_CLASSIC_CTRL_BITS = {False: 34, True: 54}  # g: SOF..DLC + CRC-15 bits, before data and stuffing


@dataclass(frozen=True)
class FrameLength:
    """Bit count of one frame, split by bitrate phase.

    ``nominal_bits`` are sent at the arbitration bitrate, ``data_bits`` at the data bitrate (always
    0 for classic frames and FD frames without BRS). ``stuff_bits`` counts the dynamic stuff bits
    (for FD frames the fixed stuff bits are in the totals but not in ``stuff_bits``).
    """

    nominal_bits: int
    data_bits: int
    stuff_bits: int

    @property
    def total_bits(self) -> int:
        """All bits of the frame, SOF to the end of the intermission."""
        return self.nominal_bits + self.data_bits

    def duration(self, bitrate: float, data_bitrate: float | None = None) -> float:
        """Time on the wire [s] at ``bitrate`` (and ``data_bitrate`` for the BRS phase) [bit/s]."""
        _check_rate("bitrate", bitrate)
        if self.data_bits == 0:
            return self.nominal_bits / bitrate
        if data_bitrate is None:
            raise ValueError("data_bitrate: required for a CAN FD frame with bit-rate switch")
        _check_rate("data_bitrate", data_bitrate)
        return self.nominal_bits / bitrate + self.data_bits / data_bitrate


def _check_rate(name: str, value: float) -> None:
    if not value > 0:
        raise ValueError(f"{name}: must be > 0 bit/s, got {value!r}")


def bits_of(value: int, width: int) -> list[int]:
    """``value`` as ``width`` bits, most significant first."""
    return [(value >> (width - 1 - i)) & 1 for i in range(width)]


def _check_id(can_id: int, extended: bool) -> None:
    limit = 1 << (29 if extended else 11)
    if not 0 <= can_id < limit:
        kind = "29-bit" if extended else "11-bit"
        raise ValueError(f"can_id: 0x{can_id:X} does not fit a {kind} identifier")


def head_bits(
    can_id: int, dlc_code: int, *, extended: bool, fd: bool, brs: bool, remote: bool
) -> list[int]:
    """Unstuffed bits SOF..last DLC bit (19 base / 39 extended classic, 22 / 41 FD)."""
    _check_id(can_id, extended)
    rtr = 1 if remote else 0  # classic RTR; in FD this position is RRS, always 0
    bits = [0]  # SOF
    if extended:
        # base ID = 11 most significant bits, SRR = 1, IDE = 1, ID extension = 18 low bits
        bits += bits_of(can_id >> 18, 11) + [1, 1] + bits_of(can_id & 0x3FFFF, 18) + [rtr]
        bits += [1, 0] if fd else [0, 0]  # FDF res | r1 r0
    else:
        bits += bits_of(can_id, 11) + [rtr, 0]  # RTR/RRS, IDE = 0
        bits += [1, 0] if fd else [0]  # FDF res | r0
    if fd:
        bits += [1 if brs else 0, 0]  # BRS, ESI (error active)
    return bits + bits_of(dlc_code, 4)


def fd_bits(can_id: int, data: bytes, *, extended: bool = False, brs: bool = True) -> list[int]:
    """Unstuffed bits SOF..last data bit of a CAN FD data frame (the dynamically stuffed region)."""
    if len(data) not in FD_LENGTHS:
        raise ValueError(f"data: {len(data)} bytes is not a CAN FD length {FD_LENGTHS}")
    code = FD_LENGTHS.index(len(data))
    bits = head_bits(can_id, code, extended=extended, fd=True, brs=brs, remote=False)
    for byte in data:
        bits += bits_of(byte, 8)
    return bits


def fd_crc_width(n_bytes: int) -> int:
    """CRC width of a CAN FD frame: 17 bits up to 16 data bytes, 21 above."""
    return 17 if n_bytes <= 16 else 21


def fd_fixed_field_bits(n_bytes: int) -> int:
    """Stuff-count field + CRC + fixed stuff bits of a CAN FD frame (27 or 32 bits)."""
    field = 4 + fd_crc_width(n_bytes)
    return field + 1 + (field - 1) // 4


def _brs_split(extended: bool) -> int:
    """Number of unstuffed bits SOF..BRS, BRS included (sent at the nominal rate), in an FD
    frame: SOF ID[11] RRS IDE FDF res BRS (17), or SOF ID[11] SRR IDE ID[18] RRS FDF res BRS
    (36)."""
    return 36 if extended else 17


def _crc15_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        reg = byte << 7
        for _ in range(8):
            reg = ((reg << 1) ^ CRC15_POLY) if reg & 0x4000 else reg << 1
            reg &= 0x7FFF
        table.append(reg)
    return tuple(table)


#: CRC-15 register after shifting one byte into a zero register (MSB first)
_CRC15_TABLE: tuple[int, ...] = _crc15_table()


def _crc15_bytes(message: bytes) -> int:
    """CRC-15 of whole bytes (with init 0, leading zero bits do not change a CRC)."""
    reg = 0
    for byte in message:
        reg = ((reg << 8) & 0x7FFF) ^ _CRC15_TABLE[((reg >> 7) ^ byte) & 0xFF]
    return reg


def _stuff_step(state: int, bit: int) -> tuple[int, int]:
    """One bit through the stuffing state machine; state = 4 * last_bit + (run_length - 1)
    with run_length 1..4 (the stuffed stream's last bit and how often it repeats)."""
    last, run = state >> 2, (state & 3) + 1
    run = run + 1 if bit == last else 1
    if run == STUFF_RUN:
        return 4 * (1 - bit), 1  # the stuff bit, complement of ``bit``, starts a run of 1
    return 4 * bit + run - 1, 0


def _stuff_byte_table() -> tuple[tuple[int, int], ...]:
    """(state after, stuff bits inserted) for each (state, byte) = state * 256 + byte."""
    table = []
    for state in range(8):
        for byte in range(256):
            st, count = state, 0
            for k in range(7, -1, -1):
                st, inserted = _stuff_step(st, (byte >> k) & 1)
                count += inserted
            table.append((st, count))
    return tuple(table)


_STUFF_TABLE: tuple[tuple[int, int], ...] = _stuff_byte_table()


def _count_stuff(value: int, nbits: int, stuff_at_end: bool) -> int:
    """Stuff bits of the ``nbits``-bit sequence ``value`` (MSB first, ``nbits`` >= 2; its first
    bit is SOF). ``stuff_at_end=False``: no stuff bit after the last bit (CAN FD)."""
    state = 4 * (value >> (nbits - 1))  # after SOF: a run of 1
    count = 0
    body = nbits - 2  # bits between SOF and the last bit
    lead = body % 8
    for shift in range(nbits - 2, nbits - 2 - lead, -1):
        state, inserted = _stuff_step(state, (value >> shift) & 1)
        count += inserted
    whole = (body - lead) // 8
    for byte in ((value >> 1) & ((1 << (8 * whole)) - 1)).to_bytes(whole, "big"):
        state, inserted = _STUFF_TABLE[state * 256 + byte]
        count += inserted
    state, inserted = _stuff_step(state, value & 1)
    return count + inserted if stuff_at_end else count


def _head_value(
    can_id: int, dlc_code: int, extended: bool, fd: bool, brs: bool, remote: bool
) -> tuple[int, int]:
    """:func:`head_bits` as (value, number of bits), MSB first."""
    _check_id(can_id, extended)
    rtr = 1 if remote else 0
    if extended:
        value = ((can_id >> 18) << 21) | (0b11 << 19) | ((can_id & 0x3FFFF) << 1) | rtr
        value, nbits = (value << 2) | (0b10 if fd else 0), 1 + 11 + 2 + 18 + 1 + 2
    else:
        value, nbits = (can_id << 2) | (rtr << 1), 1 + 11 + 2
        value, nbits = ((value << 2) | 0b10, nbits + 2) if fd else (value << 1, nbits + 1)
    if fd:
        value, nbits = (value << 2) | (0b10 if brs else 0), nbits + 2
    return (value << 4) | dlc_code, nbits + 4


def frame_length(
    can_id: int,
    data: bytes,
    *,
    extended: bool = False,
    fd: bool = False,
    brs: bool = False,
    remote: bool = False,
    dlc: int | None = None,
) -> FrameLength:
    """Exact length of one frame as transmitted, SOF to the end of IFS, stuff bits included.

    ``dlc`` only for remote frames (the requested length code). Integer arithmetic with a CRC
    table and a stuffing state table, several times faster than the literal bit-by-bit construction
    (tests/bitlen_oracle.py), which it equals.
    """
    n = len(data)
    if not fd:
        if brs:
            raise ValueError("brs: bit-rate switch exists only in CAN FD frames")
        if remote and data:
            raise ValueError("data: a remote frame carries no data")
        if n > 8:
            raise ValueError(f"data: classic CAN carries at most 8 bytes, got {n}")
        code = (0 if dlc is None else dlc) if remote else n
        if not 0 <= code <= 15:
            raise ValueError(f"dlc: must be 0..15, got {code}")
        head, head_bits = _head_value(can_id, code, extended, False, False, remote)
        nbits = head_bits + 8 * n
        value = (head << (8 * n)) | int.from_bytes(data, "big")
        crc = _crc15_bytes(value.to_bytes((nbits + 7) // 8, "big"))
        stuff_bits = _count_stuff((value << 15) | crc, nbits + 15, True)
        return FrameLength(nbits + 15 + stuff_bits + TAIL_BITS, 0, stuff_bits)
    if remote:
        raise ValueError("remote: CAN FD has no remote frames")
    if n not in FD_LENGTHS:
        raise ValueError(f"data: {n} bytes is not a CAN FD length {FD_LENGTHS}")
    head, head_bits = _head_value(can_id, FD_LENGTHS.index(n), extended, True, brs, False)
    nbits = head_bits + 8 * n
    value = (head << (8 * n)) | int.from_bytes(data, "big")
    stuff_bits = _count_stuff(value, nbits, False)
    fixed = fd_fixed_field_bits(n)
    if not brs:
        return FrameLength(nbits + stuff_bits + fixed + TAIL_BITS, 0, stuff_bits)
    split = _brs_split(extended)
    nominal_stuff = _count_stuff(value >> (nbits - split), split, True)  # incl. one after BRS
    data_phase = nbits - split + stuff_bits - nominal_stuff + fixed
    return FrameLength(split + nominal_stuff + TAIL_BITS, data_phase, stuff_bits)


def message_length(msg: object) -> FrameLength:
    """Exact length of a ``can.Message`` (duck-typed: arbitration_id, data, is_extended_id,
    is_fd, bitrate_switch, is_remote_frame, dlc). The last few frames' lengths are remembered:
    a frame that the simulated bus timed and a logger then counts is computed once."""
    return _recent_length(
        int(msg.arbitration_id),  # type: ignore[attr-defined]
        bytes(msg.data or b""),  # type: ignore[attr-defined]
        bool(msg.is_extended_id),  # type: ignore[attr-defined]
        bool(msg.is_fd),  # type: ignore[attr-defined]
        bool(msg.bitrate_switch),  # type: ignore[attr-defined]
        bool(msg.is_remote_frame),  # type: ignore[attr-defined]
        int(msg.dlc),  # type: ignore[attr-defined]
    )


@functools.lru_cache(maxsize=64)
def _recent_length(can_id: int, data: bytes, extended: bool, fd: bool, brs: bool,
                   remote: bool, dlc: int) -> FrameLength:
    """:func:`frame_length` of the recent frames (FrameLength is immutable)."""
    return frame_length(can_id, data, extended=extended, fd=fd, brs=brs, remote=remote,
                        dlc=dlc)


def worst_case_bits(n_bytes: int, *, extended: bool = False) -> int:
    """Upper bound on the length of a classic frame with ``n_bytes`` data bytes [bits].

    ``g + 8n + 13 + floor((g + 8n - 1) / 4)``, g = 34 (11-bit ID) or 54 (29-bit ID).
    """
    if not 0 <= n_bytes <= 8:
        raise ValueError(f"n_bytes: classic CAN carries 0..8 bytes, got {n_bytes}")
    g = _CLASSIC_CTRL_BITS[extended]
    return g + 8 * n_bytes + TAIL_BITS + (g + 8 * n_bytes - 1) // 4


def fd_padded_length(n_bytes: int) -> int:
    """Smallest CAN FD payload length that holds ``n_bytes`` bytes."""
    for length in FD_LENGTHS:
        if length >= n_bytes:
            return length
    raise ValueError(f"n_bytes: CAN FD carries at most 64 bytes, got {n_bytes}")


def worst_case_length(
    n_bytes: int, *, extended: bool = False, fd: bool = False, brs: bool = False
) -> FrameLength:
    """Upper bound on the length of any frame with this format and payload size, by phase.

    Classic: :func:`worst_case_bits`. FD: the dynamically stuffed region SOF..DATA (L bits) gets
    at most floor((L - 1) / 4) stuff bits, counted in the nominal phase up to BRS (its own bound)
    and the rest in the data phase; the fixed-stuffed CRC field and the tail are added exactly.
    """
    if not fd:
        if brs:
            raise ValueError("brs: bit-rate switch exists only in CAN FD frames")
        return FrameLength(worst_case_bits(n_bytes, extended=extended), 0, 0)
    n = fd_padded_length(n_bytes)
    region = len(fd_bits(0, bytes(n), extended=extended, brs=brs))
    stuff_total = (region - 1) // 4
    fixed = fd_fixed_field_bits(n)
    if not brs:
        return FrameLength(region + stuff_total + fixed + TAIL_BITS, 0, stuff_total)
    split = _brs_split(extended)
    stuff_nominal = (split - 1) // 4
    nominal = split + stuff_nominal + TAIL_BITS
    data_phase = (region - split) + (stuff_total - stuff_nominal) + fixed
    return FrameLength(nominal, data_phase, stuff_total)


def expected_length(
    can_id: int,
    n_bytes: int,
    *,
    extended: bool = False,
    fd: bool = False,
    brs: bool = False,
) -> float:
    """Expected total bit count when payload bits (and, classic, CRC bits) are fair coin flips.

    Exact expectation by dynamic programming over the stuffing state (last bit, run length) with
    the identifier and control bits fixed. For payloads of 2 bytes or more the CRC-15 of random
    data is uniformly distributed, so this is the mean length over uniformly random payloads.
    """
    if fd:
        n = fd_padded_length(n_bytes)
        head = head_bits(
            can_id, FD_LENGTHS.index(n), extended=extended, fd=True, brs=brs, remote=False
        )
        pattern: list[int | None] = [*head, *([None] * (8 * n))]
        tail = fd_fixed_field_bits(n) + TAIL_BITS
        return len(pattern) + _expected_stuff(pattern, stuff_at_end=False) + tail
    if not 0 <= n_bytes <= 8:
        raise ValueError(f"n_bytes: classic CAN carries 0..8 bytes, got {n_bytes}")
    head = head_bits(can_id, n_bytes, extended=extended, fd=False, brs=False, remote=False)
    pattern = [*head, *([None] * (8 * n_bytes + 15))]
    return len(pattern) + _expected_stuff(pattern, stuff_at_end=True) + TAIL_BITS


def _expected_stuff(pattern: Sequence[int | None], *, stuff_at_end: bool) -> float:
    """Expected stuff-bit count over a pattern of fixed bits (0/1) and fair random bits (None)."""
    # state: (run_bit, run_length) -> probability; run_bit -1 before the first bit
    states: dict[tuple[int, int], float] = {(-1, 0): 1.0}
    expected = 0.0
    last = len(pattern) - 1
    for i, fixed in enumerate(pattern):
        choices = ((fixed, 1.0),) if fixed is not None else ((0, 0.5), (1, 0.5))
        nxt: dict[tuple[int, int], float] = {}
        for (run_bit, run), p in states.items():
            for bit, pb in choices:
                run_new = run + 1 if bit == run_bit else 1
                key = (bit, run_new)
                if run_new == STUFF_RUN and (stuff_at_end or i < last):
                    expected += p * pb
                    key = (1 - bit, 1)
                nxt[key] = nxt.get(key, 0.0) + p * pb
        states = nxt
    return expected
