"""Fixed-point CC kinematics against the float64 reference (host.reference.kinematics)."""

from __future__ import annotations

import numpy as np
import pytest

from firmware import cc_kinematics as ck
from host.reference import kinematics as ref

Q24 = float(1 << 24)
Q30 = float(1 << 30)
COUNT = 10000


def random_configurations(count: int, seed: int) -> np.ndarray:
    """q over the full working range: |k s| <= 3 rad, all phi, s in [0.1, 0.3] m, with a
    quarter exactly straight (k = 0) and a quarter with |k| < 1e-5."""
    rng = np.random.default_rng(seed)
    s = rng.uniform(0.1, 0.3, count)
    k = rng.uniform(-3.0, 3.0, count) / s
    k[: count // 4] = 0.0
    k[count // 4 : count // 2] = rng.uniform(-1e-5, 1e-5, count // 4)
    phi = rng.uniform(-np.pi, np.pi, count)
    return np.stack([k, phi, s], axis=1)


def to_raw(q: np.ndarray) -> np.ndarray:
    return np.round(q * Q24).astype(np.int64)


def firmware_pose(raw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    out3 = [0, 0, 0]
    out9 = [0] * 9
    jac9 = [0] * 9
    p = np.empty((len(raw), 3))
    r = np.empty((len(raw), 3, 3))
    jac = np.empty((len(raw), 3, 3))
    for n, (k, phi, s) in enumerate(raw.tolist()):
        ck.cc_tip_q24(k, phi, s, out3)
        ck.cc_rotation_q30(k, phi, s, out9)
        ck.cc_jacobian_q24(k, phi, s, jac9)
        p[n] = out3
        r[n] = np.reshape(out9, (3, 3))
        jac[n] = np.reshape(jac9, (3, 3))
    return p / Q24, r / Q30, jac / Q24


@pytest.fixture(scope="module")
def sampled():
    raw = to_raw(random_configurations(COUNT, seed=11))
    q_exact = raw / Q24  # the float reference sees exactly the quantised configuration
    p_ref, r_ref, j_ref = ref.kinematics(q_exact)
    p_fw, r_fw, j_fw = firmware_pose(raw)
    return raw, q_exact, (p_ref, r_ref, j_ref), (p_fw, r_fw, j_fw)


def test_forward_kinematics_within_20_um_of_reference(sampled):
    _, _, (p_ref, r_ref, _), (p_fw, r_fw, _) = sampled
    err = np.abs(p_fw - p_ref).max()
    print(f"FK worst error {err * 1e6:.3f} um over {COUNT} configurations")
    assert err < 20e-6
    assert np.abs(r_fw - r_ref).max() < 1e-6


def test_jacobian_within_1e_3_relative_frobenius(sampled):
    _, _, (_, _, j_ref), (_, _, j_fw) = sampled
    rel = np.linalg.norm(j_fw - j_ref, axis=(1, 2)) / np.linalg.norm(j_ref, axis=(1, 2))
    print(f"J_p worst relative Frobenius error {rel.max():.2e}")
    assert rel.max() < 1e-3


def test_straight_configuration_has_rank_two_jacobian_and_finite_values():
    jac9 = [0] * 9
    ck.cc_jacobian_q24(0, 12345678, int(0.2 * Q24), jac9)
    jac = np.reshape(jac9, (3, 3)) / Q24
    assert np.all(jac[:, 1] == 0.0)  # d p / d phi vanishes when straight
    assert np.linalg.matrix_rank(jac, tol=1e-9) == 2


def test_inverse_kinematics_round_trip(sampled):
    raw, q_exact, _, _ = sampled
    out3 = [0, 0, 0]
    p3 = [0, 0, 0]
    r9 = [0] * 9
    worst_pos = 0.0
    worst_q = 0.0
    for (k, phi, s), q in zip(raw.tolist(), q_exact, strict=True):
        ck.cc_tip_q24(k, phi, s, p3)
        ck.cc_rotation_q30(k, phi, s, r9)
        status = ck.cc_ik_q24(p3, r9, phi, out3)
        q_back = np.array(out3) / Q24
        # the recovered configuration reproduces the pose whatever the branch
        p_back = ref.position(q_back)
        worst_pos = max(worst_pos, float(np.abs(p_back - p3_to_m(p3)).max()))
        if abs(q[0] * q[2]) > 1e-3:  # away from the phi ambiguity at k = 0
            assert status == ck.IK_OK
            dq = np.abs(q_back - q)
            dq[1] = abs(ref.wrap_angle(q_back[1] - q[1]))
            worst_q = max(worst_q, float(dq[0] * q[2] + dq[1] * abs(q[0] * q[2]) * q[2] + dq[2]))
        else:
            assert np.isfinite(q_back).all()
    print(f"IK round trip: pose {worst_pos * 1e6:.2f} um, q (as tip displacement) {worst_q:.2e}")
    assert worst_pos < 20e-6
    assert worst_q < 20e-6


def p3_to_m(p3: list[int]) -> np.ndarray:
    return np.array(p3) / Q24


def test_inverse_kinematics_keeps_the_hint_when_straight_and_picks_the_nearest_branch():
    out3 = [0, 0, 0]
    p3 = [0, 0, 0]
    r9 = [0] * 9
    s = int(0.2 * Q24)
    ck.cc_tip_q24(0, 0, s, p3)
    ck.cc_rotation_q30(0, 0, s, r9)
    hint = int(0.7 * Q24)
    assert ck.cc_ik_q24(p3, r9, hint, out3) == ck.IK_STRAIGHT
    assert out3 == [0, hint, s]
    # (k, phi) and (-k, phi + pi) are the same pose: the branch nearest the hint is returned
    k = int(2.0 * Q24)
    phi = int(1.4 * Q24)
    ck.cc_tip_q24(k, phi, s, p3)
    ck.cc_rotation_q30(k, phi, s, r9)
    ck.cc_ik_q24(p3, r9, phi - int(np.pi * Q24), out3)
    assert abs(out3[0] + k) < 50 and abs(out3[1] - (phi - ck.PI_Q24)) < 50


def test_dls_matches_reference_operator_and_is_bounded_at_straight(sampled):
    raw, q_exact, (_, _, j_ref), _ = sampled
    lam = 1e-3
    damp = [round(lam * lam * Q30)] * 3
    rng = np.random.default_rng(5)
    out3 = [0, 0, 0]
    worst = 0.0
    for n in range(0, COUNT, 5):
        v = rng.uniform(-0.1, 0.1, 3)
        v_raw = np.round(v * Q24).astype(int).tolist()
        k, phi, s = raw[n].tolist()
        ck.cc_dls_solve_q24(k, phi, s, damp, v_raw, out3, [1, 1, 1])
        expected = ref.dls_pinv(j_ref[n], lam) @ (np.array(v_raw) / Q24)
        got = np.array(out3) / Q24
        worst = max(worst, float(np.abs(got - expected).max() / np.abs(expected).max()))
        assert np.isfinite(got).all()
        if k == 0:
            assert out3[1] == 0  # phi_dot is exactly zero at the straight configuration
    print(f"DLS worst error {worst:.2e} of the largest rate component")
    assert worst < 2e-2
