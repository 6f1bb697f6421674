"""``--firmware c`` on the command line (issue 15): ``softarm run`` writes the same bus logs
(.log, .blf, .asc) with either firmware, and a firmware that cannot run stops in one line.
tests/test_c_node.py compares the two firmwares in lockstep and the arm.log of whole runs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from hil_sim import cfirmware, firmwares
from hil_sim.closed_loop import LoopConfig

ROOT = Path(__file__).resolve().parents[1]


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


def _summary_of_run(tmp_path: Path, *args: str) -> dict:
    from hil_sim import cli

    out = tmp_path / "out"
    cli.main(["run", *args, "--duration", "0.3", "--quiet", "--no-figures", "--out", str(out)])
    return json.loads((out / "summary.json").read_text())


def test_softarm_run_takes_the_fast_path_unless_told_otherwise(core, tmp_path: Path):
    summary = _summary_of_run(tmp_path)
    assert (summary["firmware"], summary["plant_kernel"]) == ("c", "c")
    summary = _summary_of_run(tmp_path, "--firmware", "python", "--plant-kernel", "numpy")
    assert (summary["firmware"], summary["plant_kernel"]) == ("python", "numpy")
    scenario = tmp_path / "reference.toml"
    scenario.write_text((ROOT / "scenarios" / "paper_3_consensus.toml").read_text()
                        .replace("[run]", '[run]\nfirmware = "python"\nplant_kernel = "numpy"'))
    summary = _summary_of_run(tmp_path, str(scenario))
    assert (summary["firmware"], summary["plant_kernel"]) == ("python", "numpy")


def test_the_fast_firmware_falls_back_with_one_line_unless_under_ci(monkeypatch, capsys):
    def no_compiler():
        raise cfirmware.CBuildError("no C compiler found ('cc' or gcc on PATH)")

    monkeypatch.setattr(cfirmware, "load", no_compiler)
    monkeypatch.delenv("CI", raising=False)
    assert firmwares.fast_firmware() == "python"
    assert capsys.readouterr().err == ("firmware: C core unavailable (no C compiler found ('cc' "
                                       "or gcc on PATH)); running the Python firmware\n")
    monkeypatch.setenv("CI", "true")
    with pytest.raises(cfirmware.CBuildError, match="no C compiler found"):
        firmwares.fast_firmware()
