"""Whole runs with the C firmware alone on the buses (``--firmware c``) against the Python
firmware (issue 15): at the same seed the candump arm.log is byte-identical, for each strategy
on 3 and 5 modules and for a bus with loss, corruption and a babbling node; and the command
line writes the same bus logs either way. tests/test_c_node.py steps the two in lockstep."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest

from hil_sim import cfirmware, firmwares
from hil_sim.closed_loop import ClosedLoop, LoopConfig
from hil_sim.scenario import load_scenario
from host.bus.logger import BusLogger

ROOT = Path(__file__).resolve().parents[1]
DURATION_S = 3.0
SCENARIOS = ("paper_3_consensus.toml", "paper_3_bipartite.toml", "paper_3_formation.toml",
             "sorosim_5_consensus.toml", "sorosim_5_bipartite.toml",
             "sorosim_5_formation.toml", "fault_babbler_corruption.toml")


def arm_log(cfg: LoopConfig, path: Path) -> bytes:
    """The candump arm.log of a run of ``cfg``."""
    logger = BusLogger(None, [path], quiet=True, channel_map={"arm": 0})
    try:
        ClosedLoop(cfg, tap=logger.handle).run()
    finally:
        logger.close()
    return path.read_bytes()


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_the_c_firmware_writes_the_byte_identical_arm_log(scenario: str, core, tmp_path: Path):
    cfg, _ = load_scenario(ROOT / "scenarios" / scenario)
    cfg = dataclasses.replace(cfg, duration_s=DURATION_S)
    python = arm_log(cfg, tmp_path / "python.log")
    c = arm_log(dataclasses.replace(cfg, firmware="c"), tmp_path / "c.log")
    assert len(python.splitlines()) > 100 * cfg.modules * DURATION_S  # the tips alone
    assert c == python, f"{scenario}: the C firmware's arm.log differs"


def test_softarm_run_writes_the_same_bus_logs_with_either_firmware(core, tmp_path: Path):
    logs = {}
    for firmware in firmwares.FIRMWARES:
        out = tmp_path / firmware
        subprocess.run([sys.executable, "-m", "hil_sim.cli", "run", "--firmware", firmware,
                        "--duration", "1", "--out", str(out), "--no-figures", "--quiet"],
                       check=False, capture_output=True, text=True, cwd=ROOT)
        asc = (out / "arm.asc").read_bytes().split(b"\n", 1)
        assert asc[0].startswith(b"date ")  # the wall-clock date of the file
        logs[firmware] = {"arm.log": (out / "arm.log").read_bytes(),
                          "arm.blf": (out / "arm.blf").read_bytes(), "arm.asc": asc[1]}
    assert logs["c"] == logs["python"]


def test_a_c_core_that_cannot_be_built_stops_the_run_in_one_line(monkeypatch):
    def no_compiler():
        raise cfirmware.CBuildError("no C compiler found ('cc' or gcc on PATH)")

    monkeypatch.setattr(cfirmware, "load", no_compiler)
    with pytest.raises(ValueError, match=r"^firmware: 'c' cannot run here: no C compiler found"):
        LoopConfig(firmware="c").check()
    LoopConfig(firmware="python").check()  # the Python firmware needs nothing


def test_an_unknown_firmware_is_named():
    with pytest.raises(ValueError, match=r"firmware: must be one of \('python', 'c'\), got 'rust'"):
        LoopConfig(firmware="rust").check()
