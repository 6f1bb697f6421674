"""Every ``softarm`` command and every option of it says what it is (issue 13)."""

from __future__ import annotations

import argparse

import pytest

from hil_sim.cli import SUBCOMMANDS, build_parser


def command_parser(name: str) -> argparse.ArgumentParser:
    """The sub-parser of ``softarm NAME`` with its options added."""
    parser = build_parser(name)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[name]


@pytest.mark.parametrize("name", sorted(SUBCOMMANDS))
def test_every_option_has_a_help_text(name: str):
    parser = command_parser(name)
    assert parser.description
    silent = [action.option_strings or [action.dest] for action in parser._actions
              if not isinstance(action, argparse._HelpAction) and not (action.help or "").strip()]
    assert silent == [], f"softarm {name}: options without a help text: {silent}"
