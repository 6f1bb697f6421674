"""The paper's centralized baseline in C (hil_sim/c/central_controller.c, built into the cffi
extension with the firmware): one controller computing the kinematic law and eq. (14) for all
N modules from the module firmware's own functions.

* The rotation derivative the Jacobian uses (the angular-velocity Jacobian of
  R = Rz(phi) Rx(k s)) against central differences of the float64 reference rotation.
* The fixed-point tip Jacobian against central differences of the float64 chain model
  (host/reference/kinematics.py, written independently of the firmware) at random
  configurations, N = 1, 2, 5, 16 and 64: within JACOBIAN_TOL (measured: <= 3.2e-7 up to
  N = 16, 2.1e-6 at N = 64); the tip within TIP_TOL of the float chain's (measured 1.7e-6
  at N = 64).
* One step's y and q_dot against the float64 damped pseudo-inverse of the same J and error
  (the same uniform rate scaling), also on the rank-deficient straight arm.
* From the straight arm, iterating the kinematic step on the kinematic model (q integrated,
  no plant) reaches 1 mm of a reachable target (the tip of a random configuration inside the
  agents' box) for N = 2, 4, 8, 16 and 64 within STEP_LIMIT steps (4 s at 100 Hz; measured
  over 100 other targets per N = 2..16: at most 234 steps, N = 8; median 73-119; N = 64: at
  most 80 of 40), and q stays inside the box.
* The active set: a coordinate at its box limit pushed outwards is frozen.
* central_dynamic_step equals N separate dyn_step calls on copies of the same states, bit for
  bit, over consecutive steps.
* Out-of-range N (0, negative, > CENTRAL_N_MAX) is refused: CENTRAL_BAD_MODULES returned and
  nothing written.
* The sources: warning-free under the strict set on the host (with and without
  -Ifirmware/c) and for Cortex-M0+ and Cortex-M4F with arm-none-eabi-gcc (skipped where that
  cross compiler is not installed: .ci/run does not install it), no float, no system header
  but stdint/stddef/string, no library call but memcpy and memset, and the sanitizer driver
  tests/c/sanitize_central_controller.c clean under ASan and UBSan.

Where the C firmware cannot be built (no compiler, no cffi) the tests skip with the reason;
under CI=true they fail instead (tests/c_checks.py).
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from c_checks import compiler, run_driver

from firmware import fixmath as fm
from firmware import params
from firmware.dynamic_control import DynamicConfig, cc_strain_q24
from hil_sim import cfirmware
from hil_sim.cortexm import baseline
from host.reference.kinematics import rotation, tip_position

ROOT = Path(__file__).resolve().parents[1]
SOURCES = [cfirmware.PORT_DIR / "central_controller.c", cfirmware.PORT_DIR / "central_controller.h"]
STRICT = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wconversion", "-Wshadow")
CROSS = {
    "cortex-m0plus": ("-mcpu=cortex-m0plus", "-mthumb", "-Os"),
    "cortex-m4f": ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-Os"),
}
Q24 = fm.Q24_ONE
Q30 = fm.Q30_ONE
L = params.MODULE_LENGTH_M
N_MAX = 64
#: the law's gain K [1/s] and damping lambda of the tests (K dt = 0.1 at 100 Hz; lambda = 0.05
#: left a few targets crawling for ~900 steps where the free columns' singular value along the
#: error, with s at its limits, fell below lambda)
GAIN = 10.0
DAMPING = 0.02
#: |J_fixed - J_float| bound per entry (m per unit of q): Q24 and Q30 rounding along the chain
JACOBIAN_TOL = 5e-6
#: |tip_fixed - tip_float| bound [m]
TIP_TOL = 5e-6
#: kinematic steps (100 Hz) within which every test target is reached to 1 mm
STEP_LIMIT = 400
REACHED = 1e-3


def draw_q(rng: np.random.Generator, n: int) -> np.ndarray:
    """A random configuration (n, 3) inside the agents' box: s in [0.8, 1.25] L, a bend
    |k s| <= min(1.2, 3 / n) rad per module (the arm bends <= ~3 rad), any phi."""
    s = rng.uniform(0.8, 1.25, n) * L
    theta = rng.uniform(0.0, min(1.2, 3.0 / n), n) * rng.choice([-1.0, 1.0], n)
    return np.stack([theta / s, rng.uniform(-np.pi, np.pi, n), s], axis=-1)


def fixed(values) -> list[int]:
    """Q24 integers of a float array (flattened)."""
    return [round(v * Q24) for v in np.ravel(values)]


def kinematic_config(ffi, n: int, damping: float = DAMPING):
    """The law's config for N modules (hil_sim/cortexm/baseline.py's, the benchmark's)."""
    return baseline.kinematic_config(ffi, n, GAIN, damping)


