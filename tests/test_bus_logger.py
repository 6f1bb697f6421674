"""Bus logger on python-can's virtual bus: all three formats, counters, progress line."""

from __future__ import annotations

import io
import threading
import uuid
from pathlib import Path

import can
import pytest

from host.bus import bitlen
from host.bus.log_reader import read_log
from host.bus.logger import BusLogger, Counters, open_writer


def _messages(n: int) -> list[can.Message]:
    return [
        can.Message(
            arbitration_id=0x100 + k % 5,
            data=bytes([k % 256, k // 256, 3, 4, 5]),
            is_extended_id=False,
        )
        for k in range(n)
    ]


def test_logs_a_virtual_bus_in_three_formats(tmp_path: Path) -> None:
    channel = f"t{uuid.uuid4().hex}"
    sender = can.Bus(interface="virtual", channel=channel)
    listener = can.Bus(interface="virtual", channel=channel)
    sent = _messages(300)
    paths = [tmp_path / "x.log", tmp_path / "x.asc", tmp_path / "x.blf"]
    progress = io.StringIO()
    try:
        logger = BusLogger(listener, paths, bitrate=500_000, progress=progress, interval_s=0.0)
        thread = threading.Thread(target=lambda: [sender.send(m) for m in sent])
        thread.start()
        with logger:
            counters = logger.run(duration_s=10.0, max_frames=len(sent))
        thread.join()
    finally:
        sender.shutdown()
        listener.shutdown()
    assert counters.frames == 300 and counters.error_frames == 0
    assert counters.per_id == {0x100 + i: 60 for i in range(5)}
    assert counters.bits == sum(bitlen.message_length(m).total_bits for m in sent)
    assert counters.busy_s == pytest.approx(counters.bits / 500_000)
    logs = [read_log(p) for p in paths]
    assert logs[0].frames == logs[1].frames == logs[2].frames
    assert [(f.can_id, f.data) for f in logs[0].frames] == [
        (m.arbitration_id, bytes(m.data)) for m in sent
    ]
    lines = progress.getvalue()
    assert "300 frames" in lines and "load" in lines and lines.endswith("\n")


def test_stops_on_event_and_duration(tmp_path: Path) -> None:
    bus = can.Bus(interface="virtual", channel=f"t{uuid.uuid4().hex}")
    try:
        stop = threading.Event()
        stop.set()
        with BusLogger(bus, [tmp_path / "a.log"], quiet=True) as logger:
            assert logger.run(stop=stop) == Counters()
        ticks = iter([0.0, 0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5])
        with BusLogger(bus, [tmp_path / "b.log"], quiet=True, clock=lambda: next(ticks)) as logger:
            assert logger.run(duration_s=1.0, poll_s=0.0).frames == 0
    finally:
        bus.shutdown()


def test_bad_outputs_named(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="out: .*x.txt"):
        open_writer(tmp_path / "x.txt")
    with pytest.raises(ValueError, match="out"):
        BusLogger(None, [])
    with pytest.raises(ValueError, match="bitrate"):
        BusLogger(None, [tmp_path / "x.log"], bitrate=0)


def test_command_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from hil_sim.cli import main as softarm

    def main(argv: list[str]) -> int:
        return softarm(["log", *argv])

    out = tmp_path / "cli.blf"
    assert main(["--interface", "virtual", "--channel", "cli0", "--duration", "0.2", str(out)]) == 0
    assert out.exists() and "0 frames" in capsys.readouterr().err
    assert main(["--interface", "no_such_interface", "--duration", "0.1", str(out)]) == 2
    assert "cannot open" in capsys.readouterr().err
    assert main(["--interface", "virtual", "--duration", "0.1", str(tmp_path / "x.csv")]) == 2


def test_handle_never_modifies_the_message_and_numbers_channels(tmp_path: Path) -> None:
    msg = can.Message(timestamp=12.0000004, arbitration_id=0x10, data=b"\x01", channel="arm")
    hil = can.Message(timestamp=12.5, arbitration_id=0x10, data=b"\x02", channel="hil")
    own = can.Message(timestamp=12.6, arbitration_id=0x11, data=b"\x03", channel="can5")
    paths = [tmp_path / "h.log", tmp_path / "h.asc", tmp_path / "h.blf"]
    with BusLogger(None, paths, quiet=True, channel_map={"hil": 2}) as logger:
        for m in (msg, hil, own):
            logger.handle(m)
    assert (msg.timestamp, msg.channel) == (12.0000004, "arm")
    assert logger.channel_map == {"hil": 2, "arm": 3}
    logs = [read_log(p) for p in paths]
    assert logs[0].frames == logs[1].frames == logs[2].frames
    assert [f.channel for f in logs[0].frames] == ["3", "2", "5"]
    assert logs[0].start_timestamp == 12.0
    with pytest.raises(ValueError, match="channel_map"):
        BusLogger(None, paths[:1], channel_map={"arm": 300})
