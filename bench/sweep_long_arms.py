"""Long arms with the plant in the loop (issue 18): the closed loop of ``softarm run`` on targets
of the feasibility generator, per module count and strategy, against the issue's bounds.

    python3 bench/sweep_long_arms.py [--modules 6 8 12 16] [--strategy consensus bipartite
                                     formation] [--targets 5] [--seed 18] [--law gravity]
                                     [--frames convention]

Per N and strategy: ``--targets`` shapes of the strategy's family that the plant holds with
every pressure 0.5 MPa inside the limits (host/plant/feasibility.py: total bend uniform in
0.3-1.2 rad, bending plane uniform, arc length 0.9-1.1 of rest; the drawn shapes it drops
are counted; ``--frames flange``: Consensus and Bipartite shapes of the family in the
arm's flange frames, as its shape residual measures them, instead of DESIGN.md's
convention chain), their tips as targets (a Formation's shape as its references), and for
8-module Consensus also the issue's target 0.2475,-0.5854,1.4623. Each run: hanging, from
straight, the default rates (100 Hz / 1 kHz, plant 1 ms, 1 Mbit/s), the C firmware
(``--firmware python``: the same logs, slower), the C plant kernel, 30 s (45 s from 12
modules on).
Bounds: final tip error and shape residual below 1 mm, 1 mm reached within 30 s (up to 8
modules) or 45 s. Every run is printed, the failures listed at the end, not hidden.
"""

from __future__ import annotations

import argparse
import math
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from firmware.node import DYNAMIC_LAWS  # noqa: E402
from hil_sim.closed_loop import ClosedLoop, LoopConfig  # noqa: E402
from hil_sim.firmwares import FIRMWARES  # noqa: E402
from hil_sim.summary import shape_residual  # noqa: E402
from host.plant.feasibility import SHAPE_FRAMES, feasible_targets  # noqa: E402
from host.plant.integrator import DivergenceError  # noqa: E402

#: issue 18's 8-module Consensus target (a planar arc, k = 0.5 1/m, phi = 0.4 rad)
ISSUE_TARGET_8: tuple[float, float, float] = (0.2475, -0.5854, 1.4623)


def bounds_s(modules: int) -> tuple[float, float]:
    """(run duration, time-to-1-mm bound) [s] for an arm of ``modules`` modules."""
    return (30.0, 30.0) if modules <= 8 else (45.0, 45.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modules", type=int, nargs="+", default=[6, 8, 12, 16])
    parser.add_argument("--strategy", nargs="+", default=["consensus", "bipartite", "formation"],
                        choices=("consensus", "bipartite", "formation"))
    parser.add_argument("--targets", type=int, default=5, help="generator targets per case")
    parser.add_argument("--seed", type=int, default=18, help="the generator's seed")
    parser.add_argument("--firmware", choices=FIRMWARES, default="c",
                        help="the modules' firmware (default c; python: the same results, slower)")
    parser.add_argument("--law", choices=DYNAMIC_LAWS, default="gravity",
                        help="the modules' dynamic law (default gravity)")
    parser.add_argument("--frames", choices=SHAPE_FRAMES, default="convention",
                        help="frames the generator's Consensus / Bipartite shapes are of the "
                             "family in (default convention; flange: the arm's)")
    args = parser.parse_args()
    print("| N | strategy | target [m] | final error | time to 1 mm | shape residual | "
          "pressures [kPa] | wall s | bounds |")
    print("|---|---|---|---|---|---|---|---|---|")
    failures: list[str] = []
    for n in args.modules:
        duration, bound = bounds_s(n)
        for strategy in args.strategy:
            shapes, dropped = feasible_targets(
                n, strategy, args.targets, seed=args.seed,
                frames="convention" if strategy == "formation" else args.frames)
            print(f"<!-- {n} modules, {strategy}: {len(shapes)} targets, {dropped} drawn "
                  "shapes dropped -->", flush=True)
            cases = [(tuple(s.target), s.p_ref if strategy == "formation" else None)
                     for s in shapes]
            if n == 8 and strategy == "consensus":
                cases.insert(0, (ISSUE_TARGET_8, None))
            for target, p_ref in cases:
                cfg = LoopConfig(modules=n, strategy=strategy, target=target, p_ref=p_ref,
                                 duration_s=duration, firmware=args.firmware, plant_kernel="c",
                                 dynamic_law=args.law)
                where = f"{n} {strategy} {', '.join(f'{v:.4f}' for v in target)}"
                t0 = time.perf_counter()
                try:
                    result = ClosedLoop(cfg).run()
                except DivergenceError as exc:
                    failures.append(f"{where}: plant diverged ({exc})")
                    print(f"| {n} | {strategy} | {where.split(' ', 2)[2]} | plant diverged "
                          "| | | | | missed |", flush=True)
                    continue
                wall = time.perf_counter() - t0
                t1 = result.time_to(1e-3)
                residual = shape_residual(strategy, result.q[-1], p_ref)
                ok = (result.final_error < 1e-3 and residual < 1e-3 and t1 <= bound)
                if not ok:
                    failures.append(f"{where}: {result.final_error * 1e3:.3f} mm, 1 mm "
                                    f"{'never' if math.isinf(t1) else f'{t1:.2f} s'}, "
                                    f"residual {residual * 1e3:.3f} mm")
                p = result.pressures_kpa
                print(f"| {n} | {strategy} | {where.split(' ', 2)[2]} | "
                      f"{result.final_error * 1e3:.3f} mm | "
                      f"{'never' if math.isinf(t1) else f'{t1:.2f} s'} | "
                      f"{residual * 1e3:.3f} mm | {np.nanmin(p):.0f}..{np.nanmax(p):.0f} | "
                      f"{wall:.0f} | {'met' if ok else 'missed'} |", flush=True)
    print(f"\nfailures ({len(failures)}):" if failures else "\nno failures")
    for line in failures:
        print(f"- {line}")


if __name__ == "__main__":
    main()
