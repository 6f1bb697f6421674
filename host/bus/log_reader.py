"""Reading CAN logs (candump ``-l`` .log, Vector .asc, .blf) into one normalised frame list.

python-can's ``LogReader`` does the parsing. Normalisation makes the three formats read back
identically: timestamps relative to the first entry, rounded to 1 us (the resolution of the
candump format); channels as text, a number for any channel that is or ends in a number
(``can0``, ``vcan0`` and ASC/BLF channel 0 all become ``"0"``).

python-can's readers stop silently where a file is cut and skip lines they do not know, so each
file's structure is checked first; a file that fails is an error naming the file (and, for the
text formats, the line), never a partial read:

- .blf: the file header (``LOGG``, 144 bytes) and its object count and file size; each ``LOBJ``
  object must end within the file, each ``LOG_CONTAINER`` must decompress to the size it
  declares, and the objects inside the containers must add up to the header's count;
- .asc: a ``date``/``base`` header, ``End TriggerBlock`` as the last line (python-can's
  ``ASCWriter`` ends every file with it), and every line a CAN frame (classic, remote, error,
  CAN FD), a ``//`` comment or a header/trigger-block keyword line;
- .log: every line ``(timestamp) channel id#data`` (``id#R`` remote, ``id##<flags><data>``
  CAN FD, an optional ``R``/``T`` direction), the last one ended by a line end.
"""

from __future__ import annotations

import re
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from host.bus.bitlen import FD_LENGTHS

#: log file suffixes and the python-can writer/reader used for them
LOG_SUFFIXES: tuple[str, ...] = (".log", ".asc", ".blf")


class LogError(Exception):
    """A log cannot be used; ``exit_code`` tells the CLI which kind of bad input it is."""

    exit_code: int = 3


class UnreadableLog(LogError):
    """Missing file, unknown format, or content python-can cannot parse (exit code 3)."""

    exit_code = 3


class TruncatedLog(UnreadableLog):
    """The file ends before its content does (exit code 3): a BLF shorter than its header
    declares or with an object past its end, an ASC without its closing ``End TriggerBlock``,
    a candump log whose last line has no line end."""


class MalformedLog(UnreadableLog):
    """A line of a text log (.asc, .log) that is not part of its format (exit code 3)."""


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


# --- text formats -------------------------------------------------------------------------------


def _numbered_lines(p: Path) -> list[tuple[int, str]]:
    """(1-based line number, line with its line end) of each non-blank line of ``p``, split as
    python-can's text readers split (universal newlines); undecodable bytes become U+FFFD so
    that their line is the one named."""
    with open(p, encoding="utf-8", errors="replace") as fh:
        return [(n, line) for n, line in enumerate(fh, start=1) if line.strip()]


def _quote(line: str) -> str:
    """A log line for an error message: stripped, at most 40 characters, quoted."""
    text = line.strip()
    return repr(text if len(text) <= 40 else text[:37] + "...")


#: one candump ``-l`` line: ``(timestamp) channel id#data`` (3 hex digits standard, 8 extended;
#: 0..8 data bytes), ``id#R[len]`` remote, ``id##<flags><data>`` CAN FD; python-can's
#: ``CanutilsLogWriter`` appends a direction, ``R`` or ``T``
_CANDUMP_LINE = re.compile(
    r"\(\d+\.\d+\)\s+\S+\s+(?:[0-9A-F]{3}|[0-9A-F]{8})"
    r"(?:#(?:[0-9A-F]{2}){0,8}|#R\d?|##[0-9A-F](?P<fd>(?:[0-9A-F]{2})*))"
    r"(?:\s+[RT])?",
    re.IGNORECASE,
)


