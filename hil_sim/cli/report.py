"""``softarm report LOG --dbc DBC``: check a bus log's timing, E2E, load and budgets.

Exit codes: 0 all checks passed; 1 a check failed (each failed check is named on stderr);
2 bad options, DBC or budget file; 3 unreadable log: missing, unknown suffix, not parsable,
truncated (a .blf shorter than its header declares or with an object past its end, an .asc
without its closing "End TriggerBlock", a .log whose last line has no line end) or with a
malformed line (one that is not a frame, comment or header line of its format); 4 DBC mismatch
(identifiers in the log that the DBC does not define); 5 empty log. A bad log is one line on
stderr, "softarm report: error: log: FILE[:LINE]: problem", never a partial report.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from hil_sim.cli.dbc_options import add_dbc_arguments, bitrates
from hil_sim.cli.option_checks import BITRATE, LATENCY_MS, check_options
from hil_sim.outputs import check_file_out, check_out
from hil_sim.run_schema import Number
from host.bus import dbc_spec, log_analysis
from host.bus.log_reader import LogError, normalise_channel, read_log


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``softarm report``."""
    parser.epilog = __doc__.split("\n\n", 1)[1]
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("log", help="candump -l .log, .asc or .blf file")
    add_dbc_arguments(parser, "DBC file describing the bus")
    parser.add_argument("--budget", help="TOML budget file (bus ceilings, per-node limits)")
    parser.add_argument("--json", dest="json_out", help="write the full report as JSON here")
    parser.add_argument("--plots", help="write PNG plots into this directory (needs matplotlib)")
    parser.add_argument(
        "--gap-tolerance",
        type=float,
        default=0.5,
        help="an interval > (1 + this) x cycle time is a gap; default 0.5",
    )
    parser.add_argument(
        "--period-tolerance",
        type=float,
        default=0.02,
        help="allowed relative error of the mean period; default 0.02",
    )
    parser.add_argument(
        "--window-ms", type=float, default=100.0, help="bus load window [ms], default 100"
    )
    parser.add_argument("--channel", help="analyse only this channel (e.g. 0 or can0)")
    parser.add_argument(
        "--tx-channel", help="channel holding transmit-request entries (for latency)"
    )
    parser.add_argument(
        "--jitter-ms",
        type=float,
        default=0.0,
        help="queuing jitter assumed for the latency bound [ms], default 0",
    )
    parser.add_argument(
        "--allow-unknown",
        action="store_true",
        help="unknown identifiers fail the 'unknown_id' check instead of exit 4",
    )
    parser.add_argument(
        "--ignore",
        action="append",
        default=[],
        metavar="CHECK",
        help=f"do not fail on this check (repeatable): {', '.join(log_analysis.CHECKS)}",
    )
    parser.add_argument("--quiet", action="store_true", help="print only the failed checks")


def run(args: argparse.Namespace) -> int:
    """Read, analyse, print; return the exit code."""
    try:
        spec = dbc_spec.load(args.dbc)
    except dbc_spec.DbcError as exc:
        print(f"softarm report: error: {exc}", file=sys.stderr)
        return log_analysis.EXIT_BAD_INPUT
    check_options(args, {"bitrate": BITRATE, "data_bitrate": BITRATE,
                         "jitter_ms": LATENCY_MS, "window_ms": Number(0.01, 3_600_000, unit="ms"),
                         "gap_tolerance": Number(0, 1000), "period_tolerance": Number(0, 1)})
    if args.json_out:
        check_file_out(Path(args.json_out), "--json")
    if args.plots:
        check_out(Path(args.plots), "--plots")
    budget = log_analysis.load_budget(args.budget) if args.budget else None
    ignore = frozenset(c for item in args.ignore for c in item.split(",") if c)
    bitrate, data_bitrate = bitrates(args, spec)
    options = log_analysis.Options(
        bitrate=bitrate,
        data_bitrate=data_bitrate,
        gap_tolerance=args.gap_tolerance,
        period_tolerance=args.period_tolerance,
        window_s=args.window_ms / 1000,
        allow_unknown=args.allow_unknown,
        tx_channel=None if args.tx_channel is None else normalise_channel(args.tx_channel),
        channel=None if args.channel is None else normalise_channel(args.channel),
        jitter_s=args.jitter_ms / 1000,
        budget=budget,
        ignore=ignore,
    )
    try:
        log = read_log(args.log)
        report = log_analysis.analyse(log, spec, options)
    except (LogError, log_analysis.DbcMismatch) as exc:
        print(f"softarm report: error: {exc}", file=sys.stderr)
        return exc.exit_code
    if args.json_out:
        Path(args.json_out).write_text(json.dumps(report, indent=1) + "\n")
    if args.plots:
        log_analysis.write_plots(report, args.plots)
    text = log_analysis.text_table(report)
    if args.quiet:
        text = "\n".join(line for line in text.splitlines() if line.startswith("FAILED"))
    if text:
        print(text)
    for check in report["failed"]:
        print(f"softarm report: check failed: {check}", file=sys.stderr)
    return log_analysis.EXIT_CHECK_FAILED if report["failed"] else log_analysis.EXIT_OK
