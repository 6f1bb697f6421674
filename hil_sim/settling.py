"""When a run has settled: the one "time to tol" that every loop's result reports."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def settle_time(t: ArrayLike, err: ArrayLike, tol: float) -> float:
    """First time of ``t`` [s] from which ``err`` stays below ``tol`` (0 if it always is, inf if
    it never settles)."""
    above = np.nonzero(np.asarray(err) >= tol)[0]
    if above.size == 0:
        return 0.0
    last = int(above[-1])
    times = np.asarray(t)
    return float(times[last + 1]) if last + 1 < len(times) else float("inf")
