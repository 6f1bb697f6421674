"""The float64 reference cascade on the plant (hil_sim.reference_loop.simulate_plant_loop).

    python3 bench/reference_plant_loop.py                       # the default cases below
    python3 bench/reference_plant_loop.py --modules 8 --target 0.2475,-0.5854,1.4623 \\
        --duration 20 [--strategy consensus] [--kernel numpy|c] [--law key=value ...]
        [--imu-period-ms 10] [--command-delay-ms 10] [--dynamic float|fixed]

Hanging, from straight, kinematic 100 Hz / dynamic 1 kHz / plant 1 ms, ideal sensors and
frames, the gravity-compensated law (host/reference/dynamics.py, GravityLawConfig's
defaults unless --law sets keywords). Prints one row per case: final tip error, time to
1 mm, shape residual (hil_sim.summary.shape_residual on the plant's CC fit), chamber
pressure range, saturated steps, wall time. Default cases: the paper's 3-module and
SoRoSim's 5-module Consensus targets (15 s and 20 s, as their scenario files) and issue 18's
8-module target (a planar arc k = 0.5 1/m, phi = 0.4 rad in the flange frames, 20 s).
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from hil_sim.reference_loop import simulate_plant_loop  # noqa: E402
from hil_sim.summary import shape_residual  # noqa: E402
from host.reference.dynamics import GravityLawConfig  # noqa: E402

#: (name, modules, target [m], duration [s])
CASES: tuple[tuple[str, int, tuple[float, float, float], float], ...] = (
    ("paper_3_consensus", 3, (0.0723, -0.175, 0.574), 15.0),
    ("sorosim_5_consensus", 5, (0.011, -0.370, 1.008), 20.0),
    ("issue18_8_consensus", 8, (0.2475, -0.5854, 1.4623), 20.0),
)


def parse_target(text: str) -> tuple[float, float, float]:
    """'x,y,z' [m] -> three floats."""
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise SystemExit(f"--target: expected x,y,z in metres, got {text!r}") from None
    if len(values) != 3:
        raise SystemExit(f"--target: expected three numbers x,y,z, got {text!r}")
    return values  # type: ignore[return-value]


def parse_law(items: list[str]) -> GravityLawConfig:
    """key=value GravityLawConfig keywords -> the config."""
    kw: dict[str, float] = {}
    for item in items:
        key, _, value = item.partition("=")
        try:
            kw[key] = float(value)
        except ValueError:
            raise SystemExit(f"--law {item!r}: expected key=number") from None
    try:
        return GravityLawConfig(**kw)
    except TypeError as exc:
        raise SystemExit(f"--law: {exc}") from None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modules", type=int, default=None)
    parser.add_argument("--target", type=parse_target, default=None)
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--strategy", default="consensus",
                        choices=("consensus", "bipartite"))
    parser.add_argument("--kernel", default="numpy", choices=("numpy", "c"))
    parser.add_argument("--law", nargs="*", default=[], help="GravityLawConfig key=value")
    parser.add_argument("--imu-period-ms", type=int, default=1,
                        help="IMU sample held this long (the HIL channel's gravity: 10)")
    parser.add_argument("--command-delay-ms", type=int, default=0,
                        help="pressure commands reach the valves this much late")
    parser.add_argument("--dynamic", default="float", choices=("float", "fixed"),
                        help="the law in float64 or the firmware's fixed-point port")
    args = parser.parse_args()
    law = parse_law(args.law)
    if (args.modules is None) != (args.target is None):
        raise SystemExit("--modules and --target go together")
    cases = CASES if args.modules is None else (
        (f"{args.modules}_{args.strategy}", args.modules, args.target, args.duration),)
    print("| case | final tip error | time to 1 mm | shape residual | pressures | saturated "
          "steps | wall |")
    print("|---|---|---|---|---|---|---|")
    for name, n, target, duration in cases:
        t0 = time.perf_counter()
        r = simulate_plant_loop(n, args.strategy, np.array(target), duration=duration,
                                law_cfg=law, plant_kernel=args.kernel,
                                imu_period_ms=args.imu_period_ms,
                                command_delay_ms=args.command_delay_ms,
                                dynamic=args.dynamic)
        wall = time.perf_counter() - t0
        shape = shape_residual(args.strategy, r.q[-1], None)
        t1 = r.time_to(1e-3)
        print(f"| {name} | {1e3 * r.final_error:.3f} mm | "
              f"{'never' if not np.isfinite(t1) else f'{t1:.2f} s'} | {1e3 * shape:.3f} mm | "
              f"{r.pressures.min() / 1e3:.0f}..{r.pressures.max() / 1e3:.0f} kPa | "
              f"{int(r.saturated_steps.sum())} | {wall:.0f} s |", flush=True)


if __name__ == "__main__":
    main()
