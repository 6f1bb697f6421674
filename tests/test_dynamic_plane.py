"""The fast path's dynamic tasks in C batches (hil_sim/dynamic_plane.py): run late, each at
its own instant's clock, they give what the scheduler's events give (arm-bus log, plant
state, pressures, every counter), also where a module's activation falls on a plant step's
nanosecond (then the order the scheduler would take decides which runs first)."""

from __future__ import annotations

import pytest

from hil_sim import closed_loop as cl
from hil_sim.clock import NodeClock
from hil_sim.closed_loop import ClosedLoop, LoopConfig, TopologyEvent

MS = 1_000_000


def _run(cfg: LoopConfig, direct: bool, restart_at_ms: int | None = None) -> dict:
    log: list[tuple[float, int, bytes]] = []
    loop = ClosedLoop(cfg, tap=lambda m: log.append((m.timestamp, m.arbitration_id,
                                                     bytes(m.data))), direct_hil=direct)
    assert (loop.dynamic_plane is not None) == direct
    if restart_at_ms is not None:
        loop.sched.at(restart_at_ms * MS, loop.slots[0].restart)
    result = loop.run()
    runs = (loop.dynamic_plane.runs if direct
            else [slot.tasks[0].runs for slot in loop.slots])
    return {"arm": log, "q": loop.plant.q.tobytes(), "pressures": result.pressures_kpa.tobytes(),
            "hil": loop.hil.stats().to_dict(), "runs": runs,
            "node_rx": [(s.firmware.hil_rx.accepted, s.firmware.hil_rx.lost,
                         s.firmware.arm_rx.accepted, s.firmware.state, s.firmware.agent.q_cmd)
                        for s in loop.slots],
            "ties": loop.dynamic_plane.plant_ties if direct else None}


def _same(cfg: LoopConfig, restart_at_ms: int | None = None) -> list[int]:
    events, plane = _run(cfg, False, restart_at_ms), _run(cfg, True, restart_at_ms)
    assert len(plane["arm"]) > 100 and min(plane["runs"]) > 500
    for key in events:
        if key != "ties":
            assert plane[key] == events[key], key
    return plane["ties"]


def test_the_plane_gives_what_the_events_give(core):
    cfg = LoopConfig(modules=4, duration_s=0.8, firmware="c", plant_kernel="c", seed=6)
    _same(cfg)
    _same(cfg, restart_at_ms=420)  # module 1's firmware reboots: its old node's tasks first


def test_activations_on_a_plant_step_s_nanosecond_keep_the_scheduler_s_order(core,
                                                                             monkeypatch):
    """Clocks 1 ns ahead of the plant's millisecond grid, without drift, with 0-2 ns of jitter
    put a third of the activations on a plant step's nanosecond, drawn before, at or after the
    instant the plant step was scheduled: both orders occur."""
    def on_the_grid(offset_s: float, drift_ppm: float, jitter_s: float, seed: int
                    ) -> NodeClock:
        return NodeClock(offset_s=(round(offset_s * 1e3) + 1) * 1e-3 - 1e-9, drift_ppm=0.0,
                         jitter_s=2e-9, seed=seed)

    monkeypatch.setattr(cl, "NodeClock", on_the_grid)
    cfg = LoopConfig(modules=3, duration_s=0.8, firmware="c", plant_kernel="c", seed=8)
    first, after = _same(cfg)
    assert first > 100 and after > 100


def test_the_plane_stays_off_where_the_link_is_off_or_the_topology_changes(core):
    assert ClosedLoop(LoopConfig(modules=2, duration_s=0.1, firmware="c"),
                      direct_hil=False).dynamic_plane is None
    assert ClosedLoop(LoopConfig(modules=2, duration_s=0.1)).dynamic_plane is None
    with pytest.raises(ValueError):  # topology events need the Python firmware
        ClosedLoop(LoopConfig(modules=2, duration_s=0.1, firmware="c",
                              events=(TopologyEvent("add_module", 0.05),)))
