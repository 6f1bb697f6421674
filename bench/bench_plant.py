"""Benchmark of the plant simulator (host/plant) with PyElastica side by side.

    python3 bench/bench_plant.py            # full run (~2-4 min on 2 cores)
    python3 bench/bench_plant.py --quick    # shorter runs, same tables
    python3 bench/bench_plant.py --kernels  # only the numpy and C kernels side by side

Prints: (1) static accuracy of the 3-module clamped cantilever vs the basis order (reference
85.08 mm); (2) integrator error vs step size; (3) simulated seconds per wall second of 3- and
5-module hanging arms driven by time-varying pressures at the default settings; (4) the step
cost of the numpy and the C kernel side by side for N = 3, 5, 8, 16, 32 (``--kernels``: only
this table); (5) PyElastica (optional extra `[peers]`; skipped cleanly if not
installed) on the same cantilever: its static error and its speed at the time step its
explicit integrator needs, and the speed ratio at equal or better static accuracy.
Wall times are measured here and now; the machine may be shared, so the ratio in one run is
what counts (both are timed in the same run, one after the other).
"""

from __future__ import annotations

import os

# one BLAS thread: with several, the n x n solve of N >= 16 modules spends most of its time in
# thread contention on this shared 2-core machine (set before numpy loads OpenBLAS)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import importlib.util  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from firmware import params  # noqa: E402
from firmware.params import MODULE_LENGTH_M  # noqa: E402
from host.plant import IntegratorParams, Plant, PlantConfig, RodParams  # noqa: E402
from host.plant.actuation import ChamberActuation  # noqa: E402

REFERENCE_MM = 85.08
HORIZONTAL_G = (params.GRAVITY_M_S2, 0.0, 0.0)
BIAS = params.P_BIAS_PA


def cantilever_mm(orders: dict[str, int] | None, n_gauss: int) -> float:
    """Static tip deflection [mm] of the horizontal 3-module cantilever (Newton solve)."""
    kw = {} if orders is None else {"orders": orders}
    plant = Plant(
        PlantConfig(n_modules=3, rod=RodParams(gravity_m_s2=HORIZONTAL_G), n_gauss=n_gauss, **kw)
    )
    plant.reset(equilibrium=True)
    return float(plant.ground_truth().frame_pos[-1, 0] * 1e3)


def table_basis_order() -> float:
    """Print the deflection vs order table; return the default settings' deflection [mm]."""
    print("\n(1) Cantilever static deflection vs basis order (reference 85.08 mm)")
    print(f"{'strains':<34}{'order':>6}{'coords':>8}{'tip [mm]':>11}{'error':>9}")
    default = cantilever_mm(None, 2)
    print(
        f"{'default: bend 1, stretch 0':<34}{'-':>6}{5 * 3:>8}{default:>11.3f}"
        f"{(default - REFERENCE_MM) / REFERENCE_MM:>9.2%}"
    )
    for label, groups in (
        ("bend+stretch", ("bend", "stretch")),
        ("bend+stretch+shear+torsion", ("bend", "stretch", "shear", "torsion")),
    ):
        for order in (0, 1, 2, 3):
            orders = {g: order for g in groups}
            ng = order + 2
            mm = cantilever_mm(orders, ng)
            n = Plant(PlantConfig(n_modules=3, orders=orders)).model.n
            print(
                f"{label:<34}{order:>6}{n:>8}{mm:>11.3f}{(mm - REFERENCE_MM) / REFERENCE_MM:>9.2%}"
            )
    return default


def table_step_error(quick: bool) -> None:
    """Tip error after 0.3 s of a damped swing vs step size (reference dt = 0.0625 ms)."""
    print("\n(2) Integrator error vs step (2 modules, damped swing under gravity, 0.3 s)")

    def tip(dt: float, every: int = 1, extrapolate: bool = False) -> np.ndarray:
        integ = IntegratorParams(dt_s=dt, evaluate_every=every, extrapolate_mass=extrapolate)
        plant = Plant(PlantConfig(n_modules=2, integrator=integ))
        plant.reset(cc=np.array([[2.0, 0.3, MODULE_LENGTH_M], [1.0, 0.0, MODULE_LENGTH_M]]))
        for _ in range(round(0.3 / dt)):
            r = plant.step(np.full((2, 3), BIAS))
        return r.tracker_pos

    ref = tip(0.0625e-3, extrapolate=True)
    steps = (8e-3, 4e-3, 2e-3, 1e-3) if not quick else (4e-3, 2e-3, 1e-3)
    for label, extrapolate in (("default (M held)", False), ("extrapolate_mass", True)):
        errs = [float(np.linalg.norm(tip(dt, extrapolate=extrapolate) - ref)) for dt in steps]
        cells = "  ".join(
            f"{dt * 1e3:.0f} ms: {e * 1e3:.4f}" for dt, e in zip(steps, errs, strict=True)
        )
        print(f"  {label:<18} tip error [mm] at {cells}")
    errs = [float(np.linalg.norm(tip(1e-3, every=k) - ref)) for k in (2, 3, 5)]
    print(
        "  default, dt 1 ms, evaluate_every 2 / 3 / 5: "
        + " / ".join(f"{e * 1e3:.4f}" for e in errs)
        + " mm"
    )


