"""What the bus tools need from a DBC file: frames, cycle times, senders, E2E signals, modules.

Read with cantools. Everything the logger report and the static budget check is taken from the
DBC, never from the firmware's frame table, so the tools work on any DBC with these conventions:

- periodic frames declare ``GenMsgCycleTime`` [ms] (cantools ``Message.cycle_time``);
- E2E-protected frames have an 8-bit signal named like a CRC (``crc``, any case) and a 4-bit
  signal named like an alive counter (``counter``, ``alive``, ``ctr``, ``cnt``) at the layout
  of :mod:`firmware.e2e` (CRC in byte ``CRC_BYTE``, counter in the low nibble of byte
  ``COUNTER_BYTE``); the CRC and the counter's range (0..COUNTER_MAX) are checked with
  :mod:`firmware.e2e` itself, with the frame's ID as the data ID;
- per-module frames end in ``_<index>`` (``ModuleTip_03``); other frames are global;
- the sender is the DBC transmitter node (``BO_ ... : <len> <sender>``);
- optional Vector attributes: ``Baudrate`` and ``BaudrateCANFD`` (database) give the default
  bitrates, ``CANFD_BRS`` (frame, or its default) whether an FD frame switches bitrate.
"""

from __future__ import annotations

import fnmatch
import re
from collections.abc import Mapping
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

from firmware import e2e
from host.bus.schedulability import Flow

_CRC_NAME = re.compile(r"crc", re.IGNORECASE)
_COUNTER_NAME = re.compile(r"counter|alive|ctr|cnt", re.IGNORECASE)
_MODULE_SUFFIX = re.compile(r"_(\d+)$")

#: --rates key meaning "the fastest periodic frames of the DBC" (the kinematic loop's frames)
KINEMATIC = "kinematic"


class DbcError(ValueError):
    """The DBC file cannot be read or is not usable (message names the file and the problem)."""


@dataclass(frozen=True)
class FrameSpec:
    """One DBC frame as the bus tools see it. ``cycle_ms`` None: not periodic."""

    name: str
    can_id: int
    extended: bool
    length: int
    fd: bool
    cycle_ms: int | None
    sender: str
    module: int
    e2e: bool
    brs: bool = False

    def flow(self, period_s: Fraction | None = None) -> Flow:
        """This frame as a periodic flow (period = DBC cycle time unless ``period_s`` given)."""
        if period_s is None:
            if self.cycle_ms is None:
                raise ValueError(f"{self.name}: no GenMsgCycleTime in the DBC")
            period_s = Fraction(self.cycle_ms, 1000)
        return Flow(
            self.name,
            self.can_id,
            self.length,
            period_s,
            extended=self.extended,
            fd=self.fd,
            brs=self.brs,
            sender=self.sender,
        )


@dataclass(frozen=True)
class BusSpec:
    """All frames of one DBC, by (can_id, extended)."""

    path: str
    frames: dict[tuple[int, bool], FrameSpec]
    bitrate: float | None = None
    data_bitrate: float | None = None

    def lookup(self, can_id: int, extended: bool) -> FrameSpec | None:
        """The frame with this identifier, or None when the DBC does not define it."""
        return self.frames.get((can_id, extended))

    @property
    def modules(self) -> int:
        """Highest module index of a per-module frame (0 when there are none)."""
        return max((f.module for f in self.frames.values()), default=0)

    @property
    def kinematic_ms(self) -> int | None:
        """Shortest cycle time of the DBC [ms]: the frames of the fastest periodic loop."""
        return min((f.cycle_ms for f in self.frames.values() if f.cycle_ms), default=None)


def _is_e2e(message: object) -> bool:
    crc = counter = False
    for sig in message.signals:  # type: ignore[attr-defined]
        little = sig.byte_order == "little_endian"
        if _CRC_NAME.search(sig.name) and sig.length == 8:
            crc = little and sig.start == 8 * e2e.CRC_BYTE
        elif _COUNTER_NAME.search(sig.name) and sig.length == 4:
            counter = little and sig.start == 8 * e2e.COUNTER_BYTE
    return crc and counter


