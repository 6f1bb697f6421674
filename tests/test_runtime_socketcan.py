"""``softarm launch`` on SocketCAN (vcan0 arm bus, vcan1 HIL I/O): one process per module.
Runs where both interfaces exist and are up on this machine; else skipped with the reason
(this project's machines have no CAN in their kernel: the QEMU guest test,
tests/test_vcan_launch.py, covers the path there)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from hil_sim.runtime.interfaces import check_channel

ROOT = Path(__file__).resolve().parents[1]


def _reason() -> str | None:
    try:
        check_channel("socketcan", "vcan0")
        check_channel("socketcan", "vcan1", "io_channel")
    except ValueError as exc:
        return f"no usable vcan here: {exc}"
    return None


REASON = _reason()


@pytest.mark.skipif(REASON is not None, reason=str(REASON))
def test_socketcan_launch_runs_one_process_per_module(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "hil_sim.cli", "launch", "--interface", "socketcan",
         "--channel", "vcan0", "--io-channel", "vcan1", "--duration", "6",
         "--kinematic-hz", "50", "--dynamic-hz", "500", "--plant-dt-ms", "2",
         "--tolerance-mm", "1000", "--no-figures", "--out", str(tmp_path)],
        cwd=ROOT, capture_output=True, text=True, timeout=90, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["runtime"]["processes"]
    assert all(summary["nodes"][f"MODULE_0{i}"]["sent"] > 100 for i in (1, 2, 3))


def test_skip_reason_names_the_missing_interface() -> None:
    """Where there is no vcan0, the reason says so (the check itself is what the skip uses)."""
    if REASON is None:
        pytest.skip("vcan0 and vcan1 exist here")
    assert "vcan0" in REASON or "vcan1" in REASON
