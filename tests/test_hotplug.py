"""Modules added, removed and replaced at run time with the plant (issue 19), in simulated time
on the fast path (tests/loop_paths.py: the C firmware, bit for bit the Python's through these
scenarios' events, tests/test_c_topology.py, the C plant kernel and the C plant I/O, resized
at each event; the direct HIL link and the arm-bus fan-out are left out with events):
scenarios/hotplug_*.toml run 5 -> 6 -> 5 modules (each strategy) and a middle module swapped.
After each event the arm's tip (the arm as it is then) is back below 1 mm within 20 s and
stays there until the next event or the end; no module restarts (every ModuleStatus frame on
the bus carries BootCount 1: each serial's first power-on); no commanded chamber pressure
steps by more than 200 kPa from one dynamic period to the next within 2 s of an event. Bad
[[events]] entries fail before anything runs, naming the field, and so do events that reach
more arm sizes than the C firmware's image holds."""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np
import pytest
from loop_paths import fast

from firmware.params import MODULE_LENGTH_M
from hil_sim.hotplug_metrics import SETTLE_S, STEP_KPA, run_hotplug
from hil_sim.scenario import config_from_tables, load_scenario
from hil_sim.summary import summarize, table
from host.nodes.commander import CONFIRM_FRAMES, REF_RAMP_STEPS, HostCommander

SCENARIOS = pathlib.Path(__file__).resolve().parents[1] / "scenarios"
#: the scenarios, each meeting the issue's bounds (Formation on pressure-checked references,
#: ramped at each event: docs/closed_loop.md; bench/hotplug_table.py measures all four)
MEETING = ["hotplug_5_consensus.toml", "hotplug_5_bipartite.toml", "hotplug_5_replace.toml",
           "hotplug_5_formation.toml"]


@pytest.mark.parametrize("name", MEETING)
def test_hotplug_scenarios_reconverge_without_restarts_or_pressure_steps(name: str):
    cfg, _ = load_scenario(SCENARIOS / name)
    cfg = dataclasses.replace(cfg, **fast())
    run = run_hotplug(cfg)
    result = run.result
    assert [ev[1] for ev in result.events] == [ev.kind for ev in cfg.events]
    print(f"{name}: events {result.events}, settled after {run.settles_s} s, largest pressure "
          f"steps {result.event_pressure_step_kpa} kPa, boot counts {run.boots}")
    assert all(s <= SETTLE_S for s in run.settles_s), run.settles_s
    assert all(step <= STEP_KPA for step in result.event_pressure_step_kpa)
    largest = max(n for _, _, n in result.events) if result.events else cfg.modules
    assert set(run.boots) == set(range(1, max(largest, cfg.modules) + 1))
    assert all(counts == {1} for counts in run.boots.values()), run.boots
    assert list(result.modules[[0, -1]]) == [cfg.modules, result.events[-1][2]]
    assert run.meets_bounds
    summary = summarize(result)  # what summary.json and the printed table say of each event
    assert [e["back_below_1mm_s"] for e in summary["events"]] == run.settles_s
    assert summary["event_pressure_step_kpa"] == result.event_pressure_step_kpa
    assert table(summary).count("back below 1 mm after") == len(cfg.events)


#: arm sizes one C image holds (firmware/c/node.h NODE_TOPOLOGIES_MAX)
TOPOLOGIES_MAX = 8
BASE = {"run": {"modules": 5, "strategy": "consensus", "target": [0.011, -0.370, 1.008],
                "duration_s": 30.0, "firmware": "python"}}


@pytest.mark.parametrize(("run", "events", "message"), [
    ({}, [{"type": "grow", "t_s": 1.0}], "t.toml:events[0].type: must be one of add_module"),
    ({}, [{"type": "add_module"}], "t.toml:events[0].t_s: missing"),
    ({}, [{"type": "add_module", "t_s": 40.0}], "t.toml:events[0].t_s: must be in [0, 30)"),
    ({}, [{"type": "add_module", "t_s": 5.0}, {"type": "remove_module", "t_s": 2.0}],
     "t.toml:events[1].t_s: must be in [5, 30)"),
    ({}, [{"type": "replace_module", "t_s": 5.0, "module": 5}],
     "t.toml:events[0].module: must be a module 1..4"),
    ({}, [{"type": "remove_module", "t_s": 5.0, "module": 2}],
     "t.toml:events[0].module: only replace_module names a module"),
    ({"firmware": "c"}, [{"type": "add_module", "t_s": 1.0 + k} for k in range(TOPOLOGIES_MAX)],
     f"t.toml:events: the C firmware's image holds at most {TOPOLOGIES_MAX} arm sizes"),
    ({}, [{"type": "add_module", "t_s": 5.0, "seed": 3}],
     "t.toml:events[0]: p_ref, seed and held belong to a Formation's"),
])
def test_bad_events_name_the_field(run: dict, events: list, message: str):
    tables = {"run": {**BASE["run"], **run}, "events": events}
    with pytest.raises(ValueError) as err:
        config_from_tables(tables, "t.toml")
    assert message in str(err.value)


