"""Latency and jitter faults: per-receiver delivery delays match the configuration."""

from __future__ import annotations

import statistics

import can
import pytest

from hil_sim.clock import NS_PER_S
from hil_sim.faults import FaultPlan, Latency
from hil_sim.scheduler import Scheduler
from hil_sim.simbus import SimBus

N = 2000
PERIOD = 20_000_000  # 20 ms between frames: wider than the jitter span, no reordering


def _delays(plan: FaultPlan, period: int = PERIOD, n: int = N) -> dict[str, list[float]]:
    """Delivery time minus end of frame [s] for each frame at each receiver, in arrival order."""
    sched = Scheduler()
    eof: list[float] = []
    bus = SimBus(sched, "arm", faults=plan, tap=lambda m: eof.append(m.timestamp))
    tx = bus.attach("TX")
    arrivals: dict[str, list[tuple[int, float]]] = {"R0": [], "R1": []}
    for name, out in arrivals.items():
        bus.attach(name, rx_callback=lambda m, out=out: out.append(
            (int.from_bytes(m.data[:2], "little"), m.timestamp)))
    for k in range(n):
        sched.at(k * period, tx.send, can.Message(arbitration_id=0x101, is_extended_id=False,
                                                  data=k.to_bytes(2, "little") + bytes(6)))
    sched.run_until(n * period + NS_PER_S)
    for p in bus.ports:
        p.shutdown()
    assert len(eof) == n
    return {name: [t - eof[k] for k, t in got] for name, got in arrivals.items()}


def test_latency_with_uniform_jitter_matches_configuration() -> None:
    d = _delays(FaultPlan([Latency(latency_s=10e-3, jitter_s=5e-3)], seed=1))
    for name, delays in d.items():
        assert len(delays) == N, name
        assert min(delays) >= 5e-3 - 1e-9 and max(delays) <= 15e-3 + 1e-9
        assert statistics.fmean(delays) == pytest.approx(10e-3, abs=4 * 2.9e-3 / N ** 0.5)
        # uniform on [5, 15] ms: standard deviation 10 ms / sqrt(12)
        assert statistics.pstdev(delays) == pytest.approx(10e-3 / 12 ** 0.5, rel=0.06)
        assert min(delays) < 5.5e-3 and max(delays) > 14.5e-3  # the whole span is used
    assert d["R0"] != d["R1"]  # independent draws per receiver


def test_fixed_latency_for_one_receiver_only() -> None:
    d = _delays(FaultPlan([Latency(latency_s=3e-3, receivers=frozenset({"R1"}))]), n=50)
    assert all(x == 0.0 for x in d["R0"])
    assert all(abs(x - 3e-3) < 1e-9 for x in d["R1"])


def test_keep_order_holds_frames_behind_slower_predecessors() -> None:
    plan = FaultPlan([Latency(latency_s=10e-3, jitter_s=5e-3, keep_order=True)], seed=2)
    sched = Scheduler()
    bus = SimBus(sched, "arm", faults=plan)
    tx, rx = bus.attach("TX"), bus.attach("RX")
    for k in range(500):  # 1 ms apart: jitter +-5 ms would reorder without keep_order
        sched.at(k * 1_000_000, tx.send, can.Message(arbitration_id=0x101, is_extended_id=False,
                                                     data=k.to_bytes(2, "little")))
    sched.run_until(2 * NS_PER_S)
    got = list(rx)
    assert [int.from_bytes(m.data, "little") for m in got] == list(range(500))
    assert all(b.timestamp >= a.timestamp for a, b in zip(got, got[1:], strict=False))
    unordered = FaultPlan([Latency(latency_s=10e-3, jitter_s=5e-3, keep_order=False)], seed=2)
    sched = Scheduler()
    bus = SimBus(sched, "arm", faults=unordered)
    tx, rx2 = bus.attach("TX"), bus.attach("RX")
    for k in range(500):
        sched.at(k * 1_000_000, tx.send, can.Message(arbitration_id=0x101, is_extended_id=False,
                                                     data=k.to_bytes(2, "little")))
    sched.run_until(2 * NS_PER_S)
    seq = [int.from_bytes(m.data, "little") for m in rx2]
    assert sorted(seq) == list(range(500)) and seq != list(range(500))
    for p in (tx, rx, rx2):
        p.shutdown()
