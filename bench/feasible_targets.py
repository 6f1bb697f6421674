"""The long-arm sweep's targets: how many drawn shapes the plant cannot hold, per N and strategy.

    python3 bench/feasible_targets.py [--modules 3 5 6 8 12 16] [--count 5] [--seed 1]

Draws shapes of each strategy's family (host/plant/feasibility.py: total bend uniform in
0.3-1.2 rad, bending plane uniform, arc length 0.9-1.1 L) until ``count`` are held by the
hanging plant with every chamber pressure inside [0.5, 7.5] MPa, and prints the number kept
and dropped, the range of their holding pressures, and the holding pressures of the planar arc
that reaches the issue's 8-module target [0.2475, -0.5854, 1.4623] m (k = 0.5 1/m, s = 0.205 m,
bending plane 0.4 rad), which every sweep keeps.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402

import numpy as np  # noqa: E402

from host.plant.feasibility import feasible_targets, holding_pressures  # noqa: E402
from host.plant.plant import Plant, PlantConfig  # noqa: E402
from host.reference.kinematics import tip_position  # noqa: E402

#: the planar arc of the long-arm issue's 8-module target: [k 1/m, phi rad, s m] per module
#: (phi in DESIGN.md's convention frames: the plane's azimuth on the first module, 0 after it)
ISSUE_ARC: tuple[tuple[float, float, float], ...] = ((0.5, 0.4, 0.205),) + ((0.5, 0.0, 0.205),) * 7


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modules", type=int, nargs="+", default=[3, 5, 6, 8, 12, 16])
    parser.add_argument("--count", type=int, default=5)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    print(f"{'N':>3} {'strategy':>10} {'kept':>5} {'dropped':>8} {'pressures MPa':>14}")
    for n in args.modules:
        for strategy in ("consensus", "bipartite", "formation"):
            kept, dropped = feasible_targets(n, strategy, args.count, args.seed)
            low = min(t.pressures_pa.min() for t in kept) / 1e6
            high = max(t.pressures_pa.max() for t in kept) / 1e6
            print(f"{n:3d} {strategy:>10} {len(kept):5d} {dropped:8d} {low:6.2f}..{high:5.2f}",
                  flush=True)
    cc = np.array(ISSUE_ARC)
    pressures, _ = holding_pressures(Plant(PlantConfig(n_modules=8)), cc)
    print(f"issue's 8-module target {np.round(tip_position(cc), 4).tolist()}: holding pressures "
          f"{pressures.min() / 1e6:.2f}..{pressures.max() / 1e6:.2f} MPa (base module "
          f"{np.round(pressures[0] / 1e6, 2).tolist()} MPa)")


if __name__ == "__main__":
    main()
