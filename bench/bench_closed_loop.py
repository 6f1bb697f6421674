"""Realtime factor (simulated seconds per wall second) of the closed loop in simulated time,
for 3, 5, 10 and 20 modules at the default rates (kinematic 100 Hz, dynamic 1 kHz, plant 1 ms,
arm bus 1 Mbit/s), one run per size, firmware and plant kernel in the same process: the Python
firmware and its C twin (``--firmware c``), the numpy plant and its C kernel
(``--plant-kernel c``) side by side, and with the C firmware its HIL frames through the
simulated bus or handed over in C (``--hil direct``, hil_sim/hil_link.py).

    python3 bench/bench_closed_loop.py [--seconds 3] [--modules 3 5 10 20] [--firmware python c]
                                       [--plant-kernel numpy c] [--hil bus direct]
                                       [--target bend|straight]

Each run starts straight, hanging, and drives to a gentle Consensus bend (``--target
straight``: holds the straight arm, a target every length holds); the figure includes the
firmware of every node, both channels, the plant, the tracker and the host. "x first" is the
run's realtime factor over the first run of its size (the pure-Python path by default). The
last column says whether the run put the same frames on the arm bus (IDs, bytes, times) as the
first run of that size (the C plant kernel rounds differently from numpy in the last bits, so its
runs may differ where a sensor value sits on a fixed-point rounding edge).
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from firmware.params import MODULE_LENGTH_M  # noqa: E402
from hil_sim.closed_loop import ClosedLoop, LoopConfig  # noqa: E402
from hil_sim.firmwares import FIRMWARES  # noqa: E402
from host.plant.integrator import DivergenceError  # noqa: E402
from host.plant.kernels import KERNELS  # noqa: E402
from host.reference.kinematics import tip_position  # noqa: E402

HIL_PATHS = ("bus", "direct")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="simulated seconds per run")
    parser.add_argument("--modules", type=int, nargs="+", default=[3, 5, 10, 20])
    parser.add_argument("--firmware", nargs="+", choices=FIRMWARES, default=list(FIRMWARES))
    parser.add_argument("--plant-kernel", nargs="+", choices=KERNELS, default=list(KERNELS))
    parser.add_argument("--hil", nargs="+", choices=HIL_PATHS, default=list(HIL_PATHS),
                        help="the C firmware's HIL frames: through the bus, or in C")
    parser.add_argument("--target", choices=("bend", "straight"), default="bend",
                        help="a gentle Consensus bend, or the straight arm held")
    args = parser.parse_args()
    print(f"{'modules':>7s} {'firmware':>8s} {'plant':>5s} {'hil':>6s} {'simulated s':>12s} "
          f"{'wall s':>8s} "
          f"{'realtime x':>11s} {'x first':>8s} {'ms wall per sim ms':>19s} {'tip error':>10s}"
          "  same frames")
    for n in args.modules:
        # a gentle bend (1.2 rad over the whole arm) that the chambers can hold, or straight
        bend = 1.2 if args.target == "bend" else 0.0
        target = tip_position(np.tile([bend / (n * MODULE_LENGTH_M), 0.2, MODULE_LENGTH_M],
                                      (n, 1)))
        first = first_speed = None
        for firmware, kernel, hil in itertools.product(args.firmware, args.plant_kernel,
                                                       args.hil):
            if firmware == "python" and hil == "direct":
                continue  # the direct HIL link joins C to C
            cfg = LoopConfig(modules=n, target=tuple(target), duration_s=args.seconds,
                             firmware=firmware, plant_kernel=kernel)
            frames = hashlib.sha256()
            loop = ClosedLoop(cfg, tap=lambda msg, h=frames: h.update(
                b"%.6f %x " % (msg.timestamp, msg.arbitration_id) + bytes(msg.data)),
                direct_hil=hil == "direct")
            if hil == "direct" and loop.hil_link is None:
                raise SystemExit("the direct HIL link did not build for this configuration")
            t0 = time.perf_counter()
            try:
                result = loop.run()
            except DivergenceError as exc:
                print(f"{n:7d} {firmware:>8s} {kernel:>5s}  plant diverged: {exc}")
                continue
            wall = time.perf_counter() - t0
            first = first or frames.hexdigest()
            first_speed = first_speed or result.realtime_factor
            print(f"{n:7d} {firmware:>8s} {result.plant_kernel:>5s} {hil:>6s} {args.seconds:12.1f} "
                  f"{wall:8.2f} "
                  f"{result.realtime_factor:11.2f} {result.realtime_factor / first_speed:8.1f} "
                  f"{wall / args.seconds:19.3f} "
                  f"{result.final_error * 1e3:7.1f} mm  "
                  f"{'yes' if frames.hexdigest() == first else 'NO'}")


if __name__ == "__main__":
    main()
