"""Closed-loop delay sweep: scenarios x periods x HIL latency, in simulated time.

    python3 bench/sweep_delay.py [--scenarios paper_3_consensus sorosim_5_consensus]
        [--periods 10/1/1 20/2/2] [--latency-ms 0 2 5] [--jitter-ms 1] [--duration S]
        [--dynamic key=value ...] [--jobs 2]

Each run is `softarm run`'s engine (hil_sim.closed_loop) on a scenario file with the
kinematic / dynamic / plant periods [ms] overridden and Latency faults on the HIL channel:
the sensor frames reach the modules `latency` late, and the pressure commands reach the
plant `jitter +- jitter` late (uniform in [0, 2 jitter]), so the sensor-to-valve delay is
latency + jitter +- jitter, plus the sampling of the tasks. The jitter acts on the commands
only because firmware/node.py puts a module in FAULT (and resynchronises it, clearing its
plan and integrators) when the two halves of one pose sample (position and orientation
frame) arrive apart, which independent per-frame jitter on the sensor frames does every few
ms. ``--both-ways`` puts `latency +- jitter` on every HIL frame instead (sensor frames and
commands: about twice the delay, and the pairing faults). ``--dynamic`` overrides firmware
DynamicConfig keywords.
Prints one Markdown row per run: final tip error, time to 1 mm after START, the largest
error after 2 s of the run, and whether any node saw a saturated chamber at the end.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from firmware import frames  # noqa: E402
from hil_sim.closed_loop import ClosedLoop  # noqa: E402
from hil_sim.faults import Latency  # noqa: E402
from hil_sim.scenario import load_scenario  # noqa: E402

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def parse_periods(text: str) -> tuple[int, int, int]:
    """'10/1/1' -> (kinematic, dynamic, plant) periods [ms]."""
    parts = text.split("/")
    if len(parts) != 3 or not all(p.isdigit() and int(p) > 0 for p in parts):
        raise ValueError(f"periods: expected K/D/P in whole ms, e.g. 10/1/1, got {text!r}")
    return int(parts[0]), int(parts[1]), int(parts[2])


def parse_dynamic(items: list[str]) -> dict[str, float]:
    """['kp_scale=0.3', ...] -> {'kp_scale': 0.3, ...}."""
    out: dict[str, float] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"dynamic: expected key=value, got {item!r}")
        out[key.strip()] = float(value)
    return out


def hil_delay(modules: int, latency_ms: float, jitter_ms: float, both_ways: bool
              ) -> list[Latency]:
    """The HIL-channel Latency faults of one run (see the module docstring)."""
    if both_ways:
        if latency_ms <= 0:
            return []
        return [Latency(latency_s=latency_ms / 1e3, jitter_s=min(jitter_ms, latency_ms) / 1e3,
                        channel="hil")]
    out = []
    if latency_ms > 0:
        out.append(Latency(latency_s=latency_ms / 1e3, channel="hil",
                           receivers=frozenset(frames.module_node(i)
                                               for i in range(1, modules + 1))))
    if latency_ms > 0 and jitter_ms > 0:
        out.append(Latency(latency_s=jitter_ms / 1e3, jitter_s=jitter_ms / 1e3, channel="hil",
                           receivers=frozenset([frames.PLANT])))
    return out


def run_one(name: str, periods: tuple[int, int, int], latency_ms: float, jitter_ms: float,
            duration_s: float | None, dynamic: dict[str, float], both_ways: bool = False
            ) -> dict[str, float | str]:
    """One closed-loop run; returns its figures (errors in mm, times in s)."""
    cfg, _ = load_scenario(SCENARIOS / f"{name}.toml")
    faults = list(cfg.faults) + hil_delay(cfg.modules, latency_ms, jitter_ms, both_ways)
    kin, dyn, plant = periods
    cfg = dataclasses.replace(cfg, kinematic_period_ms=kin, dynamic_period_ms=dyn,
                              plant_dt_ms=plant, tracker_period_ms=kin, faults=faults,
                              dynamic=dict(cfg.dynamic, **dynamic),
                              duration_s=duration_s or cfg.duration_s)
    try:
        result = ClosedLoop(cfg).run()
    except Exception as exc:  # a diverged plant is a result of the sweep, not an error
        return {"name": name, "final": math.inf, "t1": math.inf, "max2": math.inf,
                "note": type(exc).__name__}
    late = result.t >= 2.0
    return {"name": name, "final": result.final_error * 1e3, "t1": result.time_to(1e-3),
            "max2": float(np.max(result.tip_error[late])) * 1e3 if late.any() else math.nan,
            "note": ""}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="*",
                        default=["paper_3_consensus", "sorosim_5_consensus"])
    parser.add_argument("--periods", nargs="*", default=["10/1/1", "20/2/2"])
    parser.add_argument("--latency-ms", type=float, nargs="*", default=[0.0, 2.0, 5.0])
    parser.add_argument("--jitter-ms", type=float, default=1.0)
    parser.add_argument("--duration", type=float, default=None, help="[s] (scenario's)")
    parser.add_argument("--dynamic", nargs="*", default=[], help="DynamicConfig key=value")
    parser.add_argument("--both-ways", action="store_true",
                        help="latency +- jitter on every HIL frame (sensors and commands)")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    dynamic = parse_dynamic(args.dynamic)
    cases = [(s, parse_periods(p), lat) for s in args.scenarios for p in args.periods
             for lat in args.latency_ms]
    where = ("latency +- jitter on every HIL frame" if args.both_ways else
             "latency on the sensor frames, jitter +- jitter on the commands")
    print(f"dynamic overrides: {dynamic or 'none (firmware defaults)'}; {where}")
    print("| scenario | periods K/D/P | latency, jitter | final tip error | time to 1 mm | "
          "max after 2 s |")
    print("|---|---|---|---|---|---|")
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        futures = [pool.submit(run_one, s, p, lat, args.jitter_ms, args.duration, dynamic,
                               args.both_ways) for s, p, lat in cases]
        for (s, p, lat), fut in zip(cases, futures, strict=True):
            r = fut.result()
            t1 = r["t1"]
            t1_text = "never" if math.isinf(t1) else f"{t1:.2f} s"
            jit = (min(args.jitter_ms, lat) if args.both_ways else args.jitter_ms) if lat else 0
            print(f"| {s} | {p[0]}/{p[1]}/{p[2]} ms | {lat:g}, {jit:g} ms | "
                  f"{r['final']:.3f} mm | {t1_text} | {r['max2']:.1f} mm {r['note']}|",
                  flush=True)


if __name__ == "__main__":
    main()
