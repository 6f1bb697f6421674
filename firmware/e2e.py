"""E2E protection of SoftArm frames: CRC-8 SAE J1850 and AUTOSAR E2E profile 1 style.

CRC-8 SAE J1850: polynomial 0x1D (x^8 + x^4 + x^3 + x^2 + 1), not reflected. The catalogue
variant (init 0xFF, final XOR 0xFF) has check value 0x4B for b"123456789"
(``crc8_sae_j1850``). Table-driven: one 256-byte table, computed once at import.

Profile 1, data ID mode "both" (E2E_P01_DATAID_BOTH), CRC in byte 0, counter in the low nibble
of byte 1 (bit offset 8), as AUTOSAR does it with its CRC library: the CRC register starts at
0x00, absorbs the data ID low byte, then the high byte, then the frame bytes 1..length-1 (every
byte except the CRC itself), and is sent without a final XOR. The data ID is the frame's 11-bit
CAN ID, so a frame copied onto another ID fails its CRC. The alive counter runs 0..14 and
wraps to 0 (profile 1; 15 is never sent and is rejected by the receiver's range check).
Over an 8-byte frame (72 protected bits) the CRC detects every 1- and 2-bit error (Hamming
distance 3; 0.48 % of 3-bit errors pass), on top of CAN's own CRC-15.

Everything is integer-only and allocation-free after import; buffers are bytearrays (or any
mutable byte buffer) of at least ``length`` bytes.
"""

from __future__ import annotations

POLY: int = 0x1D
CRC_BYTE: int = 0  #: byte offset of the CRC
COUNTER_BYTE: int = 1  #: byte holding the alive counter in its low nibble
COUNTER_MASK: int = 0x0F
COUNTER_MAX: int = 14  #: profile 1 counter range 0..14


def _build_table() -> bytearray:
    table = bytearray(256)
    for byte in range(256):
        reg = byte
        for _ in range(8):
            reg = ((reg << 1) ^ POLY) & 0xFF if reg & 0x80 else (reg << 1) & 0xFF
        table[byte] = reg
    return table


#: CRC_TABLE[b] = CRC register after shifting in byte b from a zero register
CRC_TABLE: bytearray = _build_table()


def crc8_update(reg: int, buf: bytes | bytearray, start: int, end: int) -> int:
    """Run the CRC register (8 bits, no init/xor applied) over ``buf[start:end]``."""
    k = start
    while k < end:
        reg = CRC_TABLE[reg ^ buf[k]]
        k += 1
    return reg


def crc8_sae_j1850(buf: bytes | bytearray, start: int, end: int) -> int:
    """Catalogue CRC-8 SAE J1850 (init 0xFF, xorout 0xFF) of ``buf[start:end]``."""
    return crc8_update(0xFF, buf, start, end) ^ 0xFF


def p01_crc(buf: bytes | bytearray, length: int, data_id: int) -> int:
    """Profile-1 CRC of a ``length``-byte frame with 16-bit ``data_id`` (both bytes mode)."""
    reg = CRC_TABLE[data_id & 0xFF]
    reg = CRC_TABLE[reg ^ ((data_id >> 8) & 0xFF)]
    return crc8_update(reg, buf, CRC_BYTE + 1, length)


#: CRC-16/CCITT-FALSE: polynomial 0x1021, register starts at 0xFFFF, not reflected, no final
#: XOR (check value 0x29B1 for b"123456789")
CRC16_POLY: int = 0x1021


def crc16_ccitt_byte(reg: int, byte: int) -> int:
    """The CRC-16/CCITT-FALSE register after shifting in one byte (MSB first)."""
    reg ^= (byte & 0xFF) << 8
    k = 0
    while k < 8:
        reg = ((reg << 1) ^ CRC16_POLY) & 0xFFFF if reg & 0x8000 else (reg << 1) & 0xFFFF
        k += 1
    return reg


def command_check(mode: int, strategy: int, graph: int, modules: int, data_id: int) -> int:
    """HostCommand's CommandCheck: CRC-16/CCITT-FALSE of the data ID (low byte, high byte)
    and the four command values (one byte each). With the frame's CRC-8 a random corruption
    goes unseen with probability about 2^-24."""
    reg = crc16_ccitt_byte(0xFFFF, data_id)
    reg = crc16_ccitt_byte(reg, data_id >> 8)
    reg = crc16_ccitt_byte(reg, mode)
    reg = crc16_ccitt_byte(reg, strategy)
    reg = crc16_ccitt_byte(reg, graph)
    return crc16_ccitt_byte(reg, modules)


def next_counter(counter: int) -> int:
    """The alive counter after ``counter`` (0..14, wraps 14 -> 0)."""
    return 0 if counter >= COUNTER_MAX else counter + 1


def protect(buf: bytearray, length: int, data_id: int, counter: int) -> None:
    """Write ``counter`` (0..14) into byte 1's low nibble, then the profile-1 CRC into byte 0.

    The payload bytes must already be packed; the high nibble of byte 1 is payload and is kept.
    """
    buf[COUNTER_BYTE] = (buf[COUNTER_BYTE] & 0xF0) | (counter & COUNTER_MASK)
    buf[CRC_BYTE] = p01_crc(buf, length, data_id)


def crc_ok(buf: bytes | bytearray, length: int, data_id: int) -> bool:
    """True if byte 0 holds the profile-1 CRC of the frame."""
    return buf[CRC_BYTE] == p01_crc(buf, length, data_id)


def counter_of(buf: bytes | bytearray) -> int:
    """The alive counter field (0..15 as received; 15 is invalid)."""
    return buf[COUNTER_BYTE] & COUNTER_MASK
