"""The arm behaves bit for bit as recorded: one closed-loop run per strategy writes the
candump arm.log whose sha256 tests/golden/arm_logs.json holds (tests/golden/arm_logs.py says
when they were recorded and why they changed). A change that means to alter behaviour
re-records the digests (``python3 -m tests.golden.arm_logs record``) and says why in its
commit."""

from __future__ import annotations

import pathlib

import pytest
from golden.arm_logs import SCENARIOS, arm_log_digest, recorded


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_arm_log_is_byte_identical_to_the_recorded_one(scenario: str, tmp_path: pathlib.Path):
    assert arm_log_digest(scenario, tmp_path) == recorded()[scenario], (
        f"{scenario}: the arm.log of a {scenario} run differs from the recorded one")
