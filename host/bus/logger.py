"""Bus logger: record any python-can bus into candump ``-l`` .log, .asc and .blf files.

Attaches to any ``can.BusABC`` (virtual, socketcan/vcan, udp_multicast, the simulated bus,
hardware) and writes every received frame to each output file, chosen by suffix: ``.log``
(python-can ``CanutilsLogWriter``, the candump ``-l`` format), ``.asc`` (``ASCWriter``),
``.blf`` (``BLFWriter``). Live counters (frames, error frames, frames per identifier, exact
stuffed bits from :mod:`host.bus.bitlen`) are kept in :class:`Counters`; a progress line on stderr
is refreshed every ``interval_s`` seconds.

Command line (any python-can interface): ``softarm log`` (hil_sim/cli/log.py)::

    softarm log --interface socketcan --channel vcan0 --bitrate 1000000 \
        --duration 10 run.log run.asc run.blf
"""

from __future__ import annotations

import copy
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import can
from can.util import channel2int

from host.bus import bitlen

#: the receive timeout of the logger's can.Notifier thread [s]: how soon it sees a stop
NOTIFIER_TIMEOUT_S: float = 0.05
#: the log formats the bus tools read back (host/bus/log_reader.py), by suffix
SUFFIXES: tuple[str, ...] = (".asc", ".blf", ".log")


@dataclass
class Counters:
    """Live counts since the logger started; bits are exact stuffed frame lengths."""

    frames: int = 0
    error_frames: int = 0
    bits: int = 0
    busy_s: float = 0.0
    per_id: dict[int, int] = field(default_factory=dict)


def open_writer(path: str | Path) -> Any:
    """python-can's writer for ``path``'s suffix (``can.Logger`` picks it: candump .log, .asc,
    .blf); ValueError names a suffix the bus tools do not read back."""
    p = Path(path)
    if p.suffix.lower() not in SUFFIXES:
        raise ValueError(f"out: {p} must end in one of {list(SUFFIXES)}")
    return can.Logger(str(p))


