"""Same seed -> byte-identical candump log of a faulty, jittery simulated bus; other seeds
differ."""

from __future__ import annotations

from pathlib import Path

import can

from firmware import e2e
from hil_sim.clock import NodeClock
from hil_sim.faults import (
    BitCorruption,
    ErrorFrames,
    FaultPlan,
    GilbertElliottLoss,
    IidLoss,
    Latency,
)
from hil_sim.scheduler import Scheduler
from hil_sim.simbus import SimBus


def _run(seed: int, path: Path) -> bytes:
    plan = FaultPlan([IidLoss(p=0.2, per_receiver=True),
                      GilbertElliottLoss.from_rate(0.1, 4.0, ids=frozenset({0x102})),
                      Latency(latency_s=2e-3, jitter_s=1e-3, receivers=frozenset({"LOG"})),
                      BitCorruption(p=0.05, mode="receiver"),
                      ErrorFrames(p=0.02)], seed=seed)
    sched = Scheduler()
    with can.CanutilsLogWriter(path, channel="can0") as writer:
        bus = SimBus(sched, "arm", faults=plan)
        ports = []
        for i in range(4):
            node = sched.add_node(f"M{i}", NodeClock(offset_s=1e-4 * i, drift_ppm=30.0 * i,
                                                     jitter_s=20e-6, seed=seed * 10 + i))
            ports.append(bus.attach(node))
        log = bus.attach("LOG", rx_callback=writer.on_message_received)
        buf = bytearray(8)
        counters = [0] * 4

        def task(i: int) -> None:
            while ports[i].recv() is not None:
                pass
            buf[2] = i
            e2e.protect(buf, 8, 0x100 + i, counters[i])
            counters[i] = e2e.next_counter(counters[i])
            ports[i].send(can.Message(arbitration_id=0x100 + i, is_extended_id=False, data=buf))

        for i in range(4):
            sched.every(1_000_000, task, i, node=sched.node(f"M{i}"))
        sched.run_until(300_000_000)
        for p in (*ports, log):
            p.shutdown()
    return path.read_bytes()


def test_same_seed_gives_byte_identical_log_and_other_seeds_differ(tmp_path: Path) -> None:
    a = _run(7, tmp_path / "a.log")
    b = _run(7, tmp_path / "b.log")
    c = _run(8, tmp_path / "c.log")
    assert len(a.splitlines()) > 500
    assert a == b
    assert a != c
