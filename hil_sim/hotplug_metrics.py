"""What a run with topology events (add_module / remove_module / replace_module) is judged by:
how long after each event the tip is back below 1 mm, the largest commanded pressure step at
an event, and every module's boot count on the bus (issue 19; tests/test_hotplug.py,
bench/hotplug_table.py)."""

from __future__ import annotations

from dataclasses import dataclass

import can

from firmware import frames
from firmware.codec import FrameCodec
from hil_sim.closed_loop import ClosedLoop, LoopConfig, LoopResult

#: the issue's bounds: back below TOL_M within SETTLE_S of each event, no pressure step
#: above STEP_KPA between consecutive dynamic periods at an event
TOL_M: float = 1e-3
SETTLE_S: float = 20.0
STEP_KPA: float = 200.0


class BootCounts:
    """A bus tap: the BootCount of every ModuleStatus frame, per module index."""

    def __init__(self) -> None:
        bus = frames.arm_bus(frames.MAX_MODULES)
        self.codecs = {f.can_id: (f.module, FrameCodec(f)) for f in bus.frames
                       if f.kind == frames.KIND_MODULE_STATUS}
        self.raw = [0] * 9
        self.seen: dict[int, set[int]] = {}

    def __call__(self, msg: can.Message) -> None:
        entry = self.codecs.get(msg.arbitration_id)
        if entry is not None:
            entry[1].unpack(msg.data, self.raw)
            self.seen.setdefault(entry[0], set()).add(self.raw[8])


@dataclass(frozen=True)
class HotplugRun:
    """One run's result, the seconds to below 1 mm after each event, and the boot counts
    seen per module index."""

    result: LoopResult
    settles_s: list[float]
    boots: dict[int, set[int]]

    @property
    def meets_bounds(self) -> bool:
        """Back below 1 mm within SETTLE_S after every event, no pressure step above
        STEP_KPA, every module on its first power-on (BootCount 1)."""
        return (all(s <= SETTLE_S for s in self.settles_s)
                and all(step <= STEP_KPA for step in self.result.event_pressure_step_kpa)
                and all(counts == {1} for counts in self.boots.values()))


def run_hotplug(cfg: LoopConfig) -> HotplugRun:
    """Run ``cfg`` (with its events) and measure it."""
    boots = BootCounts()
    result = ClosedLoop(cfg, tap=boots).run()
    return HotplugRun(result, result.settles_after_events(TOL_M), boots.seen)
