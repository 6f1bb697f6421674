"""``softarm launch [SCENARIO] --interface IF --channel CH --duration S --out DIR ...``: the
whole arm in wall-clock time on real python-can buses (see hil_sim/runtime/launch.py)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hil_sim.cli.run import add_scenario_arguments, scenario_config
from hil_sim.runtime.calibrate import DEFAULT_MARGIN, DEFAULT_SECONDS
from hil_sim.runtime.launch import (
    MAX_MISSED_FRACTION,
    Launch,
    LaunchOptions,
    missed_fractions,
)
from hil_sim.runtime.options import (
    add_bus_arguments,
    add_rate_arguments,
    add_time_scale_argument,
    bus_spec,
)
from hil_sim.summary import summarize, table


def add_arm_arguments(parser: argparse.ArgumentParser) -> None:
    """The arm, its buses, rates and process layout, and the calibration's options (shared by
    ``softarm launch`` and ``softarm calibrate``)."""
    add_scenario_arguments(parser)
    add_bus_arguments(parser)
    parser.add_argument("--processes", action="store_true",
                        help="one OS process per module and for the plant also on virtual "
                             "(always so on other interfaces)")
    add_rate_arguments(parser, trigger="sensor")
    parser.add_argument("--margin", type=float, default=DEFAULT_MARGIN,
                        help="calibration: the parts may use 1/MARGIN of the wall time they "
                             f"get (default {DEFAULT_MARGIN:g})")
    parser.add_argument("--calibrate-s", type=float, default=DEFAULT_SECONDS,
                        help="calibration: arm seconds to measure (default "
                             f"{DEFAULT_SECONDS:g})")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_arm_arguments(parser)
    add_time_scale_argument(parser, auto=True)
    parser.add_argument("--duration", type=float,
                        help="seconds after the nodes are up (arm time: wall clock / time scale)")
    parser.add_argument("--loss", type=float, help="live i.i.d. loss of every node's received "
                        "arm-bus frames, 0..1 (hil_sim.runtime.livefaults)")
    parser.add_argument("--latency-ms", type=float, help="live added receive latency [ms]")
    parser.add_argument("--jitter-ms", type=float, help="latency jitter +- [ms]")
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


def launch_options(args: argparse.Namespace, **extra) -> LaunchOptions:
    """LaunchOptions from the parsed arm arguments (and ``extra`` fields)."""
    interface, channel, io, options = bus_spec(args)
    return LaunchOptions(interface=interface, channel=channel, io_channel=io,
                         bus_options=options, bitrate=args.bitrate, processes=args.processes,
                         kinematic_hz=args.kinematic_hz, dynamic_hz=args.dynamic_hz,
                         plant_dt_ms=args.plant_dt_ms, timeout_cycles=args.timeout_cycles,
                         trigger=args.trigger, margin=args.margin,
                         calibrate_s=args.calibrate_s, **extra)


def run(args: argparse.Namespace) -> int:
    path, cfg = scenario_config(args)
    opts = launch_options(args, time_scale=args.time_scale, ready_timeout_s=args.ready_timeout,
                          stop_timeout_s=args.stop_timeout,
                          kill=[_event(e, "kill") for e in args.kill],
                          restart=[_event(e, "restart") for e in args.restart])
    out = Path(args.out)
    launch = Launch(cfg, opts, out)
    if launch.calibration is not None:
        print(launch.calibration.line(), flush=True)
    try:
        result = launch.run()
    except RuntimeError as exc:
        print(f"softarm launch: {exc}")
        return 1
    summary = summarize(result)
    summary["scenario"] = str(path)
    summary["logs"] = [str(out / f"arm{s}") for s in (".log", ".blf", ".asc")]
    summary["runtime"] = {
        "interface": opts.interface, "channel": opts.channel, "io_channel": opts.io_channel,
        "processes": launch.processes, "kinematic_hz": args.kinematic_hz,
        "dynamic_hz": args.dynamic_hz, "plant_dt_ms": args.plant_dt_ms,
        "time_scale": opts.time_scale, "calibration": launch.calibration and
        launch.calibration.to_json(), "executor": launch.executor_stats(),
        "t0_unix": launch.t0_unix, "events": launch.events, "loops": result.loop_stats,
        "missed_fraction": missed_fractions(result.loop_stats)}
    if not args.no_figures:
        from hil_sim.figures import write_figures

        summary["figures"] = [str(p) for p in write_figures(result, out)]
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(table(summary))
    for name, s in result.loop_stats.items():
        for loop, v in s["loops"].items():
            print(f"  {name} {loop:9s} jitter p50/p99/max {v['jitter_p50_us']:.0f}/"
                  f"{v['jitter_p99_us']:.0f}/{v['jitter_max_us']:.0f} us, "
                  f"overruns {v['overruns']}, missed {v['missed']} of {v['deadlines']} "
                  f"deadlines")
    behind = {k: v for k, v in summary["runtime"]["missed_fraction"].items()
              if v > MAX_MISSED_FRACTION}
    if behind:
        print(f"softarm launch: fell behind at time scale {opts.time_scale:g}: missed "
              + ", ".join(f"{k} {v:.1%}" for k, v in behind.items())
              + f" of their deadlines (more than {MAX_MISSED_FRACTION:.0%}; try "
              "--time-scale auto)")
    print(f"wrote {out / 'summary.json'}, 3 bus logs" + ("" if args.no_figures else ", figures"))
    return 0 if result.final_error < args.tolerance_mm * 1e-3 else 1


def _event(text: str, name: str) -> tuple[int, float]:
    module, sep, t = text.partition("@")
    try:
        return int(module), float(t)
    except ValueError:
        raise ValueError(f"{name}: expected MODULE@SECONDS (e.g. 2@5.0), got {text!r}") from None
