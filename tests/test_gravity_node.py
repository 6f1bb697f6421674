"""The gravity-compensated law in the node (issue 18): NodeConfig.dynamic_law "gravity".

Its options and what they leave alone (eq. (14) stays the default), the leader's flange-chained
family model against its float reference, every module's tip gathered and the feed-forward
published with u_ref, the C firmware's closed loop equal to the Python's, and one long arm in
the closed loop (6 modules on the bus and the plant, < 1 mm).
"""

from __future__ import annotations

import numpy as np
import pytest

from firmware import commands, frames
from firmware.agent import AgentConfig
from firmware.codec import TxFrame
from firmware.family_jacobian import FamilyScratch
from firmware.flange_family import flange_family_jacobian_q24
from firmware.gravity_control import GravityState
from firmware.gravity_load import GravityLoadState, gravity_feedforward
from firmware.node import GRAVITY_AGENT_DEFAULTS, ModuleNode, NodeConfig
from firmware.port import NullPort
from hil_sim.closed_loop import ClosedLoop, LoopConfig
from hil_sim.summary import shape_residual
from host.reference.laws import family_jacobian_flange

Q24 = float(1 << 24)


@pytest.mark.parametrize("strategy", ["consensus", "bipartite"])
def test_flange_family_model_matches_the_float_reference(strategy: str):
    """flange_family_jacobian_q24 against laws.family_jacobian_flange (central differences,
    step 1e-7) for N = 1..16 and random q: tip within 2 um, Jacobian within 2e-5 (m^2, m, 1)."""
    rng = np.random.default_rng(18 + len(strategy))
    sc = FamilyScratch()
    out, tip = [0] * 9, [0] * 3
    worst_j = worst_t = 0.0
    for _ in range(120):
        n = int(rng.integers(1, 17))
        q = np.array([rng.uniform(-3.0, 3.0) / max(1.0, n / 3.0), rng.uniform(-np.pi, np.pi),
                      rng.uniform(0.18, 0.24)])
        jac, tip_ref = family_jacobian_flange(q, n, strategy)
        flange_family_jacobian_q24(*(round(v * Q24) for v in q), n,
                                   1 if strategy == "bipartite" else 0, sc, out, tip)
        worst_j = max(worst_j, np.abs(np.reshape(out, (3, 3)) / Q24 - jac).max())
        worst_t = max(worst_t, np.abs(np.array(tip) / Q24 - tip_ref).max())
    assert worst_t < 2e-6 and worst_j < 2e-5, (worst_t, worst_j)


def test_issue_targets_are_flange_family_tips():
    """The issue's 8-module target is the flange Consensus arc k = 0.5 1/m, phi = 0.4 rad,
    s = 0.205 m, and the docs' 8-module Bipartite target its k = 1.0, phi = 0.3 shape: the
    fixed-point model puts both within 0.1 mm (the planar arc of 8 s)."""
    sc = FamilyScratch()
    out, tip = [0] * 9, [0] * 3
    for q, alternating, target in (((0.5, 0.4, 0.205), 0, (0.2475, -0.5854, 1.4623)),
                                   ((1.0, 0.3, 0.205), 1, (0.3885, 0.1540, 1.5667))):
        flange_family_jacobian_q24(*(round(v * Q24) for v in q), 8, alternating, sc, out, tip)
        assert np.abs(np.array(tip) / Q24 - target).max() < 1e-4


def test_eq14_stays_the_default_and_the_gravity_law_brings_its_options():
    """Without dynamic_law nothing changes (eq. (14)'s state, coupling 5/s, convention
    frames, no feed-forward); "gravity" sets GRAVITY_AGENT_DEFAULTS, which [agent] overrides."""
    eq14 = ModuleNode(NodeConfig(modules=8, index=8), NullPort(), NullPort())
    default_agent = AgentConfig(modules=8, index=8)
    assert eq14.cfg.gravity_law == 0 and eq14.grav is None and eq14.cfg.grav is None
    assert type(eq14.dyn).__name__ == "DynamicState"
    assert eq14.cfg.agent.coupling_q24 == default_agent.coupling_q24
    assert eq14.cfg.agent.flange == 0
    grav = ModuleNode(NodeConfig(modules=8, index=8, dynamic_law="gravity"), NullPort(),
                      NullPort())
    assert isinstance(grav.dyn, GravityState) and grav.grav is not None
    assert grav.cfg.agent.flange == 1
    assert grav.cfg.agent.coupling_q24 == round(GRAVITY_AGENT_DEFAULTS["coupling"] * Q24)
    own = NodeConfig(modules=8, index=8, dynamic_law="gravity", agent={"coupling": 3.0})
    assert own.agent.coupling_q24 == round(3.0 * Q24) and own.agent.flange == 1
    assert grav.cfg.g0_q24 == [0, 0, round(9.81 * Q24)]
    assert NodeConfig(modules=3, index=1, dynamic_law="gravity",
                      mounting="upright").g0_q24 == [0, 0, -round(9.81 * Q24)]


