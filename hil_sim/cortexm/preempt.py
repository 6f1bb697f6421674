"""Interrupts at random instruction boundaries: the 100 Hz kinematic task preempted by the
1 kHz dynamic task, which is itself preempted by a receive interrupt, on one stack, as the
NVIC nests them (receive above the 1 kHz timer above the 100 Hz timer).

A trial restores the period's start (hil_sim/cortexm/replay.py's image), starts the kinematic
task, stops it after k1 instructions (k1 uniform over the task's length; while the task holds
the dynamic task masked, NODE_MASK_DYNAMIC of firmware/c/port.h, the interrupt stays pending
and fires on the first boundary after the unmask, as a masked NVIC line does), pushes the
exception frame, runs the dynamic task for k2 instructions, pushes a second frame, runs the
receive handler on one frame of the period to its end, then finishes the dynamic task and the
kinematic task. All three calls carry the kinematic task's clock, so every order of them is a
valid run.

The check: the node's final bytes and the frames sent on each port must equal one of the
un-preempted runs of the same work, in any order of its atomic units: the receive handler (R),
the dynamic task (D), and the kinematic task's two halves, K1 up to the end of its masked
section (the command and the measurement) and K2 after it (the agent step; it publishes the
reference strains with one store at its end). An interrupt anywhere in K2 before that store
is the same run as one taken right at the unmask, so the 12 orders of {K1 < K2, D, R} cover
every correct outcome; a torn read or a lost update matches none. Which order each trial
matched is counted.
"""

from __future__ import annotations

import itertools
import random
from collections import Counter
from dataclasses import dataclass, field

from unicorn.arm_const import UC_ARM_REG_PC

from hil_sim.cortexm.emulator import EXCEPTION_FRAME_BYTES
from hil_sim.cortexm.replay import NodeOnCore
from hil_sim.cortexm.workload import Call, Period

KINEMATIC = "node_kinematic_task"
DYNAMIC = "node_dynamic_task"
FRAME_CALLS = ("node_on_arm_frame", "node_on_hil_frame")
#: a run's outcome: node bytes, arm-port frames, HIL-port frames
Outcome = tuple[bytes, tuple, tuple]


@dataclass
class PreemptionResult:
    """Trials run, trials that matched no serial order (each as (k1, k2, frame index)),
    how many matched each order, the deepest nested stack [bytes]."""

    trials: int = 0
    mismatches: list[tuple[int, int, int]] = field(default_factory=list)
    orders: Counter[str] = field(default_factory=Counter)
    deepest_stack: int = 0


