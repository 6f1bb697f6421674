"""Bit corruption: receiver mode is caught by the E2E CRC-8 (firmware/e2e.py) at the receiver;
bus mode is caught by the CAN CRC-15: error frames, automatic retransmission, nobody receives
a corrupted frame. Error frames and duplicates on the simulated bus."""

from __future__ import annotations

import can
import pytest

from firmware import e2e
from hil_sim.clock import NS_PER_S
from hil_sim.faults import ERROR_FRAME_BITS, BitCorruption, Duplicate, ErrorFrames, FaultPlan
from hil_sim.scheduler import Scheduler
from hil_sim.simbus import SimBus

CAN_ID = 0x103
N = 3000


def _protected(k: int) -> can.Message:
    buf = bytearray(8)
    buf[2:6] = (k * 2654435761 & 0xFFFFFFFF).to_bytes(4, "little")  # varied payload
    buf[6:8] = (k & 0xFFFF).to_bytes(2, "little")
    e2e.protect(buf, 8, CAN_ID, k % (e2e.COUNTER_MAX + 1))
    return can.Message(arbitration_id=CAN_ID, is_extended_id=False, data=buf)


def _run(plan: FaultPlan, n_rx: int = 2) -> tuple[list[list[can.Message]], SimBus, list[bytes]]:
    sched = Scheduler()
    bus = SimBus(sched, "arm", faults=plan)
    tx = bus.attach("TX")
    rxs = [bus.attach(f"R{i}") for i in range(n_rx)]
    sent = []
    for k in range(N):
        m = _protected(k)
        sent.append(bytes(m.data))
        sched.at(k * 500_000, tx.send, m)
    sched.run_until(N * 500_000 + NS_PER_S)
    got = [list(r) for r in rxs]
    for p in (tx, *rxs):
        p.shutdown()
    return got, bus, sent


@pytest.mark.parametrize("n_bits", [1, 2])
def test_receiver_corruption_is_caught_by_the_e2e_crc(n_bits: int) -> None:
    plan = FaultPlan([BitCorruption(p=0.3, n_bits=n_bits, per_receiver=True)], seed=n_bits)
    got, bus, sent = _run(plan)
    for i, msgs in enumerate(got):
        assert len(msgs) == N  # corrupted frames are still delivered
        bad = [m for m, ref in zip(msgs, sent, strict=True) if bytes(m.data) != ref]
        assert all(not e2e.crc_ok(m.data, 8, CAN_ID) for m in bad)
        good = [m for m, ref in zip(msgs, sent, strict=True) if bytes(m.data) == ref]
        assert all(e2e.crc_ok(m.data, 8, CAN_ID) for m in good)
        assert abs(len(bad) / N - 0.3) < 0.04
        assert all(sum(bin(a ^ b).count("1") for a, b in zip(m.data, ref, strict=True))
                   == n_bits for m, ref in zip(msgs, sent, strict=True) if bytes(m.data) != ref)
        assert bus.stats().nodes[f"R{i}"]["rx_corrupted"] == len(bad)
    assert bus.error_frames == 0


def test_multi_bit_corruption_escapes_the_crc8_only_at_its_2_to_minus_8_rate() -> None:
    plan = FaultPlan([BitCorruption(p=1.0, n_bits=5, per_receiver=True)], seed=11)
    got, _, sent = _run(plan)
    missed = sum(e2e.crc_ok(m.data, 8, CAN_ID) for msgs in got for m in msgs)
    assert all(bytes(m.data) != ref for m, ref in zip(got[0], sent, strict=True))
    assert missed / (2 * N) < 3 / 256  # expected 1/256 for random multi-bit patterns


def test_bus_corruption_causes_error_frames_and_retransmission_nobody_sees_it() -> None:
    plan = FaultPlan([BitCorruption(p=0.2, mode="bus")], seed=5)
    got, bus, sent = _run(plan)
    for msgs in got:
        assert [bytes(m.data) for m in msgs] == sent  # every frame arrives intact, in order
    st = bus.stats()
    assert abs(st.error_frames / (N + st.error_frames) - 0.2) < 0.03
    assert st.nodes["TX"]["tx_errors"] == st.error_frames
    good = sum(bus.frame_timing(_protected(k))[0] for k in range(N))
    # each CRC error costs the frame up to the ACK delimiter plus the error frame
    per_error = [bus.frame_timing(_protected(0))[1] - 10 + ERROR_FRAME_BITS]
    assert bus.busy_ns > good + st.error_frames * (per_error[0] - 30) * 1000
    assert bus.busy_ns < good + st.error_frames * (per_error[0] + 30) * 1000


def test_random_error_frames_delay_but_never_lose_frames() -> None:
    got, bus, sent = _run(FaultPlan([ErrorFrames(p=0.1)], seed=6))
    assert [bytes(m.data) for m in got[0]] == sent
    assert abs(bus.error_frames / (N + bus.error_frames) - 0.1) < 0.02


def test_duplicate_is_received_twice_after_a_retransmission() -> None:
    got, bus, sent = _run(FaultPlan([Duplicate(p=0.1)], seed=7), n_rx=1)
    data = [bytes(m.data) for m in got[0]]
    assert len(data) - N == bus.error_frames
    assert abs(bus.error_frames / N - 0.1) < 0.02
    assert sorted(set(data)) == sorted(sent)
    # the second copy fails the alive-counter check of firmware/rx_check.py (delta 0)
    dup = [i for i in range(1, len(data)) if data[i] == data[i - 1]]
    assert len(dup) == bus.error_frames


def test_corruption_mode_is_validated() -> None:
    with pytest.raises(ValueError, match="mode"):
        BitCorruption(p=0.1, mode="wire")
    with pytest.raises(ValueError, match="n_bits"):
        BitCorruption(p=0.1, n_bits=0)
    sched = Scheduler()
    with pytest.raises(ValueError, match="faults"):
        SimBus(sched, "hil", arbitration=False,
               faults=FaultPlan([BitCorruption(p=0.1, mode="bus")]))
