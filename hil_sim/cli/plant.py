"""``softarm plant --modules N --interface IF --channel CH --io-channel CH2 ...``: the plant in
real time on the HIL I/O channel and the tip tracker on the arm bus (until SIGINT/SIGTERM)."""

from __future__ import annotations

import argparse
import gc
import json
import sys
from pathlib import Path

from hil_sim.runtime.launch import SWITCH_INTERVAL_S
from hil_sim.runtime.options import (
    add_bus_arguments,
    add_time_scale_argument,
    bus_spec,
    open_pair,
    plant_io_ids,
    stop_on_signals,
)
from hil_sim.runtime.plant_process import GRAVITY, PlantOptions, PlantRuntime
from hil_sim.runtime.timebase import TimeBase, check_time_scale
from hil_sim.scenario import _vector


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--modules", type=int, required=True, help="number of modules N")
    add_bus_arguments(parser)
    add_time_scale_argument(parser)
    parser.add_argument("--plant-dt-ms", type=float, default=1.0, help="plant step [ms]")
    parser.add_argument("--tracker-period-ms", type=float, default=10.0)
    parser.add_argument("--target", default="0.0723,-0.175,0.574",
                        help="x,y,z [m]: the recorded tip error is measured against it")
    parser.add_argument("--gravity", choices=sorted(GRAVITY), default="hanging")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--duration", type=float, default=None)
    parser.add_argument("--out", default=None, help="folder for plant_history.npz, plant.json")
    parser.add_argument("--quiet", action="store_true")


def run(args: argparse.Namespace) -> int:
    opts = PlantOptions(modules=args.modules, plant_dt_ms=args.plant_dt_ms,
                        tracker_period_ms=args.tracker_period_ms,
                        target=_vector(args.target, "target"), gravity=args.gravity,
                        seed=args.seed)
    opts.check()
    stop = stop_on_signals()
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    gc.freeze()  # no collector pauses in the loops (they free by reference counting)
    gc.disable()
    interface, channel, io, options = bus_spec(args)
    arm, hil = open_pair(interface, channel, io, options, args.bitrate,
                         io_ids=plant_io_ids(opts.modules),
                         modules=list(range(1, opts.modules + 1)))
    try:
        runtime = PlantRuntime(opts, arm, hil, TimeBase(check_time_scale(args.time_scale)))
    except Exception:
        arm.shutdown()
        for bus in hil:
            bus.shutdown()
        raise
    try:
        runtime.run(stop, args.duration)
    finally:
        runtime.close()
    if args.out:
        runtime.write(Path(args.out))
    if not args.quiet:
        s = runtime.stats()
        p = s["loops"]["plant"]
        print(json.dumps({"plant_steps": s["steps"], "late_steps": p["late_steps"],
                          "skipped": p["skipped"], "jitter_p99_us": p["jitter_p99_us"]}),
              flush=True)
    return 0
