"""firmware/c/commands.h and firmware/c/frames.h against firmware/commands.py and
firmware/frames.py: every code, kind, ID, state and limit has the same value in C."""

from __future__ import annotations

import pytest

from firmware import commands, frames

COMMAND_CODES = [name for name in vars(commands)
                 if name.split("_")[0] in ("MODE", "STRATEGY", "GRAPH", "LAW")
                 and not name.endswith("_NAMES")]
FRAME_CONSTANTS = [name for name, value in vars(frames).items()
                   if name.split("_")[0] in ("KIND", "ID", "STATE") and isinstance(value, int)]
FRAME_LIMITS = ["MAX_MODULES", "KINEMATIC_PERIOD_MS", "DYNAMIC_PERIOD_MS", "STATUS_PERIOD_MS",
                "HOST_PERIOD_MS", "CLASSIC_LENGTH", "FD_TIP_LENGTH", "COUNTER_MAX",
                "E2E_HEADER_SIGNALS"]


def test_every_constant_is_looked_for() -> None:
    assert len(COMMAND_CODES) == 11
    assert len(FRAME_CONSTANTS) == 14 + 13 + 5  # kinds and their count, IDs, states


@pytest.mark.parametrize("name", COMMAND_CODES + FRAME_CONSTANTS + FRAME_LIMITS)
def test_the_c_constant_equals_the_python_one(core, name: str) -> None:
    source = commands if hasattr(commands, name) else frames
    assert getattr(core[0], name) == getattr(source, name)
