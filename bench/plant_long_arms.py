"""Static accuracy of the plant on long hanging arms against a finer basis (the long-arm issue).

    python3 bench/plant_long_arms.py [--modules 8 16 32]

For each N: the hanging arm's static equilibrium (Plant.static_equilibrium) under chamber
pressures that bend every module the same way (chamber 1 at 5.5 MPa, chambers 2 and 3 at
3.25 MPa: a 1.5 MPa / -0.75 MPa split around the 4 MPa bias, about 1 N m per module), in the
default basis (linear curvature, constant stretch, 2 Gauss points: 5 coordinates a module) and
in finer ones (quadratic curvature and linear stretch, 3 Gauss points; cubic curvature, linear
stretch, shear and torsion, 4 Gauss points). Columns: the tip [m], its distance to the finest
basis's tip [mm] and that distance relative to the arm's length, and the solve's wall time.
The long-arm issue's bound: the default basis within 1 % of the converged tip.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from firmware.params import MODULE_LENGTH_M  # noqa: E402
from host.plant import Plant, PlantConfig  # noqa: E402

#: (name, strain orders, Gauss points per module), coarsest first; the last is the reference
BASES: tuple[tuple[str, dict[str, int], int], ...] = (
    ("default", {"bend": 1, "stretch": 0}, 2),
    ("quadratic", {"bend": 2, "stretch": 1}, 3),
    ("cubic+shear+torsion", {"bend": 3, "stretch": 1, "shear": 1, "torsion": 1}, 4),
)
#: chamber pressures [Pa] of every module: a uniform bend in one plane
PRESSURES_PA: tuple[float, float, float] = (5.5e6, 3.25e6, 3.25e6)


def static_tip(n: int, orders: dict[str, int], n_gauss: int) -> tuple[np.ndarray, int]:
    """(tip position [m] of the hanging arm's static equilibrium, coordinates n)."""
    plant = Plant(PlantConfig(n_modules=n, orders=orders, n_gauss=n_gauss))
    q = plant.static_equilibrium(np.tile(PRESSURES_PA, (n, 1)))
    plant.reset(q=q, pressures_Pa=np.tile(PRESSURES_PA, (n, 1)))
    return plant.ground_truth().frame_pos[-1], plant.model.n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modules", type=int, nargs="+", default=[8, 16, 32])
    args = parser.parse_args()
    print(f"{'N':>3} {'basis':>20} {'coords':>6} {'tip x, y, z [m]':>30} "
          f"{'to finest [mm]':>14} {'of arm':>8} {'solve s':>8}")
    for n in args.modules:
        rows = []
        for name, orders, n_gauss in BASES:
            t0 = time.perf_counter()
            tip, coords = static_tip(n, orders, n_gauss)
            rows.append((name, coords, tip, time.perf_counter() - t0))
        reference = rows[-1][2]
        for name, coords, tip, wall in rows:
            gap = float(np.linalg.norm(tip - reference))
            print(f"{n:3d} {name:>20} {coords:6d} {np.array2string(tip, precision=5):>30} "
                  f"{gap * 1e3:14.3f} {gap / (n * MODULE_LENGTH_M):8.2e} {wall:8.1f}",
                  flush=True)


if __name__ == "__main__":
    main()
