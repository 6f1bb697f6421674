"""The checked-in DBC files: strict cantools load, cycle times, equality with the generator."""

from __future__ import annotations

import argparse
from pathlib import Path

import cantools
import pytest

from firmware import frames
from hil_sim.cli import dbc as dbc_cli
from host.bus import dbcgen

ROOT = Path(__file__).resolve().parents[1]
BUSES = {
    "softarm.dbc": frames.arm_bus(frames.DEFAULT_MODULES),
    "softarm_fd.dbc": frames.arm_bus(frames.DEFAULT_MODULES, fd=True),
    "hil_io.dbc": frames.hil_bus(frames.DEFAULT_MODULES),
}


@pytest.mark.parametrize("name", sorted(BUSES))
def test_strict_load_and_cycle_times(name: str) -> None:
    db = cantools.database.load_file(str(ROOT / "dbc" / name), strict=True)
    bus = BUSES[name]
    assert len(db.messages) == len(bus.frames)
    for fr in bus.frames:
        msg = db.get_message_by_frame_id(fr.can_id)
        assert msg.name == fr.name and msg.length == fr.length
        assert msg.cycle_time == fr.cycle_ms > 0, msg.name
        assert msg.senders == list(fr.senders or (fr.sender,))
        assert msg.is_fd == bus.fd and not msg.is_extended_frame
        assert [s.name for s in msg.signals] == [s.name for s in fr.signals]
        for sig, ref in zip(msg.signals, fr.signals, strict=True):
            assert (sig.start, sig.length, sig.is_signed) == (ref.start, ref.size, ref.signed)
            assert sig.byte_order == "little_endian"
            assert sig.scale == ref.factor and sig.offset == 0
            assert sig.is_float == ref.is_float
            assert (sig.minimum, sig.maximum) == (ref.minimum, ref.maximum)
            assert sorted(sig.receivers) == sorted(fr.receivers)
        # every frame carries the E2E header
        assert (msg.signals[0].name, msg.signals[0].start, msg.signals[0].length) == \
            ("Crc", 0, 8)
        assert (msg.signals[1].name, msg.signals[1].start, msg.signals[1].length) == \
            ("Counter", 8, 4)


def test_fd_tip_signals_are_float32() -> None:
    db = cantools.database.load_file(str(ROOT / "dbc" / "softarm_fd.dbc"), strict=True)
    text = (ROOT / "dbc" / "softarm_fd.dbc").read_text()
    tip = db.get_message_by_name("ModuleTip_07")
    assert tip.length == 16 and tip.is_fd
    assert [s.name for s in tip.signals if s.is_float] == ["TipX", "TipY", "TipZ"]
    assert "SIG_VALTYPE_ 263 TipX : 1;" in text
    classic = cantools.database.load_file(str(ROOT / "dbc" / "softarm.dbc"), strict=True)
    assert not any(s.is_float for m in classic.messages for s in m.signals)


def test_checked_in_files_equal_generated() -> None:
    texts = dbcgen.generate(frames.DEFAULT_MODULES)
    for name in dbcgen.DBC_FILES:
        assert (ROOT / "dbc" / name).read_text(encoding="utf-8") == texts[name], name
    assert (ROOT / "docs" / "protocol.md").read_text(encoding="utf-8") == texts["protocol.md"]


def test_id_allocation_and_priorities() -> None:
    n = frames.MAX_MODULES
    bus = frames.arm_bus(n)
    ids = [fr.can_id for fr in bus.frames]
    assert len(set(ids)) == len(ids) and max(ids) < 0x800 and min(ids) > 0
    by_kind: dict[int, list[int]] = {}
    for fr in bus.frames:
        by_kind.setdefault(fr.kind, []).append(fr.can_id)
        assert frames.decode_id(fr.can_id) == (fr.kind, fr.module)
        if fr.module:
            assert fr.can_id - fr.module == by_kind[fr.kind][0] - 1  # base + index
    order = [frames.KIND_HOST_COMMAND, frames.KIND_HOST_TARGET, frames.KIND_TRACKER_POSITION,
             frames.KIND_TRACKER_ORIENTATION, frames.KIND_MODULE_TIP,
             frames.KIND_FORMATION_REF, frames.KIND_MODULE_STATUS]
    for hi, lo in zip(order, order[1:], strict=False):
        assert max(by_kind[hi]) < min(by_kind[lo]), (hi, lo)
    hil_ids = [fr.can_id for fr in frames.hil_bus(n).frames]
    assert len(set(hil_ids)) == len(hil_ids) and max(hil_ids) < 0x800
    assert frames.decode_id(0x7FF) == (0, 0) and frames.decode_id(0x000) == (0, 0)


def test_tip_frame_fits_classic_frame_with_e2e() -> None:
    tip = next(f for f in frames.arm_bus(3).frames if f.name == "ModuleTip_01")
    assert tip.name == "ModuleTip_01" and tip.length == 8
    assert [(s.start, s.size) for s in tip.signals] == [(0, 8), (8, 4), (12, 17), (29, 17),
                                                        (46, 17)]
    assert tip.signals[2].factor == 2.0 ** -17 and tip.signals[2].shift == 7
    assert tip.signals[2].raw_min == -65536 and tip.signals[2].raw_max == 65535


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    dbc_cli.add_arguments(parser)
    return parser.parse_args(list(argv))


def test_cli_check_and_regenerate_64(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert dbc_cli.run(_args("--check")) == 0
    out = tmp_path / "out"
    assert dbc_cli.run(_args("--modules", "64", "--out", str(out))) == 0
    db = cantools.database.load_file(str(out / "softarm.dbc"), strict=True)
    assert db.get_message_by_name("ModuleTip_64").frame_id == 0x140
    assert db.get_message_by_name("HostTarget").receivers == {"MODULE_64"}
    assert len(cantools.database.load_file(str(out / "hil_io.dbc"), strict=True).messages) \
        == 4 * 64
    assert (out / "protocol.md").read_text().startswith("# SoftArm-CAN bus protocol")
    assert dbc_cli.run(_args("--modules", "64", "--out", str(out), "--check")) == 0
    (out / "hil_io.dbc").write_text("changed")
    assert dbc_cli.run(_args("--modules", "64", "--out", str(out), "--check")) == 1
    assert "hil_io.dbc" in capsys.readouterr().out


@pytest.mark.parametrize("n", [0, 65])
def test_bad_module_count_names_the_field(n: int) -> None:
    with pytest.raises(ValueError, match="modules"):
        dbc_cli.run(_args("--modules", str(n)))
    with pytest.raises(ValueError, match="n_modules"):
        frames.arm_bus(n)


def test_registered_in_the_softarm_dispatcher(monkeypatch: pytest.MonkeyPatch) -> None:
    """``softarm dbc`` through hil_sim.cli.main (other subcommands masked: they may not exist
    yet in this tree, and the dispatcher imports every registered module)."""
    import hil_sim.cli as cli

    assert cli.SUBCOMMANDS["dbc"][0] == "hil_sim.cli.dbc"
    monkeypatch.setattr(cli, "SUBCOMMANDS", {"dbc": cli.SUBCOMMANDS["dbc"]})
    assert cli.main(["dbc", "--check"]) == 0
    assert cli.main(["dbc", "--modules", "0", "--check"]) == 2