def load(path: str | Path) -> BusSpec:
    """Read a DBC file; raises :class:`DbcError` naming the file when it cannot be used."""
    import cantools  # runtime dependency; imported here to keep `import host.bus.dbc_spec` light

    try:
        db = cantools.database.load_file(str(path), database_format="dbc", strict=False)
    except FileNotFoundError as exc:
        raise DbcError(f"dbc: no such file: {path}") from exc
    except Exception as exc:  # cantools raises many parser exception types
        raise DbcError(f"dbc: cannot parse {path}: {exc}") from exc
    frames: dict[tuple[int, bool], FrameSpec] = {}
    brs_default = _attribute_default(db, "CANFD_BRS")
    for msg in db.messages:
        match = _MODULE_SUFFIX.search(msg.name)
        spec = FrameSpec(
            name=msg.name,
            can_id=msg.frame_id,
            extended=bool(msg.is_extended_frame),
            length=msg.length,
            fd=bool(msg.is_fd) or msg.length > 8,  # no VFrameFormat: > 8 bytes is FD
            cycle_ms=int(msg.cycle_time) if msg.cycle_time else None,
            sender=msg.senders[0] if msg.senders else "",
            module=int(match.group(1)) if match else 0,
            e2e=_is_e2e(msg),
            brs=bool(msg.is_fd) and str(_attribute(msg, "CANFD_BRS", brs_default)) == "1",
        )
        frames[(spec.can_id, spec.extended)] = spec
    if not frames:
        raise DbcError(f"dbc: {path} defines no frames")
    bitrate = _attribute(db, "Baudrate", _attribute_default(db, "Baudrate"))
    data_bitrate = _attribute(db, "BaudrateCANFD", _attribute_default(db, "BaudrateCANFD"))
    return BusSpec(
        str(path),
        frames,
        bitrate=float(bitrate) if bitrate else None,
        data_bitrate=float(data_bitrate)
        if data_bitrate and any(f.brs for f in frames.values())
        else None,
    )


def _attribute(owner: object, name: str, default: object = None) -> object:
    """Value of a DBC attribute set on ``owner`` (database or message), else ``default``."""
    specifics = getattr(owner, "dbc", None)
    attrs = getattr(specifics, "attributes", None) or {}
    return attrs[name].value if name in attrs else default


def _attribute_default(db: object, name: str) -> object:
    """Default value (BA_DEF_DEF_) of a DBC attribute, or None."""
    specifics = getattr(db, "dbc", None)
    definitions = getattr(specifics, "attribute_definitions", None) or {}
    return definitions[name].default_value if name in definitions else None


def parse_rates(items: list[str] | None) -> dict[str, float]:
    """``["kinematic=200", "ModuleStatus_*=20"]`` -> {pattern: Hz}; raises naming the item."""
    rates: dict[str, float] = {}
    for item in items or []:
        for part in item.split(","):
            key, sep, value = part.partition("=")
            try:
                hz = float(value)
            except ValueError:
                hz = -1.0
            if not sep or not key or not hz > 0:
                raise ValueError(f"rates: expected PATTERN=HZ with HZ > 0, got {part!r}")
            rates[key.strip()] = hz
    return rates


def select_flows(
    spec: BusSpec, modules: int | None = None, rates: Mapping[str, float] | None = None
) -> list[Flow]:
    """Periodic flows of modules 1..``modules`` (all when None) plus every global frame.

    ``rates`` maps a frame-name glob, or :data:`KINEMATIC` (frames with the DBC's shortest cycle
    time), to a rate [Hz] that replaces the DBC cycle time; the last matching entry wins.
    """
    if modules is not None:
        if modules < 1:
            raise ValueError(f"modules: must be >= 1, got {modules}")
        if modules > spec.modules:
            raise ValueError(
                f"modules: the DBC {spec.path} defines frames for "
                f"{spec.modules} modules, asked for {modules}"
            )
    rates = dict(rates or {})
    kin = spec.kinematic_ms
    flows: list[Flow] = []
    for frame in sorted(spec.frames.values(), key=lambda f: (f.extended, f.can_id)):
        if frame.cycle_ms is None or (modules is not None and frame.module > modules):
            continue
        period: Fraction | None = None
        for pattern, hz in rates.items():
            hit = (
                frame.cycle_ms == kin
                if pattern == KINEMATIC
                else fnmatch.fnmatchcase(frame.name, pattern)
            )
            if hit:
                period = 1 / Fraction(repr(hz))
        flows.append(frame.flow(period))
    unused = [
        p
        for p in rates
        if p != KINEMATIC and not any(fnmatch.fnmatchcase(f.name, p) for f in spec.frames.values())
    ]
    if unused:
        raise ValueError(f"rates: no frame of {spec.path} matches {unused}")
    return flows
