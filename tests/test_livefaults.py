"""FaultyBus on python-can's ``virtual`` interface: measured loss and latency match what was
asked (statistical tolerance), send-side delay/duplication, corruption caught by the E2E CRC,
and sim-only faults refused."""

from __future__ import annotations

import statistics
import threading
import time
import uuid

import can
import pytest

from firmware import e2e
from hil_sim.faults import BitCorruption, Duplicate, ErrorFrames, FaultPlan, IidLoss, Latency
from hil_sim.runtime.livefaults import FaultyBus


def _pair() -> tuple[can.BusABC, can.BusABC]:
    channel = f"livefaults-{uuid.uuid4().hex}"
    return (can.Bus(interface="virtual", channel=channel),
            can.Bus(interface="virtual", channel=channel))


def _collect(bus: can.BusABC, until: float) -> list[tuple[float, can.Message]]:
    out = []
    while time.monotonic() < until:
        m = bus.recv(timeout=max(0.0, until - time.monotonic()))
        if m is not None:
            out.append((time.monotonic(), m))
    return out


def test_receive_side_loss_and_latency_match_configuration() -> None:
    tx, raw = _pair()
    # keep_order=False: frames 1 ms apart with +-5 ms jitter would otherwise wait for their
    # predecessors, which lengthens the delays beyond the configured distribution
    plan = FaultPlan([IidLoss(p=0.3), Latency(latency_s=0.012, jitter_s=0.005,
                                              keep_order=False)], seed=3)
    rx = FaultyBus(raw, rx=plan, node="M1")
    n = 400
    sent = [0.0] * n

    def sender() -> None:  # 0.4 s of traffic at 1 kHz
        for k in range(n):
            sent[k] = time.monotonic()
            tx.send(can.Message(arbitration_id=0x101, is_extended_id=False,
                                data=k.to_bytes(2, "little") + bytes(6)))
            time.sleep(0.001)

    thread = threading.Thread(target=sender)
    thread.start()
    got = []
    while thread.is_alive():
        got += _collect(rx, time.monotonic() + 0.05)
    got += _collect(rx, time.monotonic() + 0.04)  # the last frames' delays (<= 17 ms)
    thread.join()
    ks = [int.from_bytes(m.data[:2], "little") for _, m in got]
    loss = 1 - len(ks) / n
    assert abs(loss - 0.3) < 4 * (0.3 * 0.7 / n) ** 0.5
    assert len(set(ks)) == len(ks) and ks != sorted(ks)  # no duplicates, jitter reorders
    delays = [t - sent[k] for (t, _), k in zip(got, ks, strict=True)]
    # uniform 7..17 ms: never early; late only by thread scheduling, which a loaded machine
    # stretches, so the quantiles get 4 sigma of sampling error plus 2 ms of late slack
    q10, q50, q90 = (statistics.quantiles(delays, n=10)[i] for i in (0, 4, 8))
    sd_q10 = 0.010 * (0.09 / len(delays)) ** 0.5  # quantile of U(7, 17 ms): sd = sqrt(pq/n)/f
    sd_q50 = 0.010 * (0.25 / len(delays)) ** 0.5
    assert min(delays) > 0.0069
    assert 0.008 - 4 * sd_q10 < q10 < 0.008 + 4 * sd_q10 + 0.002
    assert 0.012 - 4 * sd_q50 < q50 < 0.012 + 4 * sd_q50 + 0.002
    assert 0.016 - 4 * sd_q10 < q90 < 0.016 + 4 * sd_q10 + 0.002
    assert rx.stats["rx_lost"] == n - len(ks) and rx.stats["rx_delayed"] == len(ks)
    tx.shutdown()
    rx.shutdown()


