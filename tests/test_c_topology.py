"""The C firmware's run-time topology change and hot join (issue 19) against the Python's.

Lockstep (tests/test_c_node.py's twins: every call to both nodes, the same return codes and
frames byte for byte, the whole state compared every 25 kinematic periods and at the end)
through each hotplug scenario, its events moved to 1 s apart so that the run is short: 5 -> 6
-> 5 modules with each strategy (the added module joins a running arm: NodeConfig.hot_join),
module 3 replaced, and the gravity law's 5 -> 6 -> 5; then the same run with the C nodes
alone writes the byte-identical arm.log. By hand, on a still arm of twins that hear each
other: the state at each change field by field (the receive store re-laid out, the agent,
the references, the integrals rescaled with the Python's rounding, checked here against
exact rational arithmetic), the added module's FAULT_CONFIG when the arm shrinks below its
index, and what the C refuses where the Python re-forms (an N its image has no entry for).
"""

from __future__ import annotations

import dataclasses
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from c_checks import pytest_under_sanitizers
from node_inputs import still_arm_inputs
from test_c_node import TwinNode, run_logged, run_twins

from firmware.node import FAULT_CONFIG, ModuleNode, NodeConfig
from firmware.port import NullPort
from hil_sim import closed_loop
from hil_sim.cnode import CModuleNode
from hil_sim.scenario import load_scenario
from host.nodes.commander import HostCommander

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = {"consensus": "hotplug_5_consensus.toml", "bipartite": "hotplug_5_bipartite.toml",
             "formation": "hotplug_5_formation.toml", "replace": "hotplug_5_replace.toml",
             "gravity": "hotplug_5_consensus.toml"}


def early_events(name: str) -> closed_loop.LoopConfig:
    """The scenario with its events at 1, 2, ... s and 0.5 s after the last."""
    cfg, _ = load_scenario(ROOT / "scenarios" / SCENARIOS[name])
    events = [dataclasses.replace(ev, t_s=1.0 + k) for k, ev in enumerate(cfg.events)]
    law = {"dynamic_law": "gravity"} if name == "gravity" else {}
    return dataclasses.replace(cfg, duration_s=1.5 + len(events), events=events,
                               firmware="python", **law)


@pytest.mark.parametrize("name", SCENARIOS)
def test_the_c_firmware_matches_the_python_through_a_hotplug_run(name, core, monkeypatch,
                                                                  tmp_path: Path):
    cfg = early_events(name)
    twins = run_twins(cfg, core, monkeypatch, tmp_path / "python.log")
    assert len(twins) == cfg.modules + 1  # the added or the replacement module
    joined = twins[-1]
    assert joined.py.cfg.hot_join and joined.c.c_node.cfg.hot_join == 1
    assert joined.py.has_run == joined.c.c_node.has_run == 1
    changes = [t.c.c_node.topo_changes for t in twins[:cfg.modules]]
    expected = 0 if name == "replace" else 2  # 5 -> 6 -> 5 for every module of the start
    assert changes == [expected] * cfg.modules == [t.py.topo_changes for t in twins[:5]]
    assert all(t.c.c_node.cfg.modules == t.py.cfg.modules == 5 for t in twins[:5])
    run_logged(dataclasses.replace(cfg, firmware="c"), tmp_path / "c.log")
    python = (tmp_path / "python.log").read_bytes()
    assert len(python) > 0 and (tmp_path / "c.log").read_bytes() == python, \
        f"{name}: the C firmware's arm.log differs"


