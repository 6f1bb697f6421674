"""The codes of what the host commands and the agent runs: mode, strategy, graph, law.

One definition for the protocol (HostCommand's Mode, Strategy and Graph signals, uint8 codes on
the wire; firmware/frames.py), the agent (firmware/agent.py) and every tool that spells the
names (the command lines, the scenarios, the float reference). Each ``*_NAMES`` tuple lists the
names by code: ``STRATEGY_NAMES[STRATEGY_BIPARTITE] == "bipartite"``.
"""

from __future__ import annotations

MODE_STOP: int = 0  #: chambers at the bias pressure
MODE_START: int = 1  #: the laws run
MODE_HOLD: int = 2  #: the configuration reference is frozen
MODE_NAMES: tuple[str, ...] = ("stop", "start", "hold")

STRATEGY_CONSENSUS: int = 0  #: the paper's (4): every module takes the same shape (arc-like)
STRATEGY_BIPARTITE: int = 1  #: the paper's (9): neighbours mirror each other (S-shape)
STRATEGY_FORMATION: int = 2  #: the paper's (10): offsets between reference tip positions
STRATEGY_NAMES: tuple[str, ...] = ("consensus", "bipartite", "formation")

GRAPH_PATH: int = 0  #: module i talks to i - 1 and i + 1
GRAPH_ALL_TO_ALL: int = 1  #: every module to every module
GRAPH_LEADER_STAR: int = 2  #: every follower to the leader (module N)
GRAPH_NAMES: tuple[str, ...] = ("path", "all", "star")

LAW_DEFAULT: int = 0  #: this project's leader law (DESIGN.md)
LAW_PAPER: int = 1  #: the paper's leader law as printed
LAW_NAMES: tuple[str, ...] = ("default", "paper")

#: how far a new HostTarget may lie from the target a leader has adopted, per host period
#: since that one was last sent [m]: a further one is rejected and counted (a corrupted target
#: cannot throw the arm, a lost frame of a ramp costs nothing); the host commander ramps larger
#: changes in steps of at most this, each sent in two host periods
TARGET_STEP_MAX_M: float = 0.05
