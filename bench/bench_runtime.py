"""The wall-clock runtime at the default rates: the time scale this machine holds, per
in-process interface and module count, side by side in one run.

    python3 bench/bench_runtime.py [--modules 3 5] [--interface virtual local] [--duration 5]
                                   [--firmware c] [--plant-kernel c]

Per (modules, interface): ``softarm calibrate --json`` (the CPU demand, the wake-up latency's
scale, the chosen scale), then ``softarm launch --time-scale 1`` and ``--time-scale auto`` of
``--duration`` arm seconds (100 Hz / 1 kHz / plant 1 ms, a gentle Consensus bend as in
bench/bench_closed_loop.py), each with what it held: the worst part's missed share of its
deadlines, whether it fell behind (hil_sim/runtime/launch.py), the tip error at the end.
Machines of this kind differ up to 3x; compare rows of one run.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from firmware.params import MODULE_LENGTH_M
from host.reference.kinematics import tip_position

RATES = ["--kinematic-hz", "100", "--dynamic-hz", "1000", "--plant-dt-ms", "1"]


def _target(n: int) -> str:
    """A gentle Consensus bend of n modules (1.2 rad over the arm) as x,y,z."""
    q = np.tile([1.2 / (n * MODULE_LENGTH_M), 0.2, MODULE_LENGTH_M], (n, 1))
    return ",".join(f"{v:.4f}" for v in tip_position(q))


def _softarm(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hil_sim.cli", *args], capture_output=True,
                          text=True, check=False)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modules", type=int, nargs="+", default=[3, 5])
    parser.add_argument("--interface", nargs="+", default=["virtual", "local"])
    parser.add_argument("--duration", type=float, default=5.0, help="arm seconds per launch")
    parser.add_argument("--firmware", default="c")
    parser.add_argument("--plant-kernel", default="c")
    args = parser.parse_args()
    print(f"{'modules':>7s} {'interface':>9s} {'demand':>7s} {'latency':>8s} {'scale':>6s}   "
          f"{'at scale 1: missed, behind, error':34s} {'at auto: scale, missed, behind, error'}")
    for n in args.modules:
        arm = ["--modules", str(n), "--target", _target(n), "--firmware", args.firmware,
               "--plant-kernel", args.plant_kernel, *RATES]
        for interface in args.interface:
            cal = _softarm("calibrate", *arm, "--interface", interface, "--json")
            if cal.returncode != 0:
                print(f"{n:7d} {interface:>9s} calibrate failed: {cal.stderr.strip()}")
                continue
            c = json.loads(cal.stdout)
            cells = []
            for scale in ("1", "auto"):
                with tempfile.TemporaryDirectory(prefix="softarm-bench-runtime-") as tmp:
                    out = Path(tmp) / "out"
                    _softarm("launch", *arm, "--interface", interface, "--duration",
                             str(args.duration), "--time-scale", scale, "--no-figures",
                             "--tolerance-mm", "1000", "--out", str(out))
                    path = out / "summary.json"
                    if not path.exists():
                        cells.append("no summary")
                        continue
                    s = json.loads(path.read_text())
                rt = s["runtime"]
                missed = max(rt["missed_fraction"].values())
                cell = (f"{missed:6.1%}, {'yes' if rt['fell_behind'] else 'no':>3s}, "
                        f"{s['final_tip_error_m'] * 1e3:6.1f} mm")
                cells.append(cell if scale == "1" else f"{rt['time_scale']:4g}, {cell}")
            print(f"{n:7d} {interface:>9s} {c['demand']:7.3f} {c['latency_scale']:8g} "
                  f"{c['scale']:6g}   {cells[0]:34s} {cells[1]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
