"""SimBus arbitration and delivery: lower ID always wins under contention, priority vs FIFO
transmit queues, delivery to every other node at end of frame, own-message echo, the ideal
point-to-point channel, and node dropout."""

from __future__ import annotations

import random

import can
import pytest

from hil_sim.clock import NS_PER_S
from hil_sim.scheduler import Scheduler
from hil_sim.simbus import SimBus, arbitration_key


def _msg(can_id: int, ext: bool = False, remote: bool = False) -> can.Message:
    return can.Message(arbitration_id=can_id, is_extended_id=ext, is_remote_frame=remote,
                       dlc=8 if remote else None, data=None if remote else bytes(8))


def test_lower_id_always_wins_among_frames_queued_at_the_same_instant() -> None:
    rng = random.Random(3)
    for _trial in range(30):
        sched = Scheduler()
        bus = SimBus(sched, "arm")
        n = rng.randrange(2, 9)
        ports = [bus.attach(f"N{i}") for i in range(n + 1)]  # the last one only listens
        ids = rng.sample(range(0x800), 3 * n)
        t0 = rng.randrange(1, 10**6)
        for i in range(n):  # each node queues 3 frames in its tasks at the same ns
            for can_id in ids[3 * i:3 * i + 3]:
                sched.at(t0, ports[i].send, _msg(can_id))
        sched.run_until(t0 + 10**7)
        got = [m.arbitration_id for m in ports[n]]
        assert got == sorted(ids)
        for p in ports:
            p.shutdown()


def test_frame_queued_during_transmission_joins_the_next_arbitration() -> None:
    sched = Scheduler()
    bus = SimBus(sched, "arm")
    a, b, c, rx = (bus.attach(x) for x in "ABCR")
    sched.at(0, a.send, _msg(0x300))  # alone: starts at once
    sched.at(0, a.send, _msg(0x301))
    sched.at(1_000, b.send, _msg(0x200))  # queued during 0x300
    sched.at(2_000, c.send, _msg(0x100))  # queued during 0x300, highest priority
    sched.run_until(NS_PER_S)
    assert [m.arbitration_id for m in rx] == [0x300, 0x100, 0x200, 0x301]
    for p in (a, b, c, rx):
        p.shutdown()


def test_arbitration_key_orders_base_extended_and_remote_as_on_the_wire() -> None:
    # same 11 leading bits: base data < base remote < extended
    base = arbitration_key(0x123, False, False)
    remote = arbitration_key(0x123, False, True)
    ext = arbitration_key(0x123 << 18, True, False)
    assert base < remote < ext
    assert arbitration_key(0x122, False, True) < base
    assert arbitration_key((0x122 << 18) | 0x3FFFF, True, True) < base
    sched = Scheduler()
    bus = SimBus(sched, "arm")
    tx = [bus.attach(f"N{i}") for i in range(3)]
    rx = bus.attach("R")
    sched.at(0, tx[0].send, _msg(0x123 << 18, ext=True))
    sched.at(0, tx[1].send, _msg(0x123, remote=True))
    sched.at(0, tx[2].send, _msg(0x123))
    sched.run_until(NS_PER_S)
    got = [(m.is_extended_id, m.is_remote_frame) for m in rx]
    assert got == [(False, False), (False, True), (True, False)]
    for p in (*tx, rx):
        p.shutdown()


@pytest.mark.parametrize(("kind", "expected"), [("priority", [0x100, 0x200, 0x300]),
                                                ("fifo", [0x200, 0x300, 0x100])])
def test_priority_mailboxes_versus_fifo_queue(kind: str, expected: list[int]) -> None:
    sched = Scheduler()
    bus = SimBus(sched, "arm")
    a = bus.attach("A", tx_queue=kind)
    b, rx = bus.attach("B"), bus.attach("R")
    sched.at(0, a.send, _msg(0x300))  # FIFO: 0x300 blocks 0x100 behind it
    sched.at(0, a.send, _msg(0x100))
    sched.at(0, b.send, _msg(0x200))
    sched.run_until(NS_PER_S)
    assert [m.arbitration_id for m in rx] == expected
    for p in (a, b, rx):
        p.shutdown()


def test_delivery_to_every_other_node_and_own_echo() -> None:
    sched = Scheduler()
    bus = SimBus(sched, "arm")
    seen: list[can.Message] = []
    a = bus.attach("A", receive_own_messages=True)
    b = bus.attach("B")
    c = bus.attach("C", rx_callback=seen.append)
    sched.at(0, a.send, _msg(0x101))
    sched.at(0, b.send, _msg(0x102))
    sched.run_until(NS_PER_S)
    got_a = list(a)
    assert [(m.arbitration_id, m.is_rx) for m in got_a] == [(0x101, False), (0x102, True)]
    assert [m.arbitration_id for m in b] == [0x101]
    assert [m.arbitration_id for m in seen] == [0x101, 0x102] and c.rx_pending == 0
    assert all(m.channel == "arm" for m in got_a + seen)
    assert got_a[0].timestamp == seen[0].timestamp > 0
    st = bus.stats()
    assert st.nodes["A"]["tx_frames"] == 1 and st.nodes["C"]["rx_frames"] == 2
    assert st.per_id == {0x101: 1, 0x102: 1}
    for p in (a, b, c):
        p.shutdown()


