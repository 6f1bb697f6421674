"""Linear delay-margin analysis of the decentralized dynamic controller (eq. 14) on the plant.

    python3 bench/delay_margin.py [--modules 3 5] [--dt-ms 1 2] [--max-delay-ms 16]
                                  [--gains NAME=k=v,k=v ...]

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
loop. Gain sets: "session-1" (the first design) and "default" (firmware's defaults).
The simulated runs (bench/sweep_delay.py) check the figures on the nonlinear loop.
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

#: gain sets compared by default: name -> DynamicConfig keyword arguments
GAIN_SETS: dict[str, dict[str, float]] = {
    "session-1 (kp 1, kd 0.1 s, 50 Hz)": {
        "kp_scale": 1.0, "kd_scale_s": 0.1, "kd_gamma_s": 0.0, "ki_scale_per_s": 0.5,
        "kd_axial_s": 0.002, "derivative_cutoff_hz": 50.0},
    "default": {},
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
    """Discrete linear model of the hanging arm with valves, at period h [s]."""

    def __init__(self, modules: int, h: float) -> None:
        plant = Plant(PlantConfig(n_modules=modules))
        m = plant.model
        n = m.n
        q0 = plant.static_equilibrium(np.full((modules, 3), params.P_BIAS_PA))
        ev = m.evaluate(q0)
        mass = ev.mass
        f0 = ev.force
        kg = np.empty((n, n))
        for j in range(n):
            dq = q0.copy()
            eps = 1e-7
            dq[j] += eps
            kg[:, j] = (m.evaluate(dq).force - f0) / eps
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
        self.modules = modules
        self.h = h
        self.nx = a.shape[0]


def controller_matrices(arm: LinearArm, gains: dict[str, float]
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(Ac, Bc, Cc, Dc) of all modules' controllers: s+ = Ac s + Bc y, c = Cc s + Dc y.

    Per module and axis the state is (integral, filtered derivative, previous sample), as
    firmware.dynamic_control.dyn_step computes them, in floats; y is the strain perturbation
    and c the load command perturbation (the feed-forward K + G is constant)."""
    nl = arm.n_loads
    ns = 3
    ac = np.zeros((ns * nl, ns * nl))
    bc = np.zeros((ns * nl, nl))
    cc = np.zeros((nl, ns * nl))
    dc = np.zeros((nl, nl))
    h = arm.h
    for i in range(arm.modules):
        cfg = DynamicConfig(modules=arm.modules, index=i + 1, rate_hz=1.0 / h, **gains)
        alpha = cfg.deriv_alpha_q24 / 2.0**24
        for axis in range(3):
            row = 3 * i + axis
            kp = cfg.kp_q12[axis] / 2.0**12
            kd = cfg.kd_q12[axis] / 2.0**12
            gki = cfg.gamma_ki_q8[axis] / 2.0**8
            si, sd, sp = ns * row, ns * row + 1, ns * row + 2
            # filtered derivative d+ = (1 - alpha) d + alpha (y - prev) / h, used at once
            cc[row, si] = gki
            cc[row, sd] = -kd * (1.0 - alpha)
            cc[row, sp] = kd * alpha / h
            dc[row, row] = -kp - kd * alpha / h
            # integral of e = -y (the leader, Gamma = 0, has none: state left out)
            ac[si, si] = 1.0 if gki else 0.0
            bc[si, row] = -h if gki else 0.0
            ac[sd, sd] = 1.0 - alpha
            ac[sd, sp] = -alpha / h
            bc[sd, row] = alpha / h
            bc[sp, row] = 1.0
    return ac, bc, cc, dc


def closed_loop(arm: LinearArm, gains: dict[str, float], delay: int) -> np.ndarray:
    """Closed-loop transition matrix with ``delay`` periods between sample and command."""
    ac, bc, cc, dc = controller_matrices(arm, gains)
    nx, nl, ns = arm.nx, arm.n_loads, ac.shape[0]
    size = nx + ns + nl * delay
    t = np.zeros((size, size))
    # y_k = C x_k (sampled now); command c_k = Cc s_k + Dc y_k enters the delay line
    cmd_x = dc @ arm.cd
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
    t[nx:nx + ns, :nx] = bc @ arm.cd
    t[nx:nx + ns, nx:nx + ns] = ac
    return t


def margin(arm: LinearArm, gains: dict[str, float], max_delay: int
           ) -> tuple[list[float], int, float]:
    """Spectral radii for D = 0..max_delay, the largest stable D (-1: none), and the
    frequency [Hz] of the least stable mode at the first unstable D (nan if none)."""
    radii = []
    largest = -1
    freq = math.nan
    for d in range(max_delay + 1):
        lam = np.linalg.eigvals(closed_loop(arm, gains, d))
        k = int(np.argmax(np.abs(lam)))
        radii.append(float(abs(lam[k])))
        if radii[-1] < 1.0 and largest == d - 1:
            largest = d
        elif math.isnan(freq) and radii[-1] >= 1.0:
            freq = abs(float(np.angle(lam[k]))) / (2 * math.pi * arm.h)
    return radii, largest, freq


def parse_gains(text: str) -> tuple[str, dict[str, float]]:
    """NAME=key=value,key=value -> (NAME, {key: value})."""
    name, _, rest = text.partition("=")
    out: dict[str, float] = {}
    for item in filter(None, rest.split(",")):
        key, _, value = item.partition("=")
        out[key.strip()] = float(value)
    return name, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modules", type=int, nargs="*", default=[3, 5])
    parser.add_argument("--dt-ms", type=float, nargs="*", default=[1.0, 2.0])
    parser.add_argument("--max-delay-ms", type=float, default=16.0)
    parser.add_argument("--gains", nargs="*", default=None,
                        help="NAME=key=value,... (DynamicConfig keywords); default: built-in")
    args = parser.parse_args()
    sets = dict(parse_gains(g) for g in args.gains) if args.gains else GAIN_SETS
    print("| gains | N | period | radius at D = 0 / 2 / 4 / 10 ms | delay margin | "
          "mode lost first |")
    print("|---|---|---|---|---|---|")
    for n in args.modules:
        for dt_ms in args.dt_ms:
            arm = LinearArm(n, dt_ms / 1e3)
            max_d = int(round(args.max_delay_ms / dt_ms))
            for name, gains in sets.items():
                radii, largest, freq = margin(arm, gains, max_d)
                picks = [radii[min(int(round(ms / dt_ms)), max_d)] for ms in (0, 2, 4, 10)]
                text = " / ".join(f"{r:.4f}" for r in picks)
                dm = ("unstable" if largest < 0 else
                      f">= {largest * dt_ms:g} ms" if largest == max_d else
                      f"{largest * dt_ms:g} ms")
                f_text = "-" if math.isnan(freq) else f"{freq:.1f} Hz"
                print(f"| {name} | {n} | {dt_ms:g} ms | {text} | {dm} | {f_text} |",
                      flush=True)


if __name__ == "__main__":
    main()