def pressure_sequence(n_modules: int, steps: int, dt: float) -> np.ndarray:
    """(steps, N, 3) chamber pressures [Pa]: moments of 5 and 3 N m turning at 0.5 / 0.3 Hz."""
    t = np.arange(steps) * dt
    wr = np.zeros((steps, n_modules, 3))
    wr[:, :, 0] = 5.0 * np.sin(2 * np.pi * 0.5 * t[:, None] + np.arange(n_modules))
    wr[:, :, 1] = 3.0 * np.cos(2 * np.pi * 0.3 * t)[:, None]
    return ChamberActuation(n_modules).pressures_for(wr)


def run_arm(
    n_modules: int, sim_s: float, dt: float = 1e-3, every: int = 1, kernel: str = "numpy"
) -> tuple[float, float, float]:
    """(simulated s per wall s, wall and CPU us per step) of a hanging arm, varying pressures
    (made before the timed loop)."""
    integ = IntegratorParams(dt_s=dt, evaluate_every=every)
    plant = Plant(PlantConfig(n_modules=n_modules, integrator=integ, kernel=kernel))
    plant.reset()
    pressures = pressure_sequence(n_modules, round(sim_s / dt), dt)
    t0, c0 = time.perf_counter(), time.process_time()
    for p in pressures:
        plant.step(p)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return sim_s / wall, wall / len(pressures) * 1e6, cpu / len(pressures) * 1e6


def physics_cpu_us(n_modules: int, sim_s: float, kernel: str) -> float:
    """CPU us per integrator step alone (no valves, no sensors) along the same sequence."""
    plant = Plant(PlantConfig(n_modules=n_modules, kernel=kernel))
    plant.reset()
    pressures = pressure_sequence(n_modules, round(sim_s / plant.dt_s), plant.dt_s)
    forces = (pressures - BIAS).reshape(len(pressures), -1) @ plant._actuation_map().T
    q, v, integ = plant.q, plant.v, plant.integrator
    c0 = time.process_time()
    for k, f in enumerate(forces):
        q, v = integ.step(q, v, f, k * plant.dt_s)
    return (time.process_time() - c0) / len(forces) * 1e6


def table_speed(quick: bool) -> dict[int, float]:
    print("\n(3) Speed at the default settings (dt = 1 ms, bend order 1 + stretch, 2 Gauss points)")
    out = {}
    for n in (3, 5):
        rt, us, cpu = run_arm(n, 2.0 if quick else 5.0)
        out[n] = rt
        print(
            f"  {n} modules: {rt:6.2f} simulated s per wall s ({us:6.1f} us per step, "
            f"CPU {cpu:6.1f} us)"
        )
    for dt, every in ((1e-3, 5), (2e-3, 1), (2e-3, 2)):
        rt, us, cpu = run_arm(5, 2.0 if quick else 5.0, dt=dt, every=every)
        print(
            f"  5 modules, dt = {dt * 1e3:.0f} ms, evaluate_every = {every}: {rt:6.2f} simulated s"
            f" per wall s ({us:6.1f} us per step, CPU {cpu:6.1f} us)"
        )
    return out


def table_kernels(quick: bool) -> None:
    """Step cost of the numpy and the C kernel side by side, and their ratio."""
    print("\n(4) Step cost vs N, numpy and C kernels (dt = 1 ms, CPU us per step; the plant step"
          " includes valves and sensors, physics is the integrator step alone)")
    print(f"  {'N':>3} {'plant numpy':>12} {'plant C':>9} {'ratio':>6} {'physics numpy':>14}"
          f" {'physics C':>10} {'ratio':>6} {'C x RT':>7}")
    for n in (3, 5, 8, 16, 32):
        sim_s = (0.3 if quick else 1.0) * (0.5 if n >= 16 else 1.0)
        _, _, cpu_np = run_arm(n, sim_s)
        _, _, cpu_c = run_arm(n, sim_s, kernel="c")
        ph_np, ph_c = physics_cpu_us(n, sim_s, "numpy"), physics_cpu_us(n, sim_s, "c")
        print(f"  {n:3d} {cpu_np:12.1f} {cpu_c:9.1f} {cpu_np / cpu_c:6.1f} {ph_np:14.1f}"
              f" {ph_c:10.1f} {ph_np / ph_c:6.1f} {1e3 / cpu_c:7.1f}")


def plant_cantilever_speed(sim_s: float) -> tuple[float, float]:
    """Simulated s per wall s and per CPU s of our 3-module cantilever (self-weight, damped)."""
    plant = Plant(PlantConfig(n_modules=3, rod=RodParams(gravity_m_s2=HORIZONTAL_G)))
    plant.reset()
    p = np.full((3, 3), BIAS)
    steps = round(sim_s / plant.dt_s)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        plant.step(p)
    return sim_s / (time.perf_counter() - t0), sim_s / (time.process_time() - c0)


