"""Per-node clocks of the simulated-time closed loop: offset, drift and activation jitter.

Every MCU of the arm runs on its own crystal. A :class:`NodeClock` maps the node's local time to
the simulator's global time (both integer nanoseconds; the scheduler's time base):

    local(t) = floor((t - offset_ns) * (10**9 + drift_ppb) / 10**9)
    global(l) = offset_ns + ceil(l * 10**9 / (10**9 + drift_ppb))

``offset_ns`` is the global time at which the local clock reads 0 (the node's boot instant; may be
negative). ``drift_ppb`` (from ``drift_ppm``) > 0 means the local clock runs fast: a period of P
local ns takes P / (1 + drift) global ns. ``global(l)`` is the first global ns at which the local
clock reads at least ``l``. Exact integer arithmetic, so every platform gives the same schedule.

Jitter: each activation of a periodic task is delayed by a random amount, uniform in
``[0, jitter_ns]`` (interrupt latency, task preemption), drawn from the clock's own seeded
``random.Random`` so it does not disturb other random streams. Jitter never accumulates: the
nominal task grid stays on the local clock.

Units: constructor arguments in seconds / ppm (floats, converted once to int ns / ppb);
methods in integer nanoseconds.
"""

from __future__ import annotations

import math
import random

NS_PER_S: int = 1_000_000_000
PPB: int = 1_000_000_000  #: 10**9: drift is applied as (10**9 + drift_ppb) / 10**9


def s_to_ns(seconds: float, name: str = "time") -> int:
    """Seconds (float) -> integer nanoseconds, rounded to nearest; ValueError names ``name``."""
    if not math.isfinite(seconds):
        raise ValueError(f"{name}: must be a finite number of seconds, got {seconds!r}")
    return int(round(seconds * NS_PER_S))


class NodeClock:
    """Local clock of one node (see module doc). Immutable apart from its jitter RNG."""

    __slots__ = ("offset_ns", "drift_ppb", "jitter_ns", "seed", "_rate", "_rng", "_span")

    def __init__(self, offset_s: float = 0.0, drift_ppm: float = 0.0, jitter_s: float = 0.0,
                 seed: int = 0) -> None:
        """``offset_s`` [s] global time of local 0; ``drift_ppm`` [ppm] rate error, |.| < 1e5;
        ``jitter_s`` [s] >= 0 maximum activation delay; ``seed`` of the jitter stream."""
        if not math.isfinite(drift_ppm) or abs(drift_ppm) >= 1e5:
            raise ValueError(f"drift_ppm: must be finite with |drift| < 1e5 ppm, got {drift_ppm!r}")
        if not math.isfinite(jitter_s) or jitter_s < 0:
            raise ValueError(f"jitter_s: must be >= 0 s, got {jitter_s!r}")
        self.offset_ns: int = s_to_ns(offset_s, "offset_s")
        self.drift_ppb: int = int(round(drift_ppm * 1000))
        self.jitter_ns: int = s_to_ns(jitter_s, "jitter_s")
        self.seed: int = seed
        self._rate: int = PPB + self.drift_ppb
        self._rng = random.Random(seed)
        self._span = self.jitter_ns + 1

    def to_local(self, global_ns: int) -> int:
        """Local time [ns] shown by this clock at global time ``global_ns`` [ns]."""
        return ((global_ns - self.offset_ns) * self._rate) // PPB

    def to_global(self, local_ns: int) -> int:
        """Earliest global time [ns] at which this clock reads at least ``local_ns`` [ns]."""
        return self.offset_ns - ((-local_ns * PPB) // self._rate)

    def jitter(self) -> int:
        """One activation delay [ns], uniform in [0, jitter_ns] (0 without jitter)."""
        return int(self._rng.random() * self._span) if self.jitter_ns else 0

    def __repr__(self) -> str:
        return (f"NodeClock(offset_ns={self.offset_ns}, drift_ppb={self.drift_ppb}, "
                f"jitter_ns={self.jitter_ns}, seed={self.seed})")


def ideal_clock() -> NodeClock:
    """A clock identical to global time."""
    return NodeClock()
