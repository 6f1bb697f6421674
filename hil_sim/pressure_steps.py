"""The largest step of the commanded chamber pressures from one plant period to the next.

Issue 19's bound at a topology event: no commanded chamber pressure steps by more than
200 kPa from one dynamic period to the next. The plant sees each module's last accepted
command once per period (its dynamic period at the default rates: plant 1 ms, 1 kHz), so
:class:`CommandSteps` compares each period's commands with the last period's (an arm that
changed size starts a new comparison: the module count differs). Used by the simulated-time
loop (hil_sim/closed_loop.py, in the window after each event) and by the wall-clock plant
(hil_sim/runtime/plant_process.py, per record).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


class CommandSteps:
    """The largest |command(k) - command(k - 1)| [kPa] over every chamber, since the last
    :meth:`take`; a period whose arm has another module count than the last one's (a module
    added or removed) starts a new comparison, as a restart of the plant's inputs would."""

    def __init__(self) -> None:
        self._last: F64 | None = None
        self._diff: F64 | None = None
        self.largest_kpa = 0.0  #: the largest step seen since the last take [kPa]

    def observe(self, command_pa: F64) -> None:
        """One period's commands (N, 3) [Pa] (copied)."""
        last = self._last
        if last is None or last.shape != command_pa.shape:
            self._last = np.array(command_pa, dtype=np.float64)
            self._diff = np.empty_like(self._last)
            return
        diff = self._diff
        assert diff is not None
        np.subtract(command_pa, last, out=diff)
        np.abs(diff, out=diff)
        step = float(diff.max()) / 1e3
        if step > self.largest_kpa:
            self.largest_kpa = step
        last[...] = command_pa

    def take(self) -> float:
        """The largest step since the last take [kPa]; starts the next interval at 0."""
        largest, self.largest_kpa = self.largest_kpa, 0.0
        return largest


def steps_after_events(t_s: F64, record_steps_kpa: F64, events_t_s: list[float],
                       window_s: float, record_s: float) -> list[float]:
    """Per event, the largest step among the records within ``window_s`` [s] after it: each
    record at t_s[k] holds the largest step of the periods since the record before it
    (``record_s`` [s] apart), so the records with event < t <= event + window + record_s
    cover the window (and at most one record interval beyond it). NaN where no record is."""
    out = []
    for t_ev in events_t_s:
        inside = (t_s > t_ev) & (t_s <= t_ev + window_s + record_s)
        out.append(float(np.max(record_steps_kpa[inside])) if inside.any() else float("nan"))
    return out