def _check_candump(p: Path) -> None:
    """Raise :class:`TruncatedLog` if the last line of the candump log ``p`` has no line end,
    :class:`MalformedLog` for a line that is not a candump frame."""
    lines = _numbered_lines(p)
    if lines and not lines[-1][1].endswith("\n"):
        n, line = lines[-1]
        raise TruncatedLog(
            f"log: {p}:{n}: truncated: the last line has no line end: {_quote(line)}"
        )
    for n, line in lines:
        match = _CANDUMP_LINE.fullmatch(line.strip())
        if match is None or (match["fd"] is not None and len(match["fd"]) // 2 not in FD_LENGTHS):
            raise MalformedLog(
                f"log: {p}:{n}: malformed line, expected '(timestamp) channel id#data': "
                f"{_quote(line)}"
            )


#: ASC lines that are not frames: header keywords, comments, trigger-block limits, the start
_ASC_KEYWORD_LINE = re.compile(
    r"date\s.*|base\s+(?:hex|dec)(?:\s.*)?|(?:no\s+)?internal\s+events\s+logged|//.*"
    r"|begin\s+triggerblock(?:\s.*)?|end\s+triggerblock|\d+\.\d+\s+start\s+of\s+measurement",
    re.IGNORECASE,
)
_ASC_END = re.compile(r"end\s+triggerblock", re.IGNORECASE)
_ASC_TIME = re.compile(r"\d+\.\d+")
#: the digits of an ASC number in its ``base`` (16 or 10)
_DIGITS: dict[int, re.Pattern[str]] = {16: re.compile(r"[0-9A-F]+", re.I), 10: re.compile(r"\d+")}


def _is_number(token: str, radix: int, maximum: int) -> bool:
    """True if ``token`` is a number 0..``maximum`` written in ``radix`` (16 or 10)."""
    return bool(_DIGITS[radix].fullmatch(token)) and int(token, radix) <= maximum


def _are_bytes(tokens: list[str], radix: int) -> bool:
    """True if every token is a data byte: two hex digits (base hex) or 0..255 (base dec)."""
    return all(_is_number(t, radix, 0xFF) and (radix == 10 or len(t) == 2) for t in tokens)


def _is_asc_id(token: str, radix: int) -> bool:
    """True for an ASC identifier: a number up to 29 bits, ``x`` appended when extended."""
    digits = token[:-1] if token.lower().endswith("x") else token
    return _is_number(digits, radix, 0x1FFFFFFF)


def _is_key_values(tokens: list[str]) -> bool:
    """True for the optional tail of a Vector classic frame line, ``Length = 272000 ...``."""
    return len(tokens) % 3 == 0 and all(tokens[k + 1] == "=" for k in range(0, len(tokens), 3))


def _asc_classic_ok(fields: list[str], radix: int) -> bool:
    """``fields`` after ``time channel``: ``ErrorFrame ...``, ``id Rx|Tx r [dlc]`` or
    ``id Rx|Tx d dlc <dlc bytes>``, then optional ``key = value`` pairs."""
    if fields[:1] and fields[0].lower() == "errorframe":
        return True
    if len(fields) < 3 or not _is_asc_id(fields[0], radix) or fields[1].lower() not in ("rx", "tx"):
        return False
    kind, rest = fields[2].lower(), fields[3:]
    if kind == "r":
        return _is_key_values(rest[1:] if rest and _is_number(rest[0], radix, 15) else rest)
    if kind != "d" or not rest or not _is_number(rest[0], radix, 15):
        return False
    n = min(8, FD_LENGTHS[int(rest[0], radix)])
    return len(rest) > n and _are_bytes(rest[1 : n + 1], radix) and _is_key_values(rest[n + 1 :])


def _asc_fd_ok(fields: list[str], radix: int) -> bool:
    """``fields`` after ``time CANFD``: ``channel Rx|Tx ErrorFrame ...`` or ``channel Rx|Tx id
    [name] brs esi dlc length <length bytes>``, then numeric fields (duration, flags, crc,
    bit timings)."""
    if len(fields) < 3 or not fields[0].isdigit() or fields[1].lower() not in ("rx", "tx"):
        return False
    if fields[2].lower() == "errorframe":
        return True
    rest = fields[3:]
    if rest and not rest[0].isdigit():  # the optional symbolic name
        rest = rest[1:]
    if len(rest) < 4 or not _is_asc_id(fields[2], radix) or not _is_number(rest[2], radix, 15):
        return False
    if rest[0] not in ("0", "1") or rest[1] not in ("0", "1") or not rest[3].isdigit():
        return False
    n = int(rest[3])
    tail = rest[4 + n :]
    return (
        n in (0, FD_LENGTHS[int(rest[2], radix)])
        and len(rest) >= 4 + n
        and _are_bytes(rest[4 : 4 + n], radix)
        and all(_DIGITS[16].fullmatch(t) for t in tail)
    )


def _asc_frame_ok(tokens: list[str], radix: int) -> bool:
    """True for an ASC CAN frame line split into whitespace tokens: ``time channel ...``
    (classic, remote, error frame) or ``time CANFD ...``."""
    if len(tokens) < 3 or not _ASC_TIME.fullmatch(tokens[0]):
        return False
    if tokens[1].upper() == "CANFD":
        return _asc_fd_ok(tokens[2:], radix)
    return tokens[1].isdigit() and _asc_classic_ok(tokens[2:], radix)


def _asc_radix(lines: list[tuple[int, str]]) -> int:
    """16 or 10: the number base of the ASC header's ``base hex|dec`` line (hex without one)."""
    for _, line in lines:
        words = line.lower().split()
        if words[0] == "base" and words[1:2] == ["dec"]:
            return 10
    return 16


def _check_asc(p: Path) -> None:
    """Raise :class:`UnreadableLog` if the ASC file ``p`` has no header, :class:`TruncatedLog`
    if it does not end with ``End TriggerBlock``, :class:`MalformedLog` for a line that is
    neither a frame, a comment nor a keyword line. An empty file passes (it is an empty log)."""
    lines = _numbered_lines(p)
    if not lines:
        return
    if not any(line.strip().lower().startswith(("date", "base")) for _, line in lines[:5]):
        raise UnreadableLog(f"log: {p} is not an ASC file (no 'date'/'base' header)")
    n, last = lines[-1]
    if not _ASC_END.fullmatch(last.strip()):
        raise TruncatedLog(
            f"log: {p}:{n}: truncated: the file ends without 'End TriggerBlock', last line "
            f"{_quote(last)}"
        )
    radix = _asc_radix(lines)
    for n, line in lines:
        text = line.strip()
        if not (_ASC_KEYWORD_LINE.fullmatch(text) or _asc_frame_ok(text.split(), radix)):
            raise MalformedLog(
                f"log: {p}:{n}: malformed line, neither a CAN frame, a comment nor a header "
                f"line: {_quote(line)}"
            )


# --- BLF ----------------------------------------------------------------------------------------


def _blf_header(p: Path, data: bytes) -> tuple[int, int, int]:
    """(header size [bytes], file size [bytes], object count) from the BLF file header of
    ``p``'s content ``data``."""
    from can.io.blf import FILE_HEADER_SIZE, FILE_HEADER_STRUCT

    if data[:4] != b"LOGG"[: len(data)]:
        raise UnreadableLog(f"log: {p}: cannot parse: not a BLF file (no 'LOGG' signature)")
    if len(data) < FILE_HEADER_STRUCT.size:
        raise TruncatedLog(
            f"log: {p}: truncated: {len(data)} bytes, shorter than a BLF file header "
            f"({FILE_HEADER_SIZE} bytes)"
        )
    fields = FILE_HEADER_STRUCT.unpack_from(data)
    return fields[1], fields[10], fields[12]


def _blf_top_objects(p: Path, data: bytes, pos: int) -> Iterator[tuple[int, int, bytes]]:
    """(offset [bytes], object type, object bytes) of each top-level ``LOBJ`` object of ``p``'s
    content ``data`` from byte ``pos`` on; each object is followed by (size % 4) padding bytes
    (python-can's BLFReader and BLFWriter)."""
    from can.io.blf import LOG_CONTAINER, OBJ_HEADER_BASE_STRUCT

    while pos < len(data):
        if len(data) - pos < OBJ_HEADER_BASE_STRUCT.size:
            raise TruncatedLog(
                f"log: {p}: truncated: the file ends in the object header at byte {pos}"
            )
        signature, _, _, size, obj_type = OBJ_HEADER_BASE_STRUCT.unpack_from(data, pos)
        if signature != b"LOBJ" or size < OBJ_HEADER_BASE_STRUCT.size:
            raise UnreadableLog(f"log: {p}: cannot parse: no BLF object (LOBJ) at byte {pos}")
        if pos + size > len(data):
            kind = "container" if obj_type == LOG_CONTAINER else f"object (type {obj_type})"
            raise TruncatedLog(
                f"log: {p}: truncated: the file ends at byte {len(data)}, inside the {kind} "
                f"of {size} bytes at byte {pos}"
            )
        yield pos, obj_type, data[pos : pos + size]
        pos += size + size % 4


def _blf_container_data(p: Path, pos: int, obj: bytes) -> bytes:
    """The uncompressed content of the ``LOG_CONTAINER`` object ``obj`` at byte ``pos`` of ``p``."""
    from can.io.blf import (
        LOG_CONTAINER_STRUCT,
        NO_COMPRESSION,
        OBJ_HEADER_BASE_STRUCT,
        ZLIB_DEFLATE,
    )

    where = f"log: {p}: cannot parse: the container at byte {pos}"
    head = OBJ_HEADER_BASE_STRUCT.size + LOG_CONTAINER_STRUCT.size
    if len(obj) < head:
        raise UnreadableLog(f"{where} is shorter than its header ({len(obj)} < {head} bytes)")
    method, declared = LOG_CONTAINER_STRUCT.unpack_from(obj, OBJ_HEADER_BASE_STRUCT.size)
    content = obj[head:]
    if method == ZLIB_DEFLATE:
        try:
            content = zlib.decompress(content)
        except zlib.error as exc:
            raise UnreadableLog(f"{where} does not decompress: {exc}") from exc
    elif method != NO_COMPRESSION:
        raise UnreadableLog(f"{where} uses an unknown compression method ({method})")
    if len(content) != declared:
        raise UnreadableLog(f"{where} holds {len(content)} bytes, its header declares {declared}")
    return content


def _blf_inner_objects(p: Path, stream: bytes) -> tuple[int, int]:
    """(number, total size [bytes]) of the complete objects at the start of ``stream``, the
    joined content of ``p``'s containers (objects may span containers); an object's ``LOBJ``
    may follow up to 4 padding bytes (python-can's BLFReader rule)."""
    from can.io.blf import OBJ_HEADER_BASE_STRUCT

    count = pos = 0
    while True:
        start = stream.find(b"LOBJ", pos, pos + 8)
        if start < 0 and pos + 8 <= len(stream):
            raise UnreadableLog(f"log: {p}: cannot parse: no BLF object inside a container")
        if start < 0 or start + OBJ_HEADER_BASE_STRUCT.size > len(stream):
            return count, pos
        size = OBJ_HEADER_BASE_STRUCT.unpack_from(stream, start)[3]
        if size < OBJ_HEADER_BASE_STRUCT.size:
            raise UnreadableLog(f"log: {p}: cannot parse: a {size}-byte object inside a container")
        if start + size > len(stream):
            return count, pos
        count, pos = count + 1, start + size


def _blf_object_count(p: Path, data: bytes, pos: int) -> int:
    """The number of complete objects in ``p``'s content ``data`` from byte ``pos``: those
    inside the ``LOG_CONTAINER`` objects and those outside (an object cut by the end of the last
    container is not counted: it makes the count fall short of the header's)."""
    from can.io.blf import LOG_CONTAINER

    count, stream = 0, b""
    for offset, obj_type, obj in _blf_top_objects(p, data, pos):
        if obj_type != LOG_CONTAINER:
            count += 1
            continue
        stream += _blf_container_data(p, offset, obj)
        n, used = _blf_inner_objects(p, stream)
        count, stream = count + n, stream[used:]
    return count


def _check_blf(p: Path) -> None:
    """Raise :class:`TruncatedLog` if the BLF file ``p`` is cut short (shorter than its header
    declares, an object past its end, fewer objects than declared, a header its writer never
    completed), :class:`UnreadableLog` if its structure is not BLF."""
    data = p.read_bytes()
    header_size, file_size, declared = _blf_header(p, data)
    counted = _blf_object_count(p, data, header_size)
    if counted == declared and len(data) == file_size:
        return
    if declared == 0 and file_size == header_size:
        raise TruncatedLog(
            f"log: {p}: truncated: its header was never completed (the writer did not close "
            f"the file), {counted} objects in {len(data)} bytes"
        )
    problem = (
        f"its header declares {declared} objects in {file_size} bytes, the file holds "
        f"{counted} objects in {len(data)} bytes"
    )
    if counted < declared or len(data) < file_size:
        raise TruncatedLog(f"log: {p}: truncated: {problem}")
    raise UnreadableLog(f"log: {p}: cannot parse: {problem}")


#: the structure check of each log suffix
_CHECKS: dict[str, Callable[[Path], None]] = {
    ".log": _check_candump,
    ".asc": _check_asc,
    ".blf": _check_blf,
}


def _check_file(p: Path) -> None:
    """Raise :class:`TruncatedLog`, :class:`MalformedLog` or :class:`UnreadableLog` unless the
    log file ``p`` (a .log/.asc/.blf that exists) is complete and well formed."""
    try:
        _CHECKS[p.suffix.lower()](p)
    except OSError as exc:
        raise UnreadableLog(f"log: {p}: cannot read: {exc.strerror or exc}") from exc


def read_log(path: str | Path) -> Log:
    """Read a .log/.asc/.blf file; raises :class:`UnreadableLog` (or its :class:`TruncatedLog`,
    :class:`MalformedLog`) or :class:`EmptyLog`."""
    import can  # runtime dependency, imported only when a log is read

    p = Path(path)
    if p.suffix.lower() not in LOG_SUFFIXES:
        raise UnreadableLog(f"log: {p} is not a {'/'.join(LOG_SUFFIXES)} file")
    if not p.is_file():
        raise UnreadableLog(f"log: no such file: {p}")
    _check_file(p)
    try:
        messages = list(can.LogReader(str(p)))
    except Exception as exc:  # python-can's readers raise ValueError, struct.error, ...
        raise UnreadableLog(f"log: {p}: cannot parse: {type(exc).__name__}: {exc}") from exc
    if not messages:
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
