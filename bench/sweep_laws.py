"""Sweep the kinematic laws in float64: N x strategy x law -> final tip error, time to 1 mm.

Ideal communication, straight start (k = 1e-4), dt = 0.01 s, t_max = 40 s. Rows: the paper's
targets (3 and 5 modules; formation with a random feasible reference shape) and random
reachable non-planar targets of each family (``host.reference.shapes.random_case``).
Optional columns:
the default law with a 0.2 s first-order lag of the achieved q, and with 30 % i.i.d. loss of
neighbour frames (hold last value).

    python3 bench/sweep_laws.py                 # full table (a few minutes on one core)
    python3 bench/sweep_laws.py --n 3 5 --trials 2 --robust
    python3 bench/sweep_laws.py --n 12 16 --plan --no-paper
    python3 bench/sweep_laws.py --strategy formation --trials 20 --no-paper
    python3 bench/sweep_laws.py --strategy formation --no-paper --target-offset 0.2
    python3 bench/sweep_laws.py --n 12 16 --no-paper --firmware --plan --leader-gain 0.5

--firmware adds the fixed-point firmware loop (hil_sim/kinematic_loop.py) on the same cases:
its final error, time to 1 mm and the final tip difference to the float run (both stop once
the error stayed below 0.01 mm for 1 s).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from firmware.commands import STRATEGY_NAMES
from hil_sim.kinematic_loop import run_kinematic
from hil_sim.reference_loop import simulate_kinematic
from host.reference.laws import default_config
from host.reference.shapes import PAPER_TARGETS, formation_for_target, random_case


def _fmt(err: float, t1: float) -> str:
    return f"{err * 1e3:9.4f} {t1:6.1f}" if np.isfinite(t1) else f"{err * 1e3:9.2f}    inf"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[2, 3, 4, 5, 6, 8, 12, 16])
    ap.add_argument("--trials", type=int, default=3, help="random targets per N and strategy")
    ap.add_argument("--t-max", type=float, default=40.0)
    ap.add_argument("--graph", default="star", choices=["star", "all", "path"])
    ap.add_argument("--robust", action="store_true", help="add lag 0.2 s and 30 %% loss runs")
    ap.add_argument("--no-paper", action="store_true", help="skip the paper's law")
    ap.add_argument("--plan", action="store_true",
                    help="planned leader for every N (default: for N >= 10 only)")
    ap.add_argument("--no-plan", action="store_true", help="never plan (not even N >= 10)")
    ap.add_argument("--leader-gain", type=float, default=None, help="override K [1/s]")
    ap.add_argument("--strategy", nargs="+", default=list(STRATEGY_NAMES), choices=STRATEGY_NAMES,
                    help="strategies to sweep (default: all three)")
    ap.add_argument("--target-offset", type=float, default=0.0,
                    help="Formation: move each random target this far [m] in a random "
                         "direction from its reference shape's tip (reference not feasible)")
    ap.add_argument("--firmware", action="store_true",
                    help="also run the fixed-point firmware loop and compare")
    args = ap.parse_args()
    head = f"{'N':>3} {'strategy':10} {'target':8} {'default [mm]  t1mm[s]':>24}"
    if not args.no_paper:
        head += f" {'paper [mm]  t1mm[s]':>22}"
    if args.robust:
        head += f" {'lag0.2s [mm] t1mm':>22} {'loss30% [mm] t1mm':>22}"
    if args.firmware:
        head += f" {'firmware [mm] t1mm':>22} {'fix-float [mm]':>15}"
    print(head)
    start = time.perf_counter()
    ok = total = 0
    per: dict[str, list[int]] = {s: [0, 0] for s in args.strategy}
    fw_ok = 0
    worst_diff = 0.0
    for n in args.n:
        for strategy in args.strategy:
            rng = np.random.default_rng(1000 * n + len(strategy))
            cases = []
            if n in PAPER_TARGETS:
                tgt = np.array(PAPER_TARGETS[n])
                p_ref = (formation_for_target(tgt, n, rng).p_ref if strategy == "formation"
                         else None)
                cases.append(("paper", tgt, p_ref))
            for trial in range(args.trials):
                case = random_case(n, strategy, rng)
                tgt = case.target
                if strategy == "formation" and args.target_offset > 0.0:
                    step = rng.normal(size=3)
                    tgt = tgt + args.target_offset * step / np.linalg.norm(step)
                cases.append((f"rand{trial}", tgt, case.p_ref))
            plan = True if args.plan else (False if args.no_plan else None)
            cfg = replace(default_config(strategy), graph=args.graph, plan=plan)
            if args.leader_gain is not None:
                cfg = replace(cfg, leader_gain=args.leader_gain)
            for label, tgt, p_ref in cases:
                kw = dict(p_ref=p_ref, t_max=args.t_max, stop_error=1e-5)
                r = simulate_kinematic(n, strategy, tgt, cfg=cfg, **kw)
                total += 1
                ok += r.final_error < 5e-4
                per[strategy][0] += r.final_error < 5e-4
                per[strategy][1] += 1
                line = f"{n:3d} {strategy:10} {label:8} {_fmt(r.final_error, r.time_to(1e-3)):>24}"
                if not args.no_paper:
                    rp = simulate_kinematic(n, strategy, tgt, law="paper", **kw)
                    line += f" {_fmt(rp.final_error, rp.time_to(1e-3)):>22}"
                if args.robust:
                    rl = simulate_kinematic(n, strategy, tgt, cfg=cfg, lag_tau=0.2, **kw)
                    rd = simulate_kinematic(n, strategy, tgt, cfg=cfg, loss=0.3, seed=n, **kw)
                    line += f" {_fmt(rl.final_error, rl.time_to(1e-3)):>22}"
                    line += f" {_fmt(rd.final_error, rd.time_to(1e-3)):>22}"
                if args.firmware:
                    rf = run_kinematic(n, strategy, tgt, p_ref=p_ref, graph=args.graph,
                                       duration_s=args.t_max, stop_error_m=1e-5,
                                       agent_options={"leader_gain": cfg.leader_gain,
                                                      "plan": cfg.plan})
                    diff = float(np.linalg.norm(rf.tip - r.tip))
                    fw_ok += rf.final_error < 5e-4
                    worst_diff = max(worst_diff, diff)
                    line += f" {_fmt(rf.final_error, rf.time_to(1e-3)):>22} {diff * 1e3:15.4f}"
                print(line, flush=True)
    counts = ", ".join(f"{s} {a}/{b}" for s, (a, b) in per.items())
    if args.firmware:
        print(f"firmware below 0.5 mm: {fw_ok}/{total}; largest fixed vs float final tip "
              f"difference {worst_diff * 1e3:.4f} mm")
    print(f"default law below 0.5 mm: {ok}/{total} ({counts})  "
          f"({time.perf_counter() - start:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
