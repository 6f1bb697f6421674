"""Analysis of a CAN log against its DBC and a budget: periods, gaps, E2E, load, latency.

Definitions (times in seconds unless a field name says ``_ms``):

- Bus entries are all data frames of the log except those on the ``tx_channel`` (see latency).
- Per identifier: ``count``; ``rate_hz`` = (count - 1) / (last - first timestamp); intervals
  between consecutive entries; a *gap* is an interval > (1 + gap_tolerance) * cycle time;
  ``period_mean_ms`` / ``period_std_ms`` are over the intervals that are not gaps; ``max_gap_ms``
  is the largest interval. Check ``period``: |period mean - cycle| > period_tolerance * cycle.
- E2E (frames with a CRC and a counter signal, see :mod:`host.bus.dbc_spec`): ``crc_failures``
  counts
  frames whose CRC is wrong (firmware.e2e.crc_ok); ``invalid_counter`` counts counters above the
  profile's maximum; among the remaining frames, a counter step of 0 is ``repeated`` and a step
  of d > 1 means d - 1 ``lost`` frames (modulo COUNTER_MAX + 1, disambiguated by the elapsed
  time when the cycle time is known, so that more lost frames than the counter range are seen).
  Frames dropped for a bad CRC therefore count in ``lost`` too: the receiver never got them.
- ``dlc_mismatch``: frames whose length differs from the DBC (their E2E is not checked).
- Load: each frame occupies the bus from (timestamp - its exact duration) to its timestamp
  (timestamps are end of frame, as receivers and the simulated bus stamp them); load per window
  = busy time in the window / window length; ``measured_mean`` = total busy time / (end of the
  last frame - start of the first). The same with every frame at its worst-case length gives the
  ``worst_case_*`` figures; ``static_expected`` / ``static_worst_case`` are the loads of the
  periodic DBC frames seen in the log at their DBC cycle times (host.bus.schedulability).
- Latency (only when the log has transmit-request entries, ``tx_channel``): each entry on that
  channel is matched with the next bus entry of the same ID and data; latency = difference.
  It is checked against the worst-case response time of the static analysis of the same frames.
- ``mean_bits`` / ``mean_duration_s`` per identifier: mean exact length of its frames seen
  (feed ``mean_duration_s`` to :func:`host.bus.static_budget.static_expected_load` to compare
  rates).
- Senders (DBC transmitter of each frame): frames/s, bits/s (exact stuffed bits), ``load``
  (its busy time over the log's duration) and ``share`` (of all bits seen), checked against a
  budget file.
"""

from __future__ import annotations

import fnmatch
import math
import tomllib
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from fractions import Fraction
from pathlib import Path
from typing import Any

from firmware import e2e
from host.bus import bitlen, schedulability
from host.bus.dbc_spec import BusSpec, FrameSpec
from host.bus.log_reader import Log, LoggedFrame

#: exit codes of ``softarm report`` (2 = bad options/budget/DBC file, as every subcommand)
EXIT_OK = 0
EXIT_CHECK_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_UNREADABLE_LOG = 3
EXIT_DBC_MISMATCH = 4
EXIT_EMPTY_LOG = 5

#: every check the report can fail, in report order
CHECKS: tuple[str, ...] = (
    "unknown_id",
    "dlc",
    "period",
    "gap",
    "lost",
    "repeated",
    "crc",
    "counter_range",
    "latency",
    "load",
    "budget",
)

_BUDGET_NODE_KEYS = ("max_frames_per_s", "max_bits_per_s", "max_load", "max_share")
_BUDGET_BUS_KEYS = ("max_load", "max_peak_load", "window_ms")


class DbcMismatch(Exception):
    """The log holds identifiers the DBC does not define (exit code 4)."""

    exit_code = EXIT_DBC_MISMATCH


@dataclass(frozen=True)
class Budget:
    """Budget file contents: bus ceilings (fractions of 1) and per-node limits (glob -> limits)."""

    max_load: float | None = None
    max_peak_load: float | None = None
    window_ms: float | None = None
    nodes: dict[str, dict[str, float]] = field(default_factory=dict)


