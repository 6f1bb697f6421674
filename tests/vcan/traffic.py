"""SoftArm frames on real SocketCAN interfaces: make, send, receive, record (run in the guest).

``expected(bus, rounds, seed)`` is the traffic, deterministic: every frame of ``bus`` once per
round, packed by the firmware codec (firmware.codec.TxFrame: E2E counter and CRC) from seeded
random in-range fixed-point values, so host and guest compute the same bytes independently.

CLI (run inside the vcan guest, from the repository root; tests/test_vcan_guest.py wraps it in
``python3 -m tests.vcan.record --out DIR --`` so that candump -l records vcan0 meanwhile)::

    python3 -m tests.vcan.traffic roundtrip --out DIR [--modules 3] [--rounds 4] [--seed 1]

checks that vcan0 and vcan1 are up CAN interfaces (DIR/interfaces.json), opens python-can
``socketcan`` buses on vcan0 and vcan1 in this process, then starts a sender process
(``send``) that sends the arm bus (frames.arm_bus) on vcan0 and the HIL bus (frames.hil_bus)
on vcan1, and receives it all here (DIR/received.json, DIR/summary.json). The sender is
bounded by a timeout and ended before this exits. Exit 0 if every frame arrived.
"""

from __future__ import annotations

import argparse
import json
import random
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import can

from firmware import frames
from firmware.codec import TxFrame

from .record import stop

ARPHRD_CAN: int = 280  #: /sys/class/net/<if>/type of a CAN interface
IFF_UP: int = 0x1
ARM_CHANNEL: str = "vcan0"
HIL_CHANNEL: str = "vcan1"
SEND_GAP_S: float = 0.001  #: pause between two sent frames [s]
PROC_TIMEOUT_S: float = 120.0  #: bound on every child process of roundtrip [s]


@dataclass(frozen=True)
class Sent:
    """One frame of the traffic: CAN ID, payload, frame name and E2E alive counter."""

    can_id: int
    data: bytes
    name: str
    counter: int


def expected(bus: frames.Bus, rounds: int, seed: int) -> list[Sent]:
    """Every frame of ``bus``, ``rounds`` times, packed from seeded in-range random values."""
    if rounds < 1:
        raise ValueError(f"rounds: {rounds} must be >= 1")
    rng = random.Random(seed)
    txs = [(fr, TxFrame(fr)) for fr in bus.frames]
    out: list[Sent] = []
    for _ in range(rounds):
        for fr, tx in txs:
            fx = [0] * len(fr.signals)
            for k in range(frames.E2E_HEADER_SIGNALS, len(fr.signals)):
                sig = fr.signals[k]
                fx[k] = round(rng.uniform(sig.minimum, sig.maximum) * 2**sig.fw_frac_bits)
            tx.encode(fx)
            out.append(Sent(fr.can_id, bytes(tx.buf), fr.name, tx.counter))
    return out


def arm_traffic(modules: int, rounds: int, seed: int) -> list[Sent]:
    """The arm bus traffic (vcan0) of an arm of ``modules`` modules."""
    return expected(frames.arm_bus(modules), rounds, seed)


def hil_traffic(modules: int, rounds: int, seed: int) -> list[Sent]:
    """The HIL I/O bus traffic (vcan1); seeded apart from the arm traffic."""
    return expected(frames.hil_bus(modules), rounds, seed + 1000)


def interface_state(name: str) -> dict[str, object]:
    """``{"name", "exists", "is_can", "up"}`` of a network interface, from /sys/class/net."""
    base = Path("/sys/class/net") / name
    if not base.is_dir():
        return {"name": name, "exists": False, "is_can": False, "up": False}
    kind = int((base / "type").read_text())
    flags = int((base / "flags").read_text(), 16)
    return {"name": name, "exists": True, "is_can": kind == ARPHRD_CAN,
            "up": bool(flags & IFF_UP)}


