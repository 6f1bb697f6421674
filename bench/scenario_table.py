"""Run every scenario in scenarios/ with the plant in the loop and print the README table.

    python3 bench/scenario_table.py [--only NAME ...]

Columns: final tip error and time to 1 mm on the plant's ground truth, the shape residual on
the real arm's local tip positions (planned in brackets), the chamber pressure range, and the
realtime factor of the run.
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from hil_sim.closed_loop import ClosedLoop  # noqa: E402
from hil_sim.scenario import load_scenario  # noqa: E402
from hil_sim.summary import summarize  # noqa: E402

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", default=None, help="scenario names (no .toml)")
    args = parser.parse_args()
    names = sorted(p.stem for p in SCENARIOS.glob("*.toml"))
    if args.only:
        names = [n for n in names if n in args.only]
    print("| scenario | final tip error | time to 1 mm | shape residual (planned) | "
          "chamber pressures | realtime |")
    print("|---|---|---|---|---|---|")
    for name in names:
        cfg, _ = load_scenario(SCENARIOS / f"{name}.toml")
        s = summarize(ClosedLoop(cfg).run())
        t1 = s["time_to_1mm_s"]
        t1_text = "never" if t1 is None or math.isinf(t1) else f"{t1:.2f} s"
        print(f"| {name} | {s['final_tip_error_m'] * 1e3:.3f} mm | {t1_text} | "
              f"{s['shape_residual'] * 1e3:.3f} mm ({s['shape_residual_planned'] * 1e3:.3f}) | "
              f"{s['min_pressure_kpa']:.0f}..{s['max_pressure_kpa']:.0f} kPa | "
              f"{s['realtime_factor']:.2f}x |", flush=True)


if __name__ == "__main__":
    main()
