"""The ``softarm`` command line: one module per subcommand (the cantools layout).

Each subcommand module defines ``add_arguments(parser)`` and ``run(args) -> int``. Modules are
imported only when their subcommand is chosen, so a broken optional tool never breaks the rest.
Exit codes: 0 success, 1 a check failed (or the arm missed its target), 2 bad input
(options, files), 3 what the command measured cannot be trusted (``softarm launch``: the run
fell behind its rates, one line names a --time-scale that would hold; ``softarm report``: the
log is truncated or malformed), 130 interrupted (Ctrl-C: one line, the run's files closed; see
hil_sim/outputs.py for where they go). Any other exception is a bug and keeps its traceback.
Bad input is reported as a ValueError across the code; ``SOFTARM_TRACEBACK=1`` shows the
traceback of one, for a ValueError that comes from a bug rather than from the input.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

#: subcommand name -> (module path, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "run": ("hil_sim.cli.run", "closed loop in simulated time: firmware, plant, modelled CAN bus"),
    "demo": ("hil_sim.cli.demo", "kinematic-only demo: N firmware agents, ideal communication"),
    "dbc": ("hil_sim.cli.dbc", "regenerate or --check the DBC files and docs/protocol.md"),
    "report": ("hil_sim.cli.report", "check a bus log's periods, E2E, load and budgets"),
    "log": ("hil_sim.cli.log", "record any python-can bus into .log, .asc and .blf files"),
    "budget": ("hil_sim.cli.budget", "static bus load and CAN schedulability of a DBC"),
    "node": ("hil_sim.cli.node", "one module's firmware in wall-clock time on a python-can bus"),
    "plant": ("hil_sim.cli.plant", "the plant and tip tracker in real time on python-can buses"),
    "launch": ("hil_sim.cli.launch", "the whole arm in wall-clock time on python-can buses"),
    "calibrate": ("hil_sim.cli.calibrate", "the --time-scale at which launch holds its rates "
                  "on this machine now"),
    "image": ("hil_sim.cli.image", "one module's firmware image (config, tables, boot state) "
              "as C for a microcontroller port"),
}


#: exit code of a run ended by Ctrl-C (128 + SIGINT, as a shell reports it)
EXIT_INTERRUPTED = 130


class UsageError(Exception):
    """Raised by a subcommand for bad input; printed as one line, exit code 2."""


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; only the chosen subcommand's module is imported (and its options added)."""
    parser = argparse.ArgumentParser(prog="softarm", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module_path, help_text) in SUBCOMMANDS.items():
        sub_parser = sub.add_parser(name, help=help_text, description=help_text)
        if name == command:
            importlib.import_module(module_path).add_arguments(sub_parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    command = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(command if command in SUBCOMMANDS else None)
    args = parser.parse_args(argv)
    module = importlib.import_module(SUBCOMMANDS[args.command][0])
    try:
        return int(module.run(args))
    except (UsageError, ValueError) as exc:
        if os.environ.get("SOFTARM_TRACEBACK"):
            raise  # a ValueError of a bug, not of the input: its traceback
        print(f"softarm {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"softarm {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
