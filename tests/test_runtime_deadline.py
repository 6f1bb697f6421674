"""Deadline loops on a fake clock: no drift, overruns counted and skipped, plant catch-up."""

from __future__ import annotations

import threading

import pytest
from fake_clock import FakeClock

from hil_sim.runtime.deadline import DeadlineLoop, LoopStats, Periodic

MS = 1_000_000


def test_deadlines_do_not_drift_when_tasks_take_time() -> None:
    """Each start of a 1 ms task that works 0.3 ms is still on the 1 ms grid."""
    clock = FakeClock()
    starts: list[int] = []

    def work(now: int) -> None:
        starts.append(now)
        clock.now += 300_000

    task = Periodic("dyn", MS, work)
    DeadlineLoop([task], clock.wait, clock).run(threading.Event(), until_ns=100 * MS)
    assert starts == [k * MS for k in range(100)]
    s = task.stats.summary()
    assert s["overruns"] == 0 and s["jitter_max_us"] == 0 and s["runs"] == 100


def test_a_late_start_is_an_overrun_and_missed_deadlines_are_skipped() -> None:
    clock = FakeClock()
    calls: list[int] = []
    overruns: list[int] = []

    def work(now: int) -> None:
        calls.append(now)
        if len(calls) == 3:
            clock.now += 3_500_000  # the third run takes 3.5 periods

    task = Periodic("kin", MS, work, on_overrun=lambda: overruns.append(1))
    DeadlineLoop([task], clock.wait, clock).run(threading.Event(), until_ns=10 * MS)
    # deadline 3 ms starts late at 5.5 ms (an overrun), deadlines 4 and 5 ms are skipped
    assert calls[:4] == [0, MS, 2 * MS, 5_500_000]
    assert calls[4:] == [k * MS for k in range(6, 10)]  # back on the grid
    assert task.stats.overruns == 1 and len(overruns) == 1
    assert task.stats.skipped == 2
    # 10 deadlines: 3 (late start), 4 and 5 (skipped) were not served on time
    s = task.stats.summary()
    assert (s["deadlines"], s["missed"]) == (10, 3) and s["missed_fraction"] == 0.3


def test_catch_up_runs_missed_plant_steps() -> None:
    clock = FakeClock()
    steps: list[int] = []

    def step(now: int) -> None:
        steps.append(now)
        if len(steps) == 2:
            clock.now += 4_200_000

    task = Periodic("plant", MS, step, catch_up=5)
    DeadlineLoop([task], clock.wait, clock).run(threading.Event(), until_ns=10 * MS)
    assert len(steps) == 10  # every deadline 0..9 ms got its step
    assert task.stats.late_steps == 3 and task.stats.skipped == 0
    # 3 catch-up steps and the late start after them were not on time
    s = task.stats.summary()
    assert (s["deadlines"], s["missed"]) == (10, 4)


def test_two_tasks_keep_their_own_grids() -> None:
    clock = FakeClock()
    seen: list[tuple[str, int]] = []
    fast = Periodic("fast", MS, lambda now: seen.append(("fast", now)))
    slow = Periodic("slow", 4 * MS, lambda now: seen.append(("slow", now)), phase_ns=MS // 2)
    DeadlineLoop([fast, slow], clock.wait, clock).run(threading.Event(), until_ns=8 * MS)
    assert [t for n, t in seen if n == "slow"] == [MS // 2, 4 * MS + MS // 2]
    assert [t for n, t in seen if n == "fast"] == [k * MS for k in range(8)]


def test_stats_percentiles() -> None:
    s = LoopStats(1000)
    for k, start in enumerate([0, 1000, 2100, 3000, 4000]):
        s.record(start, k * 1000)
    out = s.summary()
    assert out["jitter_max_us"] == pytest.approx(0.1) and out["late_max_us"] == pytest.approx(0.1)


def test_bad_period_is_named() -> None:
    with pytest.raises(ValueError, match="dyn: period"):
        Periodic("dyn", 0, lambda now: None)
