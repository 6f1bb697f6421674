"""Bus report on synthetic logs with known timing, E2E faults, load, budgets and bad input."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import can
import cantools
import pytest
from cantools.database import Database, Message, Signal
from cantools.database.can import Node
from cantools.database.conversion import BaseConversion

from firmware import e2e
from hil_sim.cli import report as report_cli
from host.bus import bitlen, dbc_spec, log_analysis
from host.bus.log_reader import read_log

T0 = 1_700_000_000.0  # absolute timestamp of the logs' t = 0
TIP1, TIP2, STATUS1, EVENT = 0x101, 0x102, 0x701, 0x050


def main(argv: list[str]) -> int:
    """``softarm report ...`` through its own parser, handled as hil_sim.cli.main does."""
    assert argv[0] == "report"
    parser = argparse.ArgumentParser(prog="softarm report")
    report_cli.add_arguments(parser)
    try:
        return report_cli.run(parser.parse_args(argv[1:]))
    except ValueError as exc:
        print(f"softarm report: error: {exc}", file=sys.stderr)
        return 2


def _signals() -> list[Signal]:
    return [
        Signal("Crc", 0, 8, byte_order="little_endian"),
        Signal("Counter", 8, 4, byte_order="little_endian"),
        Signal(
            "X",
            12,
            17,
            byte_order="little_endian",
            is_signed=True,
            conversion=BaseConversion.factory(scale=2**-17),
        ),
    ]


def _write_dbc(path: Path) -> Path:
    """A small bus: two 10 ms tip frames, a 100 ms status frame, a sporadic host event."""
    messages = [
        Message(TIP1, "Tip_01", 8, _signals(), senders=["MODULE_01"], cycle_time=10),
        Message(TIP2, "Tip_02", 8, _signals(), senders=["MODULE_02"], cycle_time=10),
        Message(STATUS1, "Status_01", 8, _signals(), senders=["MODULE_01"], cycle_time=100),
        Message(
            EVENT, "Event", 2, [Signal("Code", 0, 16, byte_order="little_endian")], senders=["HOST"]
        ),
    ]
    nodes = [Node(n) for n in ("MODULE_01", "MODULE_02", "HOST")]
    path.write_text(Database(messages=messages, nodes=nodes).as_dbc_string())
    return path


def _payload(can_id: int, counter: int, k: int) -> bytes:
    buf = bytearray(8)
    buf[1] = (k & 0xF) << 4
    for j in range(2, 8):
        buf[j] = (k * 37 + j * 11 + can_id) & 0xFF
    e2e.protect(buf, 8, can_id, counter)
    return bytes(buf)


def _stream(can_id: int, period_us: int, n: int, offset_us: int = 0) -> list[list]:
    """Exactly periodic frames: [t_us, id, data, channel] with counters 0..14, 0.."""
    return [[offset_us + k * period_us, can_id, _payload(can_id, k % 15, k), 0] for k in range(n)]


def _write_log(path: Path, entries: list[list]) -> Path:
    msgs = [
        can.Message(
            timestamp=T0 + e[0] * 1e-6,
            arbitration_id=e[1],
            data=e[2],
            is_extended_id=False,
            channel=e[3],
            is_rx=e[3] == 0,
        )
        for e in sorted(entries, key=lambda e: e[0])
    ]
    with can.Logger(str(path)) as logger:
        for msg in msgs:
            logger.on_message_received(msg)
    return path


def _clean_entries() -> list[list]:
    return (
        _stream(TIP1, 10_000, 100)
        + _stream(TIP2, 10_000, 100, offset_us=300)
        + _stream(STATUS1, 100_000, 10, offset_us=9_650)
    )


@pytest.fixture()
def dbc(tmp_path: Path) -> Path:
    return _write_dbc(tmp_path / "small.dbc")


def _analyse(log: Path, dbc: Path, **kw: object) -> dict:
    return log_analysis.analyse(read_log(log), dbc_spec.load(dbc), log_analysis.Options(**kw))


def _row(report: dict, can_id: int) -> dict:
    return next(r for r in report["ids"] if r["can_id"] == can_id)


def test_clean_log_passes_with_exact_counts(tmp_path: Path, dbc: Path) -> None:
    log = _write_log(tmp_path / "clean.log", _clean_entries())
    rep = _analyse(log, dbc)
    assert rep["failed"] == []
    tip = _row(rep, TIP1)
    assert (tip["count"], tip["gaps"], tip["lost"], tip["repeated"], tip["crc_failures"]) == (
        100,
        0,
        0,
        0,
        0,
    )
    assert tip["period_mean_ms"] == pytest.approx(10.0, abs=1e-9)
    assert tip["period_std_ms"] == pytest.approx(0.0, abs=1e-9)
    assert tip["rate_hz"] == pytest.approx(100.0)
    assert _row(rep, STATUS1)["count"] == 10
    assert main(["report", str(log), "--dbc", str(dbc)]) == 0


def test_injected_faults_counted_exactly(tmp_path: Path, dbc: Path) -> None:
    tip = _stream(TIP1, 10_000, 200)
    dup = list(tip[100])
    dup[0] += 500  # frame 100 received twice, 0.5 ms apart (same counter)
    for k in (150, 151):  # corrupted payload bit: CRC fails
        data = bytearray(tip[k][2])
        data[5] ^= 0x10
        tip[k][2] = bytes(data)
    del tip[40:42]  # two frames lost: 30 ms gap
    entries = tip + [dup] + _stream(TIP2, 10_000, 200, offset_us=200)
    log = _write_log(tmp_path / "faults.log", entries)
    rep = _analyse(log, dbc)
    row = _row(rep, TIP1)
    assert row["count"] == 199
    assert row["gaps"] == 1 and row["max_gap_ms"] == pytest.approx(30.0)
    assert row["short_intervals"] == 1
    assert row["repeated"] == 1
    assert row["crc_failures"] == 2
    assert row["lost"] == 4  # 2 never sent + 2 dropped by the receiver for their CRC
    # 197 regular intervals: span 1990 ms minus the 30 ms gap
    assert row["period_mean_ms"] == pytest.approx(1960 / 197)
    assert rep["failed"] == ["gap", "lost", "repeated", "crc"]
    assert _row(rep, TIP2)["lost"] == 0
    assert main(["report", str(log), "--dbc", str(dbc)]) == 1
    assert (
        main(
            [
                "report",
                str(log),
                "--dbc",
                str(dbc),
                "--ignore",
                "gap,lost,repeated",
                "--ignore",
                "crc",
            ]
        )
        == 0
    )


def test_more_lost_frames_than_the_counter_range(tmp_path: Path, dbc: Path) -> None:
    tip = _stream(TIP1, 10_000, 150)
    del tip[60:80]  # 20 frames: the counter (mod 15) alone would say 5
    log = _write_log(tmp_path / "burst.log", tip)
    row = _row(_analyse(log, dbc), TIP1)
    assert (row["lost"], row["gaps"], row["max_gap_ms"]) == (20, 1, pytest.approx(210.0))


def test_period_and_invalid_counter_checks(tmp_path: Path, dbc: Path) -> None:
    slow = _stream(TIP1, 10_500, 50)  # 5 % slow: a period failure, but no gap
    bad = bytearray(slow[10][2])
    bad[1] = (bad[1] & 0xF0) | 15
    e2e.protect(bad, 8, TIP1, 15)  # valid CRC, counter 15 is outside profile 1's range
    slow[10][2] = bytes(bad)
    rep = _analyse(_write_log(tmp_path / "slow.log", slow), dbc)
    assert rep["failed"] == ["period", "lost", "counter_range"]  # the rejected frame is lost
    row = _row(rep, TIP1)
    assert row["period_mean_ms"] == pytest.approx(10.5)
    assert (row["invalid_counter"], row["lost"], row["gaps"]) == (1, 1, 0)


def test_dlc_mismatch_is_a_check(tmp_path: Path, dbc: Path) -> None:
    entries = _stream(TIP1, 10_000, 20) + [[55_000, TIP1, b"\x01\x02", 0]]
    rep = _analyse(_write_log(tmp_path / "dlc.log", entries), dbc)
    assert _row(rep, TIP1)["dlc_mismatch"] == 1 and "dlc" in rep["failed"]


def _overlap(a: float, b: float, lo: float, hi: float) -> float:
    return max(0.0, min(b, hi) - max(a, lo))


def test_bus_load_from_exact_stuffed_bits(tmp_path: Path, dbc: Path) -> None:
    entries = _clean_entries()
    # a burst of 30 sporadic frames between the periodic ones of the 6th window
    burst = [[500_600 + 300 * k, EVENT, bytes([k, 0]), 0] for k in range(30)]
    log = _write_log(tmp_path / "load.log", entries + burst)
    rep = _analyse(log, dbc, bitrate=500_000)
    frames = sorted(entries + burst, key=lambda e: e[0])
    spans = [(e[0] * 1e-6 - bitlen.frame_length(e[1], e[2]).total_bits / 500_000, e[0] * 1e-6)
             for e in frames]
    start, end = spans[0][0], spans[-1][1]
    busy = sum(b - a for a, b in spans)
    load = rep["load"]
    assert load["measured_mean"] == pytest.approx(busy / (end - start), rel=1e-9)
    assert load["peak_at_s"] == pytest.approx(start + 0.5, abs=1e-9)  # 6th window
    in_window = sum(_overlap(a, b, start + 0.5, start + 0.6) for a, b in spans)
    assert load["measured_peak"] == pytest.approx(in_window / 0.1, rel=1e-9)
    assert load["windows"][5] == load["measured_peak"]
    assert sum(load["windows"][:-1]) * 0.1 + load["windows"][-1] * (end - start - 0.9) == (
        pytest.approx(busy, rel=1e-9)
    )
    worst = [bitlen.worst_case_bits(len(e[2])) / 500_000 for e in frames]
    assert load["worst_case_mean"] == pytest.approx(sum(worst) / (end - start), rel=1e-9)
    # static: Tip_01, Tip_02 at 10 ms and Status_01 at 100 ms (the sporadic Event has no cycle)
    assert load["static_worst_case"] == pytest.approx((2 * 135 / 0.01 + 135 / 0.1) / 500_000)
    assert load["overlapping_frames"] == 0
    squeezed = _analyse(log, dbc, bitrate=50_000)  # wrong bitrate: frames overlap
    assert squeezed["load"]["overlapping_frames"] > 0


def test_three_formats_read_back_identically(tmp_path: Path, dbc: Path) -> None:
    entries = _clean_entries() + [[123_457, EVENT, b"\xab\xcd", 0]]
    logs = {
        ext: read_log(_write_log(tmp_path / f"x.{ext}", entries)) for ext in ("log", "asc", "blf")
    }
    assert logs["log"].frames == logs["asc"].frames == logs["blf"].frames
    assert len(logs["log"].frames) == len(entries)
    spec = dbc_spec.load(dbc)
    reports = [log_analysis.analyse(lg, spec, log_analysis.Options()) for lg in logs.values()]
    for rep in reports:
        rep.pop("log")
    assert reports[0] == reports[1] == reports[2]


def test_budget_file_per_node_limits(tmp_path: Path, dbc: Path) -> None:
    log = _write_log(tmp_path / "b.log", _clean_entries())
    budget = tmp_path / "budget.toml"
    budget.write_text(
        '[bus]\nmax_load = 0.5\n[nodes."MODULE_*"]\nmax_frames_per_s = 105\nmax_share = 0.6\n'
    )
    rep = _analyse(log, dbc, budget=log_analysis.load_budget(budget))
    assert rep["failed"] == ["budget"]
    assert len(rep["failures"]["budget"]) == 1
    assert rep["failures"]["budget"][0].startswith("MODULE_01: frames_per_s 111.")
    senders = {s["sender"]: s for s in rep["senders"]}
    assert senders["MODULE_01"]["frames"] == 110
    assert senders["MODULE_01"]["frames_per_s"] == pytest.approx(110 / rep["duration_s"])
    first = bitlen.frame_length(TIP1, _payload(TIP1, 0, 0)).total_bits / 1e6
    assert rep["duration_s"] == pytest.approx(0.9903 + first)  # first frame's start..last end
    assert senders["MODULE_01"]["share"] + senders["MODULE_02"]["share"] == pytest.approx(1.0)
    assert main(["report", str(log), "--dbc", str(dbc), "--budget", str(budget)]) == 1
    budget.write_text("[bus]\nmax_peak_load = 0.01\n")
    assert _analyse(log, dbc, budget=log_analysis.load_budget(budget))["failed"] == ["load"]


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[bus]\nmax_lod = 0.5\n", "max_lod"),
        ("[nodes.HOST]\nmax_bits_per_s = -1\n", "max_bits_per_s"),
        ("[busses]\n", "busses"),
        ("max_load = ", "not valid TOML"),
    ],
)
def test_bad_budget_names_the_field(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        log_analysis.load_budget(path)


def test_latency_from_transmit_request_entries(tmp_path: Path, dbc: Path) -> None:
    tip = _stream(TIP1, 10_000, 50)
    queued = [[e[0] - 300, e[1], e[2], 1] for e in tip]  # queued 0.3 ms before the end of frame
    queued[7][0] -= 100
    log = _write_log(tmp_path / "lat.log", tip + queued)
    rep = _analyse(log, dbc, tx_channel="1", bitrate=125_000)  # C = 1.08 ms
    row = _row(rep, TIP1)
    assert row["count"] == 50  # transmit requests are not bus traffic
    assert row["latency_max_ms"] == pytest.approx(0.4)
    assert rep["latency"]["pairs"] == 50
    assert 0.4 < row["response_bound_ms"] and rep["failed"] == []
    queued[3][0] -= 5_000  # 5.3 ms: above the worst-case response time
    late = _analyse(
        _write_log(tmp_path / "late.log", tip + queued), dbc, tx_channel="1", bitrate=125_000
    )
    assert late["failed"] == ["latency"]


def test_json_and_plots(tmp_path: Path, dbc: Path) -> None:
    log = _write_log(tmp_path / "p.log", _clean_entries())
    out, plots = tmp_path / "r.json", tmp_path / "plots"
    assert (
        main(["report", str(log), "--dbc", str(dbc), "--json", str(out), "--plots", str(plots)])
        == 0
    )
    data = json.loads(out.read_text())
    assert data["frames"] == 210 and data["failed"] == []
    names = sorted(p.name for p in plots.iterdir())
    assert "bus_load.png" in names and "period_0x101_Tip_01.png" in names
    assert all((plots / n).read_bytes()[:4] == b"\x89PNG" for n in names)


def test_bad_input_distinct_exit_codes(
    tmp_path: Path, dbc: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    garbage = tmp_path / "garbage.blf"
    garbage.write_bytes(b"this is not a BLF file at all" * 10)
    assert main(["report", str(garbage), "--dbc", str(dbc)]) == log_analysis.EXIT_UNREADABLE_LOG
    assert "cannot parse" in capsys.readouterr().err
    assert main(["report", str(tmp_path / "none.log"), "--dbc", str(dbc)]) == 3
    assert "no such file" in capsys.readouterr().err
    wrong = tmp_path / "x.txt"
    wrong.write_text("hi")
    assert main(["report", str(wrong), "--dbc", str(dbc)]) == 3
    not_asc = tmp_path / "garbage.asc"
    not_asc.write_text("garbage\nmore garbage\n")
    assert main(["report", str(not_asc), "--dbc", str(dbc)]) == 3
    assert "not an ASC file" in capsys.readouterr().err
    text = tmp_path / "garbage.log"
    text.write_text("hello world\n")
    assert main(["report", str(text), "--dbc", str(dbc)]) == 3
    empty = tmp_path / "empty.log"
    empty.write_text("")
    assert main(["report", str(empty), "--dbc", str(dbc)]) == log_analysis.EXIT_EMPTY_LOG
    assert "holds no frames" in capsys.readouterr().err
    stray = _write_log(tmp_path / "stray.log", _clean_entries() + [[5, 0x333, b"\x00", 0]])
    assert main(["report", str(stray), "--dbc", str(dbc)]) == log_analysis.EXIT_DBC_MISMATCH
    assert "0x333" in capsys.readouterr().err
    assert main(["report", str(stray), "--dbc", str(dbc), "--allow-unknown"]) == 1
    assert "unknown_id" in capsys.readouterr().err
    bad_dbc = tmp_path / "bad.dbc"
    bad_dbc.write_text("BO_ this is not a dbc")
    assert main(["report", str(stray), "--dbc", str(bad_dbc)]) == log_analysis.EXIT_BAD_INPUT
    assert main(["report", str(stray), "--dbc", str(tmp_path / "no.dbc")]) == 2
    assert main(["report", str(stray), "--dbc", str(dbc), "--ignore", "nonsense"]) == 2
    two = _write_log(
        tmp_path / "two.log",
        _stream(TIP1, 10_000, 20) + [[e[0] + 50, e[1], e[2], 2] for e in _stream(TIP2, 10_000, 20)],
    )
    assert main(["report", str(two), "--dbc", str(dbc)]) == 2  # two buses in one log
    assert "several buses" in capsys.readouterr().err
    assert main(["report", str(two), "--dbc", str(dbc), "--channel", "can2"]) == 0


def test_checked_in_dbc_is_usable() -> None:
    path = Path(__file__).resolve().parents[1] / "dbc" / "softarm.dbc"
    if not path.exists():
        pytest.skip("dbc/softarm.dbc not generated yet")
    spec = dbc_spec.load(path)
    assert spec.kinematic_ms == 10 and spec.modules >= 3
    assert all(f.e2e for f in spec.frames.values())
    assert cantools.database.load_file(str(path)).get_message_by_frame_id(0x101)


def test_cosimulation_api_measured_vs_static_load(tmp_path: Path, dbc: Path) -> None:
    """The comparison the co-simulation test makes: measured mean load of a log against the
    static expectation of the same configuration (here: exactly periodic synthetic traffic)."""
    from host.bus import static_budget

    entries = (
        _stream(TIP1, 10_000, 400)
        + _stream(TIP2, 10_000, 400, offset_us=300)
        + _stream(STATUS1, 100_000, 40, offset_us=9_650)
    )
    rep = _analyse(_write_log(tmp_path / "cosim.log", entries), dbc)
    spec = dbc_spec.load(dbc)
    config = static_budget.Config(modules=2, bitrate=1_000_000)
    measured = rep["load"]["measured_mean"]
    seconds = {r["can_id"]: r["mean_duration_s"] for r in rep["ids"]}
    exact_rates = static_budget.static_expected_load(spec, config, frame_seconds=seconds)
    assert measured == pytest.approx(exact_rates, rel=0.01)  # 400 frames over 399 periods
    assert measured == pytest.approx(static_budget.static_expected_load(spec, config), rel=0.02)
    assert measured < static_budget.budget(spec, config).worst_case_load


def test_fd_log_uses_both_bitrates(tmp_path: Path) -> None:
    messages = [
        Message(0x120, "FdTip_01", 16, _signals(), senders=["MODULE_01"], cycle_time=10, is_fd=True)
    ]
    dbc = tmp_path / "fd.dbc"
    dbc.write_text(Database(messages=messages, nodes=[Node("MODULE_01")]).as_dbc_string())
    frames = []
    for k in range(50):
        buf = bytearray(16)
        buf[4:8] = (k * 2654435761 & 0xFFFFFFFF).to_bytes(4, "little")
        e2e.protect(buf, 16, 0x120, k % 15)
        frames.append(
            can.Message(
                timestamp=T0 + k * 0.01,
                arbitration_id=0x120,
                data=bytes(buf),
                is_extended_id=False,
                is_fd=True,
                bitrate_switch=True,
                channel=0,
            )
        )
    logs = []
    for ext in ("log", "asc", "blf"):
        path = tmp_path / f"fd.{ext}"
        with can.Logger(str(path)) as logger:
            for msg in frames:
                logger.on_message_received(msg)
        logs.append(read_log(path))
    assert logs[0].frames == logs[1].frames == logs[2].frames
    assert all(f.fd and f.brs for f in logs[0].frames)
    spec = dbc_spec.load(dbc)
    rep = log_analysis.analyse(
        logs[0], spec, log_analysis.Options(bitrate=500_000, data_bitrate=2_000_000)
    )
    assert rep["failed"] == []
    busy = sum(
        bitlen.frame_length(0x120, bytes(f.data), fd=True, brs=True).duration(500_000, 2_000_000)
        for f in frames
    )
    first = bitlen.frame_length(0x120, bytes(frames[0].data), fd=True, brs=True).duration(
        500_000, 2_000_000
    )
    assert rep["load"]["measured_mean"] == pytest.approx(busy / (0.49 + first), rel=1e-9)
    with pytest.raises(ValueError, match="data_bitrate"):
        log_analysis.analyse(logs[0], spec, log_analysis.Options(bitrate=500_000))
