"""firmware/c/commands.h against firmware/commands.py: every code has the same value."""

from __future__ import annotations

import pytest

from firmware import commands

CODES = [name for name in vars(commands) if name.split("_")[0] in ("MODE", "STRATEGY", "GRAPH",
                                                                    "LAW")
         and not name.endswith("_NAMES")]


def test_every_command_code_is_in_the_c_header() -> None:
    assert len(CODES) == 11


@pytest.mark.parametrize("name", CODES)
def test_the_c_code_equals_the_python_code(core, name: str) -> None:
    assert getattr(core[0], name) == getattr(commands, name)
