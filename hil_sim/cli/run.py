"""``softarm run [SCENARIO] [options]``: the whole arm in the loop in simulated time."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from firmware.commands import GRAPH_NAMES, LAW_NAMES, STRATEGY_NAMES
from firmware.node import DYNAMIC_LAWS
from hil_sim.closed_loop import ClosedLoop, LoopConfig, LoopResult, RunInterrupted
from hil_sim.firmwares import FIRMWARES, fast_firmware
from hil_sim.outputs import interrupted_path, staged_output
from hil_sim.scenario import config_from_tables, read_scenario
from hil_sim.summary import summarize, table
from host.plant.kernels import KERNELS

DEFAULT_SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "paper_3_consensus.toml"
#: ``softarm run``'s own choices where neither the command line nor the scenario makes them:
#: the fast path, C firmware and C plant kernel (each falls back to its Python twin with a
#: one-line notice where C cannot be built here; under CI=true the build error stops the run)
FAST_PATH = {"firmware": fast_firmware, "plant_kernel": "c"}


def add_scenario_arguments(parser: argparse.ArgumentParser,
                           firmware_help: str = "module firmware: the Python reference "
                           "(default) or its C twin",
                           kernel_help: str = "plant physics: the numpy reference (default) "
                           "or the C kernel") -> None:
    """The scenario file and the arm options that override it (read by scenario_config);
    shared by ``softarm run``, ``launch`` and ``calibrate``."""
    parser.add_argument("scenario", nargs="?", default=None,
                        help="scenario TOML (default: the paper's 3-module Consensus case)")
    parser.add_argument("--modules", type=int, help="number of modules N")
    parser.add_argument("--strategy", choices=STRATEGY_NAMES,
                        help="shape strategy (default: the scenario's)")
    parser.add_argument("--graph", choices=GRAPH_NAMES,
                        help="communication graph of the consensus laws")
    parser.add_argument("--law", choices=LAW_NAMES,
                        help="leader law: this project's default or the paper's as printed")
    parser.add_argument("--firmware", choices=FIRMWARES, help=firmware_help)
    parser.add_argument("--plant-kernel", choices=KERNELS, help=kernel_help)
    parser.add_argument("--dynamic-law", choices=DYNAMIC_LAWS,
                        help="the modules' dynamic law: eq14, the paper's (default), or "
                        "gravity, the gravity-compensated law for long arms (Python firmware; "
                        "docs/dynamic_control.md)")
    parser.add_argument("--target", help="tip target x,y,z in {S_0} [m]")
    parser.add_argument("--seed", type=int,
                        help="seed of the plant's sensor noise and the bus faults")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_arguments(parser, "module firmware: the C twin of the Python reference "
                           "(default; the Python one, with a notice, where C cannot be built)",
                           "plant physics: the C kernel (default; numpy, with a notice, where "
                           "C cannot be built) or the numpy reference")
    parser.add_argument("--duration", type=float, help="simulated seconds")
    parser.add_argument("--loss", type=float, help="i.i.d. frame loss per receiver, 0..1")
    parser.add_argument("--latency-ms", type=float, help="added arm-bus latency [ms]")
    parser.add_argument("--jitter-ms", type=float, help="latency jitter +- [ms]")
    parser.add_argument("--bitrate", type=int, help="arm bus bitrate [bit/s]")
    parser.add_argument("--out", default="out/run", help="output folder (default out/run)")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def scenario_config(args: argparse.Namespace, defaults: dict | None = None,
                    **extra) -> tuple[Path, LoopConfig]:
    """The scenario file (or the default one) with the command line's common overrides
    (modules, strategy, graph, law, target, duration, seed, loss, latency, jitter: those the
    command has) and extra; ``defaults`` are the command's own choices (a callable value is
    called) where neither the command line nor the scenario's [run] table sets the key."""
    path = Path(args.scenario) if args.scenario else DEFAULT_SCENARIO
    tables = read_scenario(path)
    names = {"modules": "modules", "strategy": "strategy", "graph": "graph", "law": "law",
             "target": "target", "duration_s": "duration", "seed": "seed", "loss": "loss",
             "latency_ms": "latency_ms", "jitter_ms": "jitter_ms", "firmware": "firmware",
             "plant_kernel": "plant_kernel", "dynamic_law": "dynamic_law"}
    overrides = {key: getattr(args, name, None) for key, name in names.items()} | extra
    file_run = tables.get("run")
    file_run = file_run if isinstance(file_run, dict) else {}
    for key, value in (defaults or {}).items():
        if overrides.get(key) is None and key not in file_run:
            overrides[key] = value() if callable(value) else value
    options = {key: "--" + name.replace("_", "-") for key, name in names.items()}
    return path, config_from_tables(tables, path.name, overrides, options)


def run(args: argparse.Namespace) -> int:
    """Validate, run, write OUT (through a staging folder); 0 if the tip ends within 1 mm."""
    path, cfg = scenario_config(args, FAST_PATH, bitrate=args.bitrate)
    out = Path(args.out)
    from host.bus.logger import BusLogger

    with staged_output(out) as stage:
        names = ("arm.log", "arm.blf", "arm.asc")
        logger = BusLogger(None, [stage / n for n in names], quiet=True, channel_map={"arm": 0})
        progress = None if args.quiet else _progress_bar(cfg.duration_s)
        try:
            result = ClosedLoop(cfg, tap=logger.handle).run(progress)
        except RunInterrupted as stop:
            logger.close()
            summary = _summary(stop.result, path, interrupted_path(out), names,
                               interrupted=True)
            (stage / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
            raise
        finally:
            logger.close()
            if progress is not None:
                print(file=sys.stderr)
        summary = _summary(result, path, out, names)
        if not args.no_figures:
            from hil_sim.figures import write_figures

            summary["figures"] = [str(out / p.name) for p in write_figures(result, stage)]
        (stage / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(table(summary))
    print(f"wrote {out / 'summary.json'}, {len(names)} bus logs"
          + ("" if args.no_figures else ", figures"))
    return 0 if result.final_error < 1e-3 else 1


def _summary(result: LoopResult, scenario: Path, out: Path, logs: tuple[str, ...],
             interrupted: bool = False) -> dict:
    """summary.json of a run whose files end up in ``out``; an interrupted run says so and
    how far it got (``arm_time_s``)."""
    summary = summarize(result) if len(result.t) else {"duration_s": result.config.duration_s}
    summary["scenario"] = str(scenario)
    summary["logs"] = [str(out / name) for name in logs]
    if interrupted:
        summary["interrupted"] = True
        summary["arm_time_s"] = float(result.t[-1]) if len(result.t) else 0.0
    return summary


def _progress_bar(duration_s: float):
    width = 30

    def show(t_s: float, err_m: float) -> None:
        done = min(1.0, t_s / duration_s)
        bar = "#" * int(done * width) + "-" * (width - int(done * width))
        err = "" if math.isnan(err_m) else f"tip error {err_m * 1e3:9.3f} mm"
        print(f"\r[{bar}] {t_s:6.1f}/{duration_s:.1f} s  {err}", end="", file=sys.stderr,
              flush=True)

    return show
