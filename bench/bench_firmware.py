"""Microseconds per kinematic and dynamic step of the Python firmware and of its C twin
(firmware/c/, called through cffi), beside the float64 reference, in one run (ratios side by
side: this machine is noisy).

    python3 bench/bench_firmware.py [--repeat 2000]

The C figures include cffi's call overhead (about 0.3 us a call here; the dynamic step is three
calls), so they bound the C from above; on a microcontroller, instructions are the measure
(the Cortex-M issue). Where the C core cannot be built, its column says so and the rest runs.

Kinematic step: firmware.agent.agent_step of one module (a follower, and the leader with its
family Jacobian, for each strategy; the planned leader's once-per-target solve for N = 12,
16) against host.reference.laws.law_rates for the whole arm
divided by N (the reference is vectorised over modules). Dynamic step: the node's IK from the
sensed pose + strain + firmware.dynamic_control.dyn_step, against the float equivalent
(host.plant.sensors.fit_cc + numpy PID).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from firmware import agent as ag
from firmware import commands
from firmware.cc_kinematics import cc_ik_q24, cc_rotation_q30, cc_tip_q24
from firmware.dynamic_control import DynamicConfig, DynamicState, cc_strain_q24, dyn_step
from firmware.params import MODULE_LENGTH_M
from hil_sim import cfirmware
from host.reference.kinematics import position
from host.reference.laws import LawConfig, branch_hints, law_rates
from host.reference.shapes import random_case

Q24 = 1 << 24


def per_call_us(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(repeat):
            fn()
        best = min(best, (time.perf_counter() - t0) / repeat)
    return best * 1e6


def firmware_agent(n: int, strategy: str, index: int):
    case = random_case(n, strategy, np.random.default_rng(1))
    cfg = ag.AgentConfig(modules=n, index=index)
    st = ag.AgentState(n)
    st.strategy = commands.STRATEGY_NAMES.index(strategy)
    st.graph = commands.GRAPH_LEADER_STAR
    q = case.q[index - 1] * 0.9
    st.q_meas[:] = [int(v * Q24) for v in q]
    st.q_cmd[:] = st.q_meas
    st.nbr_p[:] = [int(v * Q24) for v in position(case.q * 0.9).ravel()]
    st.nbr_fresh[:] = [1] * n
    st.p_ref[:] = [int(v * Q24) for v in case.p_ref.ravel()]
    st.tip[:] = [int(v * Q24) for v in case.target * 0.98]
    st.target[:] = [int(v * Q24) for v in case.target]
    st.tip_fresh = st.target_fresh = 1
    return cfg, st


def python_step(cfg: ag.AgentConfig, st: ag.AgentState, step=ag.agent_step):
    """One call of the Python agent function ``step`` on this config and state."""
    return lambda: step(cfg, st)


def c_step(core, cfg: ag.AgentConfig, st: ag.AgentState, step: str = "agent_step"):
    """One call of the C twin's ``step`` on copies of the Python config and state."""
    lib, ffi = core
    c_cfg = ffi.new("struct agent_config *")
    c_st = ffi.new("struct agent_state *")
    cfirmware.copy_to_c(ffi, c_cfg, cfg)
    cfirmware.copy_to_c(ffi, c_st, st)
    function = getattr(lib, step)
    return lambda: function(c_cfg, c_st)


def firmware_planner(n: int, strategy: str):
    """The planned leader's one-period solve (ag.plan_leader, 540 family evaluations)."""
    case = random_case(n, strategy, np.random.default_rng(1))
    cfg = ag.AgentConfig(modules=n, index=n, plan=True)
    st = ag.AgentState(n)
    st.strategy = commands.STRATEGY_NAMES.index(strategy)
    st.q_meas[:] = [int(v * Q24) for v in (1e-4, 0.0, MODULE_LENGTH_M)]
    st.target[:] = [int(v * Q24) for v in case.target]
    return cfg, st


def reference_law(n: int, strategy: str):
    case = random_case(n, strategy, np.random.default_rng(1))
    cfg = LawConfig(strategy=strategy)
    q = case.q * 0.9
    p_rx = np.broadcast_to(position(q), (n, n, 3)).copy()
    z = case.p_ref[:, None, :] - case.p_ref[None, :, :]
    tip = case.target * 0.98
    hints = branch_hints(case.p_ref)
    return lambda: law_rates(cfg, q, p_rx, tip, np.eye(3), case.target, z, hints)


