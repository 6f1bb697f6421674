"""Static budget: loads, schedulability, largest N and kinematic rate, on hand-worked DBCs."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import pytest
from cantools.database import Database, Message, Signal
from cantools.database.can import Node

from hil_sim.cli import budget as budget_cli
from host.bus import dbc_spec, schedulability, static_budget

REPO = Path(__file__).resolve().parents[1]


def main(argv: list[str]) -> int:
    """``softarm budget ...`` through its own parser, handled as hil_sim.cli.main does."""
    parser = argparse.ArgumentParser(prog="softarm budget")
    budget_cli.add_arguments(parser)
    try:
        return budget_cli.run(parser.parse_args(argv))
    except ValueError as exc:
        print(f"softarm budget: error: {exc}", file=sys.stderr)
        return 2


def _sig() -> list[Signal]:
    return [
        Signal("Crc", 0, 8, byte_order="little_endian"),
        Signal("Counter", 8, 4, byte_order="little_endian"),
    ]


@pytest.fixture()
def dbc(tmp_path: Path) -> Path:
    """Host frame 0x010 every 100 ms; Tip_01..Tip_10 (0x101..) every 10 ms; all 8 bytes."""
    messages = [Message(0x010, "Host", 8, _sig(), senders=["HOST"], cycle_time=100)]
    messages += [
        Message(0x100 + i, f"Tip_{i:02d}", 8, _sig(), senders=[f"MODULE_{i:02d}"], cycle_time=10)
        for i in range(1, 11)
    ]
    nodes = [Node("HOST")] + [Node(f"MODULE_{i:02d}") for i in range(1, 11)]
    path = tmp_path / "tips.dbc"
    path.write_text(Database(messages=messages, nodes=nodes).as_dbc_string())
    return path


def test_selection_by_module_count_and_rates(dbc: Path) -> None:
    spec = dbc_spec.load(dbc)
    assert (spec.modules, spec.kinematic_ms) == (10, 10)
    flows = dbc_spec.select_flows(spec, 3, {"kinematic": 200})
    assert [f.name for f in flows] == ["Host", "Tip_01", "Tip_02", "Tip_03"]
    assert [float(f.period) for f in flows] == [0.1, 0.005, 0.005, 0.005]
    assert float(dbc_spec.select_flows(spec, 2, {"Tip_02": 50})[2].period) == 0.02
    with pytest.raises(ValueError, match="modules"):
        dbc_spec.select_flows(spec, 11)
    with pytest.raises(ValueError, match="rates"):
        dbc_spec.select_flows(spec, 2, {"Nope*": 5})
    with pytest.raises(ValueError, match="rates"):
        dbc_spec.parse_rates(["kinematic=fast"])


def test_largest_n_by_hand(dbc: Path) -> None:
    """125 kbit/s: C = 135 bits x 8 us = 1.08 ms per frame.

    Worst-case load = N x 1.08/10 + 1.08/100 = 0.108 N + 0.0108.
    Ceiling 0.8: N <= 7.3 -> 7 (load binds; R of the lowest Tip_07 = 1.08 + 6 x 1.08 + 1.08
    = 8.64 ms <= 10).
    Ceiling 1.0: N = 9 has load 0.983 but R(Tip_09) = 1.08 (Host) + 8 x 1.08 + 1.08 = 10.8 > 10;
    N = 8: R(Tip_08) = 9.72 ms <= 10 -> 8 (schedulability binds).
    """
    spec = dbc_spec.load(dbc)
    config = static_budget.Config(bitrate=125_000, load_ceiling=0.8)
    assert static_budget.largest_modules(spec, config) == 7
    full = static_budget.Config(bitrate=125_000, load_ceiling=1.0)
    assert static_budget.largest_modules(spec, full) == 8
    v9 = static_budget.budget(
        spec, static_budget.Config(modules=9, bitrate=125_000, load_ceiling=1.0))
    assert v9.worst_case_load == pytest.approx(0.108 * 9 + 0.0108)
    tip9 = v9.results[-1]
    assert tip9.flow.name == "Tip_09" and tip9.response_time == pytest.approx(10.8e-3)
    assert not v9.ok
    v8 = static_budget.budget(
        spec, static_budget.Config(modules=8, bitrate=125_000, load_ceiling=1.0))
    assert v8.results[-1].response_time == pytest.approx(9.72e-3) and v8.ok


def test_largest_kinematic_rate_by_hand(dbc: Path) -> None:
    """N = 2 at 125 kbit/s, ceiling 1: the tips at rate r, period T = 1/r.

    Tip_02 (lowest, B = 0): w = 1.08 (Host) + 1.08 (Tip_01) = 2.16, R = 3.24 ms <= T
    (busy period 3.24 < T, one instance) -> r <= 308.6 Hz; the load limit 2.16 r + 0.0108 <= 1
    allows 457 Hz. So 308 Hz.
    """
    spec = dbc_spec.load(dbc)
    config = static_budget.Config(modules=2, bitrate=125_000, load_ceiling=1.0)
    assert static_budget.largest_kinematic_rate(spec, config) == 308
    ceiling = static_budget.Config(modules=2, bitrate=125_000, load_ceiling=0.5)
    assert static_budget.largest_kinematic_rate(spec, ceiling) == 226  # (0.5 - 0.0108) / 2.16e-3


def test_static_expected_load(dbc: Path) -> None:
    spec = dbc_spec.load(dbc)
    config = static_budget.Config(modules=3, bitrate=1_000_000)
    flows = static_budget.flows(spec, config)
    bus = schedulability.Bus(1_000_000)
    expected = static_budget.static_expected_load(spec, config)
    assert expected == pytest.approx(schedulability.expected_load(flows, bus))
    # 111 unstuffed bits per frame plus a few expected stuff bits; worst case 135
    assert (
        (3 * 111 / 0.01 + 111 / 0.1) / 1e6
        < expected
        < static_budget.budget(spec, config).worst_case_load
    )


def test_budget_cli_exit_codes_and_json(
    dbc: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "b.json"
    assert (
        main(["--dbc", str(dbc), "--modules", "7", "--bitrate", "125000", "--json", str(out)]) == 0
    )
    data = json.loads(out.read_text())
    assert data["largest_modules"] == 7 and data["ok"]
    assert len(data["frames"]) == 8
    assert "largest N at these rates: 7" in capsys.readouterr().out
    assert (
        main(
            [
                "--dbc",
                str(dbc),
                "--modules",
                "9",
                "--bitrate",
                "125000",
                "--load-ceiling",
                "1",
                "--no-search",
            ]
        )
        == 1
    )
    # Tip_08 too: B = 1.08 (Tip_09) + Host + 7 tips + its own C = 10.8 ms
    assert "unschedulable: Tip_08, Tip_09" in capsys.readouterr().err
    assert main(["--dbc", str(dbc), "--modules", "8", "--bitrate", "125000", "--no-search"]) == 1
    assert "above the ceiling" in capsys.readouterr().err
    assert (
        main(
            [
                "--dbc",
                str(dbc),
                "--modules",
                "2",
                "--rates",
                "kinematic=200",
                "--bitrate",
                "125000",
                "--no-search",
            ]
        )
        == 0
    )


def test_budget_cli_bad_input(dbc: Path, tmp_path: Path) -> None:
    assert main(["--dbc", str(tmp_path / "none.dbc"), "--modules", "2"]) == 2
    assert main(["--dbc", str(dbc), "--modules", "0"]) == 2
    assert main(["--dbc", str(dbc), "--modules", "11"]) == 2
    assert main(["--dbc", str(dbc), "--modules", "2", "--rates", "x"]) == 2
    assert main(["--dbc", str(dbc), "--modules", "2", "--load-ceiling", "2"]) == 2
    assert main(["--dbc", str(dbc), "--modules", "2", "--bitrate", "0"]) == 2


@pytest.mark.parametrize(
    ("name", "extra"),
    [
        ("softarm.dbc", ["--bitrate", "1000000"]),
        ("softarm.dbc", ["--bitrate", "500000"]),
        ("softarm_fd.dbc", ["--bitrate", "1000000", "--data-bitrate", "4000000"]),
    ],
)
def test_checked_in_dbc_default_config_is_schedulable(name: str, extra: list[str]) -> None:
    path = REPO / "dbc" / name
    if not path.exists():
        pytest.skip(f"dbc/{name} not generated yet")
    assert main(["--dbc", str(path), "--modules", "5", "--no-search", *extra]) == 0
