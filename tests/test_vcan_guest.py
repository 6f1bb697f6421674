"""End to end on a real Linux vcan0/vcan1: a Debian kernel under QEMU (tests/vcan/guest.py).

Inside the guest, python-can's ``socketcan`` interface sends firmware-packed SoftArm frames
on vcan0 (arm bus) and vcan1 (HIL bus) from one process and receives them in another while
``candump -l vcan0`` records; on the host the log must hold exactly the arm frames and decode
completely with ``python3 -m cantools decode dbc/softarm.dbc``. Skipped, with the reason,
where the guest cannot run (not root, no QEMU, kernel not prepared: see docs/vcan.md).
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from vcan import guest, record, traffic

from firmware import frames

ROOT = Path(__file__).resolve().parents[1]
MODULES = 3
ROUNDS = 4
SEED = 7
GUEST_TIMEOUT_S = 420.0
CANDUMP_LINE = re.compile(r"^\((\d+\.\d{6})\) (\w+) ([0-9A-F]{3})#([0-9A-F]*)$")
DECODED_LINE = re.compile(r"^\(\d+\.\d{6}\) vcan0 ([0-9A-F]{3})#[0-9A-F]* :: (\w+)\((.*)\)$")


def _reasons() -> list[str]:
    reasons = guest.unavailable()
    if shutil.which("candump") is None:
        reasons.insert(0, "no candump (Debian package can-utils)")
    return reasons


Run = tuple[subprocess.CompletedProcess[str], Path]  #: the guest CLI's result, output folder
REASONS = _reasons()
needs_guest = pytest.mark.skipif(bool(REASONS), reason="vcan guest: " + "; ".join(REASONS))


@pytest.fixture(scope="module")
def roundtrip(tmp_path_factory: pytest.TempPathFactory) -> Run:
    """One guest boot through the CLI: ``python3 -m tests.vcan.guest run --out DIR -- sh -c``
    running ``python3 -m tests.vcan.record --out DIR -- python3 -m tests.vcan.traffic
    roundtrip``, then ``ls /sys/class/net``, a write attempt on the read-only root and
    ``exit $((rc + 3))`` (rc: the roundtrip's), so that exit code 3 means success and shows
    that a non-zero exit code comes back."""
    out = tmp_path_factory.mktemp("vcan-roundtrip")
    py = shlex.quote(sys.executable)
    script = (f"{py} -m tests.vcan.record --out {out} -- {py} -m tests.vcan.traffic roundtrip "
              f"--out {out} --modules {MODULES} --rounds {ROUNDS} --seed {SEED}; rc=$?; "
              f"ls /sys/class/net; touch /read-only-root 2>/dev/null && echo root-writable; "
              f"exit $((rc + 3))")
    proc = subprocess.run([sys.executable, "-m", "tests.vcan.guest", "run", "--out", str(out),
                           "--timeout", str(GUEST_TIMEOUT_S), "--", "sh", "-c", script],
                          cwd=ROOT, capture_output=True, text=True,
                          timeout=GUEST_TIMEOUT_S + 60, check=False)
    print(proc.stdout, proc.stderr.splitlines()[-1:])
    return proc, out


def _out(roundtrip: Run) -> Path:
    """The output folder of a successful guest run (else fail with the guest's output)."""
    proc, out = roundtrip
    assert proc.returncode == 3, f"guest run failed:\n{proc.stdout}\n{proc.stderr}"
    return out


@needs_guest
def test_guest_cli_returns_exit_code_and_output(roundtrip: Run) -> None:
    """The guest command's exit code, stdout and stderr come back; the guest has only lo,
    vcan0 and vcan1; the host root is read-only in it."""
    out = _out(roundtrip)
    proc = roundtrip[0]
    assert proc.stdout.split()[-3:] == ["lo", "vcan0", "vcan1"]
    assert "root-writable" not in proc.stdout
    assert "vcan guest: exit 3, boot" in proc.stderr
    assert json.loads((out / "summary.json").read_text())["send_rc"] == 0


def _candump_log(out: Path) -> list[str]:
    logs = sorted(out.glob("candump-*.log"))
    assert len(logs) == 1, f"expected one candump -l log, found {logs}"
    return logs[0].read_text().splitlines()


@needs_guest
def test_vcan_interfaces_are_up(roundtrip: Run) -> None:
    out = _out(roundtrip)
    states = json.loads((out / "interfaces.json").read_text())
    assert [(s["name"], s["exists"], s["is_can"], s["up"]) for s in states] == [
        ("vcan0", True, True, True), ("vcan1", True, True, True)]


@needs_guest
def test_socketcan_frames_arrive_in_another_process(roundtrip: Run) -> None:
    """Every frame, byte for byte and in order, on its own interface only."""
    out = _out(roundtrip)
    got = json.loads((out / "received.json").read_text())
    for channel, sent in (("vcan0", traffic.arm_traffic(MODULES, ROUNDS, SEED)),
                          ("vcan1", traffic.hil_traffic(MODULES, ROUNDS, SEED))):
        assert [(m["id"], bytes.fromhex(m["data"])) for m in got[channel]] == [
            (s.can_id, s.data) for s in sent], channel
        stamps = [m["timestamp"] for m in got[channel]]
        assert stamps == sorted(stamps) and stamps[0] > 0


@needs_guest
def test_candump_log_holds_every_arm_frame(roundtrip: Run) -> None:
    out = _out(roundtrip)
    sent = traffic.arm_traffic(MODULES, ROUNDS, SEED)
    rows = [CANDUMP_LINE.match(line) for line in _candump_log(out)]
    assert all(rows), "unparsable candump line"
    assert [(m.group(2), int(m.group(3), 16), bytes.fromhex(m.group(4))) for m in rows] == [
        ("vcan0", s.can_id, s.data) for s in sent]
    assert {s.name for s in sent} == {fr.name for fr in frames.arm_bus(MODULES).frames}


@needs_guest
def test_candump_log_decodes_with_cantools(roundtrip: Run) -> None:
    """``python3 -m cantools decode --single-line dbc/softarm.dbc < candump log``: every line
    names its frame and carries the E2E counter the firmware codec wrote."""
    out = _out(roundtrip)
    log = sorted(out.glob("candump-*.log"))[0]
    decoded = record.cantools_decode(log, ROOT / "dbc" / "softarm.dbc")
    sent = traffic.arm_traffic(MODULES, ROUNDS, SEED)
    assert len(decoded) == len(sent)
    for line, s in zip(decoded, sent, strict=True):
        m = DECODED_LINE.match(line)
        assert m, f"undecoded line: {line}"
        assert (int(m.group(1), 16), m.group(2)) == (s.can_id, s.name)
        assert f"Counter: {s.counter}," in m.group(3)


def _orphan_qemus() -> list[int]:
    """QEMU processes of guest runs whose job folder is gone: leaked by a finished run."""
    pids = []
    for d in Path("/proc").iterdir():
        try:
            args = (d / "cmdline").read_bytes().split(b"\0") if d.name.isdigit() else []
        except OSError:
            continue
        for word in b" ".join(args).split():
            if word.startswith(b"softarm_job=") and not Path(word[12:].decode()).exists():
                pids.append(int(d.name))
    return pids


@needs_guest
def test_hard_timeout_kills_qemu() -> None:
    with pytest.raises(guest.GuestError, match="timed out") as err:
        guest.run(["sleep", "600"], timeout=2.0, cpus=1)
    assert err.value.timed_out and err.value.result is not None
    assert err.value.result.wall_s < 2.0 + 20.0
    assert _orphan_qemus() == []


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"argv": []}, "argv"),
    ({"argv": ["true"], "interfaces": ["vcan 0"]}, "interfaces"),
    ({"argv": ["true"], "cpus": 0}, "cpus"),
    ({"argv": ["true"], "out_dir": "/tmp/a b"}, "out_dir"),
])
def test_bad_arguments_name_the_field(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        guest.run(**kwargs)  # type: ignore[arg-type]


def test_unprepared_cache_is_a_skip_reason(tmp_path: Path) -> None:
    reasons = guest.unavailable(tmp_path)
    assert any(f"no prepared guest kernel in {tmp_path}" in r for r in reasons)
    assert "tests.vcan.guest prepare" in reasons[-1]
    assert guest.find_kernel(tmp_path) is None


def test_module_order_puts_dependencies_first(tmp_path: Path) -> None:
    moddir = tmp_path / "lib" / "modules" / "9.9"
    moddir.mkdir(parents=True)
    (moddir / "modules.dep").write_text(
        "kernel/fs/9p/9p.ko: kernel/net/9p/9pnet.ko kernel/fs/netfs/netfs.ko\n"
        "kernel/net/9p/9pnet.ko:\nkernel/fs/netfs/netfs.ko:\n"
        "kernel/net/9p/9pnet_virtio.ko: kernel/net/9p/9pnet.ko\n")
    (moddir / "modules.builtin").write_text("kernel/fs/overlayfs/overlay.ko\n")
    order = [p.name for p in guest._module_order(moddir, ["9pnet_virtio", "9p", "overlay"])]
    assert order == ["9pnet.ko", "9pnet_virtio.ko", "netfs.ko", "9p.ko"]
    with pytest.raises(guest.GuestError, match="vcan"):
        guest._module_order(moddir, ["vcan"])


def test_guest_env_puts_this_python_first() -> None:
    k = guest.GuestKernel("9.9", Path("/k"), Path("/k/boot/vmlinuz-9.9"), Path("/k/i"))
    env = guest.guest_env(k, {"EXTRA": "1"})
    assert env["PATH"].split(":")[0] == os.path.dirname(sys.executable)
    assert "/usr/sbin" in env["PATH"].split(":")
    assert env["SOFTARM_GUEST_MODULES"] == "/k" and env["EXTRA"] == "1"
