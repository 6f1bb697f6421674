"""Monotonic-deadline periodic loops: no drift, overrun counting, period and jitter statistics.

One :class:`DeadlineLoop` runs several :class:`Periodic` tasks in one thread, like an MCU main
loop with timers: each task's deadlines lie on a fixed grid ``t_k = t_0 + phase + k * period``
(monotonic clock, integer nanoseconds), so late starts never shift later deadlines (no drift).
Between deadlines the loop calls ``wait(timeout_s)``, which is where received frames are handled.

A task that starts one or more whole periods after its deadline has missed deadlines: they are
counted as overruns (``on_overrun`` is called once per late start) and skipped, except for a
``catch_up`` task (the plant), which runs once per missed deadline, at most ``catch_up`` times
in a row, and counts those runs as late steps; the missed runs come first and call
``catch_up_callback`` if given (the plant steps without sending stale sensor samples), the run
of the current deadline comes last.

Skipped deadlines are also kept per :data:`SKIP_BUCKET_NS` of the clock (at the start that
skipped them), so that :func:`reached` can tell how much of a time window a loop really
served: the arm time a wall-clock run reached, over the run's window only (a part starts
before the run's t = 0 and stops after its end).
"""

from __future__ import annotations

import threading
import time
from array import array
from collections.abc import Callable
from typing import Any

NS_PER_S: int = 1_000_000_000
#: skipped deadlines are counted per this much of the loop's clock [ns] (10 ms)
SKIP_BUCKET_NS: int = 10_000_000