def pyelastica_cantilever(
    n_elem: int, dt: float, sim_s: float
) -> tuple[float, float, float, float]:
    """(tip deflection [mm] after sim_s of damped settling, simulated s per wall s, per CPU s,
    largest node speed at the end [m/s]: > 1e-3 means not settled or unstable)."""
    import elastica as ea

    class Sim(ea.BaseSystemCollection, ea.Constraints, ea.Forcing, ea.Damping):
        pass

    sim = Sim()
    rod = ea.CosseratRod.straight_rod(
        n_elem,
        np.zeros(3),
        np.array([1.0, 0.0, 0.0]),
        np.array([0.0, 1.0, 0.0]),
        3 * params.MODULE_LENGTH_M,
        params.MODULE_DIAMETER_M / 2,
        params.DENSITY_KG_M3,
        youngs_modulus=params.YOUNG_MODULUS_PA,
        shear_modulus=params.YOUNG_MODULUS_PA / 3.0,
    )
    sim.append(rod)
    sim.constrain(rod).using(
        ea.OneEndFixedBC, constrained_position_idx=(0,), constrained_director_idx=(0,)
    )
    sim.add_forcing_to(rod).using(
        ea.GravityForces, acc_gravity=np.array([0.0, -params.GRAVITY_M_S2, 0.0])
    )
    sim.dampen(rod).using(ea.AnalyticalLinearDamper, uniform_damping_constant=8.0, time_step=dt)
    sim.finalize()
    stepper = ea.PositionVerlet()
    warm = 0.05
    ea.integrate(stepper, sim, warm, round(warm / dt), progress_bar=False)  # JIT compile
    t0, c0 = time.perf_counter(), time.process_time()
    ea.integrate(
        stepper,
        sim,
        sim_s - warm,
        round((sim_s - warm) / dt),
        restart_time=warm,
        progress_bar=False,
    )
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    speed = float(np.max(np.abs(rod.velocity_collection)))
    mm = float(-rod.position_collection[1, -1] * 1e3)
    return mm, (sim_s - warm) / wall, (sim_s - warm) / cpu, speed


def table_peer(quick: bool, ours_mm: float) -> None:
    print("\n(5) PyElastica on the same cantilever (self-weight, clamped, damped to rest)")
    if importlib.util.find_spec("elastica") is None:
        print("  PyElastica not installed (pip install '.[peers]'): skipped")
        return
    sim_s = 3.0
    ours_err = abs(ours_mm - REFERENCE_MM) / REFERENCE_MM
    print(f"  ours (default settings): {ours_mm:.3f} mm, error {ours_err:.2%}; speeds are")
    print("  simulated s per wall s (per CPU s); ours is re-timed before each PyElastica run")
    # dt: PyElastica 1.0's stability limit is 1.2e-4 s at 50 elements (DESIGN.md); finer rods
    # start at dt ~ element length and halve dt until the run settles
    rows = (50, 100, 200, 300)
    if quick:
        rows = rows[:2]
    best = None
    for n_elem in rows:
        dt = 1.2e-4 * 50 / n_elem
        while True:
            mm, rt, rt_cpu, speed = pyelastica_cantilever(n_elem, dt, sim_s)
            if speed < 1e-3 and abs(mm - REFERENCE_MM) < 0.5 * REFERENCE_MM:
                break
            print(
                f"  PyElastica {n_elem:3d} elements, dt {dt:.2e} s: not settled or unstable "
                f"({mm:.1f} mm, speed {speed:.2g} m/s): dt / 2"
            )
            dt /= 2.0
        ours_rt, ours_cpu = plant_cantilever_speed(1.5)
        err = abs(mm - REFERENCE_MM) / REFERENCE_MM
        print(
            f"  PyElastica {n_elem:3d} el., dt {dt:.2e} s: {mm:7.3f} mm, error {err:5.2%}, "
            f"{rt:5.2f} ({rt_cpu:5.2f}) x RT; ours {ours_rt:5.2f} ({ours_cpu:5.2f}) x RT: "
            f"ratio {ours_rt / rt:5.1f} ({ours_cpu / rt_cpu:5.1f})"
        )
        if err <= ours_err and best is None:
            best = (n_elem, ours_rt / rt, ours_cpu / rt_cpu)
    if best is None:
        print(
            f"  no PyElastica run reached our {ours_err:.2%} error: the ratio to its most accurate"
            " run is a lower bound"
        )
    else:
        print(
            f"  at equal or better static accuracy (PyElastica {best[0]} elements): ours is "
            f"{best[1]:.1f} x faster in wall time ({best[2]:.1f} x in CPU time)"
        )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter runs")
    parser.add_argument("--skip-peer", action="store_true", help="do not run PyElastica")
    parser.add_argument("--kernels", action="store_true",
                        help="only table (4): the numpy and C kernels side by side")
    args = parser.parse_args()
    if args.kernels:
        table_kernels(args.quick)
        return 0
    ours_mm = table_basis_order()
    table_step_error(args.quick)
    table_speed(args.quick)
    table_kernels(args.quick)
    if not args.skip_peer:
        table_peer(args.quick, ours_mm)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