class StillArm:
    """Twin nodes of an arm held still (tests/node_inputs.py's sensors, no plant): the host's
    frames every period, each node's own sensor frames, every arm frame a node sends to all
    the others, then the tasks; one period is 10 ms, ten dynamic tasks."""

    def __init__(self, core, modules: int, sizes: list[int]) -> None:
        self.core = core
        self.sizes = sizes
        self.host = HostCommander(modules)
        self.host.set(mode="start", strategy="formation")
        self.host.set_target(np.array([0.0, -0.2, 0.95]))
        self.host.set_references(self._references(modules))
        self.bus: list[tuple[int, bytes]] = []
        self.twins: list[TwinNode] = []
        self.sensors: list[list[tuple[int, bytes]]] = []
        self.now = 0
        for i in range(1, modules + 1):
            self.add(i, modules, hot_join=False)

    @staticmethod
    def _references(modules: int) -> np.ndarray:
        return np.tile([0.01, -0.015, 0.2], (modules, 1))

    def add(self, index: int, modules: int, hot_join: bool) -> None:
        cfg = NodeConfig(modules=modules, index=index, hot_join=hot_join)
        self.twins.append(TwinNode(cfg, self, NullPort(), self.core, self.sizes))
        self.sensors.append(still_arm_inputs(modules, index)[1])

    def send(self, can_id: int, data: bytearray, length: int) -> bool:
        self.bus.append((can_id, bytes(data[:length])))
        return True

    def _deliver(self, sender: TwinNode | None) -> None:
        while self.bus:
            can_id, data = self.bus.pop(0)
            for twin in self.twins:
                if twin is not sender:
                    twin.on_arm_frame(can_id, len(data), data, self.now)

    def announce(self, modules: int) -> None:
        """The host's next topology (N, version + 1) and references for N."""
        self.host.set_modules(modules, self._references(modules))

    def period(self) -> None:
        for frame in self.host.frames():
            self.bus.append((frame.can_id, bytes(frame.buf[:frame.length])))
        self._deliver(None)
        for twin, sensors in zip(self.twins, self.sensors, strict=True):
            for can_id, data in sensors:
                twin.on_hil_frame(can_id, len(data), data, self.now)
        for twin in self.twins:
            twin.kinematic_task(self.now)
            self._deliver(twin)
        for k in range(10):
            for twin in self.twins:
                twin.dynamic_task(self.now + 1000 * k)
        if self.now % 100_000 == 0:
            for twin in self.twins:
                twin.status_task(self.now)
                self._deliver(twin)
        self.now += 10_000

    def check(self) -> None:
        for twin in self.twins:
            twin.check_state()
            assert not twin.c.const_differences(twin.py)


def rescaled(integral: int, old: int, new: int, limit: int) -> int:
    """_rescale_integrals' value from exact rationals: int(e) dt old / new rounded half away
    from zero, clamped to +-limit (0 where new is 0)."""
    if new == 0:
        return 0
    x = Fraction(integral * old, new)
    q = int(abs(x) + Fraction(1, 2))
    return max(-limit, min(limit, q if x >= 0 else -q))


def test_a_change_5_6_5_carries_the_state_as_the_python_does(core):
    """A still Formation arm of 5 twins runs 40 periods (integrals, received tips and
    references in every node); N = 6 is announced, module 6 joins (hot), the arm runs on; N =
    5 is announced while module 6 still listens (it is beyond N: FAULT_CONFIG, its topology
    kept), then it is taken off. At every step the C and the Python nodes are equal, field by
    field, the const tables the current topology's."""
    arm = StillArm(core, 5, [5, 6])
    for _ in range(40):
        arm.period()
    arm.check()
    assert all(t.py.dyn.integral_q30 != [0, 0, 0] for t in arm.twins[:4])
    arm.announce(6)
    arm.add(6, 6, hot_join=True)
    for _ in range(4):
        arm.period()
        arm.check()
    assert [t.c.c_node.cfg.modules for t in arm.twins] == [6] * 6
    assert [t.c.c_node.topo_changes for t in arm.twins] == [1] * 5 + [0]
    assert not arm.twins[4].c.c_node.cfg.agent.is_leader and arm.twins[5].py.cfg.agent.is_leader
    for _ in range(30):
        arm.period()
    arm.check()
    assert arm.twins[5].c.c_node.has_run == 1
    arm.announce(5)
    for _ in range(4):
        arm.period()
        arm.check()
    assert [t.c.c_node.cfg.modules for t in arm.twins] == [5] * 5 + [6]
    six = arm.twins[5]
    assert six.c.c_node.flags_rx == six.py.flags_rx == FAULT_CONFIG
    assert six.c.c_node.topo_version == six.py.topo_version == 1  # 2 not adopted
    arm.twins.pop()
    arm.sensors.pop()
    for _ in range(20):
        arm.period()
    arm.check()
    assert [t.c.c_node.topo_changes for t in arm.twins] == [2] * 5


