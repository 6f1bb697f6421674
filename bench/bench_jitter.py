"""Achieved period jitter of one node's loops in wall-clock time (not a test).

One ``NodeRuntime`` (firmware of module 1 of 3) with the default rates, kinematic 100 Hz and
dynamic 1 kHz (timer-triggered), on python-can ``virtual`` (in this process) and
``udp_multicast`` (this script re-runs itself inside ``unshare -n`` with a multicast route on
the loopback). A feeder thread plays the plant: it sends the module's pose frames every 1 ms
on the I/O channel, so the node runs its full loops (measurement, agent, PID, frames).
Prints p50 / p99 / max of |achieved period - nominal| [us] and the overruns per loop.

    python3 bench/bench_jitter.py [--duration 10]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SETUP = "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo"


def measure(interface: str, duration_s: float) -> dict:
    """Run one node for duration_s on interface; its loop statistics."""
    from hil_sim.closed_loop import frame_message
    from hil_sim.runtime.interfaces import default_io_channel
    from hil_sim.runtime.node_process import NodeOptions, NodeRuntime
    from hil_sim.runtime.options import DEFAULT_CHANNELS, node_io_ids, open_pair
    from host.nodes.plant_io import PlantIO
    from host.plant.plant import Plant, PlantConfig
    from host.plant.sensors import SensorConfig

    channel = DEFAULT_CHANNELS[interface]
    io = default_io_channel(interface, channel)
    arm, (hil,) = open_pair(interface, channel, io, {}, io_ids=node_io_ids(1), modules=[1])
    feed_arm, (feed,) = open_pair(interface, channel, io, {}, modules=[1])
    plant = Plant(PlantConfig(n_modules=3, sensors=SensorConfig(frames="material")))
    readings = plant.reset(equilibrium=True)
    stop = threading.Event()

    def feeder() -> None:  # the plant's pose frames every 1 ms (same sample, fresh counters)
        pio = PlantIO(3)
        nxt = time.monotonic()
        while not stop.is_set():
            for f in pio.pose_frames(readings)[:2]:
                feed.send(frame_message(f))
            nxt += 1e-3
            time.sleep(max(0.0, nxt - time.monotonic()))

    runtime = NodeRuntime(NodeOptions(index=1, modules=3), arm, hil)
    thread = threading.Thread(target=feeder, daemon=True)
    thread.start()
    runtime.run(stop, duration_s)
    stop.set()
    thread.join()
    runtime.close()
    feed.shutdown()
    feed_arm.shutdown()
    return runtime.stats()["loops"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--one", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(measure(args.one, args.duration)))
        return 0
    results = {"virtual": measure("virtual", args.duration)}
    proc = subprocess.run(["unshare", "-n", "sh", "-c", f'{SETUP} && exec "$@"', "sh",
                           sys.executable, __file__, "--one", "udp_multicast",
                           "--duration", str(args.duration)], capture_output=True, text=True,
                          check=False)
    if proc.returncode == 0:
        results["udp_multicast"] = json.loads(proc.stdout.splitlines()[-1])
    else:
        print(f"udp_multicast skipped: {proc.stderr.strip()[-300:]}", file=sys.stderr)
    print(f"| interface | loop | period | jitter p50 | p99 | max | overruns | runs |  "
          f"({args.duration:.0f} s each)")
    print("|---|---|---|---|---|---|---|---|")
    for interface, loops in results.items():
        for name in ("kinematic", "dynamic"):
            s = loops[name]
            print(f"| {interface} | {name} | {s['period_us'] / 1e3:g} ms | "
                  f"{s['jitter_p50_us']:.0f} us | {s['jitter_p99_us']:.0f} us | "
                  f"{s['jitter_max_us']:.0f} us | {s['overruns']} | {s['runs']} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
