"""Open a python-can bus by interface name, channel and options, with one-line errors.

Any python-can interface works (``virtual``, ``socketcan``, ``udp_multicast``, ``pcan``,
``kvaser``, ..., and this project's in-process ``local``, hil_sim/runtime/localbus.py): extra
options are passed through to ``can.Bus`` as keyword arguments
(``key=value`` strings from the command line, values read as int, float, bool or str).
Problems found before opening are reported as ``ValueError`` naming the field: an unknown
interface, a SocketCAN channel that does not exist or is down, a udp_multicast channel that is
not a multicast group; any error of python-can or the OS while opening is turned into one line.
"""

from __future__ import annotations

import ipaddress
import re
from pathlib import Path
from typing import Any

import can

IFF_UP = 0x1
ARPHRD_CAN = 280  # /sys/class/net/<if>/type of a CAN interface
SYSFS_NET = Path("/sys/class/net")
UDP_DEFAULT_PORT = 43113  # python-can's udp_multicast default port
#: the interfaces whose channels live inside one process (every part then runs in one thread)
IN_PROCESS_INTERFACES: tuple[str, ...] = ("local", "virtual")


def parse_options(items: list[str] | None) -> dict[str, Any]:
    """``["port=43113", "fd=false"]`` -> ``{"port": 43113, "fd": False}``."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.isidentifier():
            raise ValueError(f"bus option: expected key=value, got {item!r}")
        out[key] = _value(value)
    return out


def _value(text: str) -> Any:
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def default_io_channel(interface: str, channel: str) -> str:
    """The HIL I/O channel next to the arm bus: vcan0 -> vcan1, 239.74.163.2 -> .3, x -> x_io."""
    if interface == "udp_multicast":
        try:
            return str(ipaddress.ip_address(channel) + 1)
        except ValueError:
            return channel
    m = re.fullmatch(r"(.*?)(\d+)", channel)
    if m:
        return f"{m.group(1)}{int(m.group(2)) + 1}"
    return f"{channel}_io"


def io_options(interface: str, options: dict[str, Any], module: int = 0) -> dict[str, Any]:
    """Options of the I/O bus. udp_multicast has no receive filters in the kernel (every
    socket decodes every datagram), so there each module's I/O link gets its own port,
    ``port + 1 + module`` (port: the arm bus's), as a module's sensors and valves are its own
    wires on a real arm; a socket bound to a port gets every group joined on the host, so the
    ports (not the groups) keep the links apart."""
    out = dict(options)
    if interface == "udp_multicast":
        out["port"] = int(out.get("port", UDP_DEFAULT_PORT)) + 1 + module
    return out


def per_module_io(interface: str) -> bool:
    """True if every module has its own I/O link (udp_multicast, see io_options)."""
    return interface == "udp_multicast"


def check_interface(interface: str) -> None:
    """ValueError if python-can has no interface of that name."""
    if interface not in can.interfaces.VALID_INTERFACES:
        raise ValueError(f"interface: unknown python-can interface {interface!r} (known: "
                         f"{', '.join(sorted(can.interfaces.VALID_INTERFACES))})")


def check_channel(interface: str, channel: str, field: str = "channel",
                  sysfs: Path = SYSFS_NET) -> None:
    """ValueError naming ``field`` if the interface or channel cannot work (before opening):
    unknown interface; SocketCAN: no such network interface, not a CAN interface, not up;
    udp_multicast: not a multicast group address."""
    check_interface(interface)
    if not channel:
        raise ValueError(f"{field}: empty channel name")
    if interface == "socketcan":
        net = sysfs / channel
        if not net.exists():
            raise ValueError(f"{field}: no network interface {channel!r} (create it: "
                             f"ip link add dev {channel} type vcan)")
        if int((net / "type").read_text().strip()) != ARPHRD_CAN:
            raise ValueError(f"{field}: {channel} is not a CAN interface")
        flags = int((net / "flags").read_text().strip(), 16)
        if not flags & IFF_UP:
            raise ValueError(f"{field}: {channel} is not up (ip link set up {channel})")
    elif interface == "udp_multicast":
        try:
            ok = ipaddress.ip_address(channel).is_multicast
        except ValueError:
            ok = False
        if not ok:
            raise ValueError(f"{field}: udp_multicast needs a multicast group address "
                             f"(e.g. 239.74.163.2), got {channel!r}")


def open_bus(interface: str, channel: str, *, options: dict[str, Any] | None = None,
             bitrate: int | None = None, fd: bool = False, field: str = "channel"
             ) -> can.BusABC:
    """Open one bus; ValueError (one line, naming ``field``) if it cannot be opened."""
    check_channel(interface, channel, field)
    kwargs = dict(options or {})
    if bitrate is not None and interface not in (*IN_PROCESS_INTERFACES, "socketcan",
                                                 "udp_multicast"):
        kwargs.setdefault("bitrate", bitrate)
    if interface == "udp_multicast":
        kwargs.setdefault("fd", fd)
    elif fd:
        kwargs.setdefault("fd", True)
    try:
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except Exception as exc:  # python-can and the OS raise interface-specific errors
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise ValueError(f"{field}: cannot open {interface} channel {channel!r}: {text}"
                         ) from None
