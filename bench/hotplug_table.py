"""Every hot-plug scenario (scenarios/hotplug_*.toml) against the issue's bounds.

    python3 bench/hotplug_table.py [--only NAME ...] [--firmware python|c]

Columns: the events, the seconds after each until the tip is back below 1 mm for good (bound
20 s), the largest commanded pressure step between consecutive dynamic periods within 2 s of
each event (bound 200 kPa), the boot counts seen on the bus, and whether all bounds hold
(hil_sim/hotplug_metrics.py). The C firmware by default (bit for bit the Python's through these
events: tests/test_c_topology.py; --firmware python runs the reference), the C plant kernel.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from hil_sim.firmwares import FIRMWARES  # noqa: E402
from hil_sim.hotplug_metrics import run_hotplug  # noqa: E402
from hil_sim.scenario import load_scenario  # noqa: E402

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", default=None, help="scenario names (no .toml)")
    parser.add_argument("--firmware", choices=FIRMWARES, default="c",
                        help="module firmware (default c; the scenarios' own is python)")
    args = parser.parse_args()
    names = sorted(p.stem for p in SCENARIOS.glob("hotplug_*.toml"))
    print("| scenario | events | back below 1 mm after | largest pressure step | boot counts "
          "| bounds |")
    print("|---|---|---|---|---|---|")
    for name in names if not args.only else [n for n in names if n in args.only]:
        cfg, _ = load_scenario(SCENARIOS / f"{name}.toml")
        cfg.firmware = args.firmware
        run = run_hotplug(cfg)
        events = ", ".join(f"{kind} at {t:g} s" for t, kind, _ in run.result.events)
        settles = ", ".join("never" if s == float("inf") else f"{s:.2f} s"
                            for s in run.settles_s)
        steps = ", ".join(f"{s:.1f}" for s in run.result.event_pressure_step_kpa)
        boots = sorted({c for counts in run.boots.values() for c in counts})
        print(f"| {name} | {events} | {settles} | {steps} kPa | {boots} | "
              f"{'met' if run.meets_bounds else 'missed'} |", flush=True)


if __name__ == "__main__":
    main()
