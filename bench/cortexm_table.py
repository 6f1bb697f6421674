"""The Cortex-M table of docs/porting.md: one module's flash, RAM, deepest stack, instructions
per task and CPU load on a Cortex-M0+ and a Cortex-M4F, measured on the emulator.

    python3 bench/cortexm_table.py                      # the whole table (a few minutes)
    python3 bench/cortexm_table.py --modules 2 4 --cores m0plus --preempt 10000

For every core, N and strategy (and law), one control period of the leader (module N) and of
a follower (module 1, the base) is recorded from the closed loop with the plant
(hil_sim/cortexm/workload.py), replayed on the core and checked against the host build
(frames and final state byte for byte; a mismatch fails the run). Flash is .text + .rodata of
a freshly booted leader's image at N = max(--modules) (its receive tables are the largest;
replay.leader_image, the image tests/test_cortexm.py holds to 32 KiB), RAM .data + .bss of
that image. The CPU load of one module is

    load = CPI * (K + 10 D + R) / (clock * 10 ms)

with K the kinematic task's instructions, D the mean dynamic task's (ten per 100 Hz period),
R the receive handlers' of the period's frames, and CPI the bound of docs/porting.md
(CPI_BOUND below); on the M0+ also from the cycle model (hil_sim/cortexm/cycles.py: every
call of the period, each an interrupt, behind a 1-wait-state flash):

    load = cycles / (clock * 10 ms)

The planner's one-shot cost is listed apart. --preempt T runs T
preemption trials (hil_sim/cortexm/preempt.py) per core on the first N's leader and reports
the differences (must be 0) and the deepest nested stack.
"""

from __future__ import annotations

import argparse
import functools
import sys
import tempfile
import time
from pathlib import Path

from hil_sim.cortexm import elf as elf_reader
from hil_sim.cortexm import preempt, replay, toolchain, workload

#: cycles per instruction assumed for the load column (docs/porting.md, "CPU load")
CPI_BOUND = {"m0plus": 2.0, "m4f": 2.0}
STRATEGIES = (("consensus", "default"), ("consensus", "paper"), ("bipartite", "default"),
              ("formation", "default"))
PERIOD_S = 0.010
#: periods recorded for the planner: START comes at 0.2 s; the largest kinematic task is it
PLAN_STARTS = (0.20, 0.21, 0.22)


#: one recording per arm, replayed on every core
record = functools.cache(workload.record)


def measure(arm: workload.Arm, key: str, folder: Path) -> replay.PeriodCost:
    """The costs of ``arm``'s recorded period on ``key`` (checked against the host build)."""
    return replay.period_cost(record(arm), key, folder,
                              f"n{arm.modules}_{arm.index}_{arm.strategy}_{arm.law}")


def load_percent(row: replay.PeriodCost, key: str) -> float:
    """CPU load [%] of one module at the CPI bound."""
    target = toolchain.TARGETS[key]
    return 100 * CPI_BOUND[key] * row.instructions / (target.clock_hz * PERIOD_S)


def cycle_columns(row: replay.PeriodCost, key: str) -> str:
    """The cycle model's columns of a row: cycles, cycles per instruction, load [%] (empty
    cells on a core without the model)."""
    if row.cycles is None:
        return " | |"
    target = toolchain.TARGETS[key]
    load = 100 * row.cycles / (target.clock_hz * PERIOD_S)
    return f" {row.cycles} | {row.cycles / row.instructions:.2f} | {load:.1f} |"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modules", type=int, nargs="+", default=[2, 4, 8, 16, 32, 64])
    parser.add_argument("--cores", nargs="+", default=list(toolchain.TARGETS),
                        choices=list(toolchain.TARGETS))
    parser.add_argument("--preempt", type=int, default=0, metavar="TRIALS")
    args = parser.parse_args(argv)
    reason = toolchain.available()
    if reason:
        print(reason, file=sys.stderr)
        return 2
    started = time.time()
    folder = Path(tempfile.mkdtemp(prefix="softarm-cortexm-"))
    n_max = max(args.modules)
    for key in args.cores:
        target = toolchain.TARGETS[key]
        elf = replay.leader_image(n_max, key, folder)
        sizes = toolchain.section_sizes(elf)
        node_bytes = elf_reader.read(elf).symbols["node"].size
        print(f"\n## {target.name} ({target.clock_hz / 1e6:.0f} MHz, CPI bound "
              f"{CPI_BOUND[key]})")
        print(f"flash (text + rodata) {sizes['.text'] + sizes['.rodata']} B, RAM (data + bss) "
              f"{sizes['.data'] + sizes['.bss']} B, of which the module's state (node) "
              f"{node_bytes} B and the emulator's port the rest; leader image at N = {n_max}")
        print("\n| N | strategy | law | role | K instr | D instr (mean / max) | R instr | "
              "stack B | load % at CPI bound | cycles | CPI | load % at cycles |")
        print("|---|---|---|---|---|---|---|---|---|---|---|---|")
        for n in args.modules:
            for strategy, law in STRATEGIES:
                for role, index in (("leader", n), ("follower", 1)):
                    row = measure(workload.Arm.reachable(n, index, strategy=strategy,
                                                         law=law), key, folder)
                    print(f"| {n} | {strategy} | {law} | {role} | {row.kinematic} | "
                          f"{row.dynamic_mean:.0f} / {row.dynamic_max} | {row.receive} | "
                          f"{row.stack_bytes} | {load_percent(row, key):.1f} |"
                          f"{cycle_columns(row, key)}", flush=True)
        print("\nThe planner (AgentConfig plan=True: on by default from 10 modules), once per "
              "target, in the first kinematic task after START (Consensus leader):")
        for n in args.modules:
            step = max(measure(workload.Arm.reachable(n, n, plan=True, record_at_s=at), key,
                               folder).kinematic for at in PLAN_STARTS)
            ms = 1e3 * CPI_BOUND[key] * step / target.clock_hz
            print(f"- N = {n}: {step:,} instructions, {ms:.0f} ms at the CPI bound "
                  f"({ms / (1e3 * PERIOD_S):.1f} kinematic periods)", flush=True)
        if args.preempt:
            n = args.modules[0]
            period = record(workload.Arm.reachable(n, n))
            core = replay.NodeOnCore(replay.build(period, key, folder, f"preempt_{n}"), key)
            trials = preempt.Preemption(core, period)
            trial = trials.run(args.preempt)
            trial_frames = trials.frames
            print(f"\npreemption, N = {n} leader: {trial.trials} trials, "
                  f"{len(trial.mismatches)} differences, deepest nested stack "
                  f"{trial.deepest_stack} B, orders {dict(trial.orders)}")
            for k1, k2, frame in trial.mismatches[:10]:
                call = trial_frames[frame]
                print(f"  difference: K stopped after {k1}, D after {k2}, then {call.function} "
                      f"0x{call.can_id:03x}")
    print(f"\n{time.time() - started:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