def test_sender_may_reuse_its_message_after_send() -> None:
    sched = Scheduler()
    bus = SimBus(sched, "arm")
    a, b = bus.attach("A"), bus.attach("B")
    m = _msg(0x10)
    a.send(m)
    m.data[0] = 0xAA
    a.send(m)
    sched.run_until(NS_PER_S)
    assert [bytes(x.data)[0] for x in b] == [0x00, 0xAA]
    a.shutdown()
    b.shutdown()


def test_ideal_channel_delivers_at_latency_without_contention() -> None:
    sched = Scheduler()
    bus = SimBus(sched, "hil", arbitration=False, latency_s=20e-6)
    ports = [bus.attach(f"N{i}") for i in range(4)]
    for i in range(3):
        sched.at(1000, ports[i].send, _msg(0x400 - i))
    sched.run_until(NS_PER_S)
    got = list(ports[3])
    assert [m.arbitration_id for m in got] == [0x400, 0x3FF, 0x3FE]  # send order, no arbitration
    assert all(round(m.timestamp * NS_PER_S) == 21_000 for m in got)
    assert bus.busy_ns == 0
    for p in ports:
        p.shutdown()


def test_full_transmit_queue_raises_and_counts() -> None:
    sched = Scheduler()
    bus = SimBus(sched, "arm")
    a = bus.attach("A", tx_queue_size=2)
    a.send(_msg(1))
    a.send(_msg(2))
    with pytest.raises(can.CanOperationError, match="full"):
        a.send(_msg(3))
    assert a.stats.tx_dropped == 1
    with pytest.raises(ValueError, match="tx_queue"):
        bus.attach("B", tx_queue="lifo")
    with pytest.raises(ValueError, match="already attached"):
        bus.attach("A")
    a.shutdown()


def test_dropout_suspends_tasks_clears_queues_and_restarts() -> None:
    sched = Scheduler()
    bus = SimBus(sched, "arm")
    node = sched.add_node("M2")
    a = bus.attach(node)
    rx = bus.attach("R")
    events: list[tuple[str, int]] = []
    node.on_down.append(lambda n: events.append(("down", sched.now)))
    node.on_up.append(lambda n: events.append(("up", sched.now)))
    sends = []

    def task() -> None:
        sends.append(sched.now)
        a.send(_msg(0x102))
        a.send(_msg(0x702))  # lower priority: still queued when the node drops

    t = sched.every(10_000_000, task, node=node)
    sched.at(20_000_100, node.set_down)  # 0x102 on the wire, 0x702 queued
    sched.at(60_000_000, node.set_up)
    sched.at(30_000_000, rx.send, _msg(0x50))  # the node is off: does not receive it
    sched.run_until(99_000_000)
    assert events == [("down", 20_000_100), ("up", 60_000_000)]
    assert sends == [0, 10_000_000, 20_000_000, 60_000_000, 70_000_000, 80_000_000, 90_000_000]
    assert t.skipped == 3 and t.runs == 7
    assert [m.arbitration_id for m in a] == []  # 0x50 arrived while down, nothing after
    ids = [round(m.timestamp * 1e3) for m in rx if m.arbitration_id == 0x102]
    assert ids == [0, 10, 60, 70, 80, 90]  # the frame on the wire at power-off is aborted
    assert a.stats.tx_dropped == 2 and a.stats.tx_frames == 12
    assert bus.error_frames == 1
    a.shutdown()
    rx.shutdown()


def test_acceptance_filter_and_ownership_taking_send() -> None:
    sched = Scheduler()
    bus = SimBus(sched, "hil", arbitration=False, copy_on_send=False)
    plant = bus.attach("PLANT", accept_ids=range(0x101, 0x106))
    m1 = bus.attach("M1", accept_ids=(0x201,))
    m2 = bus.attach("M2", accept_ids=(0x202,))
    out = _msg(0x201)
    plant.send(out)
    plant.send(_msg(0x202))
    m1.send(_msg(0x101))
    sched.run_until(1000)
    got = list(m1)
    assert [m.arbitration_id for m in got] == [0x201] and got[0] is out  # no copy
    assert [m.arbitration_id for m in m2] == [0x202]
    assert [m.arbitration_id for m in plant] == [0x101]
    assert bus.stats().nodes["M2"]["rx_frames"] == 1  # filtered frames are not counted
    for p in (plant, m1, m2):
        p.shutdown()
