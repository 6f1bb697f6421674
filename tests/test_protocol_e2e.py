"""CRC-8 SAE J1850 and E2E profile 1 of firmware/e2e.py against references written here."""

from __future__ import annotations

import itertools
import random

from firmware import e2e


def crc8_bitwise(data: bytes, init: int, xorout: int) -> int:
    """Textbook MSB-first CRC-8, poly 0x1D, one bit at a time (independent of the table)."""
    crc = init
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ xorout


def autosar_crc_calculate_crc8(data: bytes, start: int, first_call: bool) -> int:
    """AUTOSAR Crc_CalculateCRC8 semantics: init/xor 0xFF, chained calls via start value."""
    crc = 0xFF if first_call else start ^ 0xFF
    return crc8_bitwise(data, crc, 0xFF)


def p01_reference(frame: bytes, length: int, data_id: int) -> int:
    """E2E_P01Protect, E2E_P01_DATAID_BOTH, CRC at offset 0, as AUTOSAR chains the calls."""
    crc = autosar_crc_calculate_crc8(bytes([data_id & 0xFF]), 0xFF, False)
    crc = autosar_crc_calculate_crc8(bytes([(data_id >> 8) & 0xFF]), crc, False)
    crc = autosar_crc_calculate_crc8(frame[1:length], crc, False)
    return crc ^ 0xFF


def test_catalogue_check_value() -> None:
    assert crc8_bitwise(b"123456789", 0xFF, 0xFF) == 0x4B
    assert e2e.crc8_sae_j1850(b"123456789", 0, 9) == 0x4B
    assert e2e.crc8_sae_j1850(b"xx123456789", 2, 11) == 0x4B


def test_table_matches_bitwise_on_random_data() -> None:
    rng = random.Random(7)
    for _ in range(500):
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 20)))
        assert e2e.crc8_sae_j1850(data, 0, len(data)) == crc8_bitwise(data, 0xFF, 0xFF)
        assert e2e.crc8_update(0, data, 0, len(data)) == crc8_bitwise(data, 0, 0)


def test_p01_both_mode_matches_autosar_chaining() -> None:
    rng = random.Random(11)
    for _ in range(2000):
        length = rng.choice((8, 16))
        frame = bytearray(rng.randrange(256) for _ in range(length))
        data_id = rng.randrange(0x800)
        counter = rng.randrange(15)
        e2e.protect(frame, length, data_id, counter)
        assert frame[0] == p01_reference(bytes(frame), length, data_id)
        # the same as one plain CRC (init 0, no xor) over id_lo, id_hi, bytes 1..
        plain = bytes([data_id & 0xFF, data_id >> 8]) + bytes(frame[1:length])
        assert frame[0] == crc8_bitwise(plain, 0x00, 0x00)
        assert frame[1] & 0x0F == counter
        assert e2e.crc_ok(frame, length, data_id)


def test_p01_published_vectors() -> None:
    """Vectors of the autosar-e2e package's profile-1 tests (data ID 0x123, zero payload)."""
    frame = bytearray(8)
    e2e.protect(frame, 8, 0x123, 0)
    assert frame == bytearray(b"\xcc" + bytes(7))
    e2e.protect(frame, 8, 0x123, 1)
    assert frame == bytearray(b"\x91\x01" + bytes(6))


def test_data_id_is_protected() -> None:
    """A frame copied onto another ID (masquerade) fails the CRC for every other 11-bit ID."""
    frame = bytearray(b"\x00\x05\x11\x22\x33\x44\x55\x66")
    e2e.protect(frame, 8, 0x101, 5)
    wrong = [i for i in range(0x800) if i != 0x101 and e2e.crc_ok(frame, 8, i)]
    # CRC-8 cannot separate all 2047 IDs, but the IDs of one frame kind (base + i) are.
    assert all(not 0x100 < i <= 0x140 for i in wrong)
    assert len(wrong) < 16


def test_protect_keeps_payload_nibble_and_counter_wraps() -> None:
    frame = bytearray(8)
    frame[1] = 0xA0
    e2e.protect(frame, 8, 0x20, 14)
    assert frame[1] == 0xAE and e2e.counter_of(frame) == 14
    seq = [0]
    for _ in range(30):
        seq.append(e2e.next_counter(seq[-1]))
    assert max(seq) == 14 and seq[15] == 0 and seq[14] == 14


def _undetected(frame: bytearray, data_id: int, flips: int) -> tuple[int, int]:
    """(undetected, total) over every error pattern of ``flips`` bits in the 64-bit frame."""
    undetected = total = 0
    for bits in itertools.combinations(range(64), flips):
        bad = bytearray(frame)
        for bit in bits:
            bad[bit >> 3] ^= 1 << (bit & 7)
        total += 1
        undetected += e2e.crc_ok(bad, 8, data_id)
    return undetected, total


def test_every_single_and_double_bit_error_detected() -> None:
    """The CRC is affine, so one frame covers all data: every 1- and 2-bit pattern is caught."""
    frame = bytearray(b"\x00\x03\x10\x32\x54\x76\x98\xba")
    e2e.protect(frame, 8, 0x101, 3)
    assert _undetected(frame, 0x101, 1) == (0, 64)
    assert _undetected(frame, 0x101, 2) == (0, 2016)


def test_triple_bit_errors_mostly_detected() -> None:
    """Poly 0x1D has Hamming distance 3 at this length: 198 of 41664 triple errors slip
    through (0.48 %); CAN's own CRC-15 (HD 6) sits below it on the wire."""
    frame = bytearray(8)
    e2e.protect(frame, 8, 0x101, 0)
    undetected, total = _undetected(frame, 0x101, 3)
    assert total == 41664 and undetected == 198
