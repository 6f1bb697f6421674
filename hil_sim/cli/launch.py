"""``softarm launch [SCENARIO] --interface IF --channel CH --duration S --out DIR ...``: the
whole arm in wall-clock time on real python-can buses (see hil_sim/runtime/launch.py)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hil_sim.cli.run import scenario_config
from hil_sim.runtime.launch import Launch, LaunchOptions
from hil_sim.runtime.options import add_bus_arguments, add_time_scale_argument, bus_spec
from hil_sim.summary import summarize, table


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", nargs="?", default=None,
                        help="scenario TOML (default: the paper's 3-module Consensus case)")
    add_bus_arguments(parser)
    add_time_scale_argument(parser)
    parser.add_argument("--modules", type=int)
    parser.add_argument("--strategy", choices=("consensus", "bipartite", "formation"))
    parser.add_argument("--graph", choices=("path", "all", "star"))
    parser.add_argument("--law", choices=("default", "paper"))
    parser.add_argument("--target", help="tip target x,y,z in {S_0} [m]")
    parser.add_argument("--duration", type=float,
                        help="seconds after the nodes are up (arm time: wall clock / time scale)")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--loss", type=float, help="live i.i.d. loss of every node's received "
                        "arm-bus frames, 0..1 (hil_sim.livefaults)")
    parser.add_argument("--latency-ms", type=float, help="live added receive latency [ms]")
    parser.add_argument("--jitter-ms", type=float, help="latency jitter +- [ms]")
    parser.add_argument("--processes", action="store_true",
                        help="one OS process per module and for the plant also on virtual "
                             "(always so on other interfaces)")
    parser.add_argument("--kinematic-hz", type=float, default=100.0)
    parser.add_argument("--dynamic-hz", type=float, default=1000.0)
    parser.add_argument("--plant-dt-ms", type=float, default=1.0)
    parser.add_argument("--timeout-cycles", type=int, default=3)
    parser.add_argument("--trigger", choices=("timer", "sensor"), default="sensor",
                        help="nodes' dynamic task: on each sensor sample (default) or timer")
    parser.add_argument("--ready-timeout", type=float, default=30.0,
                        help="seconds to wait for every node's first status frame")
    parser.add_argument("--stop-timeout", type=float, default=15.0,
                        help="wall-clock seconds a part may take to exit after SIGTERM before "
                             "it is killed (default 15)")
    parser.add_argument("--kill", action="append", default=[], metavar="I@T",
                        help="power module I off at T s (SIGKILL; repeatable)")
    parser.add_argument("--restart", action="append", default=[], metavar="I@T",
                        help="power module I on again at T s")
    parser.add_argument("--tolerance-mm", type=float, default=1.0,
                        help="exit 1 unless the final tip error is below this [mm]")
    parser.add_argument("--out", default="out/launch", help="output folder (default out/launch)")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")


def run(args: argparse.Namespace) -> int:
    path, cfg = scenario_config(args)
    interface, channel, io, options = bus_spec(args)
    opts = LaunchOptions(interface=interface, channel=channel, io_channel=io,
                         bus_options=options, bitrate=args.bitrate, processes=args.processes,
                         kinematic_hz=args.kinematic_hz, dynamic_hz=args.dynamic_hz,
                         plant_dt_ms=args.plant_dt_ms, timeout_cycles=args.timeout_cycles,
                         trigger=args.trigger, time_scale=args.time_scale,
                         ready_timeout_s=args.ready_timeout,
                         stop_timeout_s=args.stop_timeout,
                         kill=[_event(e, "kill") for e in args.kill],
                         restart=[_event(e, "restart") for e in args.restart])
    out = Path(args.out)
    launch = Launch(cfg, opts, out)
    try:
        result = launch.run()
    except RuntimeError as exc:
        print(f"softarm launch: {exc}")
        return 1
    summary = summarize(result)
    summary["scenario"] = str(path)
    summary["logs"] = [str(out / f"arm{s}") for s in (".log", ".blf", ".asc")]
    summary["runtime"] = {
        "interface": interface, "channel": channel, "io_channel": io,
        "processes": launch.processes, "kinematic_hz": args.kinematic_hz,
        "dynamic_hz": args.dynamic_hz, "plant_dt_ms": args.plant_dt_ms,
        "time_scale": args.time_scale, "executor": launch.executor_stats(),
        "events": launch.events, "loops": result.loop_stats}
    if not args.no_figures:
        from hil_sim.figures import write_figures

        summary["figures"] = [str(p) for p in write_figures(result, out)]
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(table(summary))
    for name, s in result.loop_stats.items():
        for loop, v in s["loops"].items():
            print(f"  {name} {loop:9s} jitter p50/p99/max {v['jitter_p50_us']:.0f}/"
                  f"{v['jitter_p99_us']:.0f}/{v['jitter_max_us']:.0f} us, "
                  f"overruns {v['overruns']}")
    print(f"wrote {out / 'summary.json'}, 3 bus logs" + ("" if args.no_figures else ", figures"))
    return 0 if result.final_error < args.tolerance_mm * 1e-3 else 1


def _event(text: str, name: str) -> tuple[int, float]:
    module, sep, t = text.partition("@")
    try:
        return int(module), float(t)
    except ValueError:
        raise ValueError(f"{name}: expected MODULE@SECONDS (e.g. 2@5.0), got {text!r}") from None
