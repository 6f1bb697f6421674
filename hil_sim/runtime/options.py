"""Command-line options shared by ``softarm node``, ``plant`` and ``launch``, and the
SIGINT/SIGTERM handling of a wall-clock process."""

from __future__ import annotations

import argparse
import faulthandler
import gc
import os
import signal
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can

from firmware import frames
from hil_sim.runtime.interfaces import (
    check_channel,
    check_interface,
    default_io_channel,
    io_options,
    open_bus,
    parse_options,
    per_module_io,
)
from hil_sim.runtime.timebase import TimeBase, check_time_scale

#: GIL switch interval while threads share a process (Python's default 5 ms is longer than a
#: dynamic period)
SWITCH_INTERVAL_S = 2e-4


def add_bus_arguments(parser: argparse.ArgumentParser, io_required: bool = False) -> None:
    """--interface, --channel, --io-channel, --bitrate, --bus-option KEY=VALUE (repeatable)."""
    parser.add_argument("--interface", default="virtual",
                        help="python-can interface: virtual, local (this project's in-process "
                             "bus without virtual's per-frame copies, hil_sim/runtime/localbus.py"
                             "), socketcan, udp_multicast, or any other python-can interface "
                             "name (default virtual)")
    parser.add_argument("--channel", default=None,
                        help="arm bus channel (default: vcan0 for socketcan, 239.74.163.2 for "
                             "udp_multicast, softarm for virtual and local)")
    parser.add_argument("--io-channel", required=io_required, default=None,
                        help="HIL I/O channel (default: the next one: vcan0 -> vcan1, "
                             "239.74.163.2 -> 239.74.163.3, softarm -> softarm_io)")
    parser.add_argument("--bitrate", type=int, default=None,
                        help="bitrate [bit/s], passed to interfaces that set one")
    parser.add_argument("--bus-option", action="append", default=[], metavar="KEY=VALUE",
                        help="extra python-can option for both buses (udp_multicast: the I/O "
                             "bus uses port + 1)")


def add_rate_arguments(parser: argparse.ArgumentParser, trigger: str) -> None:
    """The modules' loop rates and receive timeouts (``softarm node`` and ``launch``):
    --kinematic-hz, --dynamic-hz, --plant-dt-ms, --timeout-cycles, and --trigger (default
    ``trigger``: "timer" or "sensor")."""
    parser.add_argument("--kinematic-hz", type=float, default=100.0,
                        help="kinematic (consensus) loop rate [Hz], the tracker's too in a "
                             "launch (default 100)")
    parser.add_argument("--dynamic-hz", type=float, default=1000.0,
                        help="dynamic (PID) loop rate [Hz] (default 1000)")
    parser.add_argument("--plant-dt-ms", type=float, default=1.0,
                        help="plant step [ms]; it sets the sensor frames' receive timeouts "
                             "(default 1)")
    parser.add_argument("--timeout-cycles", type=int, default=3,
                        help="receive timeout in cycles of each frame (default 3)")
    parser.add_argument("--trigger", choices=("timer", "sensor"), default=trigger,
                        help="the dynamic task on each sensor sample (its timer as a watchdog) "
                             f"or on its timer (default {trigger})")


def add_time_scale_argument(parser: argparse.ArgumentParser, auto: bool = False) -> None:
    """--time-scale S (arm time runs S times slower than the wall clock; default 1); with
    ``auto``, also ``--time-scale auto`` (calibrated before the run)."""
    parser.add_argument("--time-scale", type=time_scale_value if auto else float, default=1.0,
                        metavar="S",
                        help="run the arm S times slower than the wall clock, for machines "
                             "too slow for real time (every period, timeout and duration is "
                             "in arm time; default 1: real time)"
                             + ("; auto: measure what this machine holds now and use that "
                                "(softarm calibrate, docs/runtime.md)" if auto else ""))


def time_scale_value(text: str) -> float | str:
    """argparse type of --time-scale: a number, or ``auto``."""
    if text == "auto":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number >= 1 or 'auto', got {text!r}"
                                         ) from None


DEFAULT_CHANNELS = {"socketcan": "vcan0", "udp_multicast": "239.74.163.2", "virtual": "softarm",
                    "local": "softarm"}


def bus_spec(args: argparse.Namespace) -> tuple[str, str, str, dict[str, Any]]:
    """(interface, channel, io_channel, options) from the parsed options."""
    check_interface(args.interface)
    channel = args.channel or DEFAULT_CHANNELS.get(args.interface)
    if not channel:
        raise ValueError(f"channel: --channel is required for interface {args.interface!r}")
    io = args.io_channel or default_io_channel(args.interface, channel)
    if io == channel:
        raise ValueError(f"io_channel: must differ from the arm bus channel {channel!r}")
    check_channel(args.interface, channel)
    check_channel(args.interface, io, "io_channel")
    return args.interface, channel, io, parse_options(args.bus_option)


