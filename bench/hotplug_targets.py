"""Tip targets that an arm holds both before and after a module is bolted on: for the hot-plug
scenarios (issue 19), whose target stays while N changes.

    python3 bench/hotplug_targets.py [--strategy bipartite] [--modules 5] [--count 12] [--seed 19]
    python3 bench/hotplug_targets.py --strategy formation [--target X,Y,Z] [--count 6] [--seed 1]

Candidates are the feasibility generator's targets for N modules (host/plant/feasibility.py:
shapes of the strategy's family, total bend uniform in 0.3-1.2 rad, that the plant holds with
every pressure 0.5 MPa inside the limits). For each, the firmware's kinematic layer
(hil_sim/kinematic_loop.py) plans the family shape of N and of N + 1 modules through the same
target, and the plant's holding pressures of both plans are computed. Printed per candidate:
the target, both plans' tip errors and pressure ranges, and the margin (the smallest distance
of any pressure of either arm to the limits); the candidate with the largest margin is named
last. The SoRoSim 5-module target of the first hot-plug scenarios is shown first for
comparison.

Formation (``--strategy formation``): its shape is not a family's but the references', so the
target stays (default SoRoSim's 5-module one, ``--target``) and the references are drawn for
it: ``feasible_formations`` (host/plant/feasibility.py) for N and for N + 1 modules, each
shape the arm chained at its flanges holds with every pressure 0.5 MPa inside the limits.
Printed per drawn reference: the draws dropped, the shape (flange frames), its pressure range
and margin; then the pair with the largest joint margin (the smaller of its two margins) as
the scenario's [formation] and [[events]] p_ref rows.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from firmware.params import P_MAX_PA, P_MIN_PA  # noqa: E402
from hil_sim.kinematic_loop import run_kinematic  # noqa: E402
from host.plant.feasibility import (  # noqa: E402
    FeasibleFormation,
    feasible_formations,
    feasible_targets,
    holding_pressures,
)
from host.plant.integrator import DivergenceError  # noqa: E402
from host.plant.plant import Plant, PlantConfig  # noqa: E402

#: the first hot-plug scenarios' target (SoRoSim's 5-module case)
SOROSIM_5: tuple[float, float, float] = (0.011, -0.370, 1.008)


def margin_kpa(pressures: list[np.ndarray]) -> float:
    """The smallest distance [kPa] of any pressure to [P_MIN, P_MAX] (negative: outside)."""
    low = min(float(p.min()) for p in pressures) - P_MIN_PA
    high = P_MAX_PA - max(float(p.max()) for p in pressures)
    return min(low, high) / 1e3


def toml_rows(p_ref: np.ndarray) -> str:
    """p_ref (N, 3) [m] as a TOML array of rows (micrometre resolution)."""
    rows = "".join(f"    [{x:.6f}, {y:.6f}, {z:.6f}],\n" for x, y, z in p_ref)
    return f"[\n{rows}]"


def formation(n: int, target: np.ndarray, count: int, seed: int) -> None:
    """The formation references of N and N + 1 modules for ``target`` (module docstring)."""
    drawn: dict[int, list[FeasibleFormation]] = {}
    for m in (n, n + 1):
        refs, dropped = feasible_formations(target, m, count, seed=seed)
        drawn[m] = refs
        print(f"{count} formation references of {m} modules for target "
              f"{', '.join(f'{v:+.4f}' for v in target)} (seed {seed}, {dropped} draws "
              "dropped):")
        for k, ref in enumerate(refs):
            shape = " ".join(f"[{q[0]:.3f} {q[1]:+.3f} {q[2]:.4f}]" for q in ref.q)
            low, high = ref.pressures_pa.min() / 1e3, ref.pressures_pa.max() / 1e3
            print(f"  {k:>2}  {low:5.0f}..{high:5.0f} kPa  margin {ref.margin_pa / 1e3:5.0f} kPa"
                  f"  q {shape}", flush=True)
    a, b = max(((a, b) for a in range(count) for b in range(count)),
               key=lambda ab: min(drawn[n][ab[0]].margin_pa, drawn[n + 1][ab[1]].margin_pa))
    first, second = drawn[n][a], drawn[n + 1][b]
    print(f"largest joint margin: {min(first.margin_pa, second.margin_pa) / 1e3:.0f} kPa, "
          f"references {a} of {n} modules and {b} of {n + 1}")
    print(f"[formation]  # {n} modules\np_ref = {toml_rows(first.p_ref)}")
    print(f"[[events]]  # add_module: {n + 1} modules\np_ref = {toml_rows(second.p_ref)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--strategy", default="bipartite",
                        choices=("consensus", "bipartite", "formation"))
    parser.add_argument("--modules", type=int, default=5, help="N before the module is added")
    parser.add_argument("--count", type=int, default=None,
                        help="candidates drawn (default 12; formation 6 per N)")
    parser.add_argument("--seed", type=int, default=None,
                        help="the generator's seed (default 19; formation 1)")
    parser.add_argument("--target", default=",".join(map(str, SOROSIM_5)),
                        help="formation: the target x,y,z [m] (default SoRoSim's 5-module)")
    args = parser.parse_args()
    n = args.modules
    if args.strategy == "formation":
        target = np.array([float(v) for v in args.target.split(",")])
        if target.shape != (3,):
            parser.error(f"--target: expected x,y,z, got {args.target!r}")
        formation(n, target, args.count or 6, 1 if args.seed is None else args.seed)
        return
    args.count = args.count or 12
    args.seed = 19 if args.seed is None else args.seed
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
