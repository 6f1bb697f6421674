"""Benchmark: frames per wall second through the simulated CAN bus (not a test).

    python3 bench/bench_simbus.py [--nodes 3 5 10 20] [--seconds 2] [--loss 0.3 --latency-ms 10]

Each of N nodes sends one 8-byte frame every period on its own drifting clock (the arm bus's
tip-frame pattern, payload changing every frame so the duration cache rarely hits), all other
nodes receive and drain their queues. Prints simulated frames, wall time, frames per wall second
and the realtime factor, for the arbitrated arm bus and the ideal (HIL) channel.
"""

from __future__ import annotations

import argparse
import time

import can

from hil_sim.clock import NS_PER_S, NodeClock
from hil_sim.faults import FaultPlan, IidLoss, Latency
from hil_sim.scheduler import Scheduler
from hil_sim.simbus import SimBus


def run(n_nodes: int, seconds: float, period_us: int, arbitration: bool, plan: FaultPlan | None,
        varying: bool) -> tuple[int, float, float]:
    """(frames delivered, wall seconds, bus load) of one run."""
    sched = Scheduler()
    bus = SimBus(sched, "arm" if arbitration else "hil", arbitration=arbitration, faults=plan)
    ports = []
    for i in range(n_nodes):
        node = sched.add_node(f"N{i}", NodeClock(offset_s=i * 1e-4, drift_ppm=20 * i - 50,
                                                 jitter_s=2e-5, seed=i))
        ports.append(bus.attach(node))
    counters = [0] * n_nodes

    def task(i: int) -> None:
        port = ports[i]
        while port.recv() is not None:
            pass
        counters[i] += 1
        c = counters[i] if varying else 0
        port.send(can.Message(arbitration_id=0x100 + i, is_extended_id=False,
                              data=bytes((c & 0xFF, (c >> 8) & 0xFF, i, 0, 0, 0, 0, 0))))

    for i in range(n_nodes):
        sched.every(period_us * 1000, task, i, node=sched.node(f"N{i}"))
    t0 = time.perf_counter()
    sched.run_until(int(seconds * NS_PER_S))
    wall = time.perf_counter() - t0
    for p in ports:
        p.shutdown()
    return bus.frames, wall, bus.stats().load


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, nargs="+", default=[3, 5, 10, 20])
    ap.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per run")
    ap.add_argument("--period-us", type=int, default=3333, help="frame period per node [us]")
    ap.add_argument("--loss", type=float, default=0.0)
    ap.add_argument("--latency-ms", type=float, default=0.0)
    ap.add_argument("--jitter-ms", type=float, default=0.0)
    args = ap.parse_args()
    faults = []
    if args.loss:
        faults.append(IidLoss(p=args.loss, per_receiver=True))
    if args.latency_ms:
        faults.append(Latency(latency_s=args.latency_ms / 1e3, jitter_s=args.jitter_ms / 1e3))
    plan = FaultPlan(faults, seed=1) if faults else None
    print(f"{'mode':<12}{'nodes':>6}{'frames':>9}{'wall s':>9}{'frames/s':>11}"
          f"{'rx/s':>11}{'RT x':>8}{'load':>7}")
    for arbitration in (True, False):
        for varying in (True, False) if arbitration else (True,):
            for n in args.nodes:
                frames, wall, load = run(n, args.seconds, args.period_us, arbitration, plan,
                                         varying)
                mode = ("arm" if arbitration else "ideal") + ("" if varying else "-const")
                print(f"{mode:<12}{n:>6}{frames:>9}{wall:>9.3f}{frames / wall:>11.0f}"
                      f"{frames * (n - 1) / wall:>11.0f}{args.seconds / wall:>8.1f}{load:>7.3f}")


if __name__ == "__main__":
    main()
