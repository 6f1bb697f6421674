"""``softarm launch [SCENARIO] --interface IF --channel CH --duration S --out DIR ...``: the
whole arm in wall-clock time on real python-can buses (see hil_sim/runtime/launch.py).

The options are checked and ``--time-scale auto`` calibrated first; then the run writes into
a staging folder beside DIR that replaces DIR when it completes (hil_sim/outputs.py). Its
summary.json says what the run really did (``runtime``: the arm time each part reached,
skipped and late periods, the realtime factor from them; docs/runtime.md).

Exit codes: 0 the run held its rates and the final tip error is below ``--tolerance-mm``;
1 the tip error is not (or the launch failed: its parts did not come up or wrote nothing;
DIR is left as it was); 2 bad input (one line naming the option, nothing run); 3 the run
fell behind (a part reached less than 99 % of the arm time, or missed more than 5 % of a
loop's deadlines: one line on stderr naming a ``--time-scale`` that would hold; this comes
before the tolerance, whose check means nothing then); 130 interrupted (Ctrl-C: the parts
stopped and the logs closed, summary.json with ``"interrupted": true``, all in
DIR.interrupted; DIR is left as it was).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any, NoReturn

from hil_sim.cli.option_checks import DURATION, LATENCY_MS, RATES, check_options
from hil_sim.cli.run import add_scenario_arguments, scenario_config
from hil_sim.closed_loop import LoopConfig, LoopResult, TopologyEvent
from hil_sim.outputs import check_out, interrupted_path, staged_output
from hil_sim.run_schema import Number
from hil_sim.runtime.calibrate import DEFAULT_MARGIN, DEFAULT_SECONDS
from hil_sim.runtime.launch import Launch, LaunchOptions, missed_fractions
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
    parser.add_argument("--add-module", action="append", type=float, default=[], metavar="T",
                        help="bolt a module onto the tip at arm time T [s] (repeatable; with "
                             "the scenario's [[events]]; Python firmware)")
    parser.add_argument("--remove-module", action="append", type=float, default=[],
                        metavar="T", help="take the tip module off at arm time T [s] "
                                          "(repeatable)")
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


#: exit code of a run that fell behind (docs/runtime.md)
EXIT_FELL_BEHIND = 3


def run(args: argparse.Namespace) -> int:
    check_options(args, RATES | {"duration": DURATION, "ready_timeout": Number(0.1, 3600),
                                 "tolerance_mm": Number(0, 10_000, unit="mm"),
                                 "latency_ms": LATENCY_MS, "jitter_ms": LATENCY_MS})
    path, cfg = scenario_config(args)
    cfg = with_topology_events(cfg, args.add_module, args.remove_module)
    opts = launch_options(args, time_scale=args.time_scale, ready_timeout_s=args.ready_timeout,
                          stop_timeout_s=args.stop_timeout,
                          kill=[_event(e, "kill") for e in args.kill],
                          restart=[_event(e, "restart") for e in args.restart])
    out = Path(args.out)
    check_out(out)
    launch = Launch(cfg, opts)
    if launch.calibration is not None:
        print(launch.calibration.line(), flush=True)
    try:
        with staged_output(out) as stage:
            return _run(launch, args, str(path), out, stage)
    except RuntimeError as exc:
        print(f"softarm launch: {exc}")
        return 1


def _run(launch: Launch, args: argparse.Namespace, scenario: str, out: Path,
         stage: Path) -> int:
    """Run ``launch`` into ``stage`` (what becomes ``out``), write its summary there and
    return the exit code; KeyboardInterrupt (after writing the summary) if interrupted."""
    try:
        result = launch.run(stage)
    except RuntimeError as exc:
        if not launch.interrupted:
            raise
        _write(stage, {"interrupted": True, "error": str(exc), "scenario": scenario,
                       "runtime": _runtime(launch, args)})
        raise KeyboardInterrupt from None
    timing = launch.timing(result.loop_stats)
    summary = summarize(result)
    summary["realtime_factor"] = timing["realtime_factor"]
    summary["interrupted"] = False
    summary["scenario"] = scenario
    summary["logs"] = [str(out / f"arm{s}") for s in (".log", ".blf", ".asc")]
    summary["runtime"] = _runtime(launch, args, result) | timing
    if launch.interrupted:
        _interrupted(summary, out, stage)
    if not args.no_figures:
        from hil_sim.figures import write_figures

        try:
            summary["figures"] = [str(out / p.name) for p in write_figures(result, stage)]
        except KeyboardInterrupt:  # after the run: its files are complete, its figures not
            _interrupted(summary, out, stage)
    _write(stage, summary)
    print(table(summary))
    for name, s in result.loop_stats.items():
        for loop, v in s["loops"].items():
            print(f"  {name} {loop:9s} jitter p50/p99/max {v['jitter_p50_us']:.0f}/"
                  f"{v['jitter_p99_us']:.0f}/{v['jitter_max_us']:.0f} us, "
                  f"overruns {v['overruns']}, missed {v['missed']} of {v['deadlines']} "
                  f"deadlines")
    print(f"wrote {out / 'summary.json'}, 3 bus logs" + ("" if args.no_figures else ", figures"))
    if timing["fell_behind"]:
        print(f"softarm launch: fell behind at time scale {launch.timebase.scale:g} (the arm "
              f"reached {timing['arm_s']:.2f} of {timing['window_s']:.2f} s: "
              + "; ".join(timing["behind"])
              + f"); try --time-scale {timing['suggested_time_scale']:g}", file=sys.stderr)
        return EXIT_FELL_BEHIND
    return 0 if result.final_error < args.tolerance_mm * 1e-3 else 1


def _runtime(launch: Launch, args: argparse.Namespace,
             result: LoopResult | None = None) -> dict[str, Any]:
    """summary.json's ``runtime`` but for the timing: the buses, rates, scale, calibration,
    executor, events, and (with a result) every loop's statistics and missed fractions."""
    o = launch.opts
    runtime = {
        "interface": o.interface, "channel": o.channel, "io_channel": o.io_channel,
        "processes": launch.processes, "kinematic_hz": args.kinematic_hz,
        "dynamic_hz": args.dynamic_hz, "plant_dt_ms": args.plant_dt_ms,
        "time_scale": o.time_scale, "calibration": launch.calibration and
        launch.calibration.to_json(), "executor": launch.executor_stats(),
        "t0_unix": launch.t0_unix, "events": launch.events}
    if result is not None:
        runtime |= {"loops": result.loop_stats,
                    "missed_fraction": missed_fractions(result.loop_stats)}
    return runtime


