"""The float64 reference of the gravity-compensated dynamic controller (issue 18).

* strain_geometry is the flange-frame CC module: its tip position is eq. (1)'s and its
  rotation DESIGN.md's R(q) untwisted by Rz(-phi), for random configurations; strain_from_tip
  inverts it (what a module reconstructs from a broadcast tip frame).
* distal_moments equals the brute-force first moment of mass of the chain (each module's
  centroid by quadrature along its arc, chained in flange frames).
* gravity_matrix's closed form equals central differences of W (random configurations,
  the series branch included).
* gravity_matrix reduces, for one module at small curvature and rest length, to the
  firmware's own-weight terms M_g = m s^2 / (6 L) (g_y, -g_x), F_g = -m g_z / 2
  (firmware/dynamic_control.py); stretched, to m s / 6 (the plant's coordinates).
* Statically, the feed-forward K(u_bar) + G g_b of the issue's 8-module target holds the plant
  (host/plant, static equilibrium at those pressures) within 2 mm of the target tip (measured
  1.13 mm; the elastic term alone: 447 mm).
* family_jacobian_flange: the consensus family in flange frames is one planar arc of length
  N s, and its Jacobian is the arc's (chain rule on s).
* GravityLaw freezes a module's integral while one of its chambers saturates.
* The linear analysis (bench/delay_margin.py) at N = 8: the gravity law is stable with 5 ms
  of loop delay (measured margin 13 ms), eq. (14) at the firmware's defaults is not
  (measured 2 ms), and the IMU-applied variant's first mode is damped less.
* Closed loop with the numpy plant (hil_sim.reference_loop.simulate_plant_loop), hanging, from
  straight: the paper's 3-module Consensus target to < 1 mm within 8 s (measured 1 mm at
  5.06 s, 0.004 mm at 15 s).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from firmware import params
from hil_sim.reference_loop import simulate_plant_loop
from host.plant.plant import Plant, PlantConfig
from host.plant.sensors import SensorConfig
from host.reference import dynamics
from host.reference.kinematics import kinematics, position, rot_z
from host.reference.laws import family_jacobian_flange

L = params.MODULE_LENGTH_M
ROOT = Path(__file__).resolve().parents[1]
TARGET_8 = np.array([0.2475, -0.5854, 1.4623])


def random_q(rng: np.random.Generator, n: int) -> np.ndarray:
    """n configurations with |k s| <= 1.5 rad, any phi, s in [0.8, 1.2] L."""
    s = rng.uniform(0.8, 1.2, n) * L
    return np.stack([rng.uniform(-1.5, 1.5, n) / s, rng.uniform(-np.pi, np.pi, n), s], -1)


def chain(u: np.ndarray) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """Tip [m], base rotations of every module and the tip rotation, in flange frames."""
    rot, pos, _ = dynamics.strain_geometry(u)
    tip = np.zeros(3)
    r = np.eye(3)
    bases = []
    for i in range(len(u)):
        bases.append(r)
        tip = tip + r @ pos[i]
        r = r @ rot[i]
    return tip, bases, r


def test_strain_geometry_is_the_flange_frame_module() -> None:
    q = random_q(np.random.default_rng(1), 50)
    rot, pos, _ = dynamics.strain_geometry(dynamics.strain_from_q(q))
    p_ref, r_ref, _ = kinematics(q)
    assert np.abs(pos - p_ref).max() < 1e-12
    assert np.abs(rot - r_ref @ rot_z(-q[:, 1])).max() < 1e-12
    u = dynamics.strain_from_q(q)
    assert np.abs(dynamics.strain_from_tip(pos) - u).max() < 1e-9
    straight = dynamics.strain_from_tip(np.array([0.0, 0.0, 0.9 * L]))
    assert np.allclose(straight, [0.0, 0.0, -0.1])


def test_distal_moments_equal_the_brute_force_sum() -> None:
    rng = np.random.default_rng(2)
    u = dynamics.strain_from_q(random_q(rng, 6))
    mass = dynamics.module_mass()
    h, m = dynamics.distal_moments(u, mass)
    # brute force for the chain beyond module 2 (rows 2..5), in the base frame of module 3
    sub = u[2:]
    total = np.zeros(3)
    r = np.eye(3)
    origin = np.zeros(3)
    samples = 2000
    for j in range(len(sub)):
        s = L * (1.0 + sub[j, 2])
        sigma = (np.arange(samples) + 0.5) / samples  # midpoints along the arc
        uu = np.tile(sub[j], (samples, 1))
        uu[:, 2] = sigma * s / L - 1.0  # the same curvature over a shorter arc
        _, pts, _ = dynamics.strain_geometry(uu)
        total += mass * (origin + r @ pts.mean(axis=0))
        rot, pos, _ = dynamics.strain_geometry(sub[j])
        origin = origin + r @ pos
        r = r @ rot
    assert m[2] == pytest.approx(4 * mass)
    assert np.abs(h[2] - total).max() < 1e-6 * mass
    assert np.all(h[-1] == 0.0) and m[-1] == 0.0


@pytest.mark.parametrize("eps", [0.0, 0.02])
def test_gravity_matrix_reduces_to_the_firmware_own_weight(eps: float) -> None:
    mass = dynamics.module_mass()
    u = np.array([1e-4, -2e-4, eps])
    s = L * (1.0 + eps)
    gmat = dynamics.gravity_matrix(u, np.zeros(3), 0.0, mass)
    # m s / 6: the firmware's m s^2 / (6 L) at rest length; off it the projection on the
    # plant's coordinates (bend per reference length) brings a factor L / s
    expect = np.array([[0.0, mass * s / 6.0, 0.0],
                       [-mass * s / 6.0, 0.0, 0.0],
                       [0.0, 0.0, -mass / 2.0]])
    assert np.abs(gmat - expect).max() < 1e-4 * mass * L  # terms of order k s = 5e-5


def fd_gravity_matrix(u: np.ndarray, h_d: np.ndarray, m_d: float, mass: float,
                      step: float = 1e-6) -> np.ndarray:
    """G = -(1 / L) dW/dw^T by central differences of W = m c + m_d p + R h_d."""
    s = L * (1.0 + u[2])
    w = np.array([u[0] * s / L, u[1] * s / L, u[2]])
    out = np.empty((3, 3))
    for col in range(3):
        vals = []
        for sign in (1.0, -1.0):
            ww = w.copy()
            ww[col] += sign * step
            ss = L * (1.0 + ww[2])
            rot, pos, cen = dynamics.strain_geometry(np.array([ww[0] * L / ss, ww[1] * L / ss,
                                                               ww[2]]))
            vals.append(mass * cen + m_d * pos + rot @ h_d)
        out[col] = -(vals[0] - vals[1]) / (2.0 * step) / L
    return out


def test_gravity_matrix_closed_form_equals_differences() -> None:
    rng = np.random.default_rng(4)
    mass = dynamics.module_mass()
    q = random_q(rng, 40)
    q[:5, 0] *= 1e-4  # the series branch (|theta| < 1e-3)
    for qi in q:
        u = dynamics.strain_from_q(qi)
        h_d = rng.normal(0.0, 2.0, 3)
        m_d = float(rng.uniform(0.0, 10.0))
        closed = dynamics.gravity_matrix(u, h_d, m_d, mass)
        assert np.abs(closed - fd_gravity_matrix(u, h_d, m_d, mass)).max() < 1e-6


def test_feed_forward_holds_the_eight_module_target_statically() -> None:
    n = 8
    q = np.tile([0.5, 0.4, L], (n, 1))  # the planar arc in flange frames
    u = dynamics.strain_from_q(q)
    tip, bases, _ = chain(u)
    assert np.abs(tip - TARGET_8).max() < 1e-4
    g0 = np.array([0.0, 0.0, params.GRAVITY_M_S2])
    g_b = np.array([b.T @ g0 for b in bases])
    mass = dynamics.module_mass()
    h, m = dynamics.distal_moments(u, mass)
    law = dynamics.GravityLaw(n, dynamics.GravityLawConfig())
    plant = Plant(PlantConfig(n_modules=n, sensors=SensorConfig(frames="material")))
    cc = q.copy()
    cc[1:, 1] = 0.0  # q_from_cc takes the bending planes as increments
    errors = []
    for gmat in (np.zeros((n, 3, 3)), dynamics.gravity_matrix(u, h[1:], m[1:], mass)):
        load = law.stiff * u + np.einsum("nij,nj->ni", gmat, g_b)
        p = params.P_BIAS_PA + load @ law.a_inv.T
        assert p.min() > params.P_MIN_PA and p.max() < params.P_MAX_PA
        plant.reset(q=plant.static_equilibrium(p, plant.q_from_cc(cc)))
        errors.append(float(np.linalg.norm(plant.ground_truth().frame_pos[-1] - TARGET_8)))
    assert errors[0] > 0.3  # the elastic term alone
    assert errors[1] < 2e-3


def test_flange_family_is_one_planar_arc() -> None:
    for n in (1, 4, 9):
        q = np.array([0.7, 0.3, 1.1 * L])
        jac, tip = family_jacobian_flange(q, n, "consensus")
        arc = np.array([q[0], q[1], n * q[2]])
        _, _, j_arc = kinematics(arc)
        assert np.abs(tip - position(arc)).max() < 1e-12
        j_expect = j_arc * np.array([1.0, 1.0, n])
        assert np.abs(jac - j_expect).max() < 1e-5


def test_integral_freezes_while_saturated() -> None:
    law = dynamics.GravityLaw(2, dynamics.GravityLawConfig(), rate_hz=1000.0)
    g = np.tile([0.0, 0.0, params.GRAVITY_M_S2], (2, 1))
    gmat = np.zeros((2, 3, 3))
    u_ref = np.array([[8.0, 0.0, 0.0], [0.01, 0.0, 0.0]])  # module 1 beyond its chambers
    u_meas = np.zeros((2, 3))
    for _ in range(10):
        p = law.step(u_ref, u_meas, g, gmat, g)
    assert p[0].max() == params.P_MAX_PA or p[0].min() == params.P_MIN_PA
    assert np.all(law.integral[0] == 0.0)
    assert law.integral[1, 0] == pytest.approx(0.01 * 10 * 1e-3)
    assert law.saturated_steps.tolist() == [10, 0]


def test_delay_analysis_separates_the_laws_at_eight_modules() -> None:
    spec = importlib.util.spec_from_file_location("delay_margin",
                                                  ROOT / "bench" / "delay_margin.py")
    dm = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(dm)
    arm = dm.LinearArm(8, 1e-3)

    def radius(law: str, delay: int) -> float:
        t = dm.closed_loop(arm, dm.law_gains(arm, law, {}), delay)
        return float(np.abs(np.linalg.eigvals(t)).max())

    assert radius("gravity", 5) < 1.0
    assert radius("eq14", 5) > 1.0
    _, _, _, _, (f_plan, z_plan) = dm.margin(arm, dm.law_gains(arm, "gravity", {}), 0)
    _, _, _, _, (f_imu, z_imu) = dm.margin(arm, dm.law_gains(arm, "gravity-imu", {}), 0)
    assert 0.4 < f_plan < 0.8 and z_plan > 0.05  # the 0.59 Hz first mode, 9.9 % damped
    assert z_imu < z_plan


def test_three_modules_reach_the_papers_target_with_the_plant() -> None:
    target = np.array([0.0723, -0.175, 0.574])
    r = simulate_plant_loop(3, "consensus", target, duration=8.0)
    assert r.time_to(1e-3) < 8.0
    assert r.final_error < 1e-3
    assert np.all(r.saturated_steps == 0)