def open_pair(interface: str, channel: str, io_channel: str, options: dict[str, Any],
              bitrate: int | None = None, fd: bool = False, io_ids: list[int] | None = None,
              modules: list[int] | None = None) -> tuple[can.BusABC, list[can.BusABC]]:
    """Open the arm bus and the HIL I/O bus(es) (ValueError naming channel / io_channel);
    ``io_ids``: receive only these IDs on the I/O bus (SocketCAN filters them in the kernel,
    other interfaces in python-can); ``modules``: the modules whose I/O links this process
    serves (udp_multicast: one bus each, see interfaces.io_options; else one shared bus)."""
    arm = open_bus(interface, channel, options=options, bitrate=bitrate, fd=fd)
    links = modules if per_module_io(interface) and modules else [0]
    hils: list[can.BusABC] = []
    try:
        for module in links:
            hil_options = io_options(interface, options, module)
            if io_ids:
                hil_options["can_filters"] = [{"can_id": i, "can_mask": 0x7FF,
                                               "extended": False} for i in io_ids]
            hils.append(open_bus(interface, io_channel, options=hil_options, bitrate=bitrate,
                                 field="io_channel"))
    except ValueError:
        arm.shutdown()
        for bus in hils:
            bus.shutdown()
        raise
    return arm, hils


#: a process still running this long after SIGINT/SIGTERM prints every thread's stack [s]
STACK_DUMP_AFTER_S = 8.0


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM (main thread only). A process that has not exited
    STACK_DUMP_AFTER_S seconds later writes every thread's stack to stderr (faulthandler), so
    a shutdown that hangs says where."""
    stop = threading.Event()

    def handler(_sig: int, _frame: object) -> None:
        stop.set()
        faulthandler.dump_traceback_later(STACK_DUMP_AFTER_S, exit=False)

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return stop


#: how often a part started with --stop-with-parent looks at its parent [s]
PARENT_POLL_S = 0.5


def add_parent_argument(parser: argparse.ArgumentParser) -> None:
    """--stop-with-parent (``softarm node`` / ``plant``, set by ``softarm launch``)."""
    parser.add_argument("--stop-with-parent", action="store_true",
                        help="stop as at SIGTERM when the process that started this one is "
                             "gone (a launch that was killed leaves no part running)")


def stop_with_parent(stop: threading.Event, poll_s: float = PARENT_POLL_S) -> threading.Thread:
    """A daemon thread that sets ``stop`` once this process's parent has changed (the parent
    died and the process was re-parented), saying so on standard error."""
    parent = os.getppid()

    def watch() -> None:
        while not stop.wait(poll_s):
            if os.getppid() != parent:
                print(f"parent process {parent} is gone: stopping", file=sys.stderr,
                      flush=True)
                stop.set()
                return

    thread = threading.Thread(target=watch, daemon=True, name="parent-watch")
    thread.start()
    return thread


def run_part(args: argparse.Namespace, make: Callable[[can.BusABC, list[can.BusABC],
                                                       TimeBase], Any],
             io_ids: list[int], modules: list[int]) -> Any:
    """The body of ``softarm node`` / ``plant``: stop on SIGINT/SIGTERM, a short GIL switch
    interval and no collector pauses, open the buses from ``args``, build the part with
    ``make(arm, hil_buses, timebase)`` (the buses are shut down if that fails), run it for
    ``args.duration`` (or until a signal), close it and write its files into ``args.out``.
    Returns the part (for its statistics)."""
    timebase = TimeBase(check_time_scale(args.time_scale))
    stop = stop_on_signals()
    if getattr(args, "stop_with_parent", False):
        stop_with_parent(stop)
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    gc.freeze()  # no collector pauses in the loops (they free by reference counting)
    gc.disable()
    interface, channel, io, options = bus_spec(args)
    arm, hil = open_pair(interface, channel, io, options, args.bitrate, io_ids=io_ids,
                         modules=modules)
    try:
        part = make(arm, hil, timebase)
    except Exception:
        for bus in (arm, *hil):
            bus.shutdown()
        raise
    try:
        part.run(stop, args.duration)
    finally:
        part.close()
    if args.out:
        part.write(Path(args.out))
    return part


def node_io_ids(index: int) -> list[int]:
    """The HIL frames module ``index`` receives (its pose halves and gravity)."""
    return [frames.ID_BASE_HIL_TIP_POSITION + index, frames.ID_BASE_HIL_TIP_ORIENTATION + index,
            frames.ID_BASE_HIL_GRAVITY + index]


def plant_io_ids(modules: int) -> list[int]:
    """The HIL frames the plant receives (every module's pressure command)."""
    return [frames.ID_BASE_HIL_PRESSURE_CMD + i for i in range(1, modules + 1)]