def load_budget(path: str | Path) -> Budget:
    """Read a TOML budget file; raises ValueError naming the file and the bad field::

    [bus]
    max_load = 0.5          # mean load ceiling
    max_peak_load = 0.8     # ceiling of the peak window load
    window_ms = 100         # load window
    [nodes."MODULE_*"]      # glob over DBC sender names; each matching node on its own
    max_frames_per_s = 120
    max_bits_per_s = 15000
    max_load = 0.02         # of the bitrate
    max_share = 0.1         # of all bits seen
    """
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError as exc:
        raise ValueError(f"budget: no such file: {path}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"budget: {path} is not valid TOML: {exc}") from exc
    unknown = set(data) - {"bus", "nodes"}
    if unknown:
        raise ValueError(f"budget: {path}: unknown section(s) {sorted(unknown)}")
    bus = data.get("bus", {})
    _check_keys(bus, _BUDGET_BUS_KEYS, f"{path} [bus]")
    nodes: dict[str, dict[str, float]] = {}
    for pattern, limits in data.get("nodes", {}).items():
        if not isinstance(limits, dict):
            raise ValueError(f"budget: {path} nodes.{pattern}: expected a table of limits")
        _check_keys(limits, _BUDGET_NODE_KEYS, f"{path} [nodes.{pattern}]")
        nodes[pattern] = {k: float(v) for k, v in limits.items()}
    return Budget(
        max_load=_opt_float(bus.get("max_load")),
        max_peak_load=_opt_float(bus.get("max_peak_load")),
        window_ms=_opt_float(bus.get("window_ms")),
        nodes=nodes,
    )


def _opt_float(value: Any) -> float | None:
    return None if value is None else float(value)


def _check_keys(table: dict[str, Any], allowed: tuple[str, ...], where: str) -> None:
    for key, value in table.items():
        if key not in allowed:
            raise ValueError(f"budget: {where}: unknown key {key!r} (allowed: {list(allowed)})")
        if isinstance(value, bool) or not isinstance(value, int | float) or value <= 0:
            raise ValueError(f"budget: {where}: {key} must be a number > 0, got {value!r}")


@dataclass(frozen=True)
class Options:
    """Report options. Bitrates [bit/s]; tolerances are fractions of the cycle time."""

    bitrate: float = 1_000_000
    data_bitrate: float | None = None
    gap_tolerance: float = 0.5
    period_tolerance: float = 0.02
    window_s: float = 0.1
    allow_unknown: bool = False
    tx_channel: str | None = None
    channel: str | None = None
    jitter_s: float = 0.0
    budget: Budget | None = None
    ignore: frozenset[str] = frozenset()

    def __post_init__(self) -> None:
        for name in ("bitrate", "gap_tolerance", "period_tolerance", "window_s"):
            value = getattr(self, name)
            if not value > 0:
                raise ValueError(f"{name}: must be > 0, got {value!r}")
        if self.data_bitrate is not None and not self.data_bitrate > 0:
            raise ValueError(f"data_bitrate: must be > 0, got {self.data_bitrate!r}")
        if self.jitter_s < 0:
            raise ValueError(f"jitter: must be >= 0, got {self.jitter_s!r}")
        bad = set(self.ignore) - set(CHECKS)
        if bad:
            raise ValueError(f"ignore: unknown check(s) {sorted(bad)}; checks: {list(CHECKS)}")


@dataclass
class _IdStats:
    """Mutable per-identifier accumulator."""

    spec: FrameSpec | None
    times: list[float] = field(default_factory=list)
    crc_failures: int = 0
    invalid_counter: int = 0
    repeated: int = 0
    lost: int = 0
    dlc_mismatch: int = 0
    prev_counter: int | None = None
    prev_time: float = 0.0
    latencies: list[float] = field(default_factory=list)


def _length(frame: LoggedFrame, worst: bool) -> bitlen.FrameLength:
    """Exact (or worst-case for its format and size) length of a logged frame."""
    if worst:
        return bitlen.worst_case_length(
            0 if frame.remote else len(frame.data),
            extended=frame.extended,
            fd=frame.fd,
            brs=frame.brs,
        )
    return bitlen.frame_length(
        frame.can_id,
        frame.data,
        extended=frame.extended,
        fd=frame.fd,
        brs=frame.brs,
        remote=frame.remote,
        dlc=frame.dlc,
    )


def _seconds(length: bitlen.FrameLength, options: Options) -> float:
    if length.data_bits and options.data_bitrate is None:
        raise ValueError(
            "data_bitrate: the log has CAN FD frames with bit-rate switch; give the data bitrate"
        )
    return length.duration(options.bitrate, options.data_bitrate)


def _lost_between(step: int, dt: float, cycle_s: float | None) -> int:
    """Frames lost between two counters ``step`` apart (mod the counter range) after ``dt``."""
    modulus = e2e.COUNTER_MAX + 1
    missing = step - 1
    if cycle_s:
        by_time = max(0, round(dt / cycle_s) - 1)
        missing += modulus * max(0, round((by_time - missing) / modulus))
    return missing


def _e2e_step(stats: _IdStats, frame: LoggedFrame) -> None:
    spec = stats.spec
    assert spec is not None
    if not e2e.crc_ok(frame.data, len(frame.data), frame.can_id):
        stats.crc_failures += 1
        return
    counter = e2e.counter_of(frame.data)
    if counter > e2e.COUNTER_MAX:
        stats.invalid_counter += 1
        return
    if stats.prev_counter is not None:
        step = (counter - stats.prev_counter) % (e2e.COUNTER_MAX + 1)
        if step == 0:
            stats.repeated += 1
        else:
            cycle = spec.cycle_ms / 1000 if spec.cycle_ms else None
            stats.lost += _lost_between(step, frame.t - stats.prev_time, cycle)
    stats.prev_counter = counter
    stats.prev_time = frame.t


def _windows(
    spans: Iterable[tuple[float, float]], start: float, end: float, width: float
) -> list[float]:
    """Busy time per window [start + k width, start + (k+1) width) of intervals (a, b)."""
    n = max(1, math.ceil((end - start) / width - 1e-9))
    busy = [0.0] * n
    for a, b in spans:
        k = min(n - 1, max(0, int((a - start) // width)))
        while a < b and k < n:
            w_end = start + (k + 1) * width
            seg_end = min(b, w_end) if k < n - 1 else b
            busy[k] += seg_end - a
            a = seg_end
            k += 1
    return busy


def _window_loads(busy: list[float], start: float, end: float, width: float) -> list[float]:
    loads = []
    for k, b in enumerate(busy):
        length = min(width, end - (start + k * width))
        loads.append(b / length if length > 0 else 0.0)
    return loads


def _peak(loads: list[float], start: float, end: float, width: float) -> tuple[float, float]:
    """Peak load and its window start [s], ignoring a last window shorter than half a width."""
    best, at = 0.0, start
    for k, value in enumerate(loads):
        w_start = start + k * width
        if end - w_start < width / 2 and k > 0:
            continue
        if value > best:
            best, at = value, w_start
    return best, at


def analyse(log: Log, spec: BusSpec, options: Options) -> dict[str, Any]:
    """Full report of ``log`` against ``spec`` (a JSON-ready dict; ``failed`` lists checks)."""
    frames = [
        f
        for f in log.frames
        if options.channel is None
        or f.channel == options.channel
        or f.channel == options.tx_channel
    ]
    tx_entries = [
        f for f in frames if options.tx_channel is not None and f.channel == options.tx_channel
    ]
    bus = [f for f in frames if options.tx_channel is None or f.channel != options.tx_channel]
    if not bus:
        raise ValueError(f"channel: no bus frames in {log.path} on the selected channel(s)")
    channels = sorted({f.channel for f in bus})
    if len(channels) > 1:
        raise ValueError(
            f"channel: {log.path} holds several buses (channels {channels}); "
            "choose one with --channel (and --tx-channel for transmit requests)"
        )
    unknown = sorted(
        {(f.can_id, f.extended) for f in bus if spec.lookup(f.can_id, f.extended) is None}
    )
    if unknown and not options.allow_unknown:
        names = ", ".join(_id_text(i, x) for i, x in unknown[:20])
        more = f" and {len(unknown) - 20} more" if len(unknown) > 20 else ""
        raise DbcMismatch(
            f"dbc mismatch: {len(unknown)} identifier(s) in {log.path} are not in "
            f"{spec.path}: {names}{more}"
        )
    stats: dict[tuple[int, bool], _IdStats] = {}
    for frame in bus:
        key = (frame.can_id, frame.extended)
        st = stats.get(key)
        if st is None:
            st = stats[key] = _IdStats(spec.lookup(*key))
        st.times.append(frame.t)
        if st.spec is None:
            continue
        if len(frame.data) != st.spec.length or frame.remote:
            st.dlc_mismatch += 1
        elif st.spec.e2e:
            _e2e_step(st, frame)
    _match_latency(tx_entries, bus, stats)

    lengths = [_length(f, worst=False) for f in bus]
    exact = [_seconds(n, options) for n in lengths]
    window = options.window_s
    if options.budget is not None and options.budget.window_ms is not None:
        window = options.budget.window_ms / 1000
    load = _load_section(
        bus, exact, [_seconds(_length(f, worst=True), options) for f in bus], window
    )
    span = load.pop("duration_s")

    periodic = {key: st.spec for key, st in stats.items() if st.spec and st.spec.cycle_ms}
    jitter = Fraction(repr(options.jitter_s))
    flows = [replace(s.flow(), jitter=jitter) for s in periodic.values()]
    sbus = schedulability.Bus(options.bitrate, options.data_bitrate)
    bounds = {r.flow.name: r.response_time for r in schedulability.analyse(flows, sbus)}

    failed: dict[str, list[str]] = {}

    def fail(check: str, detail: str) -> None:
        if check not in options.ignore:
            failed.setdefault(check, []).append(detail)

    for i, x in unknown:
        fail("unknown_id", _id_text(i, x))
    ids = []
    bits_by_id: dict[tuple[int, bool], int] = {}
    busy_by_id: dict[tuple[int, bool], float] = {}
    for f, n, d in zip(bus, lengths, exact, strict=True):
        key = (f.can_id, f.extended)
        bits_by_id[key] = bits_by_id.get(key, 0) + n.total_bits
        busy_by_id[key] = busy_by_id.get(key, 0.0) + d
    for key in sorted(stats, key=lambda k: (k[1], k[0])):
        row = _id_row(key, stats[key], options, bounds, fail)
        row["mean_bits"] = bits_by_id[key] / row["count"]
        row["mean_duration_s"] = busy_by_id[key] / row["count"]
        ids.append(row)
    senders = _sender_rows(stats, bits_by_id, busy_by_id, span, options, fail)
    budget = options.budget
    mean, peak = load["measured_mean"], load["measured_peak"]
    if budget is not None and budget.max_load is not None and mean > budget.max_load:
        fail("load", f"mean load {mean:.4f} > {budget.max_load}")
    if budget is not None and budget.max_peak_load is not None and peak > budget.max_peak_load:
        fail("load", f"peak load {peak:.4f} at {load['peak_at_s']:.3f} s > {budget.max_peak_load}")
    load["static_expected"] = schedulability.expected_load(flows, sbus) if flows else 0.0
    load["static_worst_case"] = schedulability.worst_case_load(flows, sbus) if flows else 0.0
    report: dict[str, Any] = {
        "log": log.path,
        "dbc": spec.path,
        "bitrate": options.bitrate,
        "data_bitrate": options.data_bitrate,
        "frames": len(bus),
        "error_frames": log.error_frames,
        "duration_s": span,
        "ids": ids,
        "senders": senders,
        "load": load,
        "latency": {
            "pairs": sum(len(st.latencies) for st in stats.values()),
            "max_s": max(
                (max(st.latencies) for st in stats.values() if st.latencies), default=None
            ),
        },
        "failed": [c for c in CHECKS if c in failed],
        "failures": {c: failed[c] for c in CHECKS if c in failed},
    }
    return report


def _load_section(
    bus: list[LoggedFrame], exact: list[float], worst: list[float], window: float
) -> dict[str, Any]:
    """Bus load of frames occupying [t - duration, t]: per window, peak, mean, worst case."""
    start = min(f.t - d for f, d in zip(bus, exact, strict=True))
    end = max(f.t for f in bus)
    span = max(end - start, 1e-9)
    loads = _window_loads(
        _windows(((f.t - d, f.t) for f, d in zip(bus, exact, strict=True)), start, end, window),
        start,
        end,
        window,
    )
    loads_w = _window_loads(
        _windows(((f.t - d, f.t) for f, d in zip(bus, worst, strict=True)), start, end, window),
        start,
        end,
        window,
    )
    peak, peak_at = _peak(loads, start, end, window)
    overlaps = sum(
        1
        for k in range(1, len(bus))
        if bus[k].t - exact[k] < bus[k - 1].t - 1e-6 and bus[k].channel == bus[k - 1].channel
    )
    return {
        "duration_s": span,
        "window_s": window,
        "measured_mean": sum(exact) / span,
        "measured_peak": peak,
        "peak_at_s": peak_at,
        "worst_case_mean": sum(worst) / span,
        "worst_case_peak": _peak(loads_w, start, end, window)[0],
        "overlapping_frames": overlaps,
        "window_start_s": start,
        "windows": loads,
        "windows_worst_case": loads_w,
    }


def _id_text(can_id: int, extended: bool) -> str:
    return f"0x{can_id:08X}" if extended else f"0x{can_id:03X}"


def _match_latency(
    tx_entries: list[LoggedFrame], bus: list[LoggedFrame], stats: dict[tuple[int, bool], _IdStats]
) -> None:
    """Pair each transmit-request entry with the next bus entry of the same ID and data."""
    pending: dict[tuple[int, bool, bytes], list[float]] = {}
    events = sorted(
        [(f.t, 0, f) for f in tx_entries] + [(f.t, 1, f) for f in bus], key=lambda e: (e[0], e[1])
    )
    for t, kind, f in events:
        key = (f.can_id, f.extended, f.data)
        if kind == 0:
            pending.setdefault(key, []).append(t)
        elif pending.get(key):
            stats[(f.can_id, f.extended)].latencies.append(t - pending[key].pop(0))


def _id_row(
    key: tuple[int, bool],
    st: _IdStats,
    options: Options,
    bounds: dict[str, float],
    fail: Callable[[str, str], None],
) -> dict[str, Any]:
    spec = st.spec
    name = spec.name if spec else "?"
    label = f"{_id_text(*key)} {name}"
    times = st.times
    intervals = [b - a for a, b in zip(times, times[1:], strict=False)]
    cycle = spec.cycle_ms / 1000 if spec and spec.cycle_ms else None
    limit = cycle * (1 + options.gap_tolerance) if cycle else math.inf
    regular = [d for d in intervals if d <= limit]
    gaps = [d for d in intervals if d > limit]
    short = sum(1 for d in intervals if cycle and d < cycle * (1 - options.gap_tolerance))
    mean = sum(regular) / len(regular) if regular else None
    std = (
        math.sqrt(sum((d - mean) ** 2 for d in regular) / len(regular))
        if mean is not None
        else None
    )
    rate = (
        (len(times) - 1) / (times[-1] - times[0])
        if len(times) > 1 and times[-1] > times[0]
        else None
    )
    if st.dlc_mismatch:
        fail("dlc", f"{label}: {st.dlc_mismatch}")
    if cycle and mean is not None and abs(mean - cycle) > options.period_tolerance * cycle:
        fail("period", f"{label}: mean {mean * 1e3:.3f} ms vs cycle {cycle * 1e3:g} ms")
    if gaps:
        fail("gap", f"{label}: {len(gaps)} (max {max(gaps) * 1e3:.3f} ms)")
    for check, count in (
        ("lost", st.lost),
        ("repeated", st.repeated),
        ("crc", st.crc_failures),
        ("counter_range", st.invalid_counter),
    ):
        if count:
            fail(check, f"{label}: {count}")
    bound = bounds.get(name)
    lat_max = max(st.latencies) if st.latencies else None
    if lat_max is not None and bound is not None and lat_max > bound + 1e-6:
        fail("latency", f"{label}: {lat_max * 1e3:.3f} ms > bound {bound * 1e3:.3f} ms")
    return {
        "id": _id_text(*key),
        "can_id": key[0],
        "extended": key[1],
        "name": name,
        "sender": spec.sender if spec else "",
        "count": len(times),
        "rate_hz": rate,
        "cycle_ms": spec.cycle_ms if spec else None,
        "period_mean_ms": None if mean is None else mean * 1e3,
        "period_std_ms": None if std is None else std * 1e3,
        "max_gap_ms": max(intervals) * 1e3 if intervals else None,
        "intervals_ms": [d * 1e3 for d in intervals],
        "gaps": len(gaps),
        "short_intervals": short,
        "e2e": bool(spec and spec.e2e),
        "lost": st.lost,
        "repeated": st.repeated,
        "crc_failures": st.crc_failures,
        "invalid_counter": st.invalid_counter,
        "dlc_mismatch": st.dlc_mismatch,
        "latency_max_ms": None if lat_max is None else lat_max * 1e3,
        "latency_mean_ms": (sum(st.latencies) / len(st.latencies) * 1e3) if st.latencies else None,
        "response_bound_ms": None if bound is None else bound * 1e3,
    }


def _sender_rows(
    stats: dict[tuple[int, bool], _IdStats],
    bits_by_id: dict[tuple[int, bool], int],
    busy_by_id: dict[tuple[int, bool], float],
    span: float,
    options: Options,
    fail: Callable[[str, str], None],
) -> list[dict[str, Any]]:
    frames: dict[str, int] = {}
    bits: dict[str, int] = {}
    busy: dict[str, float] = {}
    for key, st in stats.items():
        sender = st.spec.sender if st.spec and st.spec.sender else "?"
        frames[sender] = frames.get(sender, 0) + len(st.times)
        bits[sender] = bits.get(sender, 0) + bits_by_id[key]
        busy[sender] = busy.get(sender, 0.0) + busy_by_id[key]
    total_bits = sum(bits.values()) or 1
    rows = []
    for sender in sorted(frames):
        row = {
            "sender": sender,
            "frames": frames[sender],
            "frames_per_s": frames[sender] / span,
            "bits_per_s": bits[sender] / span,
            "load": busy[sender] / span,
            "share": bits[sender] / total_bits,
            "budget": {},
        }
        if options.budget is not None:
            for pattern, limits in options.budget.nodes.items():
                if not fnmatch.fnmatchcase(sender, pattern):
                    continue
                for limit_key, limit in limits.items():
                    value = row[limit_key.removeprefix("max_")]
                    row["budget"][limit_key] = limit
                    if value > limit:
                        fail(
                            "budget",
                            f"{sender}: {limit_key.removeprefix('max_')} "
                            f"{value:.6g} > {limit:g} ({pattern})",
                        )
        rows.append(row)
    return rows


def text_table(report: dict[str, Any]) -> str:
    """Human-readable report: per-ID table, per-sender table, load, failed checks."""
    lines = [
        f"log {report['log']}  dbc {report['dbc']}  {report['frames']} frames  "
        f"{report['duration_s']:.3f} s  {report['bitrate'] / 1e3:g} kbit/s  "
        f"error frames {report['error_frames']}",
        "",
    ]
    head = (
        f"{'ID':<11}{'name':<22}{'sender':<12}{'count':>7}{'rate':>9}{'cycle':>7}"
        f"{'mean':>9}{'std':>8}{'maxgap':>9}{'gaps':>5}{'lost':>5}{'rep':>4}{'crc':>4}"
        f"{'dlc':>4}{'lat':>8}{'bound':>8}"
    )
    lines += [head, "-" * len(head)]

    def num(v: float | None, fmt: str) -> str:
        return "-" if v is None else format(v, fmt)

    for r in report["ids"]:
        lines.append(
            f"{r['id']:<11}{r['name'][:21]:<22}{r['sender'][:11]:<12}{r['count']:>7}"
            f"{num(r['rate_hz'], '.2f'):>9}{num(r['cycle_ms'], 'd'):>7}"
            f"{num(r['period_mean_ms'], '.3f'):>9}{num(r['period_std_ms'], '.3f'):>8}"
            f"{num(r['max_gap_ms'], '.3f'):>9}{r['gaps']:>5}{r['lost']:>5}{r['repeated']:>4}"
            f"{r['crc_failures']:>4}{r['dlc_mismatch']:>4}{num(r['latency_max_ms'], '.3f'):>8}"
            f"{num(r['response_bound_ms'], '.3f'):>8}"
        )
    lines += [
        "",
        f"{'sender':<14}{'frames':>8}{'frames/s':>10}{'bits/s':>11}{'load':>8}{'share':>8}  budget",
    ]
    for s in report["senders"]:
        budget = " ".join(f"{k}={v:g}" for k, v in s["budget"].items())
        lines.append(
            f"{s['sender']:<14}{s['frames']:>8}{s['frames_per_s']:>10.2f}"
            f"{s['bits_per_s']:>11.0f}{s['load'] * 100:>7.2f}%{s['share'] * 100:>7.2f}%"
            f"  {budget}"
        )
    ld = report["load"]
    lines += [
        "",
        f"bus load (window {ld['window_s'] * 1e3:g} ms): measured mean "
        f"{ld['measured_mean'] * 100:.2f} %, peak {ld['measured_peak'] * 100:.2f} % at "
        f"{ld['peak_at_s']:.3f} s; worst case mean {ld['worst_case_mean'] * 100:.2f} %, "
        f"peak {ld['worst_case_peak'] * 100:.2f} %; static expected "
        f"{ld['static_expected'] * 100:.2f} %, static worst case "
        f"{ld['static_worst_case'] * 100:.2f} %",
    ]
    if ld["overlapping_frames"]:
        lines.append(
            f"warning: {ld['overlapping_frames']} frames start before the previous one "
            "ends: wrong --bitrate, or coarse log timestamps"
        )
    if report["latency"]["pairs"]:
        lines.append(
            f"latency: {report['latency']['pairs']} pairs, max "
            f"{report['latency']['max_s'] * 1e3:.3f} ms"
        )
    if report["failed"]:
        lines.append("")
        for check in report["failed"]:
            details = report["failures"][check]
            shown = "; ".join(details[:5]) + (
                f"; ... ({len(details)} in all)" if len(details) > 5 else ""
            )
            lines.append(f"FAILED {check}: {shown}")
    else:
        lines += ["", "all checks passed"]
    return "\n".join(lines)


def write_plots(report: dict[str, Any], directory: str | Path) -> list[Path]:
    """PNG plots: load against time, and one period histogram per identifier. Returns paths.

    matplotlib is imported here only (a runtime dependency of ``--plots`` alone).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    ld = report["load"]
    width = ld["window_s"]
    starts = [ld["window_start_s"] + k * width for k in range(len(ld["windows"]))]
    paths = []
    fig, ax = plt.subplots(figsize=(9, 3.5))
    ax.step(starts, [v * 100 for v in ld["windows"]], where="post", label="measured")
    ax.step(
        starts,
        [v * 100 for v in ld["windows_worst_case"]],
        where="post",
        label="same frames, worst-case length",
        alpha=0.7,
    )
    ax.axhline(ld["static_expected"] * 100, ls="--", color="k", lw=0.8, label="static expected")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"bus load per {width * 1e3:g} ms [%]")
    ax.legend(loc="best", fontsize="small")
    fig.tight_layout()
    paths.append(out / "bus_load.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)
    for r in report["ids"]:
        if not r["intervals_ms"]:
            continue
        fig, ax = plt.subplots(figsize=(5, 3))
        lo, hi = min(r["intervals_ms"]), max(r["intervals_ms"])
        pad = 0.0 if hi - lo > 1e-3 else 0.005 * max(hi, 1e-3)  # exactly periodic: widen
        ax.hist(r["intervals_ms"], bins=50, range=(lo - pad, hi + pad))
        if r["cycle_ms"]:
            ax.axvline(r["cycle_ms"], color="k", ls="--", lw=0.8, label="DBC cycle")
            ax.legend(fontsize="small")
        ax.set_xlabel("interval [ms]")
        ax.set_ylabel("frames")
        ax.set_title(f"{r['id']} {r['name']}", fontsize="medium")
        fig.tight_layout()
        paths.append(out / f"period_{r['id']}_{r['name']}.png")
        fig.savefig(paths[-1], dpi=80)
        plt.close(fig)
    return paths
