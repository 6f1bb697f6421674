"""firmware/gravity_control.py: the fixed-point 1 kHz step of the gravity-compensated law
against its float64 reference (host/reference/dynamics.py, GravityLaw.step).

* Random sequences of 400 steps (reference and measurement wandering, the IMU tilted away from
  the planned gravity, G of a bent 8-module chain's base module), with the swing damping's
  own-bend term off (the default) and on: every chamber pressure within PRESSURE_TOL of the
  float law's, the loads within LOAD_TOL (measured: at most 0.057 kPa and 0.0006 N m).
* Saturation: a reference beyond the chambers clamps them, counts the step and freezes the
  integral, as the float law does.
* The step allocates nothing: after a warm-up (and a first measurement, which itself holds
  one block, as an empty loop's does), 1000 and 20000 steps leave sys.getallocatedblocks()
  unchanged (in a fresh interpreter, with the collector off).
* Bad configuration values are refused naming the field.
* Closed loop: the fixed-point port (gravity_load + grav_step, hil_sim.reference_loop's
  FixedPointGravityLaw) in the float cascade with the numpy plant reaches the paper's
  3-module Consensus target to < 1 mm within 8 s (as the float law: 1 mm at 5.06 s).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from firmware import params
from firmware.gravity_control import GravityConfig, GravityState, grav_step
from hil_sim.reference_loop import simulate_plant_loop
from host.reference import dynamics

Q24 = 1 << 24
Q16 = 1 << 16
#: |p_fixed - p_float| bound [kPa]: Q24 strains, Q16 G, Q12 loads over 400 steps
PRESSURE_TOL = 0.5
#: |load_fixed - load_float| bound [N m or N]
LOAD_TOL = 0.01


def fx(v: np.ndarray, one: int) -> list[int]:
    return [round(float(x) * one) for x in np.ravel(v)]


def base_module_g(n: int = 8) -> np.ndarray:
    """G of the base module of an n-module arc (k = 0.5 1/m, phi = 0.4 rad)."""
    u = dynamics.strain_from_q(np.tile([0.5, 0.4, params.MODULE_LENGTH_M], (n, 1)))
    mass = dynamics.module_mass()
    h, m = dynamics.distal_moments(u, mass)
    return dynamics.gravity_matrix(u[0], h[1], m[1], mass)


@pytest.mark.parametrize("sky_own", [0.0, 1.0])
def test_step_matches_the_float_law(sky_own: float) -> None:
    rng = np.random.default_rng(7)
    cfg = GravityConfig(sky_own=sky_own)
    st = GravityState()
    law = dynamics.GravityLaw(1, dynamics.GravityLawConfig(sky_own=sky_own))
    gmat = base_module_g()
    gmat_q = fx(gmat, Q16)
    gmat_used = np.array(gmat_q, dtype=float).reshape(3, 3) / Q16
    g = params.GRAVITY_M_S2
    u_ref = np.array([0.45, 0.2, 0.01])
    u = np.array([0.40, 0.25, 0.005])
    tilt = np.array([0.02, -0.01])
    worst_p = worst_load = 0.0
    for _ in range(400):
        u_ref = u_ref + rng.normal(0.0, 2e-3, 3) * [1.0, 1.0, 0.05]
        u = u + 0.05 * (u_ref - u) + rng.normal(0.0, 1e-3, 3) * [1.0, 1.0, 0.05]
        tilt = tilt + rng.normal(0.0, 1e-3, 2)
        g_plan = g * np.array([0.1, -0.2, np.sqrt(1.0 - 0.05)])
        g_imu = g_plan + g * np.cross(g_plan / g, [tilt[0], tilt[1], 0.0])
        ur, um = fx(u_ref, Q24), fx(u, Q24)
        gp, gi = fx(g_plan, Q24), fx(g_imu, Q24)
        grav_step(cfg, st, ur, um, gi, gp, gmat_q)
        p_float = law.step(np.array(ur)[None] / Q24, np.array(um)[None] / Q24,
                           np.array(gp)[None] / Q24, gmat_used[None], np.array(gi)[None] / Q24)
        p_fixed = np.array(st.pressure_kpa_q16) / Q16
        worst_p = max(worst_p, float(np.abs(p_fixed - p_float[0] / 1e3).max()))
        load_float = (p_float[0] - params.P_BIAS_PA) @ np.linalg.inv(law.a_inv).T
        worst_load = max(worst_load, float(np.abs(np.array(st.load_q12) / 4096 - load_float)
                                           .max()))
    assert st.saturated_steps == 0
    assert worst_p < PRESSURE_TOL
    assert worst_load < LOAD_TOL


def test_saturation_freezes_the_integral() -> None:
    cfg = GravityConfig()
    st = GravityState()
    g = [0, 0, round(params.GRAVITY_M_S2 * Q24)]
    zero_g = [0] * 9
    for _ in range(5):
        grav_step(cfg, st, [8 * Q24, 0, 0], [0, 0, 0], g, g, zero_g)
    assert st.saturated_steps == 5
    assert st.integral_q30 == [0, 0, 0]
    assert max(st.pressure_kpa_q16) == cfg.p_max_q16
    for _ in range(5):
        grav_step(cfg, st, [Q24 // 100, 0, 0], [0, 0, 0], g, g, zero_g)
    assert st.saturated_steps == 5
    assert st.integral_q30[0] > 0


ALLOC_PROBE = """
import gc, sys
from firmware.gravity_control import GravityConfig, GravityState, grav_step
from hil_sim.reference_loop import simulate_plant_loop
cfg, st = GravityConfig(sky_own=1.0), GravityState()
g = [1 << 20, -(1 << 21), 164000000]
gi = [1 << 21, -(1 << 20), 164000000]
gm = [3000, -70000, 1200, 90000, 2000, -500, 10, 20, -21000]
ur = [7000000, 3000000, 100000]
um = [6000000, 3500000, 90000]
def run(k):
    for n in range(k):
        um[0] = 6000000 + (n % 50) * 1000
        gi[1] = -(1 << 20) + (n % 30) * 5000
        grav_step(cfg, st, ur, um, gi, g, gm)
run(2000)
gc.collect()
gc.disable()
deltas = []
for k in (1000, 1000, 20000):  # the first measurement warms the measuring up
    before = sys.getallocatedblocks()
    run(k)
    deltas.append(sys.getallocatedblocks() - before)
print(deltas[1], deltas[2])
"""


def test_step_allocates_nothing() -> None:
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-c", ALLOC_PROBE], capture_output=True, text=True,
                         cwd=root, timeout=120, check=True)
    short, long = map(int, out.stdout.strip().splitlines()[-1].split())
    assert short == long == 0


@pytest.mark.parametrize("name, value", [("kp_scale", 0.0), ("ki_per_s", -1.0),
                                         ("sky_cutoff_hz", float("nan")), ("sky_own", True)])
def test_bad_configuration_is_refused(name: str, value: object) -> None:
    with pytest.raises(ValueError, match=f"gravity.{name}"):
        GravityConfig(**{name: value})


def test_the_port_holds_the_arm_in_closed_loop() -> None:
    r = simulate_plant_loop(3, "consensus", np.array([0.0723, -0.175, 0.574]), duration=8.0,
                            dynamic="fixed")
    assert r.time_to(1e-3) < 8.0
    assert r.final_error < 1e-3
    assert np.all(r.saturated_steps == 0)