def firmware_dynamic(core=None):
    """The node's dynamic step in Python, or with ``core`` = (lib, ffi) in C."""
    cfg = DynamicConfig(modules=3, index=1)
    st = DynamicState()
    q = [int(0.9 * Q24), int(0.3 * Q24), int(0.21 * Q24)]
    p = [0, 0, 0]
    rot = [0] * 9
    cc_tip_q24(q[0], q[1], q[2], p)
    cc_rotation_q30(q[0], q[1], q[2], rot)
    q_meas = [0, 0, 0]
    u_meas = [0, 0, 0]
    u_ref = [int(0.85 * Q24), int(0.2 * Q24), int(0.02 * Q24)]
    grav = [0, 0, int(9.81 * Q24)]

    def step() -> None:
        cc_ik_q24(p, rot, q[1], q_meas)
        cc_strain_q24(q_meas[0], q_meas[1], q_meas[2], cfg.inv_length_q24, u_meas)
        dyn_step(cfg, st, u_ref, u_meas, grav)

    if core is None:
        return step
    lib, ffi = core
    c_cfg = ffi.new("struct dynamic_config *")
    c_st = ffi.new("struct dynamic_state *")
    cfirmware.copy_to_c(ffi, c_cfg, cfg)
    cfirmware.copy_to_c(ffi, c_st, st)
    c_p, c_rot, c_u_ref, c_grav = (ffi.new("int32_t[]", v) for v in (p, rot, u_ref, grav))
    c_q, c_u = ffi.new("int32_t[3]"), ffi.new("int32_t[3]")
    inv_length = cfg.inv_length_q24

    def c_step() -> None:
        lib.cc_ik_q24(c_p, c_rot, q[1], c_q)
        lib.cc_strain_q24(c_q[0], c_q[1], c_q[2], inv_length, c_u)
        lib.dyn_step(c_cfg, c_st, c_u_ref, c_u, c_grav)

    return c_step


def reference_dynamic():
    from host.plant.sensors import fit_cc
    from host.reference.kinematics import position, rotation

    q = np.array([0.9, 0.3, 0.21])
    rot, pos = rotation(q), position(q)
    kp = np.array([6.36, 6.36, 28274.0])
    integ = np.zeros(3)
    u_ref = np.array([0.85, 0.2, 0.02])
    a_inv = np.linalg.inv(np.array([[0.0, 1.0, -1.0], [-1.0, 0.5, 0.5], [1.0, 1.0, 1.0]]))

    def step() -> None:
        q = fit_cc(rot, pos, 0.3)
        u = np.array([q[0] * np.cos(q[1]), q[0] * np.sin(q[1]), q[2] / MODULE_LENGTH_M - 1.0])
        e = u_ref - u
        integ[:] += e * 1e-3
        a_inv @ (kp * e + integ)

    return step


def row(name: str, python_us: float, c_us: float | None, ref_us: float | None) -> str:
    """One line of the table: Python, C and float reference [us], Python/C and Python/ref."""
    c = f"{c_us:9.2f}" if c_us is not None else f"{'-':>9s}"
    speedup = f"{python_us / c_us:8.1f}" if c_us else f"{'-':>8s}"
    ref = f"{ref_us:13.1f} {python_us / ref_us:8.2f}" if ref_us else f"{'':13s} {'':8s}"
    return f"{name:44s} {python_us:11.1f} {c} {speedup} {ref}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=500)
    args = parser.parse_args()
    r = args.repeat
    try:
        core = cfirmware.load()
    except cfirmware.CBuildError as exc:
        core = None
        print(f"C firmware: {exc}; its column is left empty")
    print(f"{'step':44s} {'Python us':>11s} {'C us':>9s} {'Py / C':>8s} {'float ref us':>13s} "
          f"{'Py / ref':>8s}")
    for n in (3, 5, 8):
        for strategy in commands.STRATEGY_NAMES:
            ref_us = per_call_us(reference_law(n, strategy), max(20, r // 10)) / n
            for role, index, repeat in (("follower", 1, r), ("leader", n, max(20, r // 5))):
                cfg, st = firmware_agent(n, strategy, index)
                c_us = per_call_us(c_step(core, cfg, st), repeat * 10) if core else None
                python_us = per_call_us(python_step(cfg, st), repeat)
                print(row(f"kinematic N={n} {strategy:10s} {role}", python_us, c_us, ref_us))
    for n in (12, 16):
        for strategy in ("consensus", "bipartite"):
            cfg, st = firmware_planner(n, strategy)
            c_us = per_call_us(c_step(core, cfg, st, "plan_leader"), 1) if core else None
            python_us = per_call_us(python_step(cfg, st, ag.plan_leader), 1)
            print(row(f"planner N={n} {strategy:10s} (once per target)", python_us, c_us, None))
    c_us = per_call_us(firmware_dynamic(core), r * 40) if core else None
    print(row("dynamic (IK + strain + PID + A^-1)", per_call_us(firmware_dynamic(), r * 4),
              c_us, per_call_us(reference_dynamic(), r * 4)))


if __name__ == "__main__":
    main()
