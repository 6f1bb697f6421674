"""The C E2E protection (firmware/c/e2e.c) against the Python firmware (issue 15): CRC-8
profile 1, the catalogue CRC-8, HostCommand's CRC-16 CommandCheck, the alive counter, bit for
bit on random frames (SOFTARM_C_SAMPLES overrides the count)."""

from __future__ import annotations

import os
import random

from firmware import e2e

SAMPLES = int(os.environ.get("SOFTARM_C_SAMPLES", "10000"))


def frames(rng: random.Random, count: int):
    """(buffer, length, data ID) of random frames of 2..64 bytes (CRC and counter bytes and
    payload), 11-bit IDs."""
    for _ in range(count):
        length = rng.choice((2, 3, 8, 8, 8, 12, 16, 64))
        yield bytearray(rng.randbytes(length)), length, rng.randrange(0x800)


def test_crcs_and_counter_are_bit_exact(core):
    lib, ffi = core
    rng = random.Random(8)
    for buf, length, data_id in frames(rng, SAMPLES):
        cbuf = ffi.from_buffer("uint8_t[]", buf)
        assert lib.p01_crc(cbuf, length, data_id) == e2e.p01_crc(buf, length, data_id)
        assert lib.crc8_sae_j1850(cbuf, 0, length) == e2e.crc8_sae_j1850(buf, 0, length)
        reg, start = rng.randrange(256), rng.randrange(length)
        assert lib.crc8_update(reg, cbuf, start, length) == e2e.crc8_update(reg, buf, start,
                                                                            length)
        assert bool(lib.crc_ok(cbuf, length, data_id)) == e2e.crc_ok(buf, length, data_id)
        assert lib.counter_of(cbuf) == e2e.counter_of(buf)
        counter = rng.randrange(15)
        py, cc = bytearray(buf), bytearray(buf)
        e2e.protect(py, length, data_id, counter)
        lib.protect(ffi.from_buffer("uint8_t[]", cc), length, data_id, counter)
        assert cc == py and lib.crc_ok(ffi.from_buffer("uint8_t[]", cc), length, data_id)
    assert [lib.next_counter(k) for k in range(16)] == [e2e.next_counter(k) for k in range(16)]


def test_command_check_is_bit_exact(core):
    lib, _ = core
    rng = random.Random(9)
    for _ in range(SAMPLES):
        args = (rng.randrange(3), rng.randrange(3), rng.randrange(3), rng.randint(1, 64),
                rng.randrange(0x800))
        assert lib.command_check(*args) == e2e.command_check(*args)
    assert lib.command_check(0, 0, 0, 0, 0) == e2e.command_check(0, 0, 0, 0, 0)
