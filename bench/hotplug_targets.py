"""Tip targets that an arm holds both before and after a module is bolted on: for the hot-plug
scenarios (issue 19), whose target stays while N changes.

    python3 bench/hotplug_targets.py [--strategy bipartite] [--modules 5] [--count 12] [--seed 19]

Candidates are the feasibility generator's targets for N modules (host/plant/feasibility.py:
shapes of the strategy's family, total bend uniform in 0.3-1.2 rad, that the plant holds with
every pressure 0.5 MPa inside the limits). For each, the firmware's kinematic layer
(hil_sim/kinematic_loop.py) plans the family shape of N and of N + 1 modules through the same
target, and the plant's holding pressures of both plans are computed. Printed per candidate:
the target, both plans' tip errors and pressure ranges, and the margin (the smallest distance
of any pressure of either arm to the limits); the candidate with the largest margin is named
last. The SoRoSim 5-module target of the first hot-plug scenarios is shown first for
comparison.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from firmware.params import P_MAX_PA, P_MIN_PA  # noqa: E402
from hil_sim.kinematic_loop import run_kinematic  # noqa: E402
from host.plant.feasibility import feasible_targets, holding_pressures  # noqa: E402
from host.plant.integrator import DivergenceError  # noqa: E402
from host.plant.plant import Plant, PlantConfig  # noqa: E402

#: the first hot-plug scenarios' target (SoRoSim's 5-module case)
SOROSIM_5: tuple[float, float, float] = (0.011, -0.370, 1.008)


def margin_kpa(pressures: list[np.ndarray]) -> float:
    """The smallest distance [kPa] of any pressure to [P_MIN, P_MAX] (negative: outside)."""
    low = min(float(p.min()) for p in pressures) - P_MIN_PA
    high = P_MAX_PA - max(float(p.max()) for p in pressures)
    return min(low, high) / 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--strategy", default="bipartite", choices=("consensus", "bipartite"))
    parser.add_argument("--modules", type=int, default=5, help="N before the module is added")
    parser.add_argument("--count", type=int, default=12, help="candidates drawn")
    parser.add_argument("--seed", type=int, default=19, help="the generator's seed")
    args = parser.parse_args()
    n = args.modules
    plants = {m: Plant(PlantConfig(n_modules=m)) for m in (n, n + 1)}
    candidates, dropped = feasible_targets(n, args.strategy, args.count, seed=args.seed)
    print(f"{args.count} feasible {args.strategy} targets of {n} modules (seed {args.seed}, "
          f"{dropped} draws dropped); plans of {n} and {n + 1} modules through each:")
    best: tuple[float, np.ndarray] | None = None
    for k, target in enumerate([np.array(SOROSIM_5), *(c.target for c in candidates)]):
        row = [f"{'SoRoSim' if k == 0 else k:>7}", " ".join(f"{v:+.4f}" for v in target)]
        pressures = []
        for m, plant in plants.items():
            plan = run_kinematic(m, args.strategy, target, duration_s=30.0, stop_error_m=1e-5)
            try:
                p, _ = holding_pressures(plant, plan.q)
            except DivergenceError:
                row.append(f"N={m}: no static equilibrium")
                break
            pressures.append(p)
            row.append(f"N={m}: {plan.final_error * 1e3:.3f} mm, "
                       f"{p.min() / 1e3:5.0f}..{p.max() / 1e3:5.0f} kPa")
        if len(pressures) == 2:
            margin = margin_kpa(pressures)
            row.append(f"margin {margin:6.0f} kPa")
            if k > 0 and (best is None or margin > best[0]):
                best = (margin, target)
        print("  ".join(row), flush=True)
    if best is not None:
        print(f"largest margin: {best[0]:.0f} kPa at target "
              f"{', '.join(f'{v:.4f}' for v in best[1])}")


if __name__ == "__main__":
    main()
