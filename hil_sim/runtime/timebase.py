"""Arm time: the clock every wall-clock part runs on, optionally slower than the wall clock.

``TimeBase(scale)`` reads the system-wide monotonic clock (CLOCK_MONOTONIC: the same in every
process of one machine, so parts in different processes agree) and divides it by ``scale``:
with ``scale = 1`` arm time is real time; with ``scale = S > 1`` the whole arm runs S times
slower than the wall clock (time dilation). Every period, timeout and duration of a part is
in arm time, so the firmware, the plant and the logger see the same rates as in real time,
while each arm millisecond gets S wall milliseconds of CPU: the way to run the closed loop on
a machine too slow for it (software emulation, issue 8), honestly labelled (``summary.json``
``runtime.time_scale``). Bus timestamps (candump, python-can) stay wall-clock: divide their
differences by S, or compare them with cycle times multiplied by S.
"""

from __future__ import annotations

import time

NS_PER_S: int = 1_000_000_000
#: resolution of the scale (it is kept as a ratio of integers, SCALE_DEN / SCALE_DEN = 1)
SCALE_DEN: int = 1000


def check_time_scale(scale: float) -> float:
    """``scale`` as a float, or ValueError naming time_scale. "At most 3 decimals" is judged
    within 1e-6 of a multiple of 1 / SCALE_DEN: a scale the calibration rounded to 0.1 is not
    one in binary (16.1 * 1000 = 16100.000000000002)."""
    if not isinstance(scale, (int, float)) or not 1.0 <= scale <= 1000.0 or \
            abs(round(scale * SCALE_DEN) - scale * SCALE_DEN) > 1e-6:
        raise ValueError(f"time_scale: must be a number in [1, 1000] with at most 3 decimals "
                         f"(arm time runs that many times slower than the wall clock), "
                         f"got {scale!r}")
    return float(scale)


class TimeBase:
    """Arm time [ns] = monotonic wall time [ns] / scale (see module doc)."""

    def __init__(self, scale: float = 1.0) -> None:
        self.scale = check_time_scale(scale)
        self._num = round(self.scale * SCALE_DEN)

    def now_ns(self) -> int:
        """Arm time [ns] (integer: monotonic_ns * 1000 // round(scale * 1000))."""
        if self._num == SCALE_DEN:
            return time.monotonic_ns()
        return time.monotonic_ns() * SCALE_DEN // self._num

    def now_s(self) -> float:
        """Arm time [s]."""
        return self.now_ns() / NS_PER_S

    def wall_s(self, arm_s: float) -> float:
        """The wall-clock length [s] of ``arm_s`` seconds of arm time."""
        return arm_s * self.scale

    def sleep(self, arm_s: float) -> None:
        """Sleep ``arm_s`` seconds of arm time (nothing if <= 0)."""
        if arm_s > 0:
            time.sleep(arm_s * self.scale)