def test_send_side_delay_and_duplicates() -> None:
    raw, listener = _pair()
    plan = FaultPlan([Latency(latency_s=0.010), Duplicate(p=1.0, ids=frozenset({0x2}))], seed=1)
    tx = FaultyBus(raw, tx=plan, node="M2")
    t0 = time.monotonic()
    tx.send(can.Message(arbitration_id=0x1, is_extended_id=False, data=b"\x01"))
    tx.send(can.Message(arbitration_id=0x2, is_extended_id=False, data=b"\x02"))
    got = _collect(listener, t0 + 0.06)
    assert [m.arbitration_id for _, m in got] == [0x1, 0x2, 0x2]
    assert all(0.009 < t - t0 < 0.03 for t, _ in got)
    assert tx.stats["tx_delayed"] == 2 and tx.stats["tx_duplicated"] == 1
    assert tx.stats["tx_frames"] == 3
    tx.shutdown()
    listener.shutdown()


def test_live_corruption_is_caught_by_the_e2e_crc() -> None:
    tx, raw = _pair()
    rx = FaultyBus(raw, rx=FaultPlan([BitCorruption(p=0.5, n_bits=2)], seed=2))
    refs = []
    for k in range(200):
        buf = bytearray(8)
        buf[2] = k
        e2e.protect(buf, 8, 0x105, k % 15)
        refs.append(bytes(buf))
        tx.send(can.Message(arbitration_id=0x105, is_extended_id=False, data=buf))
    got = [rx.recv(timeout=0.5) for _ in range(200)]
    assert all(m is not None for m in got)
    bad = [m for m, ref in zip(got, refs, strict=True) if bytes(m.data) != ref]
    assert 70 < len(bad) < 130 and rx.stats["rx_corrupted"] == len(bad)
    assert not any(e2e.crc_ok(m.data, 8, 0x105) for m in bad)
    tx.shutdown()
    rx.shutdown()


def test_faults_a_live_bus_cannot_inject_are_refused() -> None:
    tx, raw = _pair()
    with pytest.raises(ValueError, match="ErrorFrames"):
        FaultyBus(raw, rx=FaultPlan([ErrorFrames(p=0.1)]), own_bus=False)
    with pytest.raises(ValueError, match="BitCorruption"):
        FaultyBus(raw, tx=FaultPlan([BitCorruption(p=0.1, mode="bus")]), own_bus=False)
    with pytest.raises(ValueError, match="senders"):
        FaultyBus(raw, rx=FaultPlan([IidLoss(p=0.1, senders=frozenset({"M1"}))]),
                  own_bus=False)
    with pytest.raises(ValueError, match="bus"):
        FaultyBus("vcan0", rx=None)  # type: ignore[arg-type]
    tx.shutdown()
    raw.shutdown()


def test_latency_is_in_arm_time_when_time_is_dilated() -> None:
    """time_scale 4: a 10 ms latency holds each received frame 40 ms of wall clock."""
    tx, raw = _pair()
    rx = FaultyBus(raw, rx=FaultPlan([Latency(latency_s=0.010)], seed=1), time_scale=4.0)
    sent = {}
    got: list[tuple[float, can.Message]] = []
    receiver = threading.Thread(
        target=lambda: got.extend(_collect(rx, time.monotonic() + 0.4)))
    receiver.start()
    for k in range(20):
        sent[k] = time.monotonic()
        tx.send(can.Message(arbitration_id=0x100 + k, data=bytes(8), is_extended_id=False))
        time.sleep(0.005)
    receiver.join()
    delays = [t - sent[m.arbitration_id - 0x100] for t, m in got]
    assert len(delays) == 20
    assert 0.038 < statistics.median(delays) < 0.050, delays
    for bus in (tx, rx):
        bus.shutdown()


def test_time_scale_out_of_range_is_refused() -> None:
    _, raw = _pair()
    with pytest.raises(ValueError, match="time_scale"):
        FaultyBus(raw, rx=FaultPlan([Latency(latency_s=0.010)]), time_scale=0.5)
    raw.shutdown()
