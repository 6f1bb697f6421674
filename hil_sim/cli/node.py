"""``softarm node --index I --modules N --interface IF --channel CH ...``: one module's
firmware in wall-clock time (runs until SIGINT/SIGTERM or --duration; exit 0)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from firmware.node import DYNAMIC_LAWS, MOUNTINGS
from hil_sim.cli.option_checks import DURATION, LATENCY_MS, RATES, SEED, check_options
from hil_sim.firmwares import FIRMWARES
from hil_sim.outputs import check_out
from hil_sim.runtime.node_process import (
    NodeOptions,
    NodeRuntime,
    format_loop_stats,
    power_on_count,
)
from hil_sim.runtime.options import (
    add_bus_arguments,
    add_parent_argument,
    add_rate_arguments,
    add_time_scale_argument,
    node_io_ids,
    run_part,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``softarm node``."""
    parser.add_argument("--index", type=int, required=True, help="module index 1..N")
    parser.add_argument("--modules", type=int, required=True, help="number of modules N")
    add_bus_arguments(parser)
    add_time_scale_argument(parser)
    add_parent_argument(parser)
    add_rate_arguments(parser, trigger="timer")
    parser.add_argument("--fault-loss", type=float, default=0.0,
                        help="i.i.d. loss of received arm-bus frames, 0..1")
    parser.add_argument("--fault-latency-ms", type=float, default=0.0,
                        help="added latency of received arm-bus frames [ms]")
    parser.add_argument("--fault-jitter-ms", type=float, default=0.0,
                        help="latency jitter +- [ms]")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the live faults (with the module index)")
    parser.add_argument("--agent-json", default="{}", help="firmware [agent] options (JSON)")
    parser.add_argument("--firmware", choices=FIRMWARES, default="python",
                        help="the Python reference firmware (default) or its C twin")
    parser.add_argument("--dynamic-json", default="{}", help="firmware [dynamic] options (JSON)")
    parser.add_argument("--duration", type=float, default=None,
                        help="seconds of arm time (default: until SIGINT/SIGTERM)")
    parser.add_argument("--out", default=None,
                        help="folder for node_II.npz (history) and node_II.json (statistics)")
    parser.add_argument("--hot-join", action="store_true",
                        help="power on into a running arm (an added or replacement module: no "
                             "pressure command before its first running period)")
    parser.add_argument("--dynamic-law", choices=DYNAMIC_LAWS, default=DYNAMIC_LAWS[0],
                        help="the dynamic law: eq14 (the paper's, default) or gravity (the "
                             "gravity-compensated law for long arms; Python firmware)")
    parser.add_argument("--mounting", choices=tuple(MOUNTINGS), default="hanging",
                        help="how the arm hangs: the gravity the gravity law assumes "
                             "(default hanging)")
    parser.add_argument("--nvm", default=None, metavar="FILE",
                        help="the module's non-volatile boot counter (a file, stepped at each "
                             "start; sent as ModuleStatus.BootCount); default: none, 0")
    parser.add_argument("--quiet", action="store_true", help="no loop statistics at exit")


def run(args: argparse.Namespace) -> int:
    check_options(args, RATES | {"duration": DURATION, "seed": SEED,
                                 "fault_latency_ms": LATENCY_MS, "fault_jitter_ms": LATENCY_MS})
    if args.out is not None:
        check_out(Path(args.out))
    opts = NodeOptions(index=args.index, modules=args.modules, kinematic_hz=args.kinematic_hz,
                       dynamic_hz=args.dynamic_hz, plant_dt_ms=args.plant_dt_ms,
                       timeout_cycles=args.timeout_cycles, agent=_json(args.agent_json, "agent"),
                       dynamic=_json(args.dynamic_json, "dynamic"), loss=args.fault_loss,
                       latency_ms=args.fault_latency_ms, jitter_ms=args.fault_jitter_ms,
                       seed=args.seed, trigger=args.trigger, firmware=args.firmware,
                       hot_join=args.hot_join, dynamic_law=args.dynamic_law,
                       mounting=args.mounting)
    opts.check()
    if args.nvm is not None:  # a power-on that counts: the options were good
        opts.boot_count = power_on_count(Path(args.nvm))
    runtime = run_part(args, lambda arm, hil, timebase: NodeRuntime(opts, arm, hil[0], timebase),
                       node_io_ids(opts.index), [opts.index])
    if not args.quiet:
        print(format_loop_stats(runtime.stats()), flush=True)
    return 0


def _json(text: str, name: str) -> dict:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{name}_json: not valid JSON: {exc}") from None
    if not isinstance(value, dict):
        raise ValueError(f"{name}_json: must be a JSON object, got {text!r}")
    return value
