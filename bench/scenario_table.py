"""Run every scenario in scenarios/ with the plant in the loop and print the README table.

    python3 bench/scenario_table.py [--only NAME ...] [--firmware python|c]
                                    [--plant-kernel numpy|c]

Each scenario runs as ``softarm run scenarios/NAME.toml`` runs it: by default on the fast path
(C firmware, C plant kernel), or with the firmware and kernel given. Columns: final tip
error and time to 1 mm on the plant's ground truth, the shape residual on the real arm's local
tip positions (planned in brackets), the chamber pressure range, and the
realtime factor of the run.
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from hil_sim.closed_loop import ClosedLoop  # noqa: E402
from hil_sim.firmwares import FIRMWARES  # noqa: E402
from hil_sim.scenario import load_scenario  # noqa: E402
from hil_sim.summary import summarize  # noqa: E402
from host.plant.kernels import KERNELS  # noqa: E402

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", default=None, help="scenario names (no .toml)")
    parser.add_argument("--firmware", choices=FIRMWARES, default="c",
                        help="module firmware (default c, as softarm run)")
    parser.add_argument("--plant-kernel", choices=KERNELS, default="c",
                        help="plant kernel (default c, as softarm run)")
    args = parser.parse_args()
    # the hotplug scenarios have their own table (bench/hotplug_table.py, docs/closed_loop.md,
    # tests/test_hotplug.py)
    names = sorted(p.stem for p in SCENARIOS.glob("*.toml") if not p.stem.startswith("hotplug_"))
    if args.only:
        names = [n for n in names if n in args.only]
    print("| scenario | final tip error | time to 1 mm | shape residual (planned) | "
          "chamber pressures | realtime |")
    print("|---|---|---|---|---|---|")
    for name in names:
        cfg, _ = load_scenario(SCENARIOS / f"{name}.toml")
        cfg.firmware, cfg.plant_kernel = args.firmware, args.plant_kernel
        s = summarize(ClosedLoop(cfg).run())
        t1 = s["time_to_1mm_s"]
        t1_text = "never" if t1 is None or math.isinf(t1) else f"{t1:.2f} s"
        print(f"| {name} | {s['final_tip_error_m'] * 1e3:.3f} mm | {t1_text} | "
              f"{s['shape_residual'] * 1e3:.3f} mm ({s['shape_residual_planned'] * 1e3:.3f}) | "
              f"{s['min_pressure_kpa']:.0f}..{s['max_pressure_kpa']:.0f} kPa | "
              f"{s['realtime_factor']:.2f}x |", flush=True)


if __name__ == "__main__":
    main()
