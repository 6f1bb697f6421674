"""Record CAN interfaces with ``candump -l`` while a command runs (run inside the vcan guest).

    python3 -m tests.vcan.record --out DIR [--iface vcan0 ...] [--timeout S] -- CMD [ARGS...]

starts ``candump -l IFACE...`` in DIR (default interface vcan0), waits until its socket is bound
on every interface (it appears in /proc/net/can/rcvlist_all: no frame sent after this point is
missed), runs CMD, then stops candump with SIGINT (it flushes and closes its log) and exits with
CMD's exit code (124 if CMD outlived ``--timeout``: it then gets SIGTERM, later SIGKILL). The log
is DIR/candump-<date>_<time>.log (all interfaces in one file, the interface named on each
line), in candump's log format, which ``python3 -m cantools decode dbc/softarm.dbc < LOG`` reads.

From Python, ``with recording(out_dir, ["vcan0"]): ...`` does the same around a block.
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

RCVLIST_ALL: Path = Path("/proc/net/can/rcvlist_all")
READY_TIMEOUT_S: float = 60.0  #: how long candump may take to bind its socket [s]
STOP_TIMEOUT_S: float = 10.0  #: after SIGINT (and again after SIGTERM) before SIGKILL [s]
EXIT_TIMEOUT: int = 124


def raw_receivers(iface: str) -> int:
    """Unfiltered CAN_RAW sockets bound to ``iface`` (rows of /proc/net/can/rcvlist_all)."""
    text = RCVLIST_ALL.read_text()
    return sum(1 for line in text.splitlines() if line.split()[:1] == [iface])


def stop(proc: subprocess.Popen[bytes], sig: int = signal.SIGINT) -> int:
    """End a child: ``sig``, then SIGTERM, then SIGKILL, each after STOP_TIMEOUT_S; exit code."""
    for s in (sig, signal.SIGTERM, signal.SIGKILL):
        if proc.poll() is not None:
            break
        proc.send_signal(s)
        try:
            proc.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            continue
    return proc.wait()


@contextmanager
def recording(out_dir: Path, ifaces: Sequence[str]) -> Iterator[subprocess.Popen[bytes]]:
    """``candump -l IFACE...`` in ``out_dir``, bound on every interface before the block runs,
    stopped (log flushed) when it ends; yields the candump process."""
    if not ifaces:
        raise ValueError("ifaces: no interface to record")
    out_dir.mkdir(parents=True, exist_ok=True)
    before = {i: raw_receivers(i) for i in ifaces}
    dump = subprocess.Popen(["candump", "-l", *ifaces], cwd=out_dir, stdout=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + READY_TIMEOUT_S
        while any(raw_receivers(i) <= before[i] for i in ifaces):
            if time.monotonic() > deadline or dump.poll() is not None:
                raise RuntimeError(f"candump did not start on {list(ifaces)}")
            time.sleep(0.05)
        yield dump
    finally:
        stop(dump)


def cantools_decode(log: Path, dbc: Path) -> list[str]:
    """``python3 -m cantools decode --single-line DBC < LOG`` (on the host): the decoded lines;
    AssertionError with cantools' stderr if it fails."""
    with log.open() as stdin:
        proc = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line",
                               str(dbc)], stdin=stdin, capture_output=True, text=True,
                              timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.splitlines()


def main(argv: Sequence[str] | None = None) -> int:
    """CLI (see the module docstring)."""
    p = argparse.ArgumentParser(prog="python3 -m tests.vcan.record", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, required=True, help="folder of the candump logs")
    p.add_argument("--iface", action="append", help="interface to record (repeatable)")
    p.add_argument("--timeout", type=float, default=None, help="bound on CMD [s]")
    p.add_argument("command", nargs=argparse.REMAINDER, help="-- CMD [ARGS...]")
    args = p.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        p.error("command: nothing to run after --")
    with recording(args.out, args.iface or ["vcan0"]):
        proc = subprocess.Popen(command)
        try:
            return proc.wait(timeout=args.timeout)
        except subprocess.TimeoutExpired:
            stop(proc, signal.SIGTERM)
            print(f"record: {command[0]} timed out after {args.timeout} s", file=sys.stderr)
            return EXIT_TIMEOUT
        finally:
            stop(proc, signal.SIGTERM)


if __name__ == "__main__":
    sys.exit(main())
