"""The host's command sender: mode, strategy, graph, target and formation references.

Every frame repeats at its 100 ms cycle, so a module that (re)starts gets the whole command
within one cycle. Values are validated here, before anything reaches the bus. HostCommand
carries a second check (CommandCheck, a CRC-16 over its values); the modules adopt a target
or a formation reference once two consecutive frames carry it (firmware/command_guard.py),
and the leader rejects a target further than commands.TARGET_STEP_MAX_M from its adopted one: so a
target change is ramped, each step at most RAMP_FRACTION x that bound and sent in
CONFIRM_FRAMES consecutive frames.
"""

from __future__ import annotations

import numpy as np

from firmware import commands, e2e, frames
from firmware.codec import TxFrame
from host.nodes.packing import frame_by_name, to_q24

#: every target component lies within +-this [m] (the HostTarget signals' range)
TARGET_LIMIT_M: float = 8.0
#: frames of one value a module needs before it adopts it (firmware/command_guard.py)
CONFIRM_FRAMES: int = 2
#: a ramp step's share of commands.TARGET_STEP_MAX_M (the rest covers the Q24 rounding)
RAMP_FRACTION: float = 0.9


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
        self.p_ref: np.ndarray | None = None
        self.fd = fd
        self.topology_version = 0  # HostCommand.TopologyVersion, stepped by set_modules

    def set_modules(self, modules: int, p_ref: np.ndarray | None = None) -> None:
        """Announce a new topology: N = ``modules`` (1..frames.MAX_MODULES) with the next
        topology version (mod 256), and the formation references for it (``p_ref`` (N, 3)
        [m], required if references were being sent). The command and target frames carry on
        (their alive counters too); the reference frames of kept modules as well."""
        if isinstance(modules, bool) or not isinstance(modules, int) or \
                not 1 <= modules <= frames.MAX_MODULES:
            raise ValueError(f"modules: must be an integer in 1..{frames.MAX_MODULES}, "
                             f"got {modules!r}")
        if self.p_ref is not None and p_ref is None:
            raise ValueError(f"p_ref: a formation needs references for {modules} modules")
        bus = frames.arm_bus(modules, fd=self.fd)
        kept = self.ref_frames[:modules]
        self.ref_frames = kept + [frame_by_name(bus, f"FormationRef_{i:02d}")
                                  for i in range(len(kept) + 1, modules + 1)]
        self.modules = modules
        self.topology_version = (self.topology_version + 1) & 0xFF
        if p_ref is not None:
            self.set_references(p_ref)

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

    def frames(self) -> list[TxFrame]:
        """Pack every host frame of one 100 ms cycle (command, target, references)."""
        self._ramp()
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


def _lookup(names: tuple[str, ...], name: str, field: str) -> int:
    """The code of ``name`` (its index in ``names``); ValueError naming ``field`` if unknown."""
    if name not in names:
        raise ValueError(f"{field}: must be one of {sorted(names)}, got {name!r}")
    return names.index(name)
