"""``softarm log OUT...``: record any python-can bus into candump .log, .asc and .blf files.

The bus logger of host/bus/logger.py on a bus that python-can opens (``--interface``,
``--channel``); a progress line with frames, rate and load on stderr; Ctrl-C stops it cleanly
(the files are closed and complete). Exit 2 if the bus cannot be opened or an output is bad.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from hil_sim.cli import UsageError
from hil_sim.cli.option_checks import BITRATE, check_options
from hil_sim.outputs import check_file_out
from hil_sim.run_schema import Number
from host.bus.logger import SUFFIXES, BusLogger


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``softarm log``."""
    parser.add_argument("out", nargs="+",
                        help=f"output files, the format by suffix: {', '.join(SUFFIXES)}")
    parser.add_argument("--interface", default="socketcan",
                        help="python-can interface (default socketcan)")
    parser.add_argument("--channel", default="vcan0", help="python-can channel (default vcan0)")
    parser.add_argument("--bitrate", type=float, default=1_000_000,
                        help="arbitration bitrate [bit/s] for the load figure, and the bus's if "
                             "the interface sets one (default 1000000)")
    parser.add_argument("--data-bitrate", type=float, default=None,
                        help="CAN FD data-phase bitrate [bit/s] (load of FD frames with BRS)")
    parser.add_argument("--fd", action="store_true", help="open the bus in CAN FD mode")
    parser.add_argument("--duration", type=float, default=None,
                        help="seconds to log (default: until Ctrl-C)")
    parser.add_argument("--max-frames", type=int, default=None,
                        help="stop after this many frames")


def run(args: argparse.Namespace) -> int:
    """Open the bus, log until a limit or Ctrl-C, print the final counts; 0, or 2 on bad input."""
    import can

    check_options(args, {"bitrate": BITRATE, "data_bitrate": BITRATE,
                         "duration": Number(1e-3, 1e9, unit="s"),
                         "max_frames": Number(1, 10**12, integer=True)})
    for out in args.out:
        check_file_out(Path(out), "out")
    try:
        bus = can.Bus(interface=args.interface, channel=args.channel, fd=args.fd,
                      bitrate=int(args.bitrate))
    except Exception as exc:  # python-can raises interface-specific errors
        raise UsageError(f"cannot open {args.interface}:{args.channel}: {exc}") from None
    try:
        with BusLogger(bus, args.out, bitrate=args.bitrate,
                       data_bitrate=args.data_bitrate) as logger:
            try:
                counters = logger.run(args.duration, args.max_frames)
            except KeyboardInterrupt:
                counters = logger.counters
    finally:
        bus.shutdown()
    print(f"logged {counters.frames} frames ({counters.error_frames} error frames) "
          f"to {', '.join(args.out)}")
    return 0
