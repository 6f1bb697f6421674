"""The options ``softarm report`` and ``softarm budget`` share: the DBC file and the bitrates.

A bitrate not given on the command line is the DBC's (``BusSpec.bitrate`` from its Baudrate
attribute, else 1 Mbit/s; the data bitrate from BaudrateCANFD, else none).
"""

from __future__ import annotations

import argparse

from host.bus.dbc_spec import BusSpec

#: the arbitration bitrate when neither the command line nor the DBC gives one [bit/s]
DEFAULT_BITRATE: int = 1_000_000


def add_dbc_arguments(parser: argparse.ArgumentParser, dbc_help: str) -> None:
    """``--dbc`` (required) and ``--bitrate`` / ``--data-bitrate`` [bit/s]."""
    parser.add_argument("--dbc", required=True, help=dbc_help)
    parser.add_argument("--bitrate", type=float, default=None,
                        help="(arbitration) bitrate [bit/s]; default the DBC's Baudrate, "
                             f"else {DEFAULT_BITRATE}")
    parser.add_argument("--data-bitrate", type=float, default=None,
                        help="CAN FD data-phase bitrate [bit/s] (frames with CANFD_BRS); "
                             "default the DBC's BaudrateCANFD")


def bitrates(args: argparse.Namespace, spec: BusSpec) -> tuple[float, float | None]:
    """(bitrate, data bitrate) [bit/s]: the command line's, else the DBC's."""
    bitrate = args.bitrate if args.bitrate is not None else (spec.bitrate or DEFAULT_BITRATE)
    data_bitrate = args.data_bitrate if args.data_bitrate is not None else spec.data_bitrate
    return bitrate, data_bitrate
