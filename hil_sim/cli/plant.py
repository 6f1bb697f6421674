"""``softarm plant --modules N --interface IF --channel CH --io-channel CH2 ...``: the plant in
real time on the HIL I/O channel and the tip tracker on the arm bus (until SIGINT/SIGTERM)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hil_sim.cli.option_checks import DURATION, RATES, SEED, check_options
from hil_sim.outputs import check_out
from hil_sim.run_schema import Number
from hil_sim.runtime.options import (
    add_bus_arguments,
    add_parent_argument,
    add_time_scale_argument,
    plant_io_ids,
    run_part,
)
from hil_sim.runtime.plant_process import GRAVITY, PlantOptions, PlantRuntime, follow_stdin
from hil_sim.scenario import vector3
from host.plant.kernels import KERNELS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``softarm plant``."""
    parser.add_argument("--modules", type=int, required=True, help="number of modules N")
    add_bus_arguments(parser)
    add_time_scale_argument(parser)
    add_parent_argument(parser)
    parser.add_argument("--plant-dt-ms", type=float, default=1.0, help="plant step [ms]")
    parser.add_argument("--tracker-period-ms", type=float, default=10.0,
                        help="tip tracker frame period [ms] (default 10)")
    parser.add_argument("--target", default="0.0723,-0.175,0.574",
                        help="x,y,z [m]: the recorded tip error is measured against it")
    parser.add_argument("--gravity", choices=sorted(GRAVITY), default="hanging",
                        help="how the arm is mounted (default hanging)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the sensor noise")
    parser.add_argument("--plant-kernel", choices=KERNELS, default="numpy",
                        help="plant physics: the numpy reference (default) or the C kernel")
    parser.add_argument("--duration", type=float, default=None,
                        help="seconds of arm time (default: until SIGINT/SIGTERM)")
    parser.add_argument("--max-modules", type=int, default=None,
                        help="the most modules the arm will have (its I/O is opened for that "
                             "many; default: --modules)")
    parser.add_argument("--topology-stdin", action="store_true",
                        help="read 'modules N' lines from standard input: modules bolted on "
                             "or taken off the tip at run time")
    parser.add_argument("--out", default=None, help="folder for plant_history.npz, plant.json")
    parser.add_argument("--quiet", action="store_true", help="no loop statistics at exit")


def run(args: argparse.Namespace) -> int:
    check_options(args, {"plant_dt_ms": RATES["plant_dt_ms"], "duration": DURATION,
                         "seed": SEED, "tracker_period_ms": Number(1, 1000, unit="ms")})
    if args.out is not None:
        check_out(Path(args.out))
    opts = PlantOptions(modules=args.modules, plant_dt_ms=args.plant_dt_ms,
                        tracker_period_ms=args.tracker_period_ms,
                        target=vector3(args.target, "target"), gravity=args.gravity,
                        seed=args.seed, kernel=args.plant_kernel, max_modules=args.max_modules)
    opts.check()

    def make(arm, hil, timebase) -> PlantRuntime:
        runtime = PlantRuntime(opts, arm, hil, timebase)
        if args.topology_stdin:
            follow_stdin(runtime)
        return runtime

    top = opts.most_modules
    runtime = run_part(args, make, plant_io_ids(top), list(range(1, top + 1)))
    if not args.quiet:
        s = runtime.stats()
        p = s["loops"]["plant"]
        print(json.dumps({"plant_steps": s["steps"], "late_steps": p["late_steps"],
                          "skipped": p["skipped"], "jitter_p99_us": p["jitter_p99_us"]}),
              flush=True)
    return 0
