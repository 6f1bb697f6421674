"""Reading CAN logs (candump ``-l`` .log, Vector .asc, .blf) into one normalised frame list.

python-can's ``LogReader`` does the parsing. Normalisation makes the three formats read back
identically: timestamps relative to the first entry, rounded to 1 us (the resolution of the
candump format); channels as text, a number for any channel that is or ends in a number
(``can0``, ``vcan0`` and ASC/BLF channel 0 all become ``"0"``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

#: log file suffixes and the python-can writer/reader used for them
LOG_SUFFIXES: tuple[str, ...] = (".log", ".asc", ".blf")



class LogError(Exception):
    """A log cannot be used; ``exit_code`` tells the CLI which kind of bad input it is."""

    exit_code: int = 3


class UnreadableLog(LogError):
    """Missing file, unknown format, or content python-can cannot parse (exit code 3)."""

    exit_code = 3


class EmptyLog(LogError):
    """The log holds no data frame (exit code 5)."""

    exit_code = 5


@dataclass(frozen=True)
class LoggedFrame:
    """One data frame of a log. ``t`` [s] from the first entry of the log."""

    t: float
    can_id: int
    extended: bool
    fd: bool
    brs: bool
    remote: bool
    dlc: int
    data: bytes
    rx: bool
    channel: str


@dataclass(frozen=True)
class Log:
    """A read log: its data frames in time order and the number of error frames."""

    path: str
    frames: list[LoggedFrame]
    error_frames: int
    start_timestamp: float


def normalise_channel(channel: object) -> str:
    """``0``, ``"can0"``, ``"vcan0"`` -> ``"0"`` (python-can's ``channel2int``); other names
    unchanged; None -> ``""``."""
    from can.util import channel2int  # runtime dependency, imported only when needed

    if channel is None:
        return ""
    number = channel2int(channel)
    return str(channel) if number is None else str(number)


def _has_asc_header(path: Path) -> bool:
    """True when an ASC file (whose frames python-can skips silently when unparsable) starts
    with its header; an empty file counts as a header-less empty log."""
    with open(path, errors="replace") as fh:
        lines = [line.strip().lower() for line in fh.readlines(4096) if line.strip()]
    return not lines or any(line.startswith(("date", "base")) for line in lines[:5])


def read_log(path: str | Path) -> Log:
    """Read a .log/.asc/.blf file; raises :class:`UnreadableLog` or :class:`EmptyLog`."""
    import can  # runtime dependency, imported only when a log is read

    p = Path(path)
    if p.suffix.lower() not in LOG_SUFFIXES:
        raise UnreadableLog(f"log: {p} is not a {'/'.join(LOG_SUFFIXES)} file")
    if not p.is_file():
        raise UnreadableLog(f"log: no such file: {p}")
    try:
        messages = list(can.LogReader(str(p)))
    except Exception as exc:  # python-can's readers raise ValueError, struct.error, ...
        raise UnreadableLog(f"log: cannot parse {p}: {type(exc).__name__}: {exc}") from exc
    if not messages:
        if p.suffix.lower() == ".asc" and not _has_asc_header(p):
            raise UnreadableLog(f"log: {p} is not an ASC file (no 'date'/'base' header)")
        raise EmptyLog(f"log: {p} holds no frames")
    t0_us = round(messages[0].timestamp * 1e6)
    frames: list[LoggedFrame] = []
    errors = 0
    for msg in messages:
        if msg.is_error_frame:
            errors += 1
            continue
        frames.append(
            LoggedFrame(
                t=(round(msg.timestamp * 1e6) - t0_us) / 1e6,
                can_id=int(msg.arbitration_id),
                extended=bool(msg.is_extended_id),
                fd=bool(msg.is_fd),
                brs=bool(msg.bitrate_switch),
                remote=bool(msg.is_remote_frame),
                dlc=int(msg.dlc),
                data=bytes(msg.data or b""),
                rx=bool(msg.is_rx),
                channel=normalise_channel(msg.channel),
            )
        )
    if not frames:
        raise EmptyLog(f"log: {p} holds no data frames ({errors} error frames)")
    frames.sort(key=lambda f: f.t)
    return Log(str(p), frames, errors, t0_us / 1e6)
