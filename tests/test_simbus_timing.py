"""SimBus timing: frame durations are host/bus/bitlen.py's exact stuffed bit counts at the bitrate,
back-to-back frames follow each other by exactly their durations, and the measured bus load is
the sum of the frame durations over the elapsed time."""

from __future__ import annotations

import random

import can
import pytest

from hil_sim.clock import NS_PER_S, NodeClock
from hil_sim.scheduler import Scheduler
from hil_sim.simbus import SimBus
from host.bus import bitlen


def _msgs(rng: random.Random, n: int, fd: bool = False) -> list[can.Message]:
    out = []
    for _ in range(n):
        if fd:
            size = rng.choice(bitlen.FD_LENGTHS)
            out.append(can.Message(arbitration_id=rng.randrange(0x800), is_extended_id=False,
                                   is_fd=True, bitrate_switch=rng.random() < 0.7,
                                   data=bytes(rng.randrange(256) for _ in range(size))))
        else:
            ext = rng.random() < 0.2
            out.append(can.Message(arbitration_id=rng.randrange(1 << (29 if ext else 11)),
                                   is_extended_id=ext,
                                   data=bytes(rng.randrange(256) for _ in range(rng.randrange(9)))))
    return out


def _expected_ns(m: can.Message, bitrate: int, data_bitrate: int | None) -> float:
    length = bitlen.frame_length(m.arbitration_id, bytes(m.data), extended=m.is_extended_id,
                                 fd=m.is_fd, brs=m.bitrate_switch)
    return length.duration(bitrate, data_bitrate) * NS_PER_S


@pytest.mark.parametrize(("bitrate", "data_bitrate", "fd"),
                         [(500_000, None, False), (1_000_000, None, False),
                          (1_000_000, 5_000_000, True), (500_000, 2_000_000, True)])
def test_isolated_frame_duration_is_exact_stuffed_bit_count(bitrate: int,
                                                            data_bitrate: int | None,
                                                            fd: bool) -> None:
    rng = random.Random(bitrate + (data_bitrate or 0))
    msgs = _msgs(rng, 200, fd)
    sched = Scheduler()
    bus = SimBus(sched, "arm", bitrate=bitrate, data_bitrate=data_bitrate, fd=fd)
    tx, rx = bus.attach("TX"), bus.attach("RX")
    gap = 2_000_000  # 2 ms between frames: the bus is idle at every send
    for k, m in enumerate(msgs):
        sched.at(k * gap, tx.send, m)
    sched.run_until(len(msgs) * gap)
    got = list(rx)
    assert len(got) == len(msgs)
    for k, (m, r) in enumerate(zip(msgs, got, strict=True)):
        assert r.arbitration_id == m.arbitration_id and r.data == m.data
        measured = round(r.timestamp * NS_PER_S) - k * gap
        assert abs(measured - _expected_ns(m, bitrate, data_bitrate)) <= 1.0
    tx.shutdown()
    rx.shutdown()


def test_back_to_back_frames_are_spaced_by_their_durations() -> None:
    rng = random.Random(5)
    msgs = _msgs(rng, 60)
    sched = Scheduler()
    bus = SimBus(sched, "arm", bitrate=500_000)
    tx, rx = bus.attach("TX", tx_queue="fifo"), bus.attach("RX")
    for m in msgs:
        tx.send(m)  # all queued at t = 0, FIFO keeps the order
    sched.run_until(NS_PER_S)
    got = list(rx)
    t_prev = 0.0
    for m, r in zip(msgs, got, strict=True):
        assert abs((r.timestamp - t_prev) * NS_PER_S - _expected_ns(m, 500_000, None)) <= 1.0
        t_prev = r.timestamp
    assert bus.busy_ns == round(got[-1].timestamp * NS_PER_S)  # never idle until the last one
    tx.shutdown()
    rx.shutdown()


def test_bus_load_is_sum_of_frame_durations_over_time() -> None:
    sched = Scheduler()
    logged: list[can.Message] = []
    bus = SimBus(sched, "arm", tap=logged.append)
    rng = random.Random(11)
    ports = []
    for i in range(6):
        node = sched.add_node(f"N{i}", NodeClock(offset_s=rng.random() * 1e-3,
                                                 drift_ppm=rng.uniform(-100, 100),
                                                 jitter_s=5e-5, seed=i))
        ports.append(bus.attach(node))

    def task(i: int) -> None:
        port = ports[i]
        while port.recv() is not None:
            pass
        port.send(can.Message(arbitration_id=0x100 + i, is_extended_id=False,
                              data=bytes(rng.randrange(256) for _ in range(8))))

    tasks = [sched.every(rng.choice((1_000_000, 2_000_000, 700_000)), task, i,
                         node=sched.node(f"N{i}")) for i in range(6)]
    sched.run_until(NS_PER_S // 2)
    for t in tasks:
        t.cancel()
    while not bus.idle:  # let the queued frames finish
        sched.run_for(1_000_000)
    total = sum(bus.frame_timing(m)[0] for m in logged)
    assert bus.busy_ns == total
    stats = bus.stats()
    assert stats.frames == len(logged)
    assert stats.load == pytest.approx(total / (sched.now - bus.t0), rel=1e-12)
    assert 0.2 < stats.load < 0.95  # a real load, not an idle bus
    for m in logged[:200]:
        assert abs(bus.frame_timing(m)[0] - _expected_ns(m, 1_000_000, None)) <= 0.5
    for p in ports:
        p.shutdown()


def test_frame_on_wrong_bus_kind_is_rejected_with_field_name() -> None:
    sched = Scheduler()
    bus = SimBus(sched, "arm")
    port = bus.attach("A")
    with pytest.raises(ValueError, match="is_fd"):
        port.send(can.Message(arbitration_id=1, is_extended_id=False, is_fd=True, data=bytes(12)))
    fd_bus = SimBus(sched, "fd", fd=True)
    p2 = fd_bus.attach("B")
    with pytest.raises(ValueError, match="data_bitrate"):
        p2.send(can.Message(arbitration_id=1, is_extended_id=False, is_fd=True,
                            bitrate_switch=True, data=bytes(12)))
    with pytest.raises(ValueError, match="bitrate"):
        SimBus(sched, "x", bitrate=0)
    port.shutdown()
    p2.shutdown()