def test_the_integrals_are_rescaled_with_the_pythons_rounding(core):
    """A module whose Gamma changes (5 -> 6 modules: Gamma_2 3 -> 4): the C's integrals after
    the change equal the Python's and exact rational rounding of int(e) dt Gamma K_I old /
    new, for values whose quotient has a remainder of exactly one half, just below and just
    above it, of both signs, and ones clamped to the new bound."""
    cfg = NodeConfig(modules=5, index=2)
    old = list(cfg.dynamic.gamma_ki_q8)
    new = list(cfg.for_modules(6).dynamic.gamma_ki_q8)
    limit = cfg.for_modules(6).dynamic.integral_limit_q30
    assert new[0] % 2 == 0 and old != new

    def remainder(r: int) -> int:  # an integral v with v old[0] = r mod new[0]
        return r * pow(old[0], -1, new[0]) % new[0] + 3000 * new[0]

    half, below, above = (remainder(new[0] // 2 + d) for d in (0, -1, 1))
    assert half * old[0] % new[0] == new[0] // 2
    assert rescaled(half, old[0], new[0], limit[0]) != half * old[0] // new[0]  # rounded up
    for case in ([half, -half, 7], [below, -above, -2 * limit[2]],
                 [above, -below, 2 * limit[2]]):
        twin = TwinNode(cfg, NullPort(), NullPort(), core, [6])
        host = HostCommander(5)
        host.set_modules(6)
        twin.py.dyn.integral_q30[:] = case
        twin.c.c_node.dyn.eq14.integral_q30 = case
        for _ in range(2):  # the pair confirmed by two consecutive commands
            frame = host.frames()[0]
            twin.on_arm_frame(frame.can_id, frame.length, bytes(frame.buf[:frame.length]), 0)
        twin.kinematic_task(0)  # not synced: the change, nothing else
        twin.check_state()
        assert twin.py.topo_changes == 1
        want = [rescaled(v, o, n, lim) for v, o, n, lim in zip(case, old, new, limit,
                                                                strict=True)]
        assert list(twin.c.c_node.dyn.eq14.integral_q30) == want == twin.py.dyn.integral_q30
    assert abs(want[2]) == limit[2]


def test_an_n_without_an_entry_is_refused_by_the_c_node(core):
    """A C node whose image holds no entry for the announced N raises FAULT_CONFIG and keeps
    its topology and version (the Python node re-forms: a run gives the C every N it
    reaches); its own N under a new version is adopted, as by the Python."""
    cfg = NodeConfig(modules=5, index=2)
    c = CModuleNode(cfg, NullPort(), NullPort(), core, topologies=[4])
    py = ModuleNode(cfg, NullPort(), NullPort())
    host = HostCommander(5)
    host.set_modules(6)
    for _ in range(2):
        frame = host.frames()[0]
        for node in (c, py):
            node.on_arm_frame(frame.can_id, frame.length, bytes(frame.buf[:frame.length]), 0)
    c.kinematic_task(0)
    py.kinematic_task(0)
    assert py.cfg.modules == 6 and py.topo_version == 1  # the Python re-forms
    assert c.c_node.cfg.modules == 5 and c.c_node.topo_version == 0
    assert c.c_node.flags_rx == FAULT_CONFIG and c.fault_flags & FAULT_CONFIG
    host.set_modules(5)  # back to the node's own N, version 2: no table entry needed
    c = CModuleNode(cfg, NullPort(), NullPort(), core)
    for _ in range(2):
        frame = host.frames()[0]
        c.on_arm_frame(frame.can_id, frame.length, bytes(frame.buf[:frame.length]), 0)
    c.kinematic_task(0)
    assert c.c_node.topo_version == 2 and c.c_node.flags_rx == 0


def test_the_image_holds_the_reachable_sizes_the_module_is_part_of(core):
    """Entries for the boot N and each other size >= the index, none below it; more sizes than
    NODE_TOPOLOGIES_MAX are refused, naming the limit."""
    lib, _ = core
    c = CModuleNode(NodeConfig(modules=5, index=5), NullPort(), NullPort(), core,
                    topologies=[3, 4, 5, 6, 7])
    table = c.c_node.cfg.topologies
    assert [table.entry[k].cfg.modules for k in range(table.count)] == [5, 6, 7]
    names = [name for name, _, _ in c.c_objects()]
    assert "topology_6_arm_rx_tables" in names and "topology_4_node_config" not in names
    assert not c.const_differences(ModuleNode(NodeConfig(modules=5, index=5), NullPort(),
                                              NullPort()))
    sizes = range(2, 3 + lib.NODE_TOPOLOGIES_MAX)
    with pytest.raises(ValueError, match="beyond the C's NODE_TOPOLOGIES_MAX"):
        CModuleNode(NodeConfig(modules=2, index=1), NullPort(), NullPort(), core,
                    topologies=sizes)


def test_the_topology_changes_run_clean_under_address_and_undefined_sanitizers(core):
    """The C firmware built with -fsanitize=address,undefined (SOFTARM_C_SANITIZE=1) through
    the still arm's 5 -> 6 -> 5, the rescale cases and the Formation hotplug run (the receive
    store re-laid out both ways): in lockstep and without a report."""
    proc = pytest_under_sanitizers(Path(__file__), "5_6_5 or rounding or hotplug_run and formation")
    assert proc.returncode == 0 and "3 passed" in proc.stdout, proc.stdout + proc.stderr