def kinematic_state(ffi, q: np.ndarray, target) -> object:
    st = ffi.new("struct central_kinematic_state *")
    st.q[0:q.size] = fixed(q)
    st.target = fixed(target)
    return st


def state_q(st, n: int) -> np.ndarray:
    """The state's q as floats (n, 3)."""
    return np.array(list(st.q[0:3 * n]), dtype=np.float64).reshape(n, 3) / Q24


def c_jacobian(st, n: int) -> np.ndarray:
    """The state's J (3, 3N) as floats."""
    return np.array([list(st.jac[c]) for c in range(3 * n)], dtype=np.float64).T / Q24


def float_jacobian(q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """d tip / d q of the float64 chain by central differences (truncation ~ h^2 (N L)^3)."""
    flat = q.ravel()
    columns = []
    for c in range(flat.size):
        up = flat.copy()
        down = flat.copy()
        up[c] += h
        down[c] -= h
        columns.append((tip_position(up.reshape(q.shape))
                        - tip_position(down.reshape(q.shape))) / (2 * h))
    return np.stack(columns, axis=1)


def float_rates(jac: np.ndarray, err: np.ndarray, lam_sq: float) -> tuple[np.ndarray, np.ndarray]:
    """(y, q_dot) of the float64 law with the C's uniform rate scaling."""
    y = np.linalg.solve(jac @ jac.T + lam_sq * np.eye(3), GAIN * err)
    q_dot = jac.T @ y
    limit = np.tile([10.0, 10.0, 0.2], jac.shape[1] // 3)
    return y, q_dot / max(1.0, float(np.max(np.abs(q_dot) / limit)))


# --- the law ------------------------------------------------------------------------------


def test_the_rotation_derivative_is_the_angular_velocity_jacobian():
    """dR/dq_j R^T = [omega_j]x with omega = (s w, e_z, k w), w = (cos phi, sin phi, 0): the
    derivation behind the Jacobian's d(R rho)/dq_j = omega_j x (R rho)."""
    rng = np.random.default_rng(3)
    h = 1e-6
    for q in draw_q(rng, 20):
        k, phi, s = q
        w = np.array([np.cos(phi), np.sin(phi), 0.0])
        omega = np.stack([s * w, np.array([0.0, 0.0, 1.0]), k * w])
        for j in range(3):
            dq = np.zeros(3)
            dq[j] = h
            skew = (rotation(q + dq) - rotation(q - dq)) / (2 * h) @ rotation(q).T
            x, y, z = omega[j]
            assert np.allclose(skew, [[0, -z, y], [z, 0, -x], [-y, x, 0]], atol=1e-8)


@pytest.mark.parametrize("n", [1, 2, 5, 16, 64])
def test_the_jacobian_matches_finite_differences_of_the_float_chain(core, n: int):
    lib, ffi = core
    rng = np.random.default_rng(n)
    worst = 0.0
    for _ in range(4):
        st = kinematic_state(ffi, draw_q(rng, n), [0.0, 0.0, 0.0])
        q = state_q(st, n)  # the fixed-point q, as the C sees it
        assert lib.central_forward(kinematic_config(ffi, n), st) == lib.CENTRAL_OK
        assert np.abs(np.array(list(st.tip[0:3])) / Q24 - tip_position(q)).max() < TIP_TOL
        worst = max(worst, np.abs(c_jacobian(st, n) - float_jacobian(q)).max())
    assert worst < JACOBIAN_TOL, worst


@pytest.mark.parametrize("n", [1, 2, 5, 16, 64])
@pytest.mark.parametrize("shape", ["random", "straight"])
def test_one_step_is_the_float_damped_pseudo_inverse(core, n: int, shape: str):
    """y and q_dot of a step against the float64 law on the C's own J, relative to their
    largest entry, within 1e-5 (measured <= 1.3e-6), but y on the straight arm with phi = 0:
    J of rank 2, cond(J J^T + lambda^2 I) ~ 4e5 at N = 64, where the 30-bit mantissa of the
    L D L^T leaves y within 1e-3 (measured 1.7e-4, in the rank gap's component, which J^T
    maps to nothing)."""
    lib, ffi = core
    rng = np.random.default_rng(100 + n)
    for _ in range(3):
        q = draw_q(rng, n) if shape == "random" else np.tile([0.0, 0.0, L], (n, 1))
        cfg = kinematic_config(ffi, n)
        st = kinematic_state(ffi, q, tip_position(draw_q(rng, n)))
        assert lib.central_kinematic_step(cfg, st) == lib.CENTRAL_OK
        assert st.frozen == 0
        err = np.array(list(st.err[0:3])) / Q24
        y, q_dot = float_rates(c_jacobian(st, n), err, cfg.lam_sq_q30 / Q30)
        c_y = np.array(list(st.y[0:3]), dtype=np.float64) / Q24
        c_q_dot = np.array(list(st.q_dot[0:3 * n]), dtype=np.float64) / Q24
        y_tol = 1e-5 if shape == "random" else 1e-3
        assert np.abs(c_y - y).max() <= y_tol * np.abs(y).max()
        assert np.abs(c_q_dot - q_dot).max() <= 1e-5 * np.abs(q_dot).max()


@pytest.mark.parametrize("n", [2, 4, 8, 16, 64])
def test_the_straight_arm_reaches_a_reachable_target(core, n: int):
    lib, ffi = core
    rng = np.random.default_rng(1000 + n)
    cfg = kinematic_config(ffi, n)
    low = np.tile([-cfg.k_max_q24, -fm.PI_Q24, cfg.s_min_q24], n) / Q24
    high = np.tile([cfg.k_max_q24, fm.PI_Q24, cfg.s_max_q24], n) / Q24
    for _ in range(5):
        target = tip_position(draw_q(rng, n))
        st = kinematic_state(ffi, np.tile([0.0, 0.0, L], (n, 1)), target)
        for _ in range(STEP_LIMIT):
            assert lib.central_kinematic_step(cfg, st) == lib.CENTRAL_OK
            if np.linalg.norm(list(st.err)) < REACHED * Q24:
                break
        q = state_q(st, n)
        assert np.linalg.norm(tip_position(q) - target) < REACHED  # the float chain's tip
        assert np.all(q.ravel() >= low) and np.all(q.ravel() <= high)


def test_a_coordinate_pushed_out_of_the_box_is_frozen(core):
    """Every s at s_max and a target beyond the arm's reach along the axis: the s columns are
    frozen (zero, no rate), the k columns take over, s stays at its limit."""
    lib, ffi = core
    n = 4
    cfg = kinematic_config(ffi, n)
    s_max = cfg.s_max_q24 / Q24
    st = kinematic_state(ffi, np.tile([0.5, 0.2, s_max], (n, 1)), [0.1, 0.0, 2 * n * s_max])
    assert lib.central_kinematic_step(cfg, st) == lib.CENTRAL_OK
    assert st.frozen == n
    for i in range(n):
        assert st.q_dot[3 * i + 2] == 0 and list(st.jac[3 * i + 2]) == [0, 0, 0]
        assert st.q[3 * i + 2] == cfg.s_max_q24
    assert any(st.q_dot[3 * i] != 0 for i in range(n))


# --- the dynamic layer --------------------------------------------------------------------


def dynamic_inputs(rng: np.random.Generator, n: int) -> tuple[list[int], list[int], list[int]]:
    """(q_cmd, u_meas, g_base) of N modules: q inside the box, the measured strain near the
    reference, gravity of 9.81 m/s^2 in any direction."""
    q_cmd = fixed(draw_q(rng, n))
    u_meas = []
    for i in range(n):
        u = [0, 0, 0]
        cc_strain_q24(*q_cmd[3 * i:3 * i + 3], round(Q24 / L), u)
        u_meas += [v + round(rng.normal(0.0, 0.05) * Q24) for v in u]
    g = rng.normal(size=(n, 3))
    g_base = fixed(9.81 * g / np.linalg.norm(g, axis=1, keepdims=True))
    return q_cmd, u_meas, g_base


@pytest.mark.parametrize("n", [1, 3, 16, 64])
def test_the_dynamic_step_is_n_separate_module_dyn_steps(core, n: int):
    lib, ffi = core
    rng = np.random.default_rng(n)
    cfg = ffi.new("struct central_dynamic_config *")
    st = ffi.new("struct central_dynamic_state *")
    cfg.modules = n
    module_cfg = ffi.new("struct dynamic_config[]", n)
    module_st = ffi.new("struct dynamic_state[]", n)
    for i in range(n):
        cfirmware.copy_to_c(ffi, cfg.module[i], DynamicConfig(modules=n, index=i + 1))
        ffi.memmove(ffi.addressof(module_cfg, i), ffi.addressof(cfg.module, i),
                    ffi.sizeof("struct dynamic_config"))
    u_ref = ffi.new("int32_t[3]")
    for _ in range(40):
        q_cmd, u_meas, g_base = dynamic_inputs(rng, n)
        c_q, c_u, c_g = (ffi.new("int32_t[]", v) for v in (q_cmd, u_meas, g_base))
        assert lib.central_dynamic_step(cfg, st, c_q, c_u, c_g) == lib.CENTRAL_OK
        for i in range(n):
            lib.cc_strain_q24(*q_cmd[3 * i:3 * i + 3], module_cfg[i].inv_length_q24, u_ref)
            lib.dyn_step(ffi.addressof(module_cfg, i), ffi.addressof(module_st, i), u_ref,
                         c_u + 3 * i, c_g + 3 * i)
            assert list(st.u_ref_q24[3 * i:3 * i + 3]) == list(u_ref)
            assert bytes(ffi.buffer(ffi.addressof(st.module, i))) == \
                bytes(ffi.buffer(ffi.addressof(module_st, i))), f"module {i + 1}"
    if n > 1:  # the integral ran (Gamma_i = N - i > 0 below the tip)
        assert any(st.module[i].integral_q30[0] != 0 for i in range(n - 1))


# --- refusal ------------------------------------------------------------------------------


@pytest.mark.parametrize("modules", [0, -1, N_MAX + 1, fm.INT32_MAX, fm.INT32_MIN])
def test_an_out_of_range_module_count_is_refused_and_nothing_written(core, modules: int):
    lib, ffi = core
    assert lib.CENTRAL_N_MAX == N_MAX
    cfg = kinematic_config(ffi, modules)
    st = kinematic_state(ffi, np.tile([1.0, 0.5, L], (N_MAX, 1)), [0.1, 0.1, 0.5])
    before = bytes(ffi.buffer(st))
    assert lib.central_forward(cfg, st) == lib.CENTRAL_BAD_MODULES
    assert lib.central_kinematic_step(cfg, st) == lib.CENTRAL_BAD_MODULES
    assert bytes(ffi.buffer(st)) == before
    dcfg = ffi.new("struct central_dynamic_config *")
    dst = ffi.new("struct central_dynamic_state *")
    dcfg.modules = modules
    inputs = ffi.new("int32_t[]", [Q24] * (3 * N_MAX))
    before = bytes(ffi.buffer(dst))
    assert lib.central_dynamic_step(dcfg, dst, inputs, inputs, inputs) == lib.CENTRAL_BAD_MODULES
    assert bytes(ffi.buffer(dst)) == before
    assert lib.CENTRAL_BAD_MODULES != lib.CENTRAL_OK


@pytest.mark.parametrize("modules", [1, N_MAX])
def test_the_range_ends_are_accepted(core, modules: int):
    lib, ffi = core
    st = kinematic_state(ffi, np.tile([0.0, 0.0, L], (modules, 1)), [0.1, 0.0, modules * L])
    assert lib.central_kinematic_step(kinematic_config(ffi, modules), st) == lib.CENTRAL_OK
    assert st.tip[2] == modules * round(L * Q24)


# --- the sources --------------------------------------------------------------------------


def test_clean_under_the_strict_warnings_on_the_host(tmp_path: Path):
    gcc = compiler()
    source = str(SOURCES[0])
    for include in ([], [f"-I{cfirmware.C_DIR}"]):
        proc = subprocess.run([gcc, *STRICT, "-O2", *include, "-c", source, "-o",
                               str(tmp_path / "central.o")],
                              capture_output=True, text=True, check=False)
        assert proc.returncode == 0 and proc.stderr == "", proc.stderr


@pytest.mark.parametrize("target", sorted(CROSS))
def test_clean_under_the_strict_warnings_for_the_cortex_m(tmp_path: Path, target: str):
    cross = shutil.which("arm-none-eabi-gcc")
    if cross is None:
        pytest.skip("arm-none-eabi-gcc not installed (the host checks still run)")
    proc = subprocess.run([cross, *STRICT, *CROSS[target], f"-I{cfirmware.C_DIR}", "-c",
                           str(SOURCES[0]), "-o", str(tmp_path / "central.o")],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr


def test_no_float_no_other_header_no_library_call(tmp_path: Path):
    comment = re.compile(r"/\*.*?\*/", re.DOTALL)
    for path in SOURCES:
        code = comment.sub("", path.read_text())
        assert re.findall(r"\b(float|double)\b", code) == [], path.name
        assert set(re.findall(r"#include <([^>]+)>", code)) <= {"stdint.h", "stddef.h",
                                                               "string.h"}, path.name
    defined: set[str] = set()
    undefined: set[str] = set()
    for source in [*sorted(cfirmware.C_DIR.glob("*.c")), SOURCES[0]]:
        obj = tmp_path / f"{source.stem}.o"
        subprocess.run([compiler(), "-std=c99", "-O2", f"-I{cfirmware.C_DIR}", "-c",
                        str(source), "-o", str(obj)], check=True)
        for line in subprocess.run(["nm", str(obj)], capture_output=True, text=True,
                                   check=True).stdout.splitlines():
            kind, name = line.split()[-2:]
            if source == SOURCES[0] and kind == "U":
                undefined.add(name)
            elif kind in "TDBR":
                defined.add(name)
    assert undefined - defined <= {"memcpy", "memset"}
    assert "dyn_step" in undefined and "cc_jacobian_q24" in undefined


def test_the_sanitizer_driver_runs_clean(tmp_path: Path):
    assert run_driver("sanitize_central_controller", tmp_path, "2000").strip().isdigit()
