"""``softarm demo``: N firmware agents reach a tip target, ideal communication, no plant.

``--reference`` runs the float64 reference laws (hil_sim/reference_loop.py) on the same case
instead: the loop the fixed-point agents are checked against.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from firmware.commands import GRAPH_NAMES, LAW_NAMES, STRATEGY_NAMES
from hil_sim.cli.option_checks import DURATION, SEED, check_options
from hil_sim.kinematic_loop import run_kinematic
from hil_sim.reference_loop import simulate_kinematic
from hil_sim.run_schema import RUN_FIELDS, check_reachable
from host.reference.laws import LawConfig, default_config, paper_config
from host.reference.shapes import PAPER_TARGETS, formation_for_target


def parse_vector(text: str, name: str) -> np.ndarray:
    """'x,y,z' -> array of 3 finite floats; ValueError naming the option otherwise."""
    try:
        values = np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise ValueError(f"{name}: expected three numbers x,y,z, got {text!r}") from None
    if values.shape != (3,) or not np.all(np.isfinite(values)):
        raise ValueError(f"{name}: expected three finite numbers x,y,z, got {text!r}")
    return values


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``softarm demo``."""
    parser.add_argument("--modules", type=int, default=3, help="N modules (default 3)")
    parser.add_argument("--strategy", choices=STRATEGY_NAMES, default="consensus",
                        help="shape strategy (default consensus)")
    parser.add_argument("--target", default=None,
                        help="tip target x,y,z in {S_0} [m] (default: the paper's for N=3, 5)")
    parser.add_argument("--law", choices=LAW_NAMES, default="default",
                        help="leader law: this project's default or the paper's as printed")
    parser.add_argument("--graph", choices=GRAPH_NAMES, default=None,
                        help="communication graph (default: star for the default law, path "
                             "for the paper's)")
    parser.add_argument("--duration", type=float, default=20.0,
                        help="simulated seconds (default 20)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the formation reference shape (default 0)")
    parser.add_argument("--reference", action="store_true",
                        help="run the float64 reference laws instead of the firmware agents")


def reference_config(strategy: str, law: str, graph: str | None) -> LawConfig:
    """The float reference's law configuration for the demo's options (graph None: the law's
    own, as the firmware demo)."""
    cfg = paper_config(strategy) if law == "paper" else default_config(strategy)
    return cfg if graph is None else replace(cfg, graph=graph)


def run(args: argparse.Namespace) -> int:
    """Run the demo; 0 if the tip ends within 1 mm of the target, else 1."""
    check_options(args, {"modules": RUN_FIELDS["modules"], "duration": DURATION, "seed": SEED})
    if args.target is None:
        if args.modules not in PAPER_TARGETS:
            raise ValueError(f"--target: required for {args.modules} modules")
        target = np.array(PAPER_TARGETS[args.modules])
    else:
        target = parse_vector(args.target, "--target")
    run = {"modules": args.modules, "strategy": args.strategy, "target": tuple(target)}
    check_reachable(run, {"modules": "--modules", "target": "--target"})
    p_ref = None
    if args.strategy == "formation":
        try:
            p_ref = formation_for_target(target, args.modules,
                                         np.random.default_rng(args.seed)).p_ref
        except ValueError:
            raise ValueError(f"--target: {tuple(target)} m is out of reach of {args.modules} "
                             "module(s) (--modules): no feasible formation found") from None
    if args.reference:
        result = simulate_kinematic(args.modules, args.strategy, target,
                                    cfg=reference_config(args.strategy, args.law, args.graph),
                                    p_ref=p_ref, t_max=args.duration)
    else:
        result = run_kinematic(args.modules, args.strategy, target, law=args.law,
                               graph=args.graph, duration_s=args.duration, p_ref=p_ref)
    agents = "float64 reference agents" if args.reference else "firmware agents"
    print(f"softarm demo: {args.modules} {agents}, {args.strategy}, {args.law} law, "
          f"target {np.round(target, 4).tolist()} m")
    step = max(1, len(result.t) // 10)
    for t, e in zip(result.t[::step], result.err[::step], strict=True):
        print(f"  t = {t:6.2f} s   tip error = {e * 1e3:10.4f} mm")
    print(f"final tip error {result.final_error * 1e3:.4f} mm; "
          f"time to 1 mm {result.time_to(1e-3):.2f} s")
    print("final q_i = [k 1/m, phi rad, s m]:")
    for i, q in enumerate(result.q, start=1):
        print(f"  module {i}: [{q[0]: .4f}, {q[1]: .4f}, {q[2]: .4f}]")
    return 0 if result.final_error < 1e-3 else 1
