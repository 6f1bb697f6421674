"""The slow, literal frame length that tests check :func:`host.bus.bitlen.frame_length` with.

Each frame is built as the list of its bits (host.bus.bitlen.head_bits, fd_bits), the CRC-15 is a
bit-serial shift register, and stuffing inserts bits one by one. The nominal phase of an FD
frame with bit-rate switch is counted from where BRS falls in the header this module builds,
not from bitlen's own constant, so the two are independent there too.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from host.bus.bitlen import (
    CRC15_POLY,
    STUFF_RUN,
    TAIL_BITS,
    FrameLength,
    bits_of,
    fd_bits,
    fd_fixed_field_bits,
    head_bits,
)


def crc15(bits: Iterable[int]) -> int:
    """CAN CRC-15 (poly 0x4599, init 0) of a bit sequence, MSB-first shift register."""
    reg = 0
    for bit in bits:
        feedback = bit ^ ((reg >> 14) & 1)
        reg = (reg << 1) & 0x7FFF
        if feedback:
            reg ^= CRC15_POLY
    return reg


def classic_bits(
    can_id: int,
    data: bytes,
    *,
    extended: bool = False,
    remote: bool = False,
    dlc: int | None = None,
) -> list[int]:
    """Unstuffed bits SOF..last CRC bit of a classic data/remote frame (the stuffed region).

    ``dlc`` is only needed for remote frames (which carry no data); for data frames it is
    ``len(data)`` (0..8).
    """
    if remote:
        if data:
            raise ValueError("data: a remote frame carries no data")
        code = 0 if dlc is None else dlc
    else:
        if len(data) > 8:
            raise ValueError(f"data: classic CAN carries at most 8 bytes, got {len(data)}")
        code = len(data)
    if not 0 <= code <= 15:
        raise ValueError(f"dlc: must be 0..15, got {code}")
    bits = head_bits(can_id, code, extended=extended, fd=False, brs=False, remote=remote)
    for byte in data:
        bits += bits_of(byte, 8)
    return bits + bits_of(crc15(bits), 15)


def stuff(bits: Sequence[int], *, stuff_at_end: bool = True) -> list[int]:
    """Apply CAN bit stuffing: after 5 equal bits insert their complement (it starts a new run).

    ``stuff_at_end=False`` omits a stuff bit due after the very last input bit (CAN FD, where the
    first fixed stuff bit takes its place).
    """
    out: list[int] = []
    run_bit = -1
    run = 0
    last = len(bits) - 1
    for i, bit in enumerate(bits):
        out.append(bit)
        if bit == run_bit:
            run += 1
        else:
            run_bit, run = bit, 1
        if run == STUFF_RUN and (stuff_at_end or i < last):
            run_bit, run = 1 - bit, 1
            out.append(run_bit)
    return out


def count_stuff_bits(bits: Sequence[int], *, stuff_at_end: bool = True) -> int:
    """Number of stuff bits :func:`stuff` would insert into ``bits``."""
    return len(stuff(bits, stuff_at_end=stuff_at_end)) - len(bits)


def _stuff_with_positions(raw: Sequence[int]) -> list[int]:
    """Stuffed FD region as a list of source indices (a stuff bit carries its preceding bit's
    index, so it is sent in the same bitrate phase as the bit that triggered it)."""
    out: list[int] = []
    run_bit = -1
    run = 0
    last = len(raw) - 1
    for i, bit in enumerate(raw):
        out.append(i)
        if bit == run_bit:
            run += 1
        else:
            run_bit, run = bit, 1
        if run == STUFF_RUN and i < last:
            run_bit, run = 1 - bit, 1
            out.append(i)
    return out


def frame_length_reference(
    can_id: int,
    data: bytes,
    *,
    extended: bool = False,
    fd: bool = False,
    brs: bool = False,
    remote: bool = False,
    dlc: int | None = None,
) -> FrameLength:
    """:func:`host.bus.bitlen.frame_length` the slow, literal way: the list of bits, stuffed
    bit by bit (the header's last five bits are ESI and the DLC: everything before them is
    SOF..BRS, sent at the nominal rate)."""
    if not fd:
        if brs:
            raise ValueError("brs: bit-rate switch exists only in CAN FD frames")
        raw = classic_bits(can_id, data, extended=extended, remote=remote, dlc=dlc)
        stuffed = stuff(raw)
        return FrameLength(len(stuffed) + TAIL_BITS, 0, len(stuffed) - len(raw))
    if remote:
        raise ValueError("remote: CAN FD has no remote frames")
    raw = fd_bits(can_id, data, extended=extended, brs=brs)
    stuffed_flags = _stuff_with_positions(raw)
    n_stuff = len(stuffed_flags) - len(raw)
    fixed = fd_fixed_field_bits(len(data))
    if not brs:
        return FrameLength(len(stuffed_flags) + fixed + TAIL_BITS, 0, n_stuff)
    split = len(head_bits(can_id, 0, extended=extended, fd=True, brs=True, remote=False)) - 5
    nominal = sum(1 for src in stuffed_flags if src < split)  # bits up to and including BRS
    data_phase = len(stuffed_flags) - nominal + fixed
    return FrameLength(nominal + TAIL_BITS, data_phase, n_stuff)
