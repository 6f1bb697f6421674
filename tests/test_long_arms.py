"""Long arms with the plant in the loop (issue 18): one run per module count, hanging, from
straight, default rates (100 Hz / 1 kHz, plant 1 ms, 1 Mbit/s), the gravity law with its
long-arm leader and followers, the C firmware (test_c_node: the Python firmware's logs byte
for byte), the C plant kernel; targets of the feasibility generator (bench/sweep_long_arms.py
prints them) and issue 18's 8-module arc. Bounds: final tip error and shape residual below
1 mm, 1 mm within 30 s up to 8 modules and within 45 s beyond. And N = 12 with 20 % frame
loss (scenarios/long_12_loss20.toml; the other fault cases are the README's commands).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from hil_sim.closed_loop import ClosedLoop, LoopConfig
from hil_sim.scenario import load_scenario
from hil_sim.summary import shape_residual
from host.plant.feasibility import feasible_targets

ROOT = Path(__file__).resolve().parents[1]
CASES = [
    # modules, strategy, target [m] (8: issue 18's arc; 12, 16: generator seed 18), duration
    (8, "consensus", (0.2475, -0.5854, 1.4623), 20.0),
    (12, "bipartite", (-0.0917, 0.0844, 2.4937), 30.0),
    (16, "consensus", (-0.0911, 0.0641, 3.4195), 45.0),
]


def _check(cfg: LoopConfig) -> None:
    result = ClosedLoop(cfg).run()
    residual = shape_residual(cfg.strategy, result.q[-1], cfg.p_ref)
    t1 = result.time_to(1e-3)
    print(f"{cfg.modules} {cfg.strategy}: {result.final_error * 1e3:.3f} mm, 1 mm at "
          f"{t1:.2f} s, shape residual {residual * 1e3:.3f} mm")
    assert result.final_error < 1e-3
    assert residual < 1e-3
    assert t1 <= (30.0 if cfg.modules <= 8 else 45.0)


@pytest.mark.parametrize(("modules", "strategy", "target", "duration"), CASES,
                         ids=[f"{n}-{s}" for n, s, _, _ in CASES])
def test_a_long_arm_reaches_its_target_with_its_shape(modules: int, strategy: str,
                                                       target: tuple, duration: float):
    _check(LoopConfig(modules=modules, strategy=strategy, target=target, duration_s=duration,
                      firmware="c", plant_kernel="c", dynamic_law="gravity",
                      record_period_ms=100))


def test_a_twelve_module_formation_reaches_the_target_with_its_shape():
    """The sweep's 12-module Formation target -0.1376,-0.5639,2.3640 (the generator's fifth,
    seed 18): 1.256 mm after 45 s before its followers ramped their offsets along the
    leader's path and the flange Formation leader planned its warm start (the arm rang its
    first mode from the followers' step at the start and from phase 2 starting 0.2-0.5 m
    off); now 1 mm at 33.40 s (sweep), so 40 s."""
    shapes, _ = feasible_targets(12, "formation", 5, seed=18)
    target = tuple(float(v) for v in shapes[4].target)
    assert np.max(np.abs(np.subtract(target, (-0.1376, -0.5639, 2.3640)))) < 1e-4
    _check(LoopConfig(modules=12, strategy="formation", target=target, p_ref=shapes[4].p_ref,
                      duration_s=40.0, firmware="c", plant_kernel="c", dynamic_law="gravity",
                      record_period_ms=100))


def test_twelve_modules_reach_the_target_with_20_percent_frame_loss():
    cfg, _ = load_scenario(ROOT / "scenarios" / "long_12_loss20.toml")
    assert cfg.loss == 0.2 and cfg.modules == 12 and cfg.dynamic_law == "gravity"
    _check(dataclasses.replace(cfg, firmware="c", plant_kernel="c", record_period_ms=100))


def test_a_bipartite_plan_keeps_the_chambers_inside_the_generators_margin_on_its_way():
    """The sweep's 12-module Bipartite target whose plan swept phi through pi/2 (a planar
    arc of 12 modules half way: modules 1-4 at 8,000 kPa at 6 s, 1.77 m off, 2.7 mm after
    45 s): on the branch nearest the start, 10 s, every recorded pressure stays inside
    [P_MIN + 0.5 MPa, P_MAX - 0.5 MPa], the band the feasibility generator holds the final
    shape in, and the tip is within 15 mm at the end of the path (before: 82 mm at 10.5 s)."""
    from firmware.params import P_MAX_PA, P_MIN_PA
    from host.plant.feasibility import MARGIN_PA

    cfg = LoopConfig(modules=12, strategy="bipartite", target=(-0.4427, -0.2959, 2.4918),
                     duration_s=10.0, firmware="c", plant_kernel="c", dynamic_law="gravity",
                     record_period_ms=100)
    result = ClosedLoop(cfg).run()
    p = result.pressures_kpa * 1e3
    print(f"12 bipartite: {p.min() / 1e3:.0f}..{p.max() / 1e3:.0f} kPa, "
          f"{result.final_error * 1e3:.3f} mm at 10 s")
    assert p.min() > P_MIN_PA + MARGIN_PA
    assert p.max() < P_MAX_PA - MARGIN_PA
    assert result.final_error < 15e-3