@pytest.mark.parametrize(("options", "named"), [
    ({"dynamic_law": "gravty"}, "dynamic_law"), ({"mounting": "sideways"}, "mounting"),
    ({"gravity": {"kd_s": 0.1}}, "gravity"),
    ({"dynamic_law": "gravity", "gravity": {"kp_scale": -1.0}}, "gravity.kp_scale"),
])
def test_bad_gravity_options_are_named(options: dict, named: str):
    with pytest.raises(ValueError, match=named):
        NodeConfig(modules=3, index=2, **options)


def _tip_frame(n: int, j: int, x: int, y: int, z: int, counter: int) -> tuple[int, bytes]:
    tx = TxFrame(next(f for f in frames.arm_bus(n).frames if f.name == f"ModuleTip_{j:02d}"))
    for _ in range(counter):
        tx.encode([0, 0, x, y, z])
    tx.encode([0, 0, x, y, z])
    return tx.can_id, bytes(tx.buf)


def _started(n: int, index: int, law: str = "gravity"
             ) -> tuple[ModuleNode, list[tuple[int, bytes]]]:
    """A synced node (dynamic law ``law``) of an n-module arm given START, and its sensor frames
    (pose and gravity, to be sent again before each task: they go stale within ms)."""
    from node_inputs import still_arm_inputs

    node = ModuleNode(NodeConfig(modules=n, index=index, dynamic_law=law), NullPort(),
                      NullPort())
    host, sensors = still_arm_inputs(n, index)
    _sense(node, sensors, 0)
    for _ in range(2):
        for f in host.frames():
            node.on_arm_frame(f.can_id, 8, bytes(f.buf), 0)
    node.dynamic_task(0)
    return node, sensors


def _sense(node: ModuleNode, sensors: list[tuple[int, bytes]], now_us: int) -> None:
    for can_id, data in sensors:
        node.on_hil_frame(can_id, 8, data, now_us)


def test_a_follower_gathers_every_tip_and_publishes_the_feedforward_with_u_ref():
    """Module 1 of 4 on the leader-star graph (its only neighbour is the leader) copies the
    tips of modules 2..4 into its 3N buffer; after its kinematic period the published G and
    g_plan (front buffer) are gravity_feedforward's of those tips and the published u_ref, and
    the 1 kHz steps that follow run the gravity law's step (GravityState primed)."""
    n = 4
    node, sensors = _started(n, 1)
    assert node.agent.graph == commands.GRAPH_LEADER_STAR
    sent = {2: (300000, -200000, 3400000), 3: (-100000, 50000, 3430000),
            4: (20000, 400000, 3390000)}
    for j, (x, y, z) in sent.items():
        can_id, data = _tip_frame(n, j, x, y, z, j)
        assert node.on_arm_frame(can_id, 8, data, 5000) == frames.KIND_MODULE_TIP
    _sense(node, sensors, 10_000)
    node.kinematic_task(10_000)
    assert node.state == frames.STATE_RUNNING
    for j, xyz in sent.items():
        # ModuleTip carries 2^-17 m: the Q24 value is the raw one times 2^7
        got = node.grav.tips_q24[3 * (j - 1):3 * j]
        assert np.abs(np.array(got) - np.array(xyz)).max() <= 1 << 7, (j, got)
    ref = GravityLoadState()
    gravity_feedforward(node.cfg.grav_load, ref, node.grav.tips_q24, node.u_ref,
                        node.cfg.g0_q24)
    front = node.u_ref_front
    assert node.grav.gmat_buf[front] == ref.gmat_q16
    assert node.grav.g_plan_buf[front] == ref.g_plan_q24
    assert any(ref.gmat_q16) and ref.g_plan_q24[2] > 0
    for ms in range(11, 40):
        _sense(node, sensors, 1000 * ms)
        node.dynamic_task(1000 * ms)
    assert isinstance(node.dyn, GravityState) and node.dyn.primed == 1


@pytest.mark.parametrize("law", ["eq14", "gravity"])
def test_the_star_leader_shares_its_plan_only_with_the_gravity_law(law: str):
    """With eq. (14) the leader-star leader sends its measured tip; with the gravity law its
    planned one, p(q_cmd) (here moved away from the measurement)."""
    from firmware.cc_kinematics import cc_tip_q24
    from firmware.codec import FrameCodec

    class Last(NullPort):
        data = b""

        def send(self, can_id: int, data: bytearray, length: int) -> bool:
            if can_id == node.tx_tip.can_id:
                self.data = bytes(data[:length])
            return True

    node, sensors = _started(3, 3, law)
    _sense(node, sensors, 10_000)
    node.kinematic_task(10_000)  # resynchronised, RUNNING
    node.agent.q_cmd[:] = [round(0.1 * Q24), 0, round(0.21 * Q24)]
    port = Last()
    node.arm_port = port
    _sense(node, sensors, 20_000)
    node.kinematic_task(20_000)
    dec = FrameCodec(next(f for f in frames.arm_bus(3).frames if f.name == "ModuleTip_03"))
    raw, fx = [0] * dec.n_signals, [0] * dec.n_signals
    dec.unpack(port.data, raw)
    dec.to_fixed(raw, fx)
    planned = [0, 0, 0]
    cc_tip_q24(round(0.1 * Q24), 0, round(0.21 * Q24), planned)
    sent = np.array(fx[2:5])
    expected = planned if law == "gravity" else node.kin_pose_p
    assert np.abs(sent - expected).max() <= 1 << 7
    assert np.abs(np.array(planned) - node.kin_pose_p).max() > 1e-3 * Q24


