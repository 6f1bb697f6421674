"""The C bit length of classic CAN frames (hil_sim/c/frame_bits.c) equals host/bus/bitlen.py
for every identifier width and data length, and a simulated bus that times with it
(SimBus.use_c_timing) gives every frame the duration bitlen gives it."""

from __future__ import annotations

import can
from hypothesis import given, settings
from hypothesis import strategies as st

from hil_sim.scheduler import Scheduler
from hil_sim.simbus import SimBus
from host.bus import bitlen

MS = 1_000_000


@settings(max_examples=3000, deadline=None)
@given(extended=st.booleans(), ident=st.integers(0, (1 << 29) - 1),
       data=st.binary(min_size=0, max_size=8))
def test_the_c_counts_the_bits_bitlen_counts(core, extended: bool, ident: int,
                                             data: bytes) -> None:
    lib, ffi = core
    can_id = ident if extended else ident & 0x7FF
    stuff = ffi.new("int32_t *")
    total = lib.frame_bits_classic(can_id, extended, 0, len(data),
                                   ffi.from_buffer("uint8_t[]", data), len(data), stuff)
    expected = bitlen.frame_length(can_id, data, extended=extended)
    assert (total, stuff[0]) == (expected.total_bits, expected.stuff_bits)


def test_all_ones_and_all_zero_frames_stuff_as_bitlen_says(core) -> None:
    lib, ffi = core
    stuff = ffi.new("int32_t *")
    for can_id, extended, data in ((0x7FF, False, b"\xff" * 8), (0, False, bytes(8)),
                                   ((1 << 29) - 1, True, b"\xff" * 8), (0, True, b"")):
        total = lib.frame_bits_classic(can_id, extended, 0, len(data),
                                       ffi.from_buffer("uint8_t[]", data), len(data), stuff)
        expected = bitlen.frame_length(can_id, data, extended=extended)
        assert (total, stuff[0]) == (expected.total_bits, expected.stuff_bits)


def _timeline(core, c_timing: bool) -> list[tuple[float, int]]:
    sched = Scheduler()
    bus = SimBus(sched, "arm")
    if c_timing:
        bus.use_c_timing(core)
    seen: list[tuple[float, int]] = []
    tx = bus.attach("TX")
    bus.attach("RX", rx_callback=lambda m: seen.append((m.timestamp, m.arbitration_id)))
    for k in range(200):
        data = bytes((k * 37 + j * 11) & 0xFF for j in range(k % 9))
        tx.send(can.Message(arbitration_id=(k * 97) & 0x7FF, data=data, is_extended_id=False))
        tx.send(can.Message(arbitration_id=(k * 7919) & 0x1FFFFFFF, data=data[:3],
                            is_extended_id=True))
    tx.send(can.Message(arbitration_id=0x123, is_remote_frame=True, dlc=5,
                        is_extended_id=False))  # remote: bitlen's
    sched.run_until(100 * MS)
    bus.shutdown()
    return seen


def test_a_bus_timed_in_c_delivers_every_frame_when_bitlen_s_timing_does(core) -> None:
    with_c = _timeline(core, True)
    assert len(with_c) == 401
    assert with_c == _timeline(core, False)
