"""Simulated time: node clocks (offset, drift, jitter) and the deterministic scheduler."""

from __future__ import annotations

import pytest

from hil_sim.clock import NodeClock
from hil_sim.scheduler import ORDER_BUS, Scheduler


def test_clock_offset_and_drift_map_local_and_global_time() -> None:
    c = NodeClock(offset_s=0.5, drift_ppm=100.0)
    assert c.to_local(500_000_000) == 0
    # 1 s of global time shows 1 s + 100 us on a clock 100 ppm fast
    assert c.to_local(1_500_000_000) == 1_000_100_000
    for local in (0, 1, 999, 10**9, 123_456_789_012):
        g = c.to_global(local)
        assert c.to_local(g) >= local > c.to_local(g - 1)
    slow = NodeClock(drift_ppm=-50.0)
    assert slow.to_global(10**9) == 1_000_050_003  # ceil(1e18 / (1e9 - 5e4))
    with pytest.raises(ValueError, match="drift_ppm"):
        NodeClock(drift_ppm=float("nan"))
    with pytest.raises(ValueError, match="jitter_s"):
        NodeClock(jitter_s=-1e-6)


def test_periodic_task_runs_on_its_drifting_clock_with_bounded_seeded_jitter() -> None:
    def times(seed: int) -> list[int]:
        sched = Scheduler()
        node = sched.add_node("M1", NodeClock(offset_s=1e-3, drift_ppm=200.0, jitter_s=50e-6,
                                              seed=seed))
        out: list[int] = []
        sched.every(1_000_000, lambda: out.append(sched.now), node=node)
        sched.run_until(1_000_000_000)
        return out

    a, b, c = times(1), times(1), times(2)
    assert a == b and a != c
    clock = NodeClock(offset_s=1e-3, drift_ppm=200.0)
    for k, t in enumerate(a):
        nominal = clock.to_global(k * 1_000_000)
        assert 0 <= t - nominal <= 50_000
    # 200 ppm fast: more activations than 999 in the 0.999 s after boot
    assert len(a) == 1000  # local 0 .. 999.2 ms -> 1000 grid points (0..999)
    assert clock.to_local(a[-1]) // 1_000_000 == 999



def test_each_activation_is_the_clock_s_grid_point_plus_its_next_jitter_draw() -> None:
    """The task's activation times are NodeClock.to_global of its local grid plus the clock's
    jitter stream, draw by draw (Task._fire computes them inline)."""
    def clock() -> NodeClock:
        return NodeClock(offset_s=-0.37, drift_ppm=-73.0, jitter_s=20e-6, seed=11)

    sched = Scheduler()
    node = sched.add_node("M1", clock())
    out: list[int] = []
    sched.every(1_000_000, lambda: out.append(sched.now), node=node, phase_ns=250_000)
    sched.run_until(3 * 10**9)
    reference = clock()
    first = -((250_000 - reference.to_local(0)) // 1_000_000)  # the first grid point not past
    expected = [reference.to_global(250_000 + k * 1_000_000) + reference.jitter()
                for k in range(first, first + len(out))]
    assert len(out) > 2900 and out == expected

def test_ties_run_tasks_before_bus_events_then_in_insertion_order() -> None:
    sched = Scheduler()
    log: list[str] = []
    sched.at(100, log.append, "bus", order=ORDER_BUS)
    sched.at(100, log.append, "task1")
    sched.at(100, log.append, "task2")
    sched.at(50, log.append, "early")
    ev = sched.at(100, log.append, "cancelled")
    sched.cancel(ev)
    n = sched.run_until(200)
    assert log == ["early", "task1", "task2", "bus"]
    assert n == 4 and sched.now == 200
    with pytest.raises(ValueError, match="t_ns"):
        sched.at(10, log.append, "past")


def test_every_rejects_bad_periods_and_stop_and_cancel_work() -> None:
    sched = Scheduler()
    with pytest.raises(ValueError, match="period_ns"):
        sched.every(0, print)
    with pytest.raises(ValueError, match="period_ns"):
        sched.every(1.5, print)  # type: ignore[arg-type]
    count = [0]

    def tick() -> None:
        count[0] += 1
        if count[0] == 5:
            sched.stop()

    task = sched.every(10, tick)
    sched.run_until(10**6)
    assert count[0] == 5 and sched.now == 40
    task.cancel()
    sched.run_until(10**6)
    assert count[0] == 5
    with pytest.raises(ValueError, match="already exists"):
        sched.add_node("A")
        sched.add_node("A")


def test_task_added_later_starts_on_the_next_grid_point() -> None:
    sched = Scheduler()
    node = sched.add_node("N", NodeClock())
    sched.run_until(2_500)
    seen: list[int] = []
    sched.every(1_000, lambda: seen.append(sched.now), node=node, phase_ns=200)
    sched.run_until(5_000)
    assert seen == [3_200, 4_200]
