"""The host's command sender: mode, strategy, graph, target and formation references.

Every frame repeats at its 100 ms cycle, so a module that (re)starts gets the whole command
within one cycle. Values are validated here, before anything reaches the bus. HostCommand
carries a second check (CommandCheck, a CRC-16 over its values); the modules adopt a target
or a formation reference once two consecutive frames carry it (firmware/command_guard.py),
and the leader rejects a target further than commands.TARGET_STEP_MAX_M from its adopted one: so a
target change is ramped, each step at most RAMP_FRACTION x that bound and sent in
CONFIRM_FRAMES consecutive frames. A topology change's formation references (set_modules) are
ramped too: from the arm as it is (the kept modules' old references, an added module straight)
to the new ones in REF_RAMP_STEPS equal steps, each sent in CONFIRM_FRAMES consecutive frames,
so no module's plan (and no chamber pressure) jumps at the announcement.
"""

from __future__ import annotations

import numpy as np

from firmware import commands, e2e, frames
from firmware.codec import TxFrame
from firmware.params import MODULE_LENGTH_M
from host.nodes.packing import frame_by_name, to_q24

#: every target component lies within +-this [m] (the HostTarget signals' range)
TARGET_LIMIT_M: float = 8.0
#: frames of one value a module needs before it adopts it (firmware/command_guard.py)
CONFIRM_FRAMES: int = 2
#: a ramp step's share of commands.TARGET_STEP_MAX_M (the rest covers the Q24 rounding)
RAMP_FRACTION: float = 0.9
#: steps of the formation reference ramp of a topology change (each CONFIRM_FRAMES host
#: frames: 15 steps of 2 frames at the 100 ms host period take 3 s)
REF_RAMP_STEPS: int = 15


