"""Benchmark: chain addressing from power-on, seeded runs per module count (not a test).

    python3 bench/bench_addressing.py [--runs 100] [--modules 2 32] [--loss 0.1]
                                      [--spread-s 0.1] [--timeout-s 5]

For every N in the range, ``--runs`` seeded power-ons (hil_sim/chain.py: seeds 0..runs-1,
random power-on times uniform in [0, spread], crystals within +-100 ppm, i.i.d. frame loss
per receiver on the 1 Mbit/s simulated bus) of N modules running firmware/addressing.py.
Prints one row per N: runs that ended with every module at its chain position, the worst
and the mean time [s of bus time] by which every module held its address (from t = 0, the
first possible power-on, and from the last module's power-on), the most claims and frames a
run needed, and the wall time. Exit status 1 if any run failed.
"""

from __future__ import annotations

import argparse
import sys
import time

from hil_sim.chain import POWER_ON_SPREAD_S, TIMEOUT_S, PowerOnRun


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=100, help="seeded runs per N (default 100)")
    parser.add_argument("--modules", type=int, nargs=2, default=(2, 32), metavar=("FIRST", "LAST"),
                        help="module counts FIRST..LAST (default 2 32)")
    parser.add_argument("--loss", type=float, default=0.1,
                        help="i.i.d. frame loss probability per receiver (default 0.1)")
    parser.add_argument("--spread-s", type=float, default=POWER_ON_SPREAD_S,
                        help=f"power-on window [s] (default {POWER_ON_SPREAD_S})")
    parser.add_argument("--timeout-s", type=float, default=TIMEOUT_S,
                        help=f"a run fails if not addressed by then [s] (default {TIMEOUT_S})")
    args = parser.parse_args(argv)
    first, last = args.modules
    if args.runs < 1 or not 1 <= first <= last <= 64:
        parser.error("--runs must be >= 1 and --modules FIRST LAST within 1..64, FIRST <= LAST")
    print(f"chain addressing: {args.runs} seeded runs per N, loss {args.loss:g} per receiver, "
          f"power-on spread {args.spread_s:g} s, 1 Mbit/s")
    print("|  N | ok | worst from t=0 [s] | mean [s] | worst from last power-on [s] | "
          "most claims | most frames | wall [s] |")
    print("|---|---|---|---|---|---|---|---|")
    failed = 0
    for n in range(first, last + 1):
        t0 = time.perf_counter()
        ok = 0
        done: list[float] = []
        after: list[float] = []
        claims = frames = 0
        for seed in range(args.runs):
            r = PowerOnRun(n, seed=seed, loss=args.loss, spread_s=args.spread_s).run(
                timeout_s=args.timeout_s)
            ok += r.ok
            if r.done_s is not None and r.after_last_power_on_s is not None:
                done.append(r.done_s)
                after.append(r.after_last_power_on_s)
            claims = max(claims, r.counts["claims"])
            frames = max(frames, r.frames)
        failed += args.runs - ok
        print(f"| {n:2d} | {ok}/{args.runs} | {max(done):.3f} | {sum(done) / len(done):.3f} | "
              f"{max(after):.3f} | {claims} | {frames} | {time.perf_counter() - t0:.1f} |",
              flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
