"""A monotonic clock for the deadline loops' tests: time moves only when told to."""

from __future__ import annotations


class FakeClock:
    """A monotonic clock [ns] that only moves when the loop waits or a task works."""

    def __init__(self) -> None:
        self.now = 0

    def __call__(self) -> int:
        return self.now

    def wait(self, timeout_s: float) -> None:
        self.now += max(1, round(timeout_s * 1e9))
