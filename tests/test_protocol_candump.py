"""A candump -l log of firmware-packed traffic decodes completely with the cantools CLI."""

from __future__ import annotations

import random
import re
import subprocess
import sys
from pathlib import Path

import can
import pytest

from firmware import frames
from firmware.codec import TxFrame

ROOT = Path(__file__).resolve().parents[1]
N = 3
DURATION_MS = 300
LINE = re.compile(r"^\(\d+\.\d{6}\) vcan0 ([0-9A-F]{3})##?[0-9A-F]* R :: (\w+)\((.*)\)$")


def _write_log(bus: frames.Bus, path: Path, seed: int) -> list[tuple[int, str, dict[str, int]]]:
    """Every frame of ``bus`` at its cycle time for DURATION_MS, packed by the firmware codec
    from random in-range fixed-point values, written by python-can's CanutilsLogWriter."""
    rng = random.Random(seed)
    txs = [(fr, TxFrame(fr)) for fr in bus.frames]
    sent: list[tuple[int, str, dict[str, int]]] = []
    with can.Logger(str(path)) as logger:
        assert isinstance(logger, can.CanutilsLogWriter)
        for t_ms in range(DURATION_MS):
            for fr, tx in txs:
                if t_ms % fr.cycle_ms:
                    continue
                fx = [0] * len(fr.signals)
                for k, sig in enumerate(fr.signals[2:], start=2):
                    fx[k] = round(rng.uniform(sig.minimum, sig.maximum) * 2**sig.fw_frac_bits)
                tx.encode(fx)
                logger(can.Message(timestamp=1_765_000_000 + t_ms / 1000,
                                   arbitration_id=fr.can_id, is_extended_id=False,
                                   data=bytes(tx.buf), is_fd=fr.is_fd, bitrate_switch=fr.is_fd,
                                   channel="vcan0"))
                sent.append((fr.can_id, fr.name, {"Counter": tx.counter}))
    return sent


def _cantools_decode(dbc: str, log: Path, *options: str) -> list[str]:
    with log.open() as stdin:
        proc = subprocess.run([sys.executable, "-m", "cantools", "decode", *options,
                               str(ROOT / "dbc" / dbc)], stdin=stdin, capture_output=True,
                              text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.splitlines()


@pytest.mark.parametrize(("dbc", "bus"), [
    ("softarm.dbc", frames.arm_bus(N)),
    ("softarm_fd.dbc", frames.arm_bus(N, fd=True)),
    ("hil_io.dbc", frames.hil_bus(N)),
], ids=["arm", "fd", "hil"])
def test_candump_log_decodes_completely(dbc: str, bus: frames.Bus, tmp_path: Path) -> None:
    log = tmp_path / "traffic.log"
    sent = _write_log(bus, log, seed=len(dbc))
    log_lines = log.read_text().splitlines()
    assert len(log_lines) == len(sent) > 100
    out = _cantools_decode(dbc, log, "--single-line")
    assert len(out) == len(sent)
    for line, (can_id, name, fields) in zip(out, sent, strict=True):
        match = LINE.match(line)
        assert match, f"undecoded line: {line}"
        assert int(match.group(1), 16) == can_id and match.group(2) == name
        assert f"Counter: {fields['Counter']}," in match.group(3)
    assert {n for _, n, _ in sent} == {fr.name for fr in bus.frames}  # every frame logged

def test_plain_cantools_decode_command(tmp_path: Path) -> None:
    """``python3 -m cantools decode dbc/softarm.dbc < log``, the documented command."""
    log = tmp_path / "arm.log"
    sent = _write_log(frames.arm_bus(N), log, seed=1)
    out = "\n".join(_cantools_decode("softarm.dbc", log))
    assert "Unknown frame id" not in out and "rror" not in out
    assert out.count(" ::\n") == len(sent)
    for name in {n for _, n, _ in sent}:
        assert f"{name}(" in out
    assert "Mode: " in out and "Strategy: " in out  # choices are decoded to their names
    assert re.search(r"Mode: (STOP|START|HOLD)", out)
