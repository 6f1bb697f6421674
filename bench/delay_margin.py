"""Linear delay-margin analysis of the decentralized dynamic controller (eq. 14) on the plant.

    python3 bench/delay_margin.py [--modules 3 5] [--dt-ms 1 2] [--max-delay-ms 16]
                                  [--sets NAME ...] [--gains NAME=k=v,k=v ...]
                                  [--law eq14|gravity]

The plant (host/plant, GVS, default basis) is linearised about its hanging straight static
equilibrium at the bias pressure: M dq'' + D dq' + (K - dF/dq) dq = L B_0 w, with w the
modules' realised loads (M_x, M_y, F) behind first-order valves (tau = 20 ms) and B_0 the
degree-0 bending and stretch coordinates that the chambers drive. The module sensors read the
degree-0 coordinates (u = kappa_x, kappa_y, eps). Plant and valves are discretised exactly
(zero-order hold) at the controller period, and every module runs the firmware's controller
(its gains read from firmware.dynamic_control.DynamicConfig, so the analysis uses exactly the
firmware's numbers, the same discrete derivative filter and integral; the leader has no
integral state) with a loop delay of D periods between the sample and the command's taking
effect (D = 0: the command computed from a sample acts over the next plant step). For each
gain set the table gives the spectral radius of the closed loop at 0 / 2 / 4 / 10 ms, the
largest delay that is still stable (the delay margin), and the frequency of the mode that goes
unstable first. The closed-loop runs (bench/sweep_delay.py) check the figures on the nonlinear
loop. Gain sets: "session-1" (the first design), "default" (the firmware's eq. (14)
defaults) and "gravity" (the gravity-compensated law of issue 18, host/reference/dynamics.py:
uniform PD + small integral, GravityLawConfig's defaults). For the gravity law the analysis
also closes the loop through the base IMUs: the feed-forward G_i g_b moves with the gravity
vector that module i's base IMU measures, i.e. with the proximal modules' real bending (the
IMUs read the plant, linearised by finite differences like the rest); G_i itself depends only
on the plans and is constant here.
"""

from __future__ import annotations

import argparse
import math
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from firmware import params  # noqa: E402
from firmware.dynamic_control import DynamicConfig  # noqa: E402
from host.plant.plant import Plant, PlantConfig  # noqa: E402
from host.reference import dynamics  # noqa: E402

#: the laws: "eq14" (firmware.dynamic_control, Gamma_i = N - i) and "gravity" (issue 18)
LAWS: tuple[str, ...] = ("eq14", "gravity", "gravity-imu")
#: gain sets: name -> (law, keyword arguments of DynamicConfig or GravityLawConfig)
GAIN_SETS: dict[str, tuple[str, dict[str, float]]] = {
    "session-1": ("eq14", {
        "kp_scale": 1.0, "kd_scale_s": 0.1, "kd_gamma_s": 0.0, "ki_scale_per_s": 0.5,
        "kd_axial_s": 0.002, "derivative_cutoff_hz": 50.0}),
    "default": ("eq14", {}),
    "gravity": ("gravity", {}),
}


def expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a 24-term Taylor series (numpy only)."""
    norm = float(np.max(np.sum(np.abs(a), axis=1)))
    squarings = max(0, int(math.ceil(math.log2(norm / 0.25)))) if norm > 0.25 else 0
    x = a / 2.0**squarings
    term = np.eye(a.shape[0])
    out = term.copy()
    for k in range(1, 25):
        term = term @ x / k
        out = out + term
    for _ in range(squarings):
        out = out @ out
    return out


class LinearArm:
    """Discrete linear model of the hanging arm with valves, at period h [s].

    x = (dq, dq', valve loads); y = C x the modules' strains (3N), g = Cg x the perturbation of
    the gravity vectors their base IMUs read in their base frames (3N) [m/s^2]."""

    def __init__(self, modules: int, h: float) -> None:
        plant = Plant(PlantConfig(n_modules=modules))
        m = plant.model
        n = m.n
        q0 = plant.static_equilibrium(np.full((modules, 3), params.P_BIAS_PA))
        ev = m.evaluate(q0)
        mass = ev.mass
        f0 = ev.force
        kg = np.empty((n, n))
        imu0 = _imu(m, q0)
        dimu = np.empty((3 * modules, n))
        for j in range(n):
            dq = q0.copy()
            eps = 1e-7
            dq[j] += eps
            kg[:, j] = (m.evaluate(dq).force - f0) / eps
            dimu[:, j] = (_imu(m, dq) - imu0) / eps
        k_eff = np.diag(m.stiffness) - kg
        damp = np.diag(m.damping)
        self.n_loads = 3 * modules
        b = np.zeros((n, self.n_loads))
        c = np.zeros((self.n_loads, n))
        for i in range(modules):
            for axis, comp in enumerate((0, 1, 5)):
                j = m.coordinate(i, comp, 0)
                b[j, 3 * i + axis] = m.rod.length_m
                c[3 * i + axis, j] = 1.0
        tau = params.VALVE_TIME_CONSTANT_S
        nl = self.n_loads
        minv = np.linalg.inv(mass)
        a = np.zeros((2 * n + nl, 2 * n + nl))
        a[:n, n:2 * n] = np.eye(n)
        a[n:2 * n, :n] = -minv @ k_eff
        a[n:2 * n, n:2 * n] = -minv @ damp
        a[n:2 * n, 2 * n:] = minv @ b
        a[2 * n:, 2 * n:] = -np.eye(nl) / tau
        bc = np.zeros((2 * n + nl, nl))
        bc[2 * n:, :] = np.eye(nl) / tau
        big = np.zeros((a.shape[0] + nl, a.shape[0] + nl))
        big[:a.shape[0], :a.shape[0]] = a
        big[:a.shape[0], a.shape[0]:] = bc
        e = expm(big * h)
        self.ad = e[:a.shape[0], :a.shape[0]]
        self.bd = e[:a.shape[0], a.shape[0]:]
        self.cd = np.zeros((nl, a.shape[0]))
        self.cd[:, :n] = c
        self.cg = np.zeros((nl, a.shape[0]))
        self.cg[:, :n] = dimu
        self.imu0 = imu0.reshape(modules, 3)
        self.modules = modules
        self.h = h
        self.nx = a.shape[0]


def _imu(model, q: np.ndarray) -> np.ndarray:
    """Gravity in every module's base (material) frame (3N,) [m/s^2] at coordinates q."""
    rot = model.frames(q)[4]
    bases = np.concatenate([np.eye(3)[None], rot[model.tip_nodes[:-1]]])
    return np.einsum("nji,j->ni", bases, model.gravity).reshape(-1)


class Gains:
    """Per-module gains in floats: kp, kd, gki (N, 3) [N m^2 or N per unit strain; K_D in s;
    the integral gain in 1/s, 0: no integral state], derivative filter alpha (N,), the
    gravity feed-forward matrices G (N, 3, 3) [kg m, kg] applied to the measured IMU gravity
    (zero where the law's feed-forward does not move with the IMU in the linearisation), and
    the skyhook damping c_sky (N,) [N m^2 s] with its filter alpha_sky (N,): the bending
    load -c_sky dtheta/dt / L on the tilt theta of the module's tip frame (the base frame's
    tilt from the IMU plus the own bend L kappa)."""

    def __init__(self, kp: np.ndarray, kd: np.ndarray, gki: np.ndarray, alpha: np.ndarray,
                 gmat: np.ndarray, c_sky: np.ndarray, alpha_sky: np.ndarray) -> None:
        self.kp, self.kd, self.gki, self.alpha, self.gmat = kp, kd, gki, alpha, gmat
        self.c_sky, self.alpha_sky = c_sky, alpha_sky
        self.sky_own = 0.0


def law_gains(arm: LinearArm, law: str, gains: dict[str, float]) -> Gains:
    """The gains every module of ``arm`` runs: eq. (14) from the firmware's DynamicConfig
    (its fixed-point numbers), the gravity laws from host.reference.dynamics."""
    n = arm.modules
    h = arm.h
    kp = np.zeros((n, 3))
    kd = np.zeros((n, 3))
    gki = np.zeros((n, 3))
    alpha = np.zeros(n)
    gmat = np.zeros((n, 3, 3))
    c_sky = np.zeros(n)
    alpha_sky = np.zeros(n)
    if law == "eq14":
        for i in range(n):
            cfg = DynamicConfig(modules=n, index=i + 1, rate_hz=1.0 / h, **gains)
            alpha[i] = cfg.deriv_alpha_q24 / 2.0**24
            for axis in range(3):
                kp[i, axis] = cfg.kp_q12[axis] / 2.0**12
                kd[i, axis] = cfg.kd_q12[axis] / 2.0**12
                gki[i, axis] = cfg.gamma_ki_q8[axis] / 2.0**8
    elif law in ("gravity", "gravity-imu"):
        cfg = dynamics.GravityLawConfig(**gains)
        kp1, kd1, ki1, a1 = cfg.gains(1.0 / h)
        kp[:], kd[:], gki[:], alpha[:] = kp1, kd1, ki1, a1
        for i in range(n):
            c_sky[i], alpha_sky[i] = cfg.skyhook(n, i + 1, 1.0 / h)
        if law == "gravity-imu":
            # G_i at the plans (the straight arm), applied to the IMU's measured gravity
            mass = dynamics.module_mass()
            u = np.zeros((n, 3))
            hd, md = dynamics.distal_moments(u, mass)
            gmat = dynamics.gravity_matrix(u, hd[1:], md[1:], mass)
    else:
        raise ValueError(f"law: must be one of {LAWS}, got {law!r}")
    out = Gains(kp, kd, gki, alpha, gmat, c_sky, alpha_sky)
    if law != "eq14":
        out.sky_own = cfg.sky_own
    return out


def controller_matrices(arm: LinearArm, g: Gains
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(Ac, Bc, Cc, Dc) of all modules' controllers: s+ = Ac s + Bc z, c = Cc s + Dc z, with
    z = (y, gb) the strain and IMU gravity perturbations (3N each) and c the load command
    perturbation.

    Per module and axis the state is (integral, filtered derivative, previous sample), as
    firmware.dynamic_control.dyn_step computes them, in floats; then per module the filtered
    derivative and the previous sample of the tip frame's tilt theta_x, theta_y (skyhook)."""
    nl = arm.n_loads
    ns = 3
    nabs = 4 * arm.modules
    size = ns * nl + nabs
    ac = np.zeros((size, size))
    bc = np.zeros((size, 2 * nl))
    cc = np.zeros((nl, size))
    dc = np.zeros((nl, 2 * nl))
    h = arm.h
    length = params.MODULE_LENGTH_M
    for i in range(arm.modules):
        alpha = g.alpha[i]
        dc[3 * i:3 * i + 3, nl + 3 * i:nl + 3 * i + 3] = g.gmat[i]
        for axis in range(3):
            row = 3 * i + axis
            kp, kd, gki = g.kp[i, axis], g.kd[i, axis], g.gki[i, axis]
            si, sd, sp = ns * row, ns * row + 1, ns * row + 2
            # filtered derivative d+ = (1 - alpha) d + alpha (y - prev) / h, used at once
            cc[row, si] = gki
            cc[row, sd] = -kd * (1.0 - alpha)
            cc[row, sp] = kd * alpha / h
            dc[row, row] = -kp - kd * alpha / h
            # integral of e = -y (a module without integral gain has no state)
            ac[si, si] = 1.0 if gki else 0.0
            bc[si, row] = -h if gki else 0.0
            ac[sd, sd] = 1.0 - alpha
            ac[sd, sp] = -alpha / h
            bc[sd, row] = alpha / h
            bc[sp, row] = 1.0
        # skyhook: theta_x = dg_y / g + L kappa_x, theta_y = -dg_x / g + L kappa_y (hanging,
        # g_b = g e_z); load_x,y = -c_sky dtheta_x,y/dt / L
        if g.c_sky[i] == 0.0:
            continue  # no skyhook: its states stay out (zero rows)
        a2 = g.alpha_sky[i]
        gnorm = float(np.linalg.norm(arm.imu0[i]))
        k = -g.c_sky[i] / length
        own = g.sky_own
        for axis, (src, sign) in enumerate(((1, 1.0), (0, -1.0))):
            sd = ns * nl + 4 * i + 2 * axis
            sp = sd + 1
            row = 3 * i + axis
            theta = np.zeros(2 * nl)  # theta as a combination of z = (y, gb)
            theta[row] = length * own
            theta[nl + 3 * i + src] = sign / gnorm
            ac[sd, sd] = 1.0 - a2
            ac[sd, sp] = -a2 / h
            bc[sd] = a2 / h * theta
            bc[sp] = theta
            cc[row, sd] += k * (1.0 - a2)
            cc[row, sp] += -k * a2 / h
            dc[row] += k * a2 / h * theta
    return ac, bc, cc, dc


def closed_loop(arm: LinearArm, g: Gains, delay: int) -> np.ndarray:
    """Closed-loop transition matrix with ``delay`` periods between sample and command."""
    ac, bc, cc, dc = controller_matrices(arm, g)
    nx, nl, ns = arm.nx, arm.n_loads, ac.shape[0]
    size = nx + ns + nl * delay
    t = np.zeros((size, size))
    # z_k = (C x_k, Cg x_k) (sampled now); c_k = Cc s_k + Dc z_k enters the delay line
    cz = np.vstack([arm.cd, arm.cg])
    cmd_x = dc @ cz
    cmd_s = cc
    if delay == 0:
        t[:nx, :nx] = arm.ad + arm.bd @ cmd_x
        t[:nx, nx:nx + ns] = arm.bd @ cmd_s
    else:
        t[:nx, :nx] = arm.ad
        last = nx + ns + nl * (delay - 1)
        t[:nx, last:last + nl] = arm.bd
        first = nx + ns
        t[first:first + nl, :nx] = cmd_x
        t[first:first + nl, nx:nx + ns] = cmd_s
        for k in range(1, delay):
            t[first + nl * k:first + nl * (k + 1), first + nl * (k - 1):first + nl * k] = (
                np.eye(nl))
    t[nx:nx + ns, :nx] = bc @ cz
    t[nx:nx + ns, nx:nx + ns] = ac
    return t


def margin(arm: LinearArm, g: Gains, max_delay: int, picks: tuple[int, ...] = ()
           ) -> tuple[dict[int, float], int, float, tuple[float, float], tuple[float, float]]:
    """Spectral radii {D: radius} for D = 0.. up to the first unstable D and at ``picks``
    (periods), the largest stable D (-1: none; max_delay: no unstable D up to it), the
    frequency [Hz] of the least stable mode at the first unstable D (nan if none), and at
    D = 0 the least damped mode and the first (lowest-frequency) oscillatory mode damped
    less than 50 % (the arm's first bending mode), each (frequency [Hz], damping ratio)."""
    radii: dict[int, float] = {}
    largest = -1
    freq = math.nan
    weakest = first = (math.nan, math.nan)
    for d in range(max_delay + 1):
        if not math.isnan(freq) and d not in picks:
            continue
        lam = np.linalg.eigvals(closed_loop(arm, g, d))
        k = int(np.argmax(np.abs(lam)))
        radii[d] = float(abs(lam[k]))
        if d == 0:
            live = np.abs(lam) > 1e-12  # states without dynamics (the delay line) have 0
            s = np.log(np.where(live, lam, 1.0).astype(complex)) / arm.h
            ratio = -s.real / np.maximum(np.abs(s), 1e-12)
            osc = live & (np.abs(s.imag) > 1e-6)  # oscillatory modes only
            j = int(np.argmin(np.where(osc, ratio, np.inf)))
            weakest = (abs(float(s[j].imag)) / (2 * math.pi), float(ratio[j]))
            j = int(np.argmin(np.where(osc & (ratio < 0.5), np.abs(s.imag), np.inf)))
            first = (abs(float(s[j].imag)) / (2 * math.pi), float(ratio[j]))
        if radii[d] < 1.0 and largest == d - 1:
            largest = d
        elif math.isnan(freq) and radii[d] >= 1.0:
            freq = abs(float(np.angle(lam[k]))) / (2 * math.pi * arm.h)
    return radii, largest, freq, weakest, first


def parse_gains(text: str) -> tuple[str, dict[str, float]]:
    """NAME=key=value,key=value -> (NAME, {key: value})."""
    name, _, rest = text.partition("=")
    out: dict[str, float] = {}
    for item in filter(None, rest.split(",")):
        key, _, value = item.partition("=")
        try:
            out[key.strip()] = float(value)
        except ValueError:
            raise SystemExit(f"--gains {text!r}: {key.strip()!r} needs a number, "
                             f"got {value!r}") from None
    return name, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modules", type=int, nargs="*", default=[3, 5])
    parser.add_argument("--dt-ms", type=float, nargs="*", default=[1.0, 2.0])
    parser.add_argument("--max-delay-ms", type=float, default=16.0)
    parser.add_argument("--sets", nargs="*", default=None, choices=sorted(GAIN_SETS),
                        help="built-in gain sets to analyse (default: all)")
    parser.add_argument("--gains", nargs="*", default=None,
                        help="NAME=key=value,... (keywords of --law's config); replaces --sets")
    parser.add_argument("--law", choices=LAWS, default="eq14",
                        help="the law of the --gains sets: eq14 (DynamicConfig keywords) or "
                             "gravity (GravityLawConfig keywords)")
    args = parser.parse_args()
    if args.gains:
        sets = {name: (args.law, kw) for name, kw in map(parse_gains, args.gains)}
    else:
        sets = {k: v for k, v in GAIN_SETS.items() if args.sets is None or k in args.sets}
    print("| gains | N | period | radius at D = 0 / 2 / 4 / 10 ms | delay margin | "
          "mode lost first | least damped mode at D = 0 | first mode at D = 0 |")
    print("|---|---|---|---|---|---|---|---|")
    for n in args.modules:
        for dt_ms in args.dt_ms:
            arm = LinearArm(n, dt_ms / 1e3)
            max_d = int(round(args.max_delay_ms / dt_ms))
            picks = tuple(min(int(round(ms / dt_ms)), max_d) for ms in (0, 2, 4, 10))
            for name, (law, kw) in sets.items():
                radii, largest, freq, (f0, z0), (f1, z1) = margin(
                    arm, law_gains(arm, law, kw), max_d, picks)
                text = " / ".join(f"{radii[p]:.4f}" for p in picks)
                dm = ("unstable" if largest < 0 else
                      f">= {largest * dt_ms:g} ms" if largest == max_d else
                      f"{largest * dt_ms:g} ms")
                f_text = "-" if math.isnan(freq) else f"{freq:.1f} Hz"
                print(f"| {name} | {n} | {dt_ms:g} ms | {text} | {dm} | {f_text} | "
                      f"{f0:.2f} Hz, {100 * z0:.1f} % | {f1:.2f} Hz, {100 * z1:.1f} % |",
                      flush=True)


if __name__ == "__main__":
    main()
