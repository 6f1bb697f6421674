"""Bad input to softarm node / plant / launch: one line naming the problem, exit code 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _softarm(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hil_sim.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=60, check=False)


@pytest.mark.parametrize(("args", "named"), [
    (["node", "--index", "1", "--modules", "3", "--interface", "nosuchbus"],
     "interface: unknown python-can interface 'nosuchbus'"),
    (["node", "--index", "1", "--modules", "3", "--interface", "socketcan",
      "--channel", "vcan97"], "channel: no network interface 'vcan97'"),
    (["node", "--index", "4", "--modules", "3"], "index: must be in 1..3"),
    (["node", "--index", "1", "--modules", "3", "--interface", "udp_multicast",
      "--channel", "10.0.0.1"], "channel: udp_multicast needs a multicast group address"),
    (["node", "--index", "1", "--modules", "3", "--fault-loss", "1.5"], "fault_loss"),
    (["plant", "--modules", "3", "--interface", "socketcan", "--channel", "lo"],
     "channel: lo is not a CAN interface"),
    (["launch", "--interface", "bogus", "--duration", "1"], "interface: unknown"),
    (["launch", "--interface", "virtual", "--kill", "5@1", "--duration", "1"],
     "kill/restart: module must be in 1..3"),
    (["launch", "--time-scale", "0.5", "--duration", "1"], "time_scale: must be a number"),
    (["launch", "--stop-timeout", "0", "--duration", "1"], "stop_timeout_s: must be positive"),
    (["node", "--index", "1", "--modules", "3", "--time-scale", "nan"], "time_scale"),
    (["calibrate", "--margin", "0.5"], "margin: must be in [1, 10]"),
    (["calibrate", "--calibrate-s", "0"], "calibrate_s: must be in [0.05, 60]"),
    (["launch", "--time-scale", "auto", "--margin", "11", "--duration", "1"],
     "margin: must be in [1, 10]"),
    (["launch", "--interface", "virtual", "--processes", "--duration", "1"],
     "processes: the virtual bus does not cross processes"),
    (["launch", "--restart", "2@1", "--duration", "3"],
     "restart: 2@1 without an earlier --kill 2@T0 (T0 < 1)"),
    (["launch", "--kill", "2@1", "--restart", "2@1", "--duration", "3"],
     "restart: 2@1 without an earlier --kill 2@T0 (T0 < 1)"),
    (["launch", "--kill", "2@2", "--restart", "2@1", "--duration", "3"],
     "restart: 2@1 without an earlier --kill 2@T0 (T0 < 1)"),
    (["launch", "--kill", "2@1", "--kill", "2@2", "--duration", "3"],
     "kill: module 2 is killed at 1 s and again at 2 s without a --restart 2@T between"),
    (["launch", "--kill", "2@1", "--restart", "2@1.5", "--kill", "3@1", "--kill", "2@2",
      "--restart", "2@2.5", "--kill", "2@2.7", "--kill", "2@2.8", "--duration", "3"],
     "kill: module 2 is killed at 2.7 s and again at 2.8 s"),
    (["launch", "--kill", "2@3.5", "--duration", "3"], "kill: 2@3.5 is outside the run [0, 3] s"),
    (["launch", "--kill", "2@-1", "--duration", "3"], "kill: 2@-1 is outside the run [0, 3] s"),
    (["launch", "--kill", "2@1", "--restart", "2@4", "--duration", "3"],
     "restart: 2@4 is outside the run [0, 3] s"),
])
def test_bad_input_is_one_line_and_exit_2(args: list[str], named: str) -> None:
    proc = _softarm(*args)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and named in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr


def test_socketcan_channel_that_is_not_can_or_down(tmp_path: Path) -> None:
    """A network interface that is not CAN, or a CAN interface that is down, is named (a fake
    /sys/class/net tree: this machine's kernel has no CAN)."""
    from hil_sim.runtime.interfaces import check_channel

    for name, kind, flags in (("eth7", 1, "0x1003"), ("vcan0", 280, "0x80"),
                              ("vcan1", 280, "0xc1")):
        (tmp_path / name).mkdir()
        (tmp_path / name / "type").write_text(f"{kind}\n")
        (tmp_path / name / "flags").write_text(f"{flags}\n")
    with pytest.raises(ValueError, match="^channel: eth7 is not a CAN interface$"):
        check_channel("socketcan", "eth7", sysfs=tmp_path)
    with pytest.raises(ValueError, match=r"^io_channel: vcan0 is not up \(ip link set up"):
        check_channel("socketcan", "vcan0", "io_channel", sysfs=tmp_path)
    check_channel("socketcan", "vcan1", sysfs=tmp_path)  # up: no error