class Preemption:
    """Preemption trials of one recorded period on one core."""

    def __init__(self, core: NodeOnCore, period: Period, prefix: int = 0) -> None:
        """Trials from the period's start, or from after its first ``prefix`` calls (their
        clock then the trials' clock: e.g. a pose sample received and not yet measured)."""
        self.core = core
        self.emu = core.emu
        for call in period.calls[:prefix]:
            core.call(call)
        core.drain()
        self.emu.counting = False
        self.start = self.emu.ram()
        self.now = max([c.now_us for c in period.calls[:prefix]] +
                       [next(c.now_us for c in period.calls if c.function == KINEMATIC)])
        self.frames = [Call(c.function, self.now, c.can_id, c.dlc, c.data)
                       for c in period.calls if c.function in FRAME_CALLS]
        self.kinematic = Call(KINEMATIC, self.now)
        self.dynamic = Call(DYNAMIC, self.now)
        self._in_kinematic = False
        self.k_length = self._length(self.kinematic)
        self.d_length = self._length(self.dynamic)
        self._serial: dict[int, dict[Outcome, str]] = {}
        self._unmask_pc = -1
        #: instructions of K1 (the kinematic task to the end of its masked section)
        self.k1_length = self._unmask_point()
        self.deepest = 0

    def _length(self, call: Call) -> int:
        self.emu.restore_ram(self.start)
        self.emu.counting = True
        self.core.call(call)
        self.emu.counting = False
        return self.emu.instructions

    def _outcome(self) -> Outcome:
        sent = self.core.drain()
        return (self.core.state(), tuple(f for f in sent if f[0] == 0),
                tuple(f for f in sent if f[0] == 1))

    def _unmask_point(self) -> int:
        """Instructions of K1 (the kinematic task until its critical section ends), in the
        units of ``emu.resume(count)``. Single steps find the unmask, but a step and a counted
        run disagree on a Thumb-2 IT block (a step takes the IT instruction with the one it
        conditions), so a step count runs ahead of a counted run's by one per IT passed: the
        count starts at the steps and grows by the steps still missing after a counted run
        from the start, until none are (each step adds at least one counted instruction, so
        it never passes the unmask)."""
        count = self._steps_to_unmask(0)
        while True:
            missing = self._steps_to_unmask(count)
            if missing == 0:
                return count
            count += missing

    def _steps_to_unmask(self, count: int) -> int:
        """Single steps from ``count`` counted instructions into the kinematic task (0: its
        start) to the first boundary after its critical section; 0 if it is there."""
        emu = self.emu
        emu.restore_ram(self.start)
        emu.prepare(KINEMATIC, self.core.args(self.kinematic))
        if count > 0 and emu.resume(count):
            raise RuntimeError("the kinematic task ended before its unmask")
        if count > 0 and not self._masked() and emu.uc.reg_read(UC_ARM_REG_PC) == self._unmask_pc:
            return 0
        steps, was_masked = 0, self._masked()
        while True:
            if emu.resume(1):
                raise RuntimeError("the kinematic task never masked the dynamic task")
            steps += 1
            masked = self._masked()
            if was_masked and not masked:
                self._unmask_pc = emu.uc.reg_read(UC_ARM_REG_PC)
                return steps
            was_masked = masked

    def serial(self, frame: int) -> dict[Outcome, str]:
        """The outcomes of the 12 orders of K1 < K2, D and R = frame, named like "K1 D K2 R"."""
        if frame not in self._serial:
            outcomes: dict[Outcome, str] = {}
            for order in itertools.permutations(("K1", "K2", "D", "R")):
                if order.index("K1") > order.index("K2"):
                    continue
                self.emu.restore_ram(self.start)
                for unit in order:
                    self._run_unit(unit, frame)
                outcomes.setdefault(self._outcome(), " ".join(order))
            self._serial[frame] = outcomes
        return self._serial[frame]

    def _run_unit(self, unit: str, frame: int) -> None:
        """One unit of a serial order: K1 starts the kinematic task and stops it at its unmask,
        K2 finishes it; D and R run whole, as interrupts on its stack between K1 and K2."""
        emu = self.emu
        if unit == "K1":
            emu.prepare(KINEMATIC, self.core.args(self.kinematic))
            if emu.resume(self.k1_length):
                raise RuntimeError("the kinematic task ended inside K1")
            self._in_kinematic = True
        elif unit == "K2":
            self._finish()
            self._in_kinematic = False
        else:
            call = self.dynamic if unit == "D" else self.frames[frame]
            if self._in_kinematic:
                self._interrupt(call)
            else:
                self.core.call(call)

    def _masked(self) -> bool:
        return self.emu.read_u32(self.emu.address("emu_dynamic_masked")) != 0

    def _interrupt(self, call: Call, count: int = 0, nested: Call | None = None) -> None:
        """Take ``call`` as an interrupt at the current boundary: push the exception frame, run
        it (``count`` > 0: stop after count instructions and take ``nested`` there), return."""
        emu = self.emu
        saved = emu.context()
        sp = (emu.sp - EXCEPTION_FRAME_BYTES) & ~7
        emu.uc.mem_write(sp, bytes(EXCEPTION_FRAME_BYTES))
        emu.prepare(call.function, self.core.args(call), sp=sp)
        if nested is not None:
            returned = count > 0 and emu.resume(count)
            self._interrupt(nested)  # within the call, or right after it
            if returned:
                emu.restore_context(saved)
                return
        self._finish()
        emu.restore_context(saved)

    def _finish(self) -> None:
        if not self.emu.resume():
            raise RuntimeError("a preempted call did not return")

    def trial(self, k1: int, k2: int, frame: int) -> str | None:
        """One trial; the serial order it matched, None if none. At boundary k1 of the
        kinematic task the 1 kHz interrupt comes, and k2 instructions into it the receive
        interrupt; if k1 falls in the masked section, the receive interrupt (never masked)
        takes the kinematic task there and the 1 kHz one waits for the unmask."""
        emu = self.emu
        references = self.serial(frame)
        emu.restore_ram(self.start)
        emu.paint()
        emu.prepare(KINEMATIC, self.core.args(self.kinematic))
        returned = emu.resume(k1) if k1 > 0 else False
        nested: Call | None = self.frames[frame]
        if not returned and self._masked():
            self._interrupt(nested)
            nested = None
            while not returned and self._masked():
                returned = emu.resume(1)
        self._interrupt(self.dynamic, k2, nested)  # after the task if it ended first
        if not returned:
            self._finish()
        self.deepest = emu.deepest()
        return references.get(self._outcome())

    def run(self, trials: int, seed: int = 0) -> PreemptionResult:
        """``trials`` trials at seeded random boundaries."""
        rng = random.Random(seed)
        result = PreemptionResult()
        for _ in range(trials):
            k1 = rng.randrange(1, self.k_length)
            k2 = rng.randrange(1, self.d_length)
            frame = rng.randrange(len(self.frames))
            order = self.trial(k1, k2, frame)
            result.trials += 1
            result.deepest_stack = max(result.deepest_stack, self.deepest)
            if order is None:
                result.mismatches.append((k1, k2, frame))
            else:
                result.orders[order] += 1
        return result
