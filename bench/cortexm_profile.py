"""Where a task's instructions go on a core: a block profile of one recorded period.

    python3 bench/cortexm_profile.py --modules 3 --index 1 --task node_dynamic_task --core m0plus
    python3 bench/cortexm_profile.py --modules 32 --index 1 --task node_kinematic_task

Records the period (hil_sim/cortexm/workload.py, Consensus unless --strategy), replays it on
the core and prints the instructions of the task's calls in all and by function (firmware or
libgcc), largest first (hil_sim/cortexm/replay.py function_profile).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from hil_sim.cortexm import replay, toolchain, workload

TASKS = ("node_kinematic_task", "node_dynamic_task", "node_on_arm_frame", "node_on_hil_frame")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modules", type=int, default=3)
    parser.add_argument("--index", type=int, default=1)
    parser.add_argument("--strategy", default="consensus",
                        choices=("consensus", "bipartite", "formation"))
    parser.add_argument("--task", default="node_dynamic_task", choices=TASKS)
    parser.add_argument("--core", default="m0plus", choices=list(toolchain.TARGETS))
    parser.add_argument("--top", type=int, default=12)
    args = parser.parse_args(argv)
    reason = toolchain.available()
    if reason:
        print(reason, file=sys.stderr)
        return 2
    period = workload.record(workload.Arm.reachable(args.modules, args.index,
                                                    strategy=args.strategy))
    calls = sum(c.function == args.task for c in period.calls)
    total, shares = replay.function_profile(period, args.core,
                                            Path(tempfile.mkdtemp(prefix="softarm-prof-")),
                                            args.task)
    print(f"{args.task}, module {args.index} of {args.modules} ({args.strategy}), "
          f"{toolchain.TARGETS[args.core].name}: {total:,} instructions in {calls} call(s)")
    for name, count in shares.most_common(args.top):
        print(f"  {name:32s} {count:9,d}  {100 * count / total:5.1f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
