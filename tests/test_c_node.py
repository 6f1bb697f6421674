"""The C firmware (firmware/c/ through hil_sim/cnode.py) against the Python firmware in whole
closed-loop runs (issue 15): in lockstep, and alone on the buses.

Lockstep: every module of a simulated run is a twin. The Python node drives the buses as
usual, and the C node, booted from the same configuration, gets every call the Python node gets
(each received frame, each task, at the same local time). After every call the two must have
returned the same code and sent the same frames byte for byte, and every 25 kinematic periods
and at the end their whole state must be equal (every field of struct module_node against the
Python attribute of the same name, the receive slots and the references through the C's
compact forms: CModuleNode.state_differences). The candump arm.log of that run is the Python
firmware's (the Python nodes drove the buses); the same run with the C nodes alone
(``firmware = "c"``) must then write the byte-identical arm.log. The runs cover each strategy
on 3 and 5 modules, CAN FD, the paper's law, a lossy, corrupting bus with a babbling node, a
module that drops off the bus and reboots, and the gravity-compensated law (issue 18) on 6
modules, Consensus and Bipartite.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest
from c_checks import pytest_under_sanitizers

from firmware.node import ModuleNode
from hil_sim import closed_loop
from hil_sim.cnode import CModuleNode
from hil_sim.faults import NodeDropout
from hil_sim.scenario import load_scenario
from host.bus.logger import BusLogger

ROOT = Path(__file__).resolve().parents[1]
DURATION_S = 2.5
#: every how many kinematic periods the whole state is compared (and at the end)
STATE_EVERY = 25


class CapturePort:
    """A transmit port that keeps what it is given."""

    def __init__(self) -> None:
        self.sent: list[tuple[int, bytes]] = []

    def send(self, can_id: int, data: bytearray, length: int) -> bool:
        self.sent.append((can_id, bytes(data[:length])))
        return True


class TwinNode:
    """The Python node on the real ports, its C twin on capture ports; every call to both."""

    def __init__(self, cfg, arm_port, hil_port, core, topologies=()) -> None:
        self.py_arm = CapturePort()
        self.py_hil = CapturePort()
        self.c_arm = CapturePort()
        self.c_hil = CapturePort()
        self.arm_port = arm_port
        self.hil_port = hil_port
        self.py = ModuleNode(cfg, self.py_arm, self.py_hil)
        self.c = CModuleNode(cfg, self.c_arm, self.c_hil, core, topologies)
        self.calls = 0
        self.periods = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self.py, name)

    def _forward(self) -> None:
        assert self.c_arm.sent == self.py_arm.sent and self.c_hil.sent == self.py_hil.sent, \
            f"call {self.calls}: the C node sent other frames"
        for can_id, data in self.py_arm.sent:
            self.arm_port.send(can_id, bytearray(data), len(data))
        for can_id, data in self.py_hil.sent:
            self.hil_port.send(can_id, bytearray(data), len(data))
        for port in (self.py_arm, self.py_hil, self.c_arm, self.c_hil):
            port.sent.clear()
        self.calls += 1

    def on_arm_frame(self, can_id: int, dlc: int, data, now_us: int) -> int:
        code = self.py.on_arm_frame(can_id, dlc, data, now_us)
        assert self.c.on_arm_frame(can_id, dlc, data, now_us) == code, f"call {self.calls}"
        self._forward()
        return code

    def on_hil_frame(self, can_id: int, dlc: int, data, now_us: int) -> int:
        code = self.py.on_hil_frame(can_id, dlc, data, now_us)
        assert self.c.on_hil_frame(can_id, dlc, data, now_us) == code, f"call {self.calls}"
        self._forward()
        return code

    def kinematic_task(self, now_us: int) -> None:
        self.py.kinematic_task(now_us)
        self.c.kinematic_task(now_us)
        self._forward()
        self.periods += 1
        if self.periods % STATE_EVERY == 0:
            self.check_state()

    def dynamic_task(self, now_us: int) -> None:
        self.py.dynamic_task(now_us)
        self.c.dynamic_task(now_us)
        self._forward()

    def status_task(self, now_us: int) -> None:
        self.py.status_task(now_us)
        self.c.status_task(now_us)
        self._forward()

    def check_state(self) -> None:
        diffs = self.c.state_differences(self.py)
        assert not diffs, f"after call {self.calls}: " + "; ".join(diffs[:8])


def run_logged(cfg: closed_loop.LoopConfig, log: Path | None = None) -> None:
    """Run ``cfg``, writing the candump arm.log to ``log`` if given."""
    logger = BusLogger(None, [log], quiet=True, channel_map={"arm": 0}) if log else None
    try:
        closed_loop.ClosedLoop(cfg, tap=logger.handle if logger else None).run()
    finally:
        if logger:
            logger.close()


def run_twins(cfg: closed_loop.LoopConfig, core, monkeypatch, log: Path | None = None
              ) -> list[TwinNode]:
    """Run ``cfg`` with every module a twin (the arm.log to ``log``); the twins of every boot,
    after their final state check."""
    twins: list[TwinNode] = []

    def boot(name, node_cfg, arm, hil, topologies=()):
        twin = TwinNode(node_cfg, arm, hil, core, topologies)
        twins.append(twin)
        return twin

    with monkeypatch.context() as patch:
        patch.setattr(closed_loop, "make_node", boot)
        run_logged(cfg, log)
    for twin in twins:
        twin.check_state()
    return twins


def scenario(name: str, **changes) -> closed_loop.LoopConfig:
    cfg, _ = load_scenario(ROOT / "scenarios" / name)
    return dataclasses.replace(cfg, duration_s=DURATION_S, **changes)


RUNS = {
    "paper_3_consensus": lambda: scenario("paper_3_consensus.toml"),
    "paper_3_bipartite": lambda: scenario("paper_3_bipartite.toml"),
    "paper_3_formation": lambda: scenario("paper_3_formation.toml"),
    "sorosim_5_consensus": lambda: scenario("sorosim_5_consensus.toml"),
    "sorosim_5_bipartite": lambda: scenario("sorosim_5_bipartite.toml"),
    "sorosim_5_formation": lambda: scenario("sorosim_5_formation.toml"),
    "paper_3_consensus_fd": lambda: scenario("paper_3_consensus.toml", fd=True,
                                             data_bitrate=2_000_000),
    "paper_3_bipartite_paper_law": lambda: scenario(
        "paper_3_bipartite.toml", agent={"law": "paper"}),
    "babbler_corruption": lambda: scenario("fault_babbler_corruption.toml"),
    "middle_dropout": lambda: scenario("fault_middle_dropout.toml", faults=[
        NodeDropout(node="MODULE_02", start_s=1.0, end_s=1.4)]),
    # the gravity-compensated law (issue 18), hanging, on the leader-star graph: every tip
    # gathered, the O(N) feed-forward, grav_step, the leader's flange family model and its
    # shared plan (docs/dynamic_control.md's 6-module targets, flange-frame family shapes)
    "gravity_6_consensus": lambda: scenario(
        "sorosim_5_consensus.toml", modules=6, target=(0.1427, -0.3375, 1.1539),
        dynamic_law="gravity"),
    # ... with the long arms' tip bias (on from 10 modules; here on 6: the leader chains
    # every gathered tip, plan_chain_tip, and runs on its model) and its min-jerk planner
    "gravity_6_consensus_long_arm": lambda: scenario(
        "sorosim_5_consensus.toml", modules=6, target=(0.1427, -0.3375, 1.1539),
        dynamic_law="gravity", agent={"tip_bias_tau_s": 2.0, "plan": True}),
    "gravity_6_bipartite": lambda: scenario(
        "sorosim_5_bipartite.toml", modules=6, target=(0.2204, 0.1175, 1.1955),
        dynamic_law="gravity"),
}


@pytest.mark.parametrize("run", RUNS)
def test_the_c_firmware_matches_the_python_through_a_whole_run(run, core, monkeypatch,
                                                               tmp_path: Path):
    cfg = RUNS[run]()
    twins = run_twins(cfg, core, monkeypatch, tmp_path / "python.log")
    reboots = sum(isinstance(f, NodeDropout) for f in cfg.faults)
    assert len(twins) == cfg.modules + reboots  # the rebooted module is a fresh twin
    assert all(t.periods > 30 for t in twins) and sum(t.calls for t in twins) > 10_000
    gravity = cfg.dynamic_law == "gravity"
    assert all(t.c.c_node.cfg.gravity_law == gravity for t in twins)
    if gravity:  # the feed-forward ran on gathered tips: G published, every tip heard
        assert all(any(t.c.c_node.grav.gmat_buf[0]) for t in twins)
        assert all(t.py.grav.tips_q24[3 * j + 2] != t.py.cfg.agent.module_len_q24
                   for t in twins for j in range(cfg.modules) if j != t.py.cfg.index - 1)
    python = (tmp_path / "python.log").read_bytes()
    assert len(python.splitlines()) > 100 * cfg.modules * (DURATION_S - cfg.start_delay_s)
    run_logged(dataclasses.replace(cfg, firmware="c"), tmp_path / "c.log")
    assert (tmp_path / "c.log").read_bytes() == python, f"{run}: the C firmware's arm.log differs"


@pytest.mark.parametrize(("offset", "caught"), [
    (1, r"after call \d+: tip_fx\[4\]"),  # one Q24 LSB: below the frame's LSB, in the state
    (1 << 7, "the C node sent other frames"),  # one LSB of the tip frame's 17-bit signal
])
def test_the_twin_check_sees_a_one_lsb_difference(offset, caught, core, monkeypatch):
    """Not vacuous: a Python node whose planned tip is off by one LSB fails the lockstep."""
    from firmware import node as python_node

    tip = python_node.cc_tip_q24

    def off_by_one(k, phi, s, out3):
        tip(k, phi, s, out3)
        out3[2] += offset

    monkeypatch.setattr(python_node, "cc_tip_q24", off_by_one)
    with pytest.raises(AssertionError, match=caught):
        run_twins(RUNS["paper_3_consensus"](), core, monkeypatch)


def test_the_lockstep_runs_clean_under_address_and_undefined_sanitizers(core):
    """The whole C firmware (node.c with everything it calls), built with
    -fsanitize=address,undefined (SOFTARM_C_SANITIZE=1) and driven by real closed-loop traffic:
    the Formation run, the corrupting, babbling bus and the gravity law's Bipartite run (its
    feed-forward, step and flange family model) end in lockstep and without a report."""
    proc = pytest_under_sanitizers(Path(__file__), "whole_run and (paper_3_formation or "
                                   "babbler_corruption or gravity_6_bipartite)")
    assert proc.returncode == 0 and "3 passed" in proc.stdout, proc.stdout + proc.stderr


def test_a_refused_gravity_feedforward_keeps_the_last_g_and_raises_fault_config(core):
    """The C node's answer to gravity_feedforward's refusal codes (which the Python's unbounded
    ints never return): module 1 of 3 running the gravity law publishes with its next plan the
    last good g_plan and G again and raises FAULT_CONFIG in its fault flags (state RUNNING
    kept); once the feed-forward succeeds again the flag clears and G is the new plan's."""
    from node_inputs import still_arm_inputs

    from firmware import frames
    from firmware.node import FAULT_CONFIG, NodeConfig
    from firmware.port import NullPort

    lib, _ = core
    n = 3
    node = CModuleNode(NodeConfig(modules=n, index=1, dynamic_law="gravity"), NullPort(),
                       NullPort(), core)
    host, sensors = still_arm_inputs(n, 1)
    c = node.c_node

    def period(now_us: int) -> tuple[list[int], list[int]]:
        for can_id, data in sensors:
            node.on_hil_frame(can_id, 8, data, now_us)
        for f in host.frames():
            node.on_arm_frame(f.can_id, 8, bytes(f.buf), now_us)
        node.kinematic_task(now_us)
        front = c.u_ref_front
        return list(c.grav.g_plan_buf[front]), list(c.grav.gmat_buf[front])

    period(0)
    good = period(10_000)
    assert node.state == frames.STATE_RUNNING and c.grav_refused == 0
    assert not node.fault_flags & FAULT_CONFIG
    assert any(good[1]) and good[0][2] > 0
    c.grav.tips_q24[6:9] = [0, 1, -(1 << 30)]  # module 3's tip 64 m below its base, off axis
    assert period(20_000) == good  # the last good g_plan and G, published again
    assert c.grav_refused == lib.GRAV_LOAD_BAD_TIP and node.fault_flags & FAULT_CONFIG
    assert node.state == frames.STATE_RUNNING  # the laws go on
    c.grav.tips_q24[6:9] = [0, 0, 1 << 22]
    fresh = period(30_000)
    assert c.grav_refused == 0 and not node.fault_flags & FAULT_CONFIG and fresh != good
