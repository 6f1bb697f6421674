"""``softarm budget --dbc DBC --modules N``: static bus load and CAN schedulability analysis.

Prints the worst-case response time of every periodic frame (Davis, Burns, Bril, Lukkien 2007),
the expected and worst-case bus load, and the largest module count and kinematic rate that stay
schedulable under the load ceiling. Exit codes: 0 schedulable and under the ceiling, 1 not,
2 bad options or DBC.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from hil_sim.cli.dbc_options import add_dbc_arguments, bitrates
from hil_sim.outputs import check_file_out
from host.bus import dbc_spec, static_budget


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``softarm budget``."""
    add_dbc_arguments(parser, "DBC file of the bus")
    parser.add_argument("--modules", type=int, required=True, help="number of modules N")
    parser.add_argument(
        "--rates",
        nargs="+",
        metavar="PATTERN=HZ",
        help="rate overrides: 'kinematic=HZ' (the DBC's fastest frames) or a "
        "frame-name glob, e.g. 'ModuleStatus_*=20'",
    )
    parser.add_argument(
        "--load-ceiling",
        type=float,
        default=0.8,
        help="worst-case load ceiling, fraction of 1; default 0.8",
    )
    parser.add_argument(
        "--jitter-ms", type=float, default=0.0, help="queuing jitter of every frame [ms], default 0"
    )
    parser.add_argument(
        "--no-search", action="store_true", help="skip the largest-N and largest-rate searches"
    )
    parser.add_argument("--json", dest="json_out", help="write the results as JSON here")


def run(args: argparse.Namespace) -> int:
    """Analyse, print the table, return 0 when schedulable under the ceiling."""
    try:
        spec = dbc_spec.load(args.dbc)
    except dbc_spec.DbcError as exc:
        print(f"softarm budget: error: {exc}", file=sys.stderr)
        return 2
    if not (math.isfinite(args.jitter_ms) and args.jitter_ms >= 0):
        raise ValueError(f"--jitter-ms: must be a finite number >= 0, got {args.jitter_ms}")
    if args.json_out:
        check_file_out(Path(args.json_out), "--json")
    bitrate, data_bitrate = bitrates(args, spec)
    config = static_budget.Config(
        modules=args.modules,
        rates=dbc_spec.parse_rates(args.rates),
        bitrate=bitrate,
        data_bitrate=data_bitrate,
        jitter_s=args.jitter_ms / 1000,
        load_ceiling=args.load_ceiling,
    )
    verdict = static_budget.budget(spec, config)
    out: dict[str, Any] = {
        "dbc": spec.path,
        "modules": args.modules,
        "bitrate": bitrate,
        "data_bitrate": data_bitrate,
        "load_ceiling": args.load_ceiling,
        "expected_load": verdict.expected_load,
        "worst_case_load": verdict.worst_case_load,
        "schedulable": all(r.schedulable for r in verdict.results),
        "ok": verdict.ok,
        "frames": [
            {
                "name": r.flow.name,
                "can_id": r.flow.can_id,
                "sender": r.flow.sender,
                "bytes": r.flow.n_bytes,
                "period_s": float(r.flow.period),
                "transmission_s": r.transmission_time,
                "blocking_s": r.blocking,
                "busy_period_s": r.busy_period,
                "instances": r.instances,
                "response_s": r.response_time,
                "deadline_s": r.deadline,
                "schedulable": r.schedulable,
            }
            for r in verdict.results
        ],
    }
    print(_table(out))
    if not args.no_search:
        out["largest_modules"] = static_budget.largest_modules(spec, config)
        out["dbc_modules"] = spec.modules
        out["largest_kinematic_hz"] = static_budget.largest_kinematic_rate(spec, config)
        n = out["largest_modules"]
        n_text = (
            "none" if n is None else (f">= {n} (the DBC's limit)" if n == spec.modules else str(n))
        )
        print(
            f"largest N at these rates: {n_text}; largest kinematic rate with N = "
            f"{args.modules}: {out['largest_kinematic_hz']} Hz "
            f"(ceiling {args.load_ceiling * 100:g} %)"
        )
    if args.json_out:
        Path(args.json_out).write_text(json.dumps(out, indent=1) + "\n")
    if not verdict.ok:
        late = [r.flow.name for r in verdict.results if not r.schedulable]
        if late:
            print(f"softarm budget: unschedulable: {', '.join(late)}", file=sys.stderr)
        if verdict.worst_case_load > args.load_ceiling:
            print(
                f"softarm budget: worst-case load {verdict.worst_case_load * 100:.2f} % above "
                f"the ceiling {args.load_ceiling * 100:g} %",
                file=sys.stderr,
            )
        return 1
    return 0


def _table(out: dict[str, Any]) -> str:
    head = (
        f"{'ID':<7}{'frame':<22}{'sender':<12}{'bytes':>5}{'T ms':>8}{'C us':>8}"
        f"{'B us':>8}{'busy us':>10}{'Q':>4}{'R us':>10}{'D ms':>8}  ok"
    )
    lines = [head, "-" * len(head)]
    for f in out["frames"]:
        lines.append(
            f"0x{f['can_id']:03X}  {f['name'][:21]:<22}{f['sender'][:11]:<12}{f['bytes']:>5}"
            f"{f['period_s'] * 1e3:>8.3f}{f['transmission_s'] * 1e6:>8.1f}"
            f"{f['blocking_s'] * 1e6:>8.1f}{f['busy_period_s'] * 1e6:>10.1f}{f['instances']:>4}"
            f"{f['response_s'] * 1e6:>10.1f}{f['deadline_s'] * 1e3:>8.3f}  "
            f"{'yes' if f['schedulable'] else 'NO'}"
        )
    lines.append(
        f"modules {out['modules']}, {out['bitrate'] / 1e3:g} kbit/s"
        + (f" / {out['data_bitrate'] / 1e3:g} kbit/s data" if out["data_bitrate"] else "")
        + f": expected load {out['expected_load'] * 100:.2f} %, worst case "
        f"{out['worst_case_load'] * 100:.2f} %, "
        f"{'schedulable' if out['schedulable'] else 'NOT schedulable'}"
    )
    return "\n".join(lines)