def send(modules: int, rounds: int, seed: int) -> int:
    """Send the arm traffic on vcan0 and the HIL traffic on vcan1, interleaved."""
    arm = arm_traffic(modules, rounds, seed)
    hil = hil_traffic(modules, rounds, seed)
    with can.Bus(interface="socketcan", channel=ARM_CHANNEL) as arm_bus, \
            can.Bus(interface="socketcan", channel=HIL_CHANNEL) as hil_bus:
        for k in range(max(len(arm), len(hil))):
            for bus, traffic in ((arm_bus, arm), (hil_bus, hil)):
                if k < len(traffic):
                    s = traffic[k]
                    bus.send(can.Message(arbitration_id=s.can_id, data=s.data,
                                         is_extended_id=False), timeout=1.0)
            time.sleep(SEND_GAP_S)
    return 0


def receive(buses: dict[str, can.BusABC], counts: dict[str, int],
            timeout: float) -> dict[str, list[dict[str, object]]]:
    """Receive up to ``counts[channel]`` frames on each open bus, for at most ``timeout`` [s]:
    ``{channel: [{"id", "data" (hex), "timestamp"}]}`` in arrival order."""
    got: dict[str, list[dict[str, object]]] = {ch: [] for ch in counts}
    deadline = time.monotonic() + timeout
    while any(len(got[ch]) < n for ch, n in counts.items()) and time.monotonic() < deadline:
        for ch, bus in buses.items():
            msg = bus.recv(timeout=0.01)
            while msg is not None:
                got[ch].append({"id": msg.arbitration_id, "data": msg.data.hex(),
                                "timestamp": msg.timestamp})
                msg = bus.recv(timeout=0.0)
    return got


def roundtrip(out: Path, modules: int, rounds: int, seed: int) -> int:
    """The end-to-end run of the module docstring: this process receives, a child process
    sends. Writes DIR/interfaces.json, DIR/received.json, DIR/summary.json; 0 on success."""
    out.mkdir(parents=True, exist_ok=True)
    states = [interface_state(n) for n in (ARM_CHANNEL, HIL_CHANNEL)]
    (out / "interfaces.json").write_text(json.dumps(states, indent=1) + "\n")
    if not all(s["up"] and s["is_can"] for s in states):
        print(f"interfaces not up: {states}", file=sys.stderr)
        return 1
    counts = {ARM_CHANNEL: len(arm_traffic(modules, rounds, seed)),
              HIL_CHANNEL: len(hil_traffic(modules, rounds, seed))}
    t0 = time.monotonic()
    buses = {ch: can.Bus(interface="socketcan", channel=ch) for ch in counts}
    try:
        sender = subprocess.Popen([sys.executable, "-m", "tests.vcan.traffic", "send",
                                   "--modules", str(modules), "--rounds", str(rounds),
                                   "--seed", str(seed)])
        try:
            got = receive(buses, counts, PROC_TIMEOUT_S)
            send_rc = sender.wait(timeout=PROC_TIMEOUT_S)
        finally:
            stop(sender, signal.SIGTERM)
    finally:
        for bus in buses.values():
            bus.shutdown()
    (out / "received.json").write_text(json.dumps(got, indent=1) + "\n")
    complete = all(len(got[ch]) == n for ch, n in counts.items())
    summary = {"frames": counts, "received": {ch: len(v) for ch, v in got.items()},
               "send_rc": send_rc, "total_s": time.monotonic() - t0}
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps(summary))
    return 0 if send_rc == 0 and complete else 1


def main(argv: Sequence[str] | None = None) -> int:
    """CLI: ``roundtrip`` (the whole run), or its sending part ``send``."""
    p = argparse.ArgumentParser(prog="python3 -m tests.vcan.traffic", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("cmd", choices=("roundtrip", "send"))
    p.add_argument("--out", type=Path, help="roundtrip: output folder")
    p.add_argument("--modules", type=int, default=3)
    p.add_argument("--rounds", type=int, default=4)
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args(argv)
    if args.cmd == "send":
        return send(args.modules, args.rounds, args.seed)
    if args.out is None:
        p.error("roundtrip: --out is required")
    return roundtrip(args.out, args.modules, args.rounds, args.seed)


if __name__ == "__main__":
    sys.exit(main())
