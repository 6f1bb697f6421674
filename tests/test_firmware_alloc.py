"""Allocation-free firmware steps: after warm-up, the steps leave the heap as they found it."""

from __future__ import annotations

import gc
import sys
import tracemalloc

from firmware import agent as ag
from firmware.dynamic_control import DynamicConfig, DynamicState, cc_strain_q24, dyn_step

Q24 = 1 << 24


def make_leader(strategy: int) -> tuple[ag.AgentConfig, ag.AgentState]:
    cfg = ag.AgentConfig(modules=3, index=3)
    st = ag.AgentState(3)
    st.strategy = strategy
    st.graph = ag.GRAPH_STAR
    st.q_meas[:] = [int(0.8 * Q24), int(0.3 * Q24), int(0.21 * Q24)]
    st.q_cmd[:] = st.q_meas
    st.nbr_p[:] = [int(v * Q24) for v in (0.01, -0.02, 0.2, 0.012, -0.018, 0.201, 0, 0, 0)]
    st.nbr_fresh[:] = [1, 1, 0]
    st.p_ref[:] = [int(v * Q24) for v in (0.01, -0.02, 0.2, 0.012, -0.018, 0.201, 0.02, 0, 0.2)]
    st.tip[:] = [int(0.05 * Q24), int(-0.1 * Q24), int(0.6 * Q24)]
    st.tip_fresh = 1
    st.target[:] = [int(0.07 * Q24), int(-0.17 * Q24), int(0.57 * Q24)]
    st.target_fresh = 1
    return cfg, st


def control_steps(count: int, cfg, st, dcfg, dst, u_ref, u_meas, grav) -> None:
    """One kinematic step per ten dynamic steps (100 Hz / 1 kHz), as a node runs them."""
    for n in range(count):
        if n % 10 == 0:
            ag.agent_step(cfg, st)
            st.q_meas[0] = st.q_cmd[0]  # feed the command back as a measurement
            cc_strain_q24(st.q_cmd[0], st.q_cmd[1], st.q_cmd[2], dcfg.inv_length_q24, u_ref)
        dyn_step(dcfg, dst, u_ref, u_meas, grav)


def measure(count: int, strategy: int) -> tuple[int, int]:
    """(change of sys.getallocatedblocks(), tracemalloc peak [B]) over ``count`` steps, each
    measured on its own (tracemalloc allocates for itself while it traces)."""
    cfg, st = make_leader(strategy)
    dcfg = DynamicConfig(modules=3, index=3)
    dst = DynamicState()
    u_ref = [0, 0, 0]
    u_meas = [int(0.1 * Q24), 0, int(0.01 * Q24)]
    grav = [0, 0, int(9.81 * Q24)]
    control_steps(2000, cfg, st, dcfg, dst, u_ref, u_meas, grav)  # warm-up
    gc.collect()
    gc.disable()
    try:
        before = sys.getallocatedblocks()
        control_steps(count, cfg, st, dcfg, dst, u_ref, u_meas, grav)
        after = sys.getallocatedblocks()
        tracemalloc.start()
        control_steps(count, cfg, st, dcfg, dst, u_ref, u_meas, grav)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    finally:
        gc.enable()
    return after - before, peak


def test_ten_thousand_steps_leave_allocated_blocks_unchanged():
    for strategy in (ag.STRATEGY_CONSENSUS, ag.STRATEGY_FORMATION):
        delta, _ = measure(10000 if strategy == ag.STRATEGY_CONSENSUS else 2000, strategy)
        assert abs(delta) <= 2, (strategy, delta)


def test_tracemalloc_peak_is_bounded_and_independent_of_the_step_count():
    _, peak_short = measure(1000, ag.STRATEGY_CONSENSUS)
    _, peak_long = measure(10000, ag.STRATEGY_CONSENSUS)
    print(f"tracemalloc peak: {peak_short} B over 1,000 steps, {peak_long} B over 10,000")
    assert peak_long < 16384  # transient int objects only, never a growing structure
    assert peak_long <= peak_short + 512
