"""Node and system faults: a babbling node starves lower-priority IDs (and only those), node
dropout windows suspend a node and restart it, sensor filters (stuck, noise burst), tracker
dropout windows, channel scoping."""

from __future__ import annotations

import statistics

import can
import pytest

from hil_sim.clock import NS_PER_S
from hil_sim.faults import (
    Babbler,
    FaultPlan,
    IidLoss,
    NodeDropout,
    NoiseBurst,
    StuckSensor,
    TrackerDropout,
)
from hil_sim.scheduler import Scheduler
from hil_sim.simbus import SimBus

SENDERS = {"HOST": 0x010, "TRACKER": 0x020, "M1": 0x101, "M2": 0x102, "M3": 0x701}


def _arm(plan: FaultPlan) -> tuple[Scheduler, SimBus, list[can.Message]]:
    sched = Scheduler()
    log: list[can.Message] = []
    bus = SimBus(sched, "arm", faults=plan, tap=log.append)
    for name, can_id in SENDERS.items():
        port = bus.attach(name)
        msg = can.Message(arbitration_id=can_id, is_extended_id=False, data=bytes(8))
        sched.every(10_000_000, port.send, msg, node=sched.node(name))
    return sched, bus, log


def _eofs(log: list[can.Message], can_id: int, t0: float, t1: float) -> int:
    return sum(1 for m in log if m.arbitration_id == can_id and t0 <= m.timestamp < t1)


def test_babbling_node_starves_lower_priority_ids_as_on_a_real_bus() -> None:
    plan = FaultPlan([Babbler(node="BABBLER", can_id=0x050, rate_hz=20_000, start_s=0.2,
                              end_s=0.5)])
    sched, bus, log = _arm(plan)
    sched.run_until(NS_PER_S)
    # above the babbler: every period gets through, on time
    for can_id in (0x010, 0x020):
        assert _eofs(log, can_id, 0.2, 0.5) == 30
    # below it: nothing between the first ms of the window and its end
    for can_id in (0x101, 0x102, 0x701):
        assert _eofs(log, can_id, 0.0, 0.2) == 20
        assert _eofs(log, can_id, 0.201, 0.5) == 0
        assert _eofs(log, can_id, 0.5, 1.0) == 80  # the 30 starved frames drain, then on time
    busy_in_window = _eofs(log, 0x050, 0.2, 0.5)
    assert busy_in_window > 0.95 * 0.3 / (bus.frame_timing(log[-1])[0] / NS_PER_S)
    bus.shutdown()
    assert bus.stats().nodes["BABBLER"]["tx_frames"] == _eofs(log, 0x050, 0, 1)
    assert not bus.ports


def test_low_priority_babbler_only_fills_idle_time() -> None:
    plan = FaultPlan([Babbler(node="BABBLER", can_id=0x7FF, rate_hz=20_000, start_s=0.2,
                              end_s=0.5)])
    sched, bus, log = _arm(plan)
    sched.run_until(NS_PER_S)
    for can_id in SENDERS.values():
        assert _eofs(log, can_id, 0.0, 1.0) == 100
    lat = [m.timestamp % 0.01 for m in log if m.arbitration_id == 0x701 and
           0.2 <= m.timestamp < 0.5]
    assert max(lat) < 0.001  # delayed by at most a few frames (non-preemptive blocking)


def test_node_dropout_window_suspends_the_node_and_restarts_it() -> None:
    plan = FaultPlan([NodeDropout(node="M2", start_s=0.3, end_s=0.6)])
    sched, bus, log = _arm(plan)
    m2 = sched.node("M2")
    calls: list[tuple[str, float]] = []
    m2.on_down.append(lambda n: calls.append(("down", sched.now_s)))
    m2.on_up.append(lambda n: calls.append(("up", sched.now_s)))
    plan.install(sched)
    plan.install(sched)  # once per scheduler
    port = bus.port("M2")
    seen_in_window = []
    sched.at(int(0.45 * NS_PER_S), lambda: seen_in_window.append(port.rx_pending))
    sched.run_until(NS_PER_S - 1)
    assert calls == [("down", 0.3), ("up", 0.6)]
    assert _eofs(log, 0x102, 0.3, 0.6) == 0
    assert _eofs(log, 0x102, 0.0, 0.3) == 30 and _eofs(log, 0x102, 0.6, 1.0) == 40
    assert seen_in_window == [0]  # receives nothing while off
    assert _eofs(log, 0x101, 0.0, 1.0) == 100  # the others carry on
    with pytest.raises(ValueError, match="node"):
        FaultPlan([NodeDropout(node="M9", start_s=0.1, end_s=0.2)]).install(sched)


def test_sensor_filter_stuck_and_noise_burst() -> None:
    plan = FaultPlan([StuckSensor(module=2, sensor="tip_position", start_s=1.0, end_s=2.0),
                      NoiseBurst(module=3, sigma=0.01, start_s=0.5, end_s=1.5)], seed=4)
    f = plan.sensor_filter()
    clean = [0.1, 0.2, 0.3]
    assert f.apply(0.9, 2, "tip_position", clean) is clean
    assert f.apply(1.0, 2, "tip_position", [1.0, 2.0, 3.0]) == [1.0, 2.0, 3.0]
    assert f.apply(1.5, 2, "tip_position", [9.0, 9.0, 9.0]) == [1.0, 2.0, 3.0]
    assert f.apply(1.5, 2, "gravity", clean) is clean
    assert f.apply(2.0, 2, "tip_position", clean) is clean
    noisy = [f.apply(1.0, 3, "gravity", [0.0])[0] for _ in range(4000)]
    assert statistics.pstdev(noisy) == pytest.approx(0.01, rel=0.05)
    assert abs(statistics.fmean(noisy)) < 4 * 0.01 / 4000 ** 0.5
    g = plan.sensor_filter()
    assert [g.apply(1.0, 3, "gravity", [0.0])[0] for _ in range(10)] == noisy[:10]  # seeded


def test_tracker_dropout_window() -> None:
    plan = FaultPlan([TrackerDropout(start_s=2.0, end_s=3.0)])
    assert plan.tracker_available(1.99) and plan.tracker_available(3.0)
    assert not plan.tracker_available(2.0) and not plan.tracker_available(2.5)


def test_faults_are_scoped_by_channel() -> None:
    plan = FaultPlan([IidLoss(p=1.0, channel="arm")])
    sched = Scheduler()
    arm = SimBus(sched, "arm", faults=plan)
    hil = SimBus(sched, "hil", arbitration=False, faults=plan)
    ports = [arm.attach("A"), arm.attach("B"), hil.attach("A"), hil.attach("B")]
    for p in (ports[0], ports[2]):
        p.send(can.Message(arbitration_id=0x101, is_extended_id=False, data=bytes(8)))
    sched.run_until(NS_PER_S)
    assert ports[1].rx_pending == 0 and ports[3].rx_pending == 1
    for p in ports:
        p.shutdown()