class LoopStats:
    """Start times of one task and what went wrong; figures in microseconds."""

    def __init__(self, period_ns: int) -> None:
        self.period_ns = period_ns
        self.starts = array("q")  # monotonic ns of every start
        self.lateness = array("q")  # start - deadline [ns]
        self.runs = 0
        self.overruns = 0  # late starts that missed at least one whole deadline
        self.skipped = 0  # deadlines skipped (not run)
        self.skips: dict[int, int] = {}  # start ns // SKIP_BUCKET_NS -> deadlines skipped
        self.late_steps = 0  # catch-up runs (catch_up tasks only)

    def record(self, start_ns: int, deadline_ns: int) -> None:
        """One start of the task."""
        self.runs += 1
        self.starts.append(start_ns)
        self.lateness.append(start_ns - deadline_ns)

    def skip(self, start_ns: int, count: int) -> None:
        """``count`` deadlines skipped at the start at ``start_ns``."""
        self.skipped += count
        bucket = start_ns // SKIP_BUCKET_NS
        self.skips[bucket] = self.skips.get(bucket, 0) + count

    def deadlines(self) -> int:
        """Deadlines that have come: every start, every catch-up run, every skipped one."""
        return self.runs + self.late_steps + self.skipped

    def missed(self) -> int:
        """Deadlines not served on time: skipped ones, catch-up runs and late starts (a start
        one or more whole periods after its deadline)."""
        return self.skipped + self.late_steps + self.overruns

    def summary(self) -> dict[str, Any]:
        """period_us (nominal), runs, overruns, skipped, late_steps, deadlines, missed and
        missed_fraction (missed / deadlines), p50/p99/max of the period jitter |achieved
        period - nominal| and of the lateness, in us; first_s and last_s, the first and the
        last start on the loop's clock [s] (None before the first), and skips_ms: deadlines
        skipped per SKIP_BUCKET_NS, keyed by the bucket's start on that clock [ms] (what
        :func:`reached` reads)."""
        deadlines = self.deadlines()
        s = self.starts
        out: dict[str, Any] = {
            "period_us": self.period_ns / 1e3, "runs": self.runs, "overruns": self.overruns,
            "skipped": self.skipped, "late_steps": self.late_steps, "deadlines": deadlines,
            "missed": self.missed(),
            "missed_fraction": self.missed() / deadlines if deadlines else 0.0,
            "first_s": s[0] / NS_PER_S if s else None,
            "last_s": s[-1] / NS_PER_S if s else None,
            "skips_ms": {str(b * SKIP_BUCKET_NS // 1_000_000): n
                         for b, n in sorted(self.skips.items())}}
        jitter = sorted(abs(s[k] - s[k - 1] - self.period_ns) for k in range(1, len(s)))
        late = sorted(self.lateness)
        for name, values in (("jitter", jitter), ("late", late)):
            out[f"{name}_p50_us"] = _percentile(values, 0.50) / 1e3
            out[f"{name}_p99_us"] = _percentile(values, 0.99) / 1e3
            out[f"{name}_max_us"] = (values[-1] if values else 0) / 1e3
        return out


def reached(summary: dict[str, Any], start_s: float, end_s: float) -> dict[str, float | int]:
    """What a loop (its :meth:`LoopStats.summary`) served of the window [start_s, end_s] of
    its clock [s]: ``expected_s``, the window from the later of start_s and its first start;
    ``reached_s``, the part of it up to one period after its last start, less the periods it
    skipped in the window [s]; ``skipped``, those periods. Skips are counted per bucket, and
    a bucket that overlaps the window counts whole (so reached_s is a lower bound, by at most
    the skips of the two 10 ms buckets at the window's edges). A loop that never started
    reached nothing of the whole window."""
    first, last = summary["first_s"], summary["last_s"]
    if first is None:
        return {"expected_s": round(max(0.0, end_s - start_s), 6), "reached_s": 0.0,
                "skipped": 0}
    period_s = summary["period_us"] / 1e6
    begin = max(start_s, first)
    bucket_s = SKIP_BUCKET_NS / NS_PER_S
    skipped = sum(n for key, n in summary["skips_ms"].items()
                  if begin - bucket_s < int(key) / 1e3 <= end_s)
    expected = max(0.0, end_s - begin)
    served = max(0.0, min(end_s, last + period_s) - begin)
    return {"expected_s": round(expected, 6),
            "reached_s": round(max(0.0, served - skipped * period_s), 6), "skipped": skipped}


def _percentile(sorted_values: list[int], q: float) -> float:
    if not sorted_values:
        return 0.0
    return float(sorted_values[min(len(sorted_values) - 1, int(q * len(sorted_values)))])


class Periodic:
    """One periodic task: ``callback(now_ns)`` every ``period_ns`` from ``phase_ns``."""

    def __init__(self, name: str, period_ns: int, callback: Callable[[int], None], *,
                 phase_ns: int = 0, catch_up: int = 0,
                 catch_up_callback: Callable[[int], None] | None = None,
                 on_overrun: Callable[[], None] | None = None) -> None:
        if not isinstance(period_ns, int) or period_ns <= 0:
            raise ValueError(f"{name}: period must be a positive integer [ns], got {period_ns!r}")
        self.name = name
        self.period_ns = period_ns
        self.callback = callback
        self.phase_ns = phase_ns
        self.catch_up = catch_up
        self.catch_up_callback = catch_up_callback or callback
        self.on_overrun = on_overrun
        self.next_ns = 0
        self.stats = LoopStats(period_ns)


class DeadlineLoop:
    """Runs :class:`Periodic` tasks on their deadlines until ``stop`` is set (see module doc)."""

    def __init__(self, tasks: list[Periodic], wait: Callable[[float], None],
                 clock: Callable[[], int] = time.monotonic_ns) -> None:
        if not tasks:
            raise ValueError("tasks: need at least one periodic task")
        self.tasks = tasks
        self.wait = wait
        self.clock = clock

    def run(self, stop: threading.Event, until_ns: int | None = None) -> None:
        """Run until ``stop`` is set or the clock reaches ``until_ns``."""
        t0 = self.clock()
        for task in self.tasks:
            task.next_ns = t0 + task.phase_ns
        while not stop.is_set():
            now = self.clock()
            if until_ns is not None and now >= until_ns:
                return
            task = min(self.tasks, key=next_deadline)
            if now < task.next_ns:
                wait_ns = task.next_ns - now
                if until_ns is not None:
                    wait_ns = min(wait_ns, until_ns - now)
                self.wait(wait_ns / NS_PER_S)
                continue
            start_task(task, now, self.clock)


def next_deadline(task: Periodic) -> int:
    """The task's next deadline [ns] (sort key)."""
    return task.next_ns


def start_task(task: Periodic, now: int, clock: Callable[[], int]) -> None:
    """Start ``task`` whose deadline ``task.next_ns`` has come (``now``, from ``clock``): run it,
    or catch up / count overruns when whole deadlines were missed (see module doc)."""
    stats = task.stats
    missed = (now - task.next_ns) // task.period_ns  # whole deadlines passed since
    stats.record(now, task.next_ns)
    if missed <= 0:
        task.callback(now)
        task.next_ns += task.period_ns
        return
    if task.catch_up:
        runs = min(missed, task.catch_up)
        for _ in range(runs):
            task.catch_up_callback(now)
        stats.late_steps += runs
        if missed > runs:
            stats.skip(now, missed - runs)
    else:
        stats.skip(now, missed)
    task.callback(clock())
    stats.overruns += 1
    if task.on_overrun is not None:
        task.on_overrun()
    task.next_ns += (missed + 1) * task.period_ns
