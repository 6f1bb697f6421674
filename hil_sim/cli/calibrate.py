"""``softarm calibrate [SCENARIO] [launch's arm options]``: the time scale at which ``softarm
launch`` with these options holds its rates on this machine now (hil_sim/runtime/calibrate.py);
``--json`` prints the whole measurement."""

from __future__ import annotations

import argparse
import json

from hil_sim.cli.launch import add_arm_arguments, launch_options
from hil_sim.cli.option_checks import RATES, check_options
from hil_sim.cli.run import scenario_config
from hil_sim.runtime.launch import calibrate_launch


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_arm_arguments(parser)
    parser.add_argument("--json", action="store_true",
                        help="print the measurement as JSON (loads in wall s per arm s)")


def run(args: argparse.Namespace) -> int:
    check_options(args, RATES)
    _, cfg = scenario_config(args)
    cal = calibrate_launch(cfg, launch_options(args))
    if args.json:
        print(json.dumps(cal.to_json(), indent=2))
        return 0
    print(cal.line())
    for name, load in cal.loads.items():
        print(f"  {name:10s} load {load:.3f} wall s per arm s")
    if cal.processes:
        print(f"  frame cost on {cal.interface}: {cal.frame_cost_us:.1f} us per frame sent "
              f"or received")
    print(f"use: softarm launch ... --time-scale {cal.scale:g}   (or --time-scale auto)")
    return 0
