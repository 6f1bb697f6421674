"""Cut, empty and malformed log files are errors naming the file (and line), never partial reads.

The logs are real: written by host/bus/logger.py's BusLogger (python-can's writers) or by
python-can's BLFWriter directly, then cut or edited the way a full disk, a killed logger or a
hand edit leaves them. Each bad file must fail ``read_log`` with its error type and ``softarm
report`` with exit code 3 and one line ``softarm report: error: log: <file>[:<line>]: ...``.
"""

from __future__ import annotations

from pathlib import Path

import can
import pytest
from can.io.blf import FILE_HEADER_SIZE, FILE_HEADER_STRUCT, OBJ_HEADER_BASE_STRUCT

from hil_sim.cli import main
from host.bus import log_analysis
from host.bus.log_reader import EmptyLog, MalformedLog, TruncatedLog, UnreadableLog, read_log
from host.bus.logger import BusLogger

DBC = str(Path(__file__).resolve().parents[1] / "dbc" / "softarm.dbc")
T0 = 1_700_000_000.0  # absolute timestamp of the first frame [s]
N = 2200  # data frames per log (and one error frame)


def _messages() -> list[can.Message]:
    """N data frames, 1 ms apart: classic standard and extended, remote, CAN FD with bit-rate
    switch, transmitted entries on channel 1; an error frame in the middle."""
    out = []
    for k in range(N):
        kind = k % 11
        length = 12 if kind == 7 else 8
        out.append(
            can.Message(
                timestamp=T0 + k * 1e-3,
                arbitration_id=0x1ABCDE0 + k % 3 if kind == 3 else 0x100 + k % 7,
                is_extended_id=kind == 3,
                is_remote_frame=kind == 5,
                dlc=0 if kind == 5 else None,  # the candump format keeps no remote length
                is_fd=kind == 7,
                bitrate_switch=kind == 7,
                data=None if kind == 5 else bytes((k + j) & 0xFF for j in range(length)),
                channel=1 if kind == 9 else 0,
                is_rx=kind != 9,
            )
        )
    out.insert(N // 2, can.Message(timestamp=T0 + (N // 2) * 1e-3, is_error_frame=True, channel=0))
    return out


@pytest.fixture(scope="module")
def good(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The same traffic as a complete .log, .asc and .blf file, written by BusLogger."""
    folder = tmp_path_factory.mktemp("good")
    paths = {ext: folder / f"run.{ext}" for ext in ("log", "asc", "blf")}
    with BusLogger(None, list(paths.values()), quiet=True) as logger:
        for msg in _messages():
            logger.handle(msg)
    return paths


def _multi_container_blf(path: Path) -> Path:
    """The traffic as a BLF of several LOG_CONTAINERs (4 kB of uncompressed objects each)."""
    with can.BLFWriter(str(path), max_container_size=4096) as writer:
        for msg in _messages():
            writer.on_message_received(msg)
    return path


def _container_offsets(data: bytes) -> list[int]:
    """Byte offsets of the top-level objects (containers) of a BLF written by python-can."""
    offsets, pos = [], FILE_HEADER_SIZE
    while pos < len(data):
        offsets.append(pos)
        size = OBJ_HEADER_BASE_STRUCT.unpack_from(data, pos)[3]
        pos += size + size % 4
    return offsets


def _report_fails(path: Path, capsys: pytest.CaptureFixture[str], where: str) -> str:
    """Run ``softarm report path``: exit code 3, one line on stderr naming ``where`` (the file,
    or file:line); returns that line."""
    assert main(["report", str(path), "--dbc", DBC]) == log_analysis.EXIT_UNREADABLE_LOG
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"softarm report: error: log: {where}: "), err
    return err


def _write(path: Path, content: bytes | str) -> Path:
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    return path


def test_good_files_read_completely(good: dict[str, Path]) -> None:
    logs = {ext: read_log(path) for ext, path in good.items()}
    assert logs["log"].frames == logs["asc"].frames == logs["blf"].frames
    sent = [m for m in _messages() if not m.is_error_frame]
    for log in logs.values():
        assert len(log.frames) == N and log.error_frames == 1
        assert [(f.can_id, f.extended, f.remote, f.fd, f.brs, f.data) for f in log.frames] == [
            (m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.is_fd, m.bitrate_switch,
             bytes(m.data)) for m in sent
        ]
        assert log.frames[-1].t == pytest.approx((N - 1) * 1e-3)


def test_multi_container_blf_reads_completely(tmp_path: Path) -> None:
    path = _multi_container_blf(tmp_path / "multi.blf")
    assert len(_container_offsets(path.read_bytes())) > 10
    assert len(read_log(path).frames) == N


@pytest.mark.parametrize(
    ("cut", "problem"),
    [
        (lambda data: 0, "0 bytes, shorter than a BLF file header"),
        (lambda data: 40, "40 bytes, shorter than a BLF file header"),
        (lambda data: FILE_HEADER_SIZE, "its header declares 2201 objects"),
        (lambda data: FILE_HEADER_SIZE + 10, "the file ends in the object header at byte 144"),
        (lambda data: FILE_HEADER_SIZE + 100, "the file ends at byte 244, inside the container"),
        (lambda data: len(data) // 2, "inside the container"),
        (lambda data: len(data) - 1, "inside the container"),
    ],
    ids=["empty", "in-header", "header-only", "after-header", "in-container", "half", "last-byte"],
)
def test_cut_blf_is_truncated(
    good: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], cut, problem: str
) -> None:
    data = good["blf"].read_bytes()
    path = _write(tmp_path / "cut.blf", data[: cut(data)])
    with pytest.raises(TruncatedLog, match=problem):
        read_log(path)
    assert problem in _report_fails(path, capsys, str(path))


def test_blf_cut_between_and_inside_later_containers(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = _multi_container_blf(tmp_path / "multi.blf").read_bytes()
    third = _container_offsets(data)[2]
    between = _write(tmp_path / "between.blf", data[:third])
    with pytest.raises(TruncatedLog, match=f"the file holds [0-9]+ objects in {third} bytes"):
        read_log(between)
    _report_fails(between, capsys, str(between))
    inside = _write(tmp_path / "inside.blf", data[: third + 50])
    with pytest.raises(TruncatedLog, match=f"inside the container of [0-9]+ bytes at byte {third}"):
        read_log(inside)
    _report_fails(inside, capsys, str(inside))


def _with_header(data: bytes, file_size: int, count: int) -> bytes:
    """``data`` with its BLF header's file size [bytes] and object count replaced."""
    fields = list(FILE_HEADER_STRUCT.unpack_from(data))
    fields[10], fields[12] = file_size, count
    return FILE_HEADER_STRUCT.pack(*fields) + data[FILE_HEADER_STRUCT.size :]


def test_blf_cut_with_a_header_that_matches_the_cut(
    good: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A header that agrees with the cut length does not hide the container past the end."""
    data = good["blf"].read_bytes()
    half = len(data) // 2
    path = _write(tmp_path / "half.blf", _with_header(data[:half], half, 2201))
    with pytest.raises(TruncatedLog, match=f"the file ends at byte {half}, inside the container"):
        read_log(path)
    _report_fails(path, capsys, str(path))


def test_blf_whose_writer_never_closed_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A killed logger leaves the placeholder header (0 objects, 144 bytes) and the containers
    flushed so far; the buffered rest is lost."""
    path = tmp_path / "killed.blf"
    writer = can.BLFWriter(str(path), max_container_size=4096)
    for msg in _messages():
        writer.on_message_received(msg)
    writer.file.close()  # no stop(): the header is never completed, the last buffer never written
    with pytest.raises(TruncatedLog, match="its header was never completed"):
        read_log(path)
    _report_fails(path, capsys, str(path))


def test_blf_without_frames_is_empty_not_truncated(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "none.blf"
    can.BLFWriter(str(path)).stop()
    assert path.stat().st_size == FILE_HEADER_SIZE
    with pytest.raises(EmptyLog):
        read_log(path)
    assert main(["report", str(path), "--dbc", DBC]) == log_analysis.EXIT_EMPTY_LOG
    assert "holds no frames" in capsys.readouterr().err


def test_blf_with_a_broken_container_is_unreadable(
    good: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = bytearray(good["blf"].read_bytes())
    data[FILE_HEADER_SIZE + 40 : FILE_HEADER_SIZE + 60] = bytes(20)  # inside the zlib stream
    path = _write(tmp_path / "broken.blf", bytes(data))
    with pytest.raises(UnreadableLog, match="the container at byte 144 does not decompress"):
        read_log(path)
    _report_fails(path, capsys, str(path))


def test_asc_without_end_triggerblock_is_truncated(
    good: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    lines = good["asc"].read_text().splitlines(keepends=True)
    assert lines[-1] == "End TriggerBlock\n"
    path = _write(tmp_path / "noend.asc", "".join(lines[:-1]))
    with pytest.raises(TruncatedLog, match="ends without 'End TriggerBlock'"):
        read_log(path)
    _report_fails(path, capsys, f"{path}:{len(lines) - 1}")
    middle = len(lines) // 2
    cut_line = lines[middle][:12]  # "   1.098000 " : a frame line cut in its timestamp
    assert cut_line.strip(), cut_line
    half = _write(tmp_path / "half.asc", "".join(lines[:middle]) + cut_line)
    last = middle + 1  # the cut line
    with pytest.raises(TruncatedLog, match=f"half.asc:{last}: truncated"):
        read_log(half)
    _report_fails(half, capsys, f"{half}:{last}")


@pytest.mark.parametrize(
    "bad",
    [
        "hello there",
        "   1.500000 1  101             Rx   d 8 01 02 03 04 05 06 07",  # a data byte short
        "   1.500000 1  101             Rx   d 8 01 02 03 04 05 06 07 8",
        "   1.500000 1  1G1             Rx   d 2 01 02",
        "   1.500000 1  101             Up   d 2 01 02",
        "   1.500000 1  Statistic: D 0 R 0 XD 0 XR 0 E 0 O 0 B 0.00%",
        "   1.500000 CANFD   1 Rx      101                                   1 0 9 12 00 11",
    ],
    ids=["garbage", "byte-short", "half-byte", "bad-id", "bad-direction", "event", "fd-short"],
)
def test_asc_malformed_line_named(
    good: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], bad: str
) -> None:
    lines = good["asc"].read_text().splitlines(keepends=True)
    path = _write(tmp_path / "bad.asc", "".join(lines[:20] + [bad + "\n"] + lines[20:]))
    with pytest.raises(MalformedLog, match="bad.asc:21: malformed line"):
        read_log(path)
    assert repr(bad.strip()[:37]).rstrip("'") in _report_fails(path, capsys, f"{path}:21")


def test_candump_last_line_cut_is_truncated(
    good: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = good["log"].read_text()
    n_lines = text.count("\n")
    for cut in (1, 6, 20):  # the line end only, inside the data, inside the identifier
        path = _write(tmp_path / f"cut{cut}.log", text[:-cut])
        with pytest.raises(TruncatedLog, match="the last line has no line end"):
            read_log(path)
        _report_fails(path, capsys, f"{path}:{n_lines}")


@pytest.mark.parametrize(
    "bad",
    [
        "hello world",
        "(1700000000.5) can0 12#00",  # a 2-digit identifier
        "(1700000000.5) can0 123#0",  # half a byte
        "(1700000000.5) can0 123#001122334455667788",  # 9 classic bytes
        "(1700000000.5) can0 123##1" + "00" * 9,  # 9 bytes is no CAN FD length
        "(soon) can0 123#00",
        "(1700000000.5) can0 123#00 X",
        "(1700000000.5) can0",
    ],
    ids=["garbage", "short-id", "half-byte", "9-bytes", "fd-9", "time", "direction", "no-frame"],
)
def test_candump_malformed_line_named(
    good: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], bad: str
) -> None:
    lines = good["log"].read_text().splitlines(keepends=True)
    path = _write(tmp_path / "bad.log", "".join(lines[:5] + [bad + "\n"] + lines[5:]))
    with pytest.raises(MalformedLog, match="bad.log:6: malformed line"):
        read_log(path)
    _report_fails(path, capsys, f"{path}:6")


def test_candump_format_of_can_utils_reads(tmp_path: Path) -> None:
    """candump -l's own lines (no direction; extended, remote, CAN FD, error frame) pass."""
    path = _write(
        tmp_path / "candump.log",
        "(1700000000.000000) vcan0 101#0011223344556677\n"
        "\n"
        "(1700000000.000100) vcan0 1ABCDEF0#DEADBEEF\n"
        "(1700000000.000200) vcan0 102#R\n"
        "(1700000000.000300) vcan0 103##1" + "AB" * 12 + "\n"
        "(1700000000.000400) vcan0 20000080#0000000000000000\n"
        "(1700000000.000500) vcan1 104#\n",
    )
    log = read_log(path)
    assert [(f.can_id, f.extended, f.remote, f.fd, f.brs, len(f.data)) for f in log.frames] == [
        (0x101, False, False, False, False, 8),
        (0x1ABCDEF0, True, False, False, False, 4),
        (0x102, False, True, False, False, 0),
        (0x103, False, False, True, True, 12),
        (0x104, False, False, False, False, 0),
    ]
    assert log.error_frames == 1 and [f.channel for f in log.frames][-1] == "1"
