"""The calibration behind ``--time-scale auto`` (hil_sim/runtime/calibrate.py): the stepped
clock, the scale rule, the frame counts of a measured arm, the capacity probe, a CPU-bound
process on the same core seen by the measurement, and ``softarm calibrate``."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from firmware import frames
from hil_sim.closed_loop import LoopConfig
from hil_sim.runtime.calibrate import (
    LATE_MARGIN,
    LATE_MIN_STARTS,
    SteppedTimeBase,
    choose_scale,
    frame_cost_s,
    latency_scale,
    measure_parts,
    parallel_capacity,
    part_frames,
    spin_rate,
)
from hil_sim.runtime.deadline import LoopStats
from hil_sim.runtime.launch import LaunchOptions, node_options, plant_options

ROOT = Path(__file__).resolve().parents[1]


def test_stepped_clock_jumps_over_sleeps_only() -> None:
    clock = SteppedTimeBase()
    assert clock.now_ns() == 0 and clock.scale == 1.0
    clock.sleep(0.0025)
    clock.sleep(0)
    clock.sleep(1e-12)  # at least 1 ns, so a waiting loop always moves on
    assert clock.now_ns() == 2_500_001


def test_scale_rule() -> None:
    loads = {"PLANT": 0.6, "MODULE_01": 0.2, "MODULE_02": 0.2, "LAUNCHER": 0.05}
    # one thread: every load adds up
    assert choose_scale(loads, False, 2.0, 2.0) == pytest.approx((1.05, 2.1))
    # processes on a capacity of 2 CPUs: the busiest process sets it
    assert choose_scale(loads, True, 2.0, 2.0) == pytest.approx((0.6, 1.2))
    # on half a CPU the sum does
    assert choose_scale(loads, True, 0.5, 2.0) == pytest.approx((2.1, 4.2))
    # a light arm on an idle machine runs in real time, never faster
    assert choose_scale({"executor": 0.1}, False, 2.0, 2.0)[1] == 1.0
    # rounded up to 0.1
    assert choose_scale({"executor": 0.501}, False, 2.0, 2.0)[1] == 1.1


def _arm(modules: int) -> tuple[LoopConfig, LaunchOptions]:
    cfg = LoopConfig(modules=modules, target=(0.0, -0.1, 0.4))
    return cfg, LaunchOptions(kinematic_hz=50.0, dynamic_hz=500.0, plant_dt_ms=2.0)


def test_measured_arm_counts_every_part_and_the_frames_it_pays_for() -> None:
    cfg, opts = _arm(2)
    m = measure_parts(cfg, [node_options(cfg, opts, i) for i in (1, 2)],
                      plant_options(cfg, opts), seconds=0.2, warmup_s=0.1)
    assert set(m.load) == {"PLANT", "MODULE_01", "MODULE_02", "HOST", "LOGGER"}
    assert all(v > 0 for v in m.load.values())
    assert 0.0 < m.cpu_share <= 1.0
    # every part's work happened inside the measured wall time
    assert sum(m.load.values()) * 0.2 <= m.wall_s * 1.05
    # sent per arm second: a pressure command per dynamic period, a tip frame per kinematic
    # period and a heartbeat per status period; the plant 2 pose frames per module and step,
    # a gravity frame every 10 steps, and the tracker's 2 frames per kinematic period
    per_node = 500 + 50 + 1000 / frames.STATUS_PERIOD_MS
    assert m.tx_per_s["MODULE_01"] == pytest.approx(per_node, rel=0.1)
    assert m.tx_per_s["PLANT"] == pytest.approx(2 * 2 * 500 + 2 * 50 + 2 * 50, rel=0.1)
    # a node receives its own sensor samples and every other arm frame
    assert m.rx_per_s["MODULE_01"] == pytest.approx(
        2 * 500 + 50 + (50 + 10) + 2 * 50 + m.tx_per_s["HOST"], rel=0.15)
    # the logger receives every arm-bus frame
    arm = sum(m.tx_per_s[k] for k in ("MODULE_01", "MODULE_02", "HOST")) \
        - 2 * 500 + 2 * 50  # pressure commands are HIL frames; the tracker is arm bus
    assert m.rx_per_s["LOGGER"] == pytest.approx(arm, rel=0.1)
    # udp_multicast hands a socket its own frames back: they cost again
    assert part_frames(m, "udp_multicast")["PLANT"] == pytest.approx(
        part_frames(m, "virtual")["PLANT"] + m.tx_per_s["PLANT"])


def test_frame_cost_on_a_virtual_channel() -> None:
    cost = frame_cost_s("virtual", "calibrate-test-io", {}, count=200)
    assert 0.0 < cost < 1e-3


def test_spin_rate_is_per_wall_second() -> None:
    t0 = time.perf_counter()
    rate = spin_rate(t0 + 0.1)
    assert time.perf_counter() - t0 >= 0.1 and rate > 0


def _hog(core: int) -> subprocess.Popen:
    return subprocess.Popen(["taskset", "-c", str(core), sys.executable, "-c",
                             "while True: pass"])


def test_capacity_of_one_cpu_is_one() -> None:
    """One child on one CPU runs as fast as the lone loop. The lone loop and the child spin in
    two windows one after the other, so work that starts on the machine between them (the
    other test worker's processes) takes from one only: of three measurements the best is the
    one that other work disturbed least, each capped at 1."""
    capacities = [parallel_capacity(1) for _ in range(3)]
    assert all(0.0 < c <= 1.0 for c in capacities)
    assert max(capacities) > 0.7, capacities


def _calibrate_json(*taskset: str) -> dict:
    proc = subprocess.run([*taskset, sys.executable, "-m", "hil_sim.cli", "calibrate", "--json",
                           "--kinematic-hz", "50", "--dynamic-hz", "500", "--plant-dt-ms", "2",
                           "--calibrate-s", "0.3", "--processes"],
                          cwd=ROOT, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_a_cpu_hog_on_the_same_core_raises_the_scale(record_property) -> None:
    """Calibration and a CPU-bound process pinned to one core: the measurement sees the hog
    (about half the core's time is not ours), so the loads are the wall time the parts took
    beside it, about twice their CPU time (test_scale_rule: larger loads, a larger
    scale)."""
    core = min(os.sched_getaffinity(0))
    hog = _hog(core)
    try:
        time.sleep(0.3)
        cal = _calibrate_json("taskset", "-c", str(core))
    finally:
        hog.kill()
        hog.wait()
    text = (f"with a hog on CPU {core}: {cal['cpu_share']:.2f} of the wall time was ours, "
            f"capacity {cal['capacity']:.2f} CPU, scale {cal['scale']:g}")
    print(text)
    record_property("timing", text)
    assert cal["cpus"] == 1 and cal["capacity"] <= 1.0
    assert cal["cpu_share"] < 0.75


def test_calibrate_prints_a_scale_launch_accepts() -> None:
    proc = subprocess.run([sys.executable, "-m", "hil_sim.cli", "calibrate", "--modules", "2",
                           "--target", "0.05,-0.1,0.38", "--calibrate-s", "0.1"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    first = proc.stdout.splitlines()[0]
    assert first.startswith("calibration: time scale ") and "margin 2 x demand" in first
    scale = float(first.split()[3])
    assert scale >= 1.0
    assert f"--time-scale {scale:g}" in proc.stdout


def test_the_latency_scale_puts_the_late_wake_ups_within_the_period() -> None:
    fast = LoopStats(1_000_000)  # a 1 ms loop, measured at scale 2
    for k in range(200):  # 99 % of the starts 0.1 ms late on the arm clock, 1 % 0.9 ms
        fast.record(k * 1_000_000 + (900_000 if k % 100 == 0 else 100_000), k * 1_000_000)
    slow = LoopStats(10_000_000)
    for k in range(50):
        slow.record(k * 10_000_000 + 2_000_000, k * 10_000_000)
    few = LoopStats(1_000_000)  # too few starts to count
    for k in range(LATE_MIN_STARTS - 1):
        few.record(k * 1_000_000 + 5_000_000, k * 1_000_000)
    # the 99th percentile of the fast loop (0.9 ms arm = 1.8 ms wall at scale 2) asks for
    # 1.5 x 1.8 = 2.7; the slow loop for 1.5 x 4 ms / 10 ms = 0.6
    assert latency_scale([fast, slow, few], 2.0) == pytest.approx(
        math.ceil(LATE_MARGIN * 1.8 * 10 - 1e-9) / 10)
    assert latency_scale([slow, few], 2.0) == 1.0  # never below real time
    assert latency_scale([], 3.0) == 1.0
