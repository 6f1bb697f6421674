"""A slice of bench/fuzz_node.py's fuzz of one node (issue 14): corrupted frames raise
nothing, the CRC-8 lets about 2^-8 of them through as expected, no corrupted command value is
ever acted on, and the commanded configuration never leaves its limits or moves faster than
its rate limit; a control run with the command protection switched off shows that the fuzz
does see the corrupted commands it is there to catch."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fuzz_node():
    spec = importlib.util.spec_from_file_location("fuzz_node", ROOT / "bench" / "fuzz_node.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["fuzz_node"] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_fuzzed_node_raises_nothing_and_acts_on_no_corrupted_command(fuzz_node):
    stats = fuzz_node.fuzz(60_000, p_corrupt=0.2, seed=1)
    passed = sum(stats.corrupted_passed.values())
    print(stats)
    assert stats.exceptions == 0
    assert 0.001 < passed / stats.corrupted < 0.006  # CRC-8: 2^-8 = 0.39 % of random errors
    assert stats.corrupted_command_frames > 500
    assert stats.commands_adopted_corrupted == 0
    assert stats.limit_violations == 0 and stats.rate_violations == 0
    assert stats.periods_running > 2000


def test_without_the_command_protection_the_fuzz_sees_corrupted_commands(fuzz_node,
                                                                          monkeypatch):
    from firmware import node

    def confirm_at_once(raw, first, n, state):
        if state[n] and all(raw[first + i] == state[i] for i in range(n)):
            return 0
        state[n + 1:2 * n + 1] = raw[first:first + n]
        return 1

    monkeypatch.setattr(node, "confirm_raw", confirm_at_once)
    monkeypatch.setattr(node, "command_check", lambda mode, strategy, graph, n, can_id: None)
    monkeypatch.setattr(node.ModuleNode, "_on_command", _unchecked_command)
    stats = fuzz_node.fuzz(100_000, p_corrupt=0.5, seed=1)
    print(stats)
    assert stats.commands_adopted_corrupted > 0


def _unchecked_command(self, raw: list[int]) -> None:
    """HostCommand as the firmware took it before its CommandCheck: every valid frame."""
    self.mode = raw[2]
    self.cmd_strategy = raw[3]
    self.cmd_graph = raw[4]