class HostCommander:
    """Holds the commanded state and packs its frames (see frames.arm_bus)."""

    def __init__(self, modules: int, fd: bool = False) -> None:
        bus = frames.arm_bus(modules, fd=fd)
        self.modules = modules
        self.command: TxFrame = frame_by_name(bus, "HostCommand")
        self.target_frame: TxFrame = frame_by_name(bus, "HostTarget")
        self.ref_frames: list[TxFrame] = [frame_by_name(bus, f"FormationRef_{i:02d}")
                                          for i in range(1, modules + 1)]
        self.mode = commands.MODE_STOP
        self.strategy = commands.STRATEGY_CONSENSUS
        self.graph = commands.GRAPH_LEADER_STAR
        self.target = np.zeros(3)  # the target the frames carry now [m]
        self.goal = np.zeros(3)  # the target set_target asked for [m]
        self.sent = 0  # frames sent with the current self.target (0: none sent yet)
        self.p_ref: np.ndarray | None = None  # the references the frames carry now [m]
        self.ref_start: np.ndarray | None = None  # a reference ramp's start and goal [m]
        self.ref_goal: np.ndarray | None = None
        self.ref_step = 0  # ramp steps taken (REF_RAMP_STEPS: the goal is reached)
        self.ref_sent = 0  # frames sent with the current ramp step
        self.fd = fd
        self.topology_version = 0  # HostCommand.TopologyVersion, stepped by set_modules

    def set_modules(self, modules: int, p_ref: np.ndarray | None = None) -> None:
        """Announce a new topology: N = ``modules`` (1..frames.MAX_MODULES) with the next
        topology version (mod 256), and the formation references for it (``p_ref`` (N, 3)
        [m], required if references were being sent), ramped in REF_RAMP_STEPS steps from
        the kept modules' current references and an added module's straight tip
        [0, 0, MODULE_LENGTH_M]. The command and target frames carry on (their alive
        counters too); the reference frames of kept modules as well."""
        if isinstance(modules, bool) or not isinstance(modules, int) or \
                not 1 <= modules <= frames.MAX_MODULES:
            raise ValueError(f"modules: must be an integer in 1..{frames.MAX_MODULES}, "
                             f"got {modules!r}")
        if self.p_ref is not None and p_ref is None:
            raise ValueError(f"p_ref: a formation needs references for {modules} modules")
        old = self.p_ref
        old_modules = self.modules
        self.modules = modules
        if p_ref is not None:
            try:
                self.set_references(p_ref)
            except ValueError:
                self.modules = old_modules
                raise
        bus = frames.arm_bus(modules, fd=self.fd)
        kept = self.ref_frames[:modules]
        self.ref_frames = kept + [frame_by_name(bus, f"FormationRef_{i:02d}")
                                  for i in range(len(kept) + 1, modules + 1)]
        self.topology_version = (self.topology_version + 1) & 0xFF
        if p_ref is not None and old is not None:
            start = np.tile([0.0, 0.0, MODULE_LENGTH_M], (modules, 1))
            rows = min(len(old), modules)
            start[:rows] = old[:rows]
            self.ref_start, self.ref_goal = start, self.p_ref
            self.ref_step, self.ref_sent = 0, 0
            self.p_ref = start.copy()

    def set(self, *, mode: str | None = None, strategy: str | None = None,
            graph: str | None = None) -> None:
        """Change mode ('stop'|'start'|'hold'), strategy or graph by name."""
        if mode is not None:
            self.mode = _lookup(commands.MODE_NAMES, mode, "mode")
        if strategy is not None:
            self.strategy = _lookup(commands.STRATEGY_NAMES, strategy, "strategy")
        if graph is not None:
            self.graph = _lookup(commands.GRAPH_NAMES, graph, "graph")

    def set_target(self, target_m: np.ndarray) -> None:
        """Target tip position p_d in {S_0} [m] (3 finite values within +-8 m)."""
        t = np.asarray(target_m, dtype=np.float64)
        if t.shape != (3,) or not np.all(np.isfinite(t)) or np.abs(t).max() >= TARGET_LIMIT_M:
            raise ValueError(f"target: expected 3 finite values within +-8 m, got {target_m!r}")
        self.goal = t
        if self.sent == 0:
            self.target = t.copy()  # nothing adopted yet: no ramp

    def set_references(self, p_ref: np.ndarray) -> None:
        """Formation reference local tips p_i,ref (N, 3) [m], each within +-0.5 m."""
        p = np.asarray(p_ref, dtype=np.float64)
        if p.shape != (self.modules, 3) or not np.all(np.isfinite(p)) or np.abs(p).max() >= 0.5:
            raise ValueError(f"p_ref: expected ({self.modules}, 3) finite values within "
                             f"+-0.5 m, got shape {p.shape}")
        self.p_ref = p
        self.ref_start = self.ref_goal = None  # no ramp: sent as given

    def frames(self) -> list[TxFrame]:
        """Pack every host frame of one 100 ms cycle (command, target, references)."""
        self._ramp()
        self._ramp_references()
        raw = [0] * self.command.codec.n_signals
        raw[2:7] = [self.mode, self.strategy, self.graph, self.modules, self.topology_version]
        raw[7] = e2e.command_check(self.mode, self.strategy, self.graph, self.modules,
                                   self.command.can_id)
        self.command.pack(raw)
        fx = [0] * 5
        fx[2:5] = to_q24(self.target)
        self.target_frame.encode(fx)
        out = [self.command, self.target_frame]
        if self.p_ref is not None:
            for frame, p in zip(self.ref_frames, self.p_ref, strict=True):
                fx[2:5] = to_q24(p)
                frame.encode(fx)
                out.append(frame)
        return out

    def _ramp(self) -> None:
        """Once the current target went out CONFIRM_FRAMES times, step it towards the goal by
        at most RAMP_FRACTION x commands.TARGET_STEP_MAX_M."""
        if self.sent >= CONFIRM_FRAMES:
            step = self.goal - self.target
            length = float(np.linalg.norm(step))
            if length > 0.0:
                limit = RAMP_FRACTION * commands.TARGET_STEP_MAX_M
                self.target = self.target + step * min(1.0, limit / length)
                self.sent = 0
        self.sent += 1

    def _ramp_references(self) -> None:
        """Once the current ramp step went out CONFIRM_FRAMES times, take the next of the
        REF_RAMP_STEPS steps from ref_start to ref_goal (set_modules)."""
        if self.ref_start is None or self.ref_goal is None:
            return
        if self.ref_sent >= CONFIRM_FRAMES:
            self.ref_step += 1
            self.ref_sent = 0
            frac = self.ref_step / REF_RAMP_STEPS
            self.p_ref = self.ref_start + (self.ref_goal - self.ref_start) * frac
            if self.ref_step >= REF_RAMP_STEPS:
                self.p_ref = self.ref_goal
                self.ref_start = self.ref_goal = None
        self.ref_sent += 1


def _lookup(names: tuple[str, ...], name: str, field: str) -> int:
    """The code of ``name`` (its index in ``names``); ValueError naming ``field`` if unknown."""
    if name not in names:
        raise ValueError(f"{field}: must be one of {sorted(names)}, got {name!r}")
    return names.index(name)