def _interrupted(summary: dict[str, Any], out: Path, stage: Path) -> NoReturn:
    """Write ``summary`` of an interrupted run (its files go to OUT.interrupted) into
    ``stage``, then raise KeyboardInterrupt."""
    final = interrupted_path(out)
    summary["interrupted"] = True
    summary["logs"] = [str(final / Path(p).name) for p in summary["logs"]]
    _write(stage, summary)
    raise KeyboardInterrupt


def _write(folder: Path, summary: dict[str, Any]) -> None:
    (folder / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")


def with_topology_events(cfg: LoopConfig, add_s: list[float], remove_s: list[float]
                         ) -> LoopConfig:
    """``cfg`` with ``add_module`` events at ``add_s`` and ``remove_module`` events at
    ``remove_s`` [s] among its scenario's, in time order (LoopConfig.check names a bad one; a
    Formation's events need their references, so they come from a scenario's [[events]])."""
    if not add_s and not remove_s:
        return cfg
    if cfg.strategy == "formation":
        raise ValueError("add_module: a formation's topology events need the references of the "
                         "arm after each (p_ref): give them as a scenario's [[events]]")
    extra = [TopologyEvent(kind="add_module", t_s=t) for t in add_s] + \
        [TopologyEvent(kind="remove_module", t_s=t) for t in remove_s]
    events = sorted([*cfg.events, *extra], key=lambda ev: ev.t_s)
    out = replace(cfg, events=events)
    out.check()
    return out


def _event(text: str, name: str) -> tuple[int, float]:
    module, sep, t = text.partition("@")
    try:
        return int(module), float(t)
    except ValueError:
        raise ValueError(f"{name}: expected MODULE@SECONDS (e.g. 2@5.0), got {text!r}") from None