def test_the_c_firmware_runs_the_gravity_law_as_the_python():
    """The C firmware takes the gravity law (no refusal any more) and its closed loop is the
    Python's: 6 modules, hanging, 1.5 s on the bus and the plant, every recorded
    configuration, pressure and tip error equal (tests/test_c_node.py checks the two in
    lockstep, frame for frame and state for state)."""
    results = {}
    for firmware in ("c", "python"):
        cfg = LoopConfig(modules=6, firmware=firmware, dynamic_law="gravity",
                         target=(0.1427, -0.3375, 1.1539), duration_s=1.5, plant_kernel="c",
                         record_period_ms=10)
        cfg.check()
        results[firmware] = ClosedLoop(cfg).run()
    c, py = results["c"], results["python"]
    assert len(py.q) > 100 and np.abs(py.q[-1] - py.q[0]).max() > 1e-3  # the arm moved
    np.testing.assert_array_equal(c.q, py.q)
    np.testing.assert_array_equal(c.pressures_kpa, py.pressures_kpa)
    np.testing.assert_array_equal(c.tip_error, py.tip_error)


def test_six_modules_hold_their_shape_and_reach_the_target_with_the_gravity_law():
    """Six modules, hanging, from straight, default rates and bus, the flange Consensus arc
    k = 0.5 1/m, phi = 0.4 rad, s = 0.205 m (about 9 N m at the base): < 1 mm with a
    shape residual < 1 mm after 16 s (Python firmware, C plant kernel)."""
    cfg = LoopConfig(modules=6, strategy="consensus", target=(0.1427, -0.3375, 1.1539),
                     duration_s=16.0, firmware="python", plant_kernel="c",
                     dynamic_law="gravity", record_period_ms=100)
    result = ClosedLoop(cfg).run()
    residual = shape_residual("consensus", result.q[-1], None)
    print(f"6 modules: {result.final_error * 1e3:.3f} mm, 1 mm at {result.time_to(1e-3):.2f} s,"
          f" shape residual {residual * 1e3:.3f} mm")
    assert result.final_error < 1e-3
    assert residual < 1e-3


def _run_args(*extra: str):
    import argparse

    from hil_sim.cli.run import add_arguments

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return parser.parse_args(["--modules", "6", "--target", "0.1427,-0.3375,1.1539", *extra])


def test_softarm_run_takes_the_fast_path_for_the_gravity_law(capsys):
    """--dynamic-law gravity without --firmware: the fast path's C firmware (it has the law),
    no notice; --firmware python is taken as given; without the flag, eq. (14)."""
    from hil_sim.cli.run import FAST_PATH, scenario_config
    from hil_sim.firmwares import fast_firmware

    _, cfg = scenario_config(_run_args("--dynamic-law", "gravity"), FAST_PATH)
    assert cfg.dynamic_law == "gravity" and cfg.firmware == fast_firmware()
    assert "running the Python firmware" not in capsys.readouterr().err
    _, cfg = scenario_config(_run_args("--dynamic-law", "gravity", "--firmware", "python"),
                             FAST_PATH)
    assert cfg.firmware == "python" and cfg.dynamic_law == "gravity"
    _, cfg = scenario_config(_run_args("--firmware", "python"), FAST_PATH)
    assert cfg.dynamic_law == "eq14"


def test_softarm_launch_runs_the_gravity_law_in_its_nodes(monkeypatch):
    """A launch of a scenario with the gravity law gives it to every node it starts: the node
    processes' arguments, and the node a part in this process builds (the mounting too)."""
    import can

    from hil_sim.closed_loop import LoopConfig
    from hil_sim.runtime.launch import Launch, LaunchOptions
    from hil_sim.runtime.node_process import NodeRuntime

    cfg = LoopConfig(modules=6, target=(0.1427, -0.3375, 1.1539), duration_s=5.0,
                     dynamic_law="gravity", gravity="upright")
    launch = Launch(cfg, LaunchOptions(interface="udp_multicast", channel="239.74.163.2",
                                       io_channel="239.74.163.3", time_scale=1.0))
    spawned = []
    monkeypatch.setattr(launch, "_spawn", lambda name, argv, stdin=None: spawned.append(argv))
    launch._start_node(3)
    (argv,) = spawned
    assert argv[argv.index("--dynamic-law") + 1] == "gravity"
    assert argv[argv.index("--mounting") + 1] == "upright"
    buses = [can.Bus(interface="virtual", channel=f"grav-launch-{k}") for k in range(2)]
    try:
        node = NodeRuntime(launch.node_options(3), *buses).node
        assert node.cfg.gravity_law == 1 and node.cfg.g0_q24[2] < 0  # upright: g along -z
    finally:
        for bus in buses:
            bus.shutdown()
