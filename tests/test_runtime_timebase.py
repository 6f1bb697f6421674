"""Arm time (hil_sim/runtime/timebase.py): real time at scale 1, dilated by the scale, and bad
scales refused with a message naming time_scale."""

from __future__ import annotations

import math
import time

import pytest

from hil_sim.runtime.timebase import TimeBase, check_time_scale


def test_scale_one_is_the_monotonic_clock() -> None:
    tb = TimeBase()
    before = time.monotonic_ns()
    now = tb.now_ns()
    assert before <= now <= time.monotonic_ns()
    assert tb.wall_s(0.25) == 0.25


def test_dilated_arm_time_runs_slower_by_the_scale() -> None:
    tb = TimeBase(5.0)
    wall0, arm0 = time.monotonic(), tb.now_s()
    time.sleep(0.2)
    wall, arm = time.monotonic() - wall0, tb.now_s() - arm0
    assert arm == pytest.approx(wall / 5.0, rel=0.02)
    assert tb.wall_s(0.1) == pytest.approx(0.5)
    t0 = time.monotonic()
    tb.sleep(0.02)  # 20 ms of arm time = 100 ms of wall clock
    assert 0.095 < time.monotonic() - t0 < 0.2


def test_arm_time_agrees_between_instances() -> None:
    """Parts in other processes read the same monotonic clock: instances agree."""
    a, b = TimeBase(20.0), TimeBase(20.0)
    assert abs(a.now_ns() - b.now_ns()) < 1_000_000


def test_every_scale_of_one_decimal_is_accepted() -> None:
    """The calibration rounds its scale up to 0.1 (hil_sim/runtime/calibrate.py); each such
    scale, though not exact in binary (16.1 * 1000 != 16100), is accepted as itself."""
    scales = [k / 10 for k in range(10, 10001)]
    assert 16.1 * 1000 != 16100 and all(check_time_scale(s) == s for s in scales)


@pytest.mark.parametrize("bad", [0.5, 0.0, -1.0, math.nan, math.inf, 1.0005, 2000.0, "2"])
def test_bad_scale_is_refused(bad: object) -> None:
    with pytest.raises(ValueError, match="time_scale"):
        check_time_scale(bad)  # type: ignore[arg-type]
