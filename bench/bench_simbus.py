"""Benchmark: frames per wall second through the simulated CAN bus (not a test).

    python3 bench/bench_simbus.py [--nodes 3 5 10 20] [--seconds 2] [--repeat 3]
                                  [--loss 0.3 --latency-ms 10 --jitter-ms 5]

Each of N nodes sends one 8-byte frame every period on its own drifting, jittery clock, all
other nodes receive and drain their queues. Modes: ``arm`` (arbitrated, payload changes every
frame so the duration cache misses and host/bus/bitlen.py runs per frame), ``arm-const`` (constant
payload, cache hits), ``ideal`` (the point-to-point HIL channel). Then ``loop``: the traffic
pattern of the 5-module closed loop, 1,500 frames/s on the arbitrated arm bus (7 nodes) plus
10,000 frames/s on the ideal HIL channel (6 nodes), bus cost only (no firmware, no plant).
Prints the best of ``--repeat`` runs: frames, wall time, frames per wall second, deliveries per
wall second, realtime factor (simulated s per wall s) and bus load.
"""

from __future__ import annotations

import argparse
import time

import can

from hil_sim.clock import NS_PER_S, NodeClock
from hil_sim.faults import FaultPlan, loss_and_latency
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


def run_loop(seconds: float, plan: FaultPlan | None) -> tuple[int, float, float]:
    """The 5-module closed loop's bus traffic: (frames, wall seconds, arm bus load)."""
    sched = Scheduler()
    arm = SimBus(sched, "arm", faults=plan)
    hil = SimBus(sched, "hil", arbitration=False, copy_on_send=False)
    names = ["HOST", "TRACKER"] + [f"MODULE_{i:02d}" for i in range(1, 6)]
    nodes = {n: sched.add_node(n, NodeClock(offset_s=k * 1.3e-4, drift_ppm=10 * k - 30,
                                            jitter_s=2e-5, seed=k))
             for k, n in enumerate([*names, "PLANT"])}
    arm_ports = {n: arm.attach(nodes[n]) for n in names}
    # acceptance filters as the real nodes would set them: each module takes its own sensors
    hil_ports = {n: hil.attach(nodes[n], accept_ids=(0x200 + i, 0x300 + i, 0x400 + i))
                 for i, n in enumerate(names[2:], start=1)}
    hil_ports["PLANT"] = hil.attach(nodes["PLANT"], accept_ids=range(0x101, 0x106))
    count = [0]

    def frame(can_id: int) -> can.Message:
        count[0] += 1
        c = count[0]
        return can.Message(arbitration_id=can_id, is_extended_id=False,
                           data=bytes((c & 0xFF, (c >> 8) & 0xFF, c >> 16 & 0xFF, 1, 2, 3, 4, 5)))

    def sender(port: can.BusABC, ids: tuple[int, ...]) -> None:
        while port.recv() is not None:
            pass
        for can_id in ids:
            port.send(frame(can_id))

    every = sched.every
    # arm bus, ~1,500 frames/s: 5 modules x (tip 200 Hz + status 10 Hz), tracker 2 x 100 Hz,
    # host 7 frames at 10 Hz, i.e. 1,000 + 50 + 200 + 70 = 1,320 + jitter-induced contention
    for i in range(1, 6):
        n = f"MODULE_{i:02d}"
        every(5_000_000, sender, arm_ports[n], (0x100 + i,), node=nodes[n])
        every(100_000_000, sender, arm_ports[n], (0x700 + i,), node=nodes[n])
        # HIL: 1 kHz pressure command per module
        every(1_000_000, sender, hil_ports[n], (0x100 + i,), node=nodes[n])
    every(10_000_000, sender, arm_ports["TRACKER"], (0x20, 0x21), node=nodes["TRACKER"])
    every(100_000_000, sender, arm_ports["HOST"], (0x10, 0x11, 0x201, 0x202, 0x203, 0x204,
                                                   0x205), node=nodes["HOST"])
    # HIL: the plant sends position + orientation per module at 1 kHz (10,000 frames/s)
    every(1_000_000, sender, hil_ports["PLANT"],
          tuple(b + i for i in range(1, 6) for b in (0x200, 0x300)), node=nodes["PLANT"])
    t0 = time.perf_counter()
    sched.run_until(int(seconds * NS_PER_S))
    wall = time.perf_counter() - t0
    for p in (*arm_ports.values(), *hil_ports.values()):
        p.shutdown()
    return arm.frames + hil.frames, wall, arm.stats().load


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, nargs="+", default=[3, 5, 10, 20])
    ap.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per run")
    ap.add_argument("--period-us", type=int, default=3333, help="frame period per node [us]")
    ap.add_argument("--loss", type=float, default=0.0)
    ap.add_argument("--latency-ms", type=float, default=0.0)
    ap.add_argument("--jitter-ms", type=float, default=0.0)
    ap.add_argument("--repeat", type=int, default=3, help="runs per case; the best is shown")
    args = ap.parse_args()
    faults = loss_and_latency(args.loss, args.latency_ms, args.jitter_ms, channel=None)
    plan = FaultPlan(faults, seed=1) if faults else None
    print(f"{'mode':<12}{'nodes':>6}{'frames':>9}{'wall s':>9}{'frames/s':>11}"
          f"{'rx/s':>11}{'RT x':>8}{'load':>7}")
    for arbitration in (True, False):
        for varying in (True, False) if arbitration else (True,):
            for n in args.nodes:
                frames, wall, load = min(
                    (run(n, args.seconds, args.period_us, arbitration, plan, varying)
                     for _ in range(args.repeat)), key=lambda r: r[1])
                mode = ("arm" if arbitration else "ideal") + ("" if varying else "-const")
                print(f"{mode:<12}{n:>6}{frames:>9}{wall:>9.3f}{frames / wall:>11.0f}"
                      f"{frames * (n - 1) / wall:>11.0f}{args.seconds / wall:>8.1f}{load:>7.3f}")
    frames, wall, load = min((run_loop(args.seconds, plan) for _ in range(args.repeat)),
                             key=lambda r: r[1])
    print(f"{'loop':<12}{'5+2':>6}{frames:>9}{wall:>9.3f}{frames / wall:>11.0f}{'':>11}"
          f"{args.seconds / wall:>8.1f}{load:>7.3f}")


if __name__ == "__main__":
    main()