#: the FormationRef signals' resolution, with room for the rounding [m]
LSB_M = 1e-5


def _sent_references(host: HostCommander) -> np.ndarray:
    """The FormationRef_i values [m] (N, 3) of one host cycle, decoded from the frames."""
    rows = []
    for frame in host.frames()[2:]:
        raw = [0] * frame.codec.n_signals
        fx = [0] * 5
        frame.codec.unpack(frame.buf, raw)
        frame.codec.to_fixed(raw, fx)
        rows.append([v / (1 << 24) for v in fx[2:5]])
    return np.array(rows)


@pytest.mark.parametrize("grow", [True, False])
def test_a_topology_change_ramps_the_formation_references(grow: bool):
    rng = np.random.default_rng(4)
    old = rng.uniform(-0.02, 0.02, (5 if grow else 6, 3)) + [0.0, 0.0, 0.2]
    new = rng.uniform(-0.02, 0.02, (6 if grow else 5, 3)) + [0.0, 0.0, 0.19]
    host = HostCommander(len(old))
    host.set_references(old)
    for _ in range(3):
        np.testing.assert_allclose(_sent_references(host), old, atol=LSB_M)
    host.set_modules(len(new), new)
    start = np.vstack([old, [0.0, 0.0, MODULE_LENGTH_M]]) if grow else old[:5]
    sent = np.array([_sent_references(host) for _ in range(CONFIRM_FRAMES * REF_RAMP_STEPS + 4)])
    assert sent.shape[1:] == new.shape
    np.testing.assert_allclose(sent[0], start, atol=LSB_M)  # kept rows as they were, the
    # added module straight: nothing the modules follow jumps at the announcement
    steps = np.abs(np.diff(sent, axis=0)).max(axis=(1, 2))
    assert np.all(steps <= np.abs(new - start).max() / REF_RAMP_STEPS + 2 * LSB_M)
    moved = np.flatnonzero(steps > 2 * LSB_M)
    assert len(moved) == REF_RAMP_STEPS  # each value sent in CONFIRM_FRAMES frames
    assert np.all(np.diff(moved) == CONFIRM_FRAMES)
    np.testing.assert_allclose(sent[-1], new, atol=LSB_M)
    host.set_references(old[:5] if not grow else np.vstack([old, old[-1:]]))  # no ramp
    assert np.ptp(np.array([_sent_references(host) for _ in range(3)]), axis=0).max() == 0.0


def test_a_topology_change_of_a_formation_needs_its_references():
    host = HostCommander(5)
    host.set_references(np.tile([0.0, 0.0, 0.2], (5, 1)))
    with pytest.raises(ValueError, match="p_ref: a formation needs references for 6 modules"):
        host.set_modules(6)
    with pytest.raises(ValueError, match=r"p_ref: expected \(6, 3\) finite values"):
        host.set_modules(6, np.zeros((5, 3)))
    assert host.modules == 5 and host.topology_version == 0  # nothing announced


def test_held_references_are_the_pressure_checked_draws_of_their_seed():
    """[formation] and a Formation event's seed with held = true draw references the hanging
    plant holds (host.plant.feasibility.feasible_formations), the same as the generator's."""
    from host.plant.feasibility import feasible_formations

    target = [0.011, -0.370, 1.008]
    cfg = config_from_tables({"run": {"modules": 5, "strategy": "formation", "target": target,
                                      "duration_s": 30.0},
                              "formation": {"seed": 3, "held": True},
                              "events": [{"type": "add_module", "t_s": 10.0, "seed": 4,
                                          "held": True}]}, "held.toml")
    np.testing.assert_array_equal(cfg.p_ref, feasible_formations(target, 5, 1, 3)[0][0].p_ref)
    np.testing.assert_array_equal(cfg.events[0].p_ref,
                                  feasible_formations(target, 6, 1, 4)[0][0].p_ref)