class BusLogger:
    """Receive from ``bus`` and write every frame to ``paths``.

    ``bitrate`` / ``data_bitrate`` [bit/s] enable the live bus-load figure; ``progress`` is the
    stream of the progress line (None: the current ``sys.stderr``; ``quiet``: no progress line);
    ``clock`` returns seconds (monotonic). ``channel_map`` numbers named channels (the .asc and
    .blf formats store channel numbers): e.g. ``{"arm": 0, "hil": 1}``; a name that is not in
    it and is not itself a number (``can1``, ``vcan0``) gets the next free number.
    """

    def __init__(
        self,
        bus: Any,
        paths: Sequence[str | Path],
        *,
        bitrate: float | None = None,
        data_bitrate: float | None = None,
        progress: TextIO | None = None,
        quiet: bool = False,
        interval_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
        channel_map: Mapping[str, int] | None = None,
    ) -> None:
        if not paths:
            raise ValueError("out: give at least one .log/.asc/.blf file")
        if bitrate is not None and not bitrate > 0:
            raise ValueError(f"bitrate: must be > 0 bit/s, got {bitrate!r}")
        self.bus = bus
        self.writers = [open_writer(p) for p in paths]
        self.bitrate = bitrate
        self.data_bitrate = data_bitrate
        self.progress = progress
        self.quiet = quiet
        self.interval_s = interval_s
        self.clock = clock
        self.channel_map = dict(channel_map or {})
        for name, number in self.channel_map.items():
            if not isinstance(number, int) or not 0 <= number <= 255:
                raise ValueError(f"channel_map: {name!r} must map to 0..255, got {number!r}")
        self.counters = Counters()
        self._start = clock()
        self._last_print = self._start
        self._last_busy = 0.0

    def _number(self, channel: object) -> int | None:
        """The channel number to write for a named channel, None to keep ``channel``."""
        if channel is None or isinstance(channel, int):
            return None
        if channel in self.channel_map:
            return self.channel_map[channel]
        number = channel2int(channel)
        if number is not None and 0 <= number <= 255:
            return None
        number = max(self.channel_map.values(), default=-1) + 1
        self.channel_map[str(channel)] = number
        return number

    def handle(self, msg: Any) -> None:
        """Write one received message and count it (usable as a simulated bus's tap).

        The files get the timestamp rounded to 1 us (the candump format's resolution) so that
        the three hold the same times, and a named channel as its number (``channel_map``).
        Such a message is copied first; ``msg`` itself is never modified (receivers may share
        it).
        """
        stamp = round(msg.timestamp * 1e6) / 1e6
        number = self._number(msg.channel)
        if stamp != msg.timestamp or number is not None:
            msg = copy.copy(msg)
            msg.timestamp = stamp
            if number is not None:
                msg.channel = number
        for writer in self.writers:
            writer.on_message_received(msg)
        c = self.counters
        if msg.is_error_frame:
            c.error_frames += 1
            return
        c.frames += 1
        c.per_id[msg.arbitration_id] = c.per_id.get(msg.arbitration_id, 0) + 1
        length = bitlen.message_length(msg)
        c.bits += length.total_bits
        if self.bitrate is not None and (length.data_bits == 0 or self.data_bitrate):
            c.busy_s += length.duration(self.bitrate, self.data_bitrate)

    def progress_line(self) -> str:
        """One status line: elapsed time, frames, rate, load over the last interval, errors."""
        now = self.clock()
        elapsed = max(now - self._start, 1e-9)
        c = self.counters
        line = (
            f"buslog {elapsed:8.1f} s  {c.frames:9d} frames  {c.frames / elapsed:8.1f} fr/s"
            f"  ids {len(c.per_id):4d}  errors {c.error_frames}"
        )
        if self.bitrate is not None:
            window = max(now - self._last_print, 1e-9)
            line += f"  load {100 * (c.busy_s - self._last_busy) / window:5.1f} %"
            self._last_busy = c.busy_s
        self._last_print = now
        return line

    def _show(self, final: bool = False) -> None:
        if not self.quiet:
            stream = self.progress if self.progress is not None else sys.stderr
            stream.write("\r" + self.progress_line() + ("\n" if final else ""))
            stream.flush()

    def run(
        self,
        duration_s: float | None = None,
        max_frames: int | None = None,
        stop: threading.Event | None = None,
        poll_s: float = 0.1,
    ) -> Counters:
        """Log until ``duration_s`` [s] elapsed, ``max_frames`` frames, or ``stop`` is set.

        python-can's ``can.Notifier`` receives on its own thread and hands every message to
        :meth:`handle`; this thread watches the limits every ``poll_s`` [s] and refreshes the
        progress line. Frames that arrive once ``max_frames`` are logged are not written.
        """
        end = None if duration_s is None else self._start + duration_s
        enough = threading.Event()
        lock = threading.Lock()

        def receive(msg: can.Message) -> None:
            with lock:
                if enough.is_set():
                    return
                self.handle(msg)
                if max_frames is not None and self.counters.frames >= max_frames:
                    enough.set()

        if max_frames is not None and max_frames <= 0:
            enough.set()
        notifier = can.Notifier(self.bus, [receive], timeout=max(poll_s, NOTIFIER_TIMEOUT_S))
        try:
            while not enough.is_set() and not (stop is not None and stop.is_set()):
                now = self.clock()
                if end is not None and now >= end:
                    break
                enough.wait(poll_s if end is None else max(0.0, min(poll_s, end - now)))
                if self.clock() - self._last_print >= self.interval_s:
                    self._show()
        finally:
            notifier.stop()
        self._show(final=True)
        return self.counters

    def close(self) -> None:
        """Flush and close every output file (the bus stays open: it belongs to the caller);
        closing again does nothing."""
        for writer in self.writers:
            writer.stop()
        self.writers = []

    def __enter__(self) -> BusLogger:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
