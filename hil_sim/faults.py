"""The fault vocabulary of SoftArm-CAN: ONE set of fault objects for the simulated bus
(hil_sim/simbus.py), the live-bus wrapper (hil_sim/runtime/livefaults.py) and the closed loop.

A fault is an immutable description (a frozen dataclass). A :class:`FaultPlan` holds a list of
them and one master ``seed``; it hands each user its own seeded state:

- :meth:`FaultPlan.frame_faults` -> :class:`FrameFaults`, the per-frame engine of one channel
  (used by ``SimBus`` and ``FaultyBus``, not by node code);
- :meth:`FaultPlan.install` schedules node dropouts on a :class:`~hil_sim.scheduler.Scheduler`;
- :meth:`FaultPlan.sensor_filter` -> :class:`SensorFilter` for the plant's sensor readings;
- :meth:`FaultPlan.tracker_available` tells the tracker whether it is in a dropout window.

Every random decision comes from ``random.Random`` streams seeded by the string
``"softarm/<seed>/<fault index>/<stream>"`` (``stream`` = the channel name), so the same plan and
seed give the same faults, independently of other channels and of other random streams.

Scope fields (every fault, keyword-only):

- ``start_s`` / ``end_s`` [s]: active while ``start_s <= t < end_s`` (simulated global time, or
  seconds since the ``FaultyBus`` was created on a live bus);
- ``ids``: CAN IDs the fault applies to (None = every ID);
- ``channel``: channel name (``SimBus(channel=...)``), None = every channel;
- ``senders`` / ``receivers``: node names (None = all; simulated bus only, except that a
  ``FaultyBus`` matches ``receivers`` against its own ``node`` name);
- ``frames``: ``(first, stop)``: only the matching frames number ``first <= n < stop`` (counted
  from 0 over the frames that pass the other scope fields): scheduling "per frame".

Frame faults and where they act (docs/faults.md maps each to a real CAN bus):

=====================  ===========================================================
IidLoss                frame lost with probability ``p`` (whole bus or per receiver)
GilbertElliottLoss     bursty loss, 2-state Markov chain (whole bus or per receiver)
Latency                per-receiver delivery delay ``latency_s`` +- ``jitter_s`` (uniform)
BitCorruption          flip ``n_bits`` payload bits: ``mode="receiver"`` delivers it (the E2E
                       CRC-8 rejects it), ``mode="bus"`` the CAN CRC-15 catches it: error
                       frame and automatic retransmission (simulated bus only)
ErrorFrames            transmission attempt destroyed at a random bit: error frame and
                       retransmission (simulated bus only)
Duplicate              frame received twice (simulated: error in the last EOF bit, the
                       transmitter retransmits a frame the receivers already took)
=====================  ===========================================================

Node and system faults: :class:`Babbler` (an extra transmitter flooding one ID at a rate,
simulated bus only), :class:`NodeDropout` (node powered off for a window, then restarted),
:class:`StuckSensor` and :class:`NoiseBurst` (sensor readings, via :class:`SensorFilter`),
:class:`TrackerDropout` (the tip tracker sends nothing for a window).
"""

from __future__ import annotations

import math
import random
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any

from hil_sim.clock import NS_PER_S

if TYPE_CHECKING:
    from hil_sim.scheduler import Scheduler

INF: float = math.inf
ERROR_FRAME_BITS: int = 17  #: error flag 6 + error delimiter 8 + intermission 3 [bit times]
#: bits of a frame not sent before a CRC error flag (it starts after the ACK delimiter): EOF 7 +
#: IFS 3
CRC_ERROR_TAIL_BITS: int = 10
_LOSS, _CORRUPT, _LATENCY = 0, 1, 2  # _Bound.kind of the delivery faults


def _prob(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
        raise ValueError(f"{name}: must be a probability in [0, 1], got {value!r}")


def _nonneg(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
        raise ValueError(f"{name}: must be a finite number >= 0, got {value!r}")


def _to_ns(t: float) -> int | float:
    return INF if t == INF else int(round(t * NS_PER_S))


@dataclass(frozen=True, kw_only=True)
class Scope:
    """Where and when a fault acts (see module doc). Base of every fault."""

    start_s: float = 0.0
    end_s: float = INF
    ids: frozenset[int] | None = None
    channel: str | None = None
    senders: frozenset[str] | None = None
    receivers: frozenset[str] | None = None
    frames: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.start_s, (int, float)) and math.isfinite(self.start_s)
                and self.start_s >= 0):
            raise ValueError(f"start_s: must be a finite time >= 0 s, got {self.start_s!r}")
        if not (isinstance(self.end_s, (int, float)) and self.end_s > self.start_s):
            raise ValueError(f"end_s: must be > start_s ({self.start_s}), got {self.end_s!r}")
        for name in ("ids", "senders", "receivers"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, frozenset):
                object.__setattr__(self, name, frozenset(value))
        if self.ids is not None:
            for can_id in self.ids:
                if not (isinstance(can_id, int) and 0 <= can_id < (1 << 29)):
                    raise ValueError(f"ids: {can_id!r} is not a CAN identifier")
        if self.frames is not None:
            first, stop = self.frames
            if not (isinstance(first, int) and isinstance(stop, int) and 0 <= first < stop):
                raise ValueError(f"frames: must be (first, stop) ints with 0 <= first < stop, "
                                 f"got {self.frames!r}")

    def active_at(self, t_s: float) -> bool:
        """True while ``start_s <= t_s < end_s`` [s]."""
        return self.start_s <= t_s < self.end_s


# --- frame faults ---------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class IidLoss(Scope):
    """Each frame lost with probability ``p``; one draw for every receiver (``per_receiver``
    False: nobody gets it) or one per receiver."""

    p: float
    per_receiver: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        _prob("p", self.p)


@dataclass(frozen=True, kw_only=True)
class GilbertElliottLoss(Scope):
    """Bursty loss: Markov chain Good/Bad stepped once per frame (then the loss draw), loss
    probability ``loss_good`` / ``loss_bad`` in each state. One chain for the bus or one per
    receiver. Stationary loss rate :attr:`mean_loss`; mean time in Bad ``1 / p_bad_to_good``."""

    p_good_to_bad: float
    p_bad_to_good: float
    loss_good: float = 0.0
    loss_bad: float = 1.0
    per_receiver: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("p_good_to_bad", "p_bad_to_good", "loss_good", "loss_bad"):
            _prob(name, getattr(self, name))
        if self.p_good_to_bad + self.p_bad_to_good == 0:
            raise ValueError("p_bad_to_good: p_good_to_bad + p_bad_to_good must be > 0")

    @property
    def bad_fraction(self) -> float:
        """Stationary probability of the Bad state."""
        return self.p_good_to_bad / (self.p_good_to_bad + self.p_bad_to_good)

    @property
    def mean_loss(self) -> float:
        """Stationary frame loss rate."""
        b = self.bad_fraction
        return b * self.loss_bad + (1 - b) * self.loss_good

    @classmethod
    def from_rate(cls, loss: float, mean_burst: float, **scope: Any) -> GilbertElliottLoss:
        """The classic Gilbert model (loss_good 0, loss_bad 1) with stationary ``loss`` rate and
        mean burst length ``mean_burst`` [frames] (>= 1)."""
        _prob("loss", loss)
        if not (isinstance(mean_burst, (int, float)) and mean_burst >= 1):
            raise ValueError(f"mean_burst: must be >= 1 frame, got {mean_burst!r}")
        if loss >= 1:
            raise ValueError("loss: must be < 1 for a Gilbert-Elliott chain")
        p_bg = 1.0 / mean_burst
        p_gb = loss * p_bg / (1.0 - loss)
        if p_gb > 1:
            raise ValueError(f"loss: {loss} with mean_burst {mean_burst} needs "
                             f"p_good_to_bad = {p_gb:.3f} > 1")
        return cls(p_good_to_bad=p_gb, p_bad_to_good=p_bg, **scope)


@dataclass(frozen=True, kw_only=True)
class Latency(Scope):
    """Added delivery delay per receiver, uniform in ``[latency_s - jitter_s, latency_s +
    jitter_s]`` (clamped at 0) [s], drawn per frame and receiver. ``keep_order``: a receiver's
    frames keep their order (a FIFO delay line; a frame waits for its predecessor), else
    they may overtake each other. Per channel: if any Latency fault of a channel keeps order,
    all deliveries on that channel do."""

    latency_s: float
    jitter_s: float = 0.0
    keep_order: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        _nonneg("latency_s", self.latency_s)
        _nonneg("jitter_s", self.jitter_s)


CORRUPTION_MODES: tuple[str, ...] = ("receiver", "bus")


@dataclass(frozen=True, kw_only=True)
class BitCorruption(Scope):
    """With probability ``p`` per frame flip ``n_bits`` distinct random payload bits.

    ``mode="receiver"``: the corrupted payload is delivered (corruption the CAN CRC-15 did not
    see: after the controller, in a gateway, or a CRC-15 miss); the E2E CRC-8 rejects it (it
    detects every 1- and 2-bit error of an 8-byte frame, and all but about 1/256 of the
    patterns with more bits). ``per_receiver`` draws per receiver.
    ``mode="bus"``: corruption on the wire: every receiver's CRC-15 check fails, they send an
    error frame, nobody takes the frame and the transmitter retransmits it (simulated bus only).
    """

    p: float
    n_bits: int = 1
    mode: str = "receiver"
    per_receiver: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        _prob("p", self.p)
        if not (isinstance(self.n_bits, int) and 1 <= self.n_bits <= 64):
            raise ValueError(f"n_bits: must be an int in 1..64, got {self.n_bits!r}")
        if self.mode not in CORRUPTION_MODES:
            raise ValueError(f"mode: must be one of {CORRUPTION_MODES}, got {self.mode!r}")


@dataclass(frozen=True, kw_only=True)
class ErrorFrames(Scope):
    """Each transmission attempt is destroyed with probability ``p`` at a uniformly random bit
    (EMI, a bit error): error frame, then automatic retransmission (simulated bus only)."""

    p: float

    def __post_init__(self) -> None:
        super().__post_init__()
        _prob("p", self.p)


@dataclass(frozen=True, kw_only=True)
class Duplicate(Scope):
    """Frame received twice with probability ``p`` (simulated bus: an error in the last bit of
    EOF seen by the transmitter only; it retransmits a frame the receivers already accepted)."""

    p: float

    def __post_init__(self) -> None:
        super().__post_init__()
        _prob("p", self.p)


# --- node and system faults -----------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class Babbler(Scope):
    """An extra transmitter ``node`` on the channel that queues frame ``can_id`` with ``data``
    at ``rate_hz`` while active (at most one frame pending; simulated bus only). Its name must
    differ from the attached nodes' (model a module that goes babbling with a NodeDropout of
    the module plus a Babbler)."""

    node: str = "BABBLER"
    can_id: int
    rate_hz: float
    data: bytes = bytes(8)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (isinstance(self.can_id, int) and 0 <= self.can_id < 0x800):
            raise ValueError(f"can_id: must be an 11-bit identifier, got {self.can_id!r}")
        if not (isinstance(self.rate_hz, (int, float)) and 0 < self.rate_hz <= 1e7):
            raise ValueError(f"rate_hz: must be in (0, 1e7] Hz, got {self.rate_hz!r}")
        if not isinstance(self.data, (bytes, bytearray)) or len(self.data) > 8:
            raise ValueError(f"data: must be at most 8 bytes, got {self.data!r}")


@dataclass(frozen=True, kw_only=True)
class NodeDropout(Scope):
    """Node ``node`` is powered off from ``start_s`` and restarts at ``end_s`` (never if inf):
    its tasks are skipped, its transmit and receive queues cleared, it receives nothing, and
    its ``SimNode.on_down`` / ``on_up`` callbacks run."""

    node: str

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.node or not isinstance(self.node, str):
            raise ValueError(f"node: must be a node name, got {self.node!r}")


@dataclass(frozen=True, kw_only=True)
class StuckSensor(Scope):
    """Sensor ``sensor`` of module ``module`` (None = all) repeats the first reading it gave
    inside the window until the window ends."""

    module: int | None = None
    sensor: str | None = None


@dataclass(frozen=True, kw_only=True)
class NoiseBurst(Scope):
    """Gaussian noise of standard deviation ``sigma`` (in the reading's units) added to every
    component of sensor ``sensor`` of module ``module`` (None = all) inside the window."""

    module: int | None = None
    sensor: str | None = None
    sigma: float

    def __post_init__(self) -> None:
        super().__post_init__()
        _nonneg("sigma", self.sigma)


@dataclass(frozen=True, kw_only=True)
class TrackerDropout(Scope):
    """The tip tracker delivers no sample inside the window (it sends no frame)."""


FRAME_FAULTS = (IidLoss, GilbertElliottLoss, Latency, BitCorruption, ErrorFrames, Duplicate)
ALL_FAULTS: tuple[type[Scope], ...] = (*FRAME_FAULTS, Babbler, NodeDropout, StuckSensor,
                                       NoiseBurst, TrackerDropout)
#: config ``type`` names: the class name or its snake_case form ("iid_loss", "node_dropout")
FAULT_TYPES: dict[str, type[Scope]] = {
    **{cls.__name__: cls for cls in ALL_FAULTS},
    **{"".join(f"_{c.lower()}" if c.isupper() else c for c in cls.__name__).lstrip("_"): cls
       for cls in ALL_FAULTS},
}
SIM_ONLY_FAULTS = (ErrorFrames, Babbler)
Fault = Scope


def loss_and_latency(loss: float, latency_ms: float, jitter_ms: float,
                     channel: str | None = "arm") -> list[Scope]:
    """The faults the command lines name (``--loss``, ``--latency-ms``, ``--jitter-ms``): i.i.d.
    loss per receiver (``loss``, 0..1), then a latency [ms] with a uniform jitter of
    +- ``jitter_ms`` [ms], on ``channel`` (None: every channel); a zero leaves its fault out
    (a negative one is the fault's ValueError)."""
    faults: list[Scope] = []
    if loss != 0.0:
        faults.append(IidLoss(p=loss, per_receiver=True, channel=channel))
    if latency_ms != 0.0:
        faults.append(Latency(latency_s=latency_ms / 1e3, jitter_s=jitter_ms / 1e3,
                              channel=channel))
    return faults


def fault_from_dict(config: Mapping[str, Any], where: str = "fault") -> Scope:
    """A fault from a config table (e.g. a scenario TOML ``[[faults]]`` entry): ``type`` names
    the class (``"IidLoss"`` or ``"iid_loss"``), the other keys are its fields; lists become
    frozensets (``ids``, ``senders``, ``receivers``) or a tuple (``frames``), ``data`` may be a
    list of byte values. A Gilbert-Elliott loss may give ``loss`` and ``mean_burst`` instead of
    its transition probabilities (:meth:`GilbertElliottLoss.from_rate`). ValueError names
    ``where`` and the field."""
    if not isinstance(config, Mapping):
        raise ValueError(f"{where}: must be a table of fault fields, got {config!r}")
    kind = config.get("type")
    cls = FAULT_TYPES.get(kind) if isinstance(kind, str) else None
    if cls is None:
        names = sorted(k for k in FAULT_TYPES if k[0].islower())
        raise ValueError(f"{where}.type: unknown fault {kind!r} (one of {names})")
    known = {f.name for f in fields(cls)}
    rate_form = cls is GilbertElliottLoss and ("loss" in config or "mean_burst" in config)
    if rate_form:
        known = (known - {"p_good_to_bad", "p_bad_to_good", "loss_good", "loss_bad"}) | {
            "loss", "mean_burst"}
    kwargs: dict[str, Any] = {}
    types = {f.name: f.type for f in fields(cls)} | {"loss": "float", "mean_burst": "float"}
    for key, value in config.items():
        if key == "type":
            continue
        if key not in known:
            raise ValueError(f"{where}.{key}: not a field of {cls.__name__} "
                             f"(fields: {sorted(known)})")
        _check_field_type(value, str(types[key]), f"{where}.{key}")
        if key in ("ids", "senders", "receivers") and isinstance(value, (list, tuple, set)):
            value = frozenset(value)
        elif key == "frames" and isinstance(value, list):
            value = tuple(value)
        elif key == "data" and isinstance(value, list):
            value = bytes(value)
        kwargs[key] = value
    try:
        if rate_form:
            return GilbertElliottLoss.from_rate(kwargs.pop("loss", None),  # type: ignore
                                                kwargs.pop("mean_burst", None), **kwargs)
        return cls(**kwargs)
    except TypeError as exc:  # a required field is missing
        raise ValueError(f"{where}: {cls.__name__}: {exc}") from None
    except ValueError as exc:
        raise ValueError(f"{where}.{exc}") from None


#: what a config value of each annotated field type must be, and how to say so
_FIELD_KINDS: dict[str, tuple[Any, str]] = {
    "float": (lambda v: isinstance(v, (int, float)) and not isinstance(v, bool), "a number"),
    "int": (lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer"),
    "bool": (lambda v: isinstance(v, bool), "true or false"),
    "str": (lambda v: isinstance(v, str), "a string"),
    "bytes": (lambda v: isinstance(v, (list, bytes, bytearray)) and all(
        isinstance(b, int) and not isinstance(b, bool) and 0 <= b <= 255 for b in v),
        "a list of byte values 0..255"),
    "frozenset[int]": (lambda v: isinstance(v, (list, tuple, set, frozenset)) and all(
        isinstance(i, int) and not isinstance(i, bool) for i in v), "a list of integers"),
    "frozenset[str]": (lambda v: isinstance(v, (list, tuple, set, frozenset)) and all(
        isinstance(i, str) for i in v), "a list of names"),
    "tuple[int, int]": (lambda v: isinstance(v, (list, tuple)) and len(v) == 2 and all(
        isinstance(i, int) and not isinstance(i, bool) for i in v), "two integers [first, stop]"),
}


def _check_field_type(value: Any, annotation: str, where: str) -> None:
    """ValueError naming ``where`` unless ``value`` fits the field's annotation (``float``,
    ``str | None`` ...)."""
    kinds = [k.strip() for k in annotation.split("|")]
    if value is None and "None" in kinds:
        return
    fits, wanted = _FIELD_KINDS[kinds[0]]
    if not fits(value):
        raise ValueError(f"{where}: must be {wanted}, got {value!r}")


def _stream(seed: int, index: int, stream: str) -> random.Random:
    return random.Random(f"softarm/{seed}/{index}/{stream}")


class _Bound:
    """One frame fault bound to a channel: window in ns, RNG, per-frame counter, chain state."""

    __slots__ = ("fault", "start", "end", "ids", "senders", "receivers", "first", "stop",
                 "count", "rng", "state", "per_receiver", "kind", "latency_ns", "jitter_ns")

    def __init__(self, fault: Scope, rng: random.Random) -> None:
        self.fault = fault
        self.start = _to_ns(fault.start_s)
        self.end = _to_ns(fault.end_s)
        self.ids = fault.ids
        self.senders = fault.senders
        self.receivers = fault.receivers
        self.first, self.stop = fault.frames if fault.frames is not None else (0, -1)
        self.count = 0
        self.rng = rng
        self.state: dict[str | None, bool] = {}  # Gilbert-Elliott: receiver -> in Bad state
        self.per_receiver = bool(getattr(fault, "per_receiver", False))
        self.kind = (_LATENCY if isinstance(fault, Latency) else
                     _CORRUPT if isinstance(fault, BitCorruption) else _LOSS)
        self.latency_ns = _to_ns(getattr(fault, "latency_s", 0.0))
        self.jitter_ns = _to_ns(getattr(fault, "jitter_s", 0.0))

    def matches(self, t_ns: int, can_id: int, sender: str | None) -> bool:
        """Scope test for one frame; advances the per-frame counter of matching frames."""
        if not self.start <= t_ns < self.end:
            return False
        if self.ids is not None and can_id not in self.ids:
            return False
        if self.senders is not None and sender not in self.senders:
            return False
        if self.stop < 0:
            return True
        n = self.count
        self.count = n + 1
        return self.first <= n < self.stop


class FrameFaults:
    """Per-frame fault engine of one channel (built by :meth:`FaultPlan.frame_faults`).

    Called by the bus implementations, never by node code. Times in integer ns.
    """

    def __init__(self, bound: list[_Bound]) -> None:
        self._tx_error = [b for b in bound if isinstance(b.fault, ErrorFrames)
                          or (isinstance(b.fault, BitCorruption) and b.fault.mode == "bus")]
        self._dup = [b for b in bound if isinstance(b.fault, Duplicate)]
        self._loss = [b for b in bound if isinstance(b.fault, (IidLoss, GilbertElliottLoss))]
        self._corrupt = [b for b in bound if isinstance(b.fault, BitCorruption)
                         and b.fault.mode == "receiver"]
        self._latency = [b for b in bound if isinstance(b.fault, Latency)]
        self._rx = self._loss + self._corrupt + self._latency
        self._last_release: dict[str, int] = {}  # receiver -> latest delayed release [ns]
        self._ordered_until: int = 0  # max of _last_release
        self._keep_order: bool = any(b.fault.keep_order for b in self._latency)  # type: ignore
        #: True if any fault can act on delivery (else the bus skips :meth:`route`)
        self.routes: bool = bool(self._rx)
        #: True if any fault can destroy a transmission attempt (ErrorFrames, bus corruption)
        self.attempts: bool = bool(self._tx_error)
        #: True if a Duplicate fault exists
        self.duplicates: bool = bool(self._dup)

    def attempt(self, t_ns: int, can_id: int, sender: str | None, total_bits: int) -> int:
        """Fate of a transmission attempt starting at ``t_ns``: -1 if it succeeds, else the
        number of frame bits sent before the error flag starts."""
        for b in self._tx_error:
            if not b.matches(t_ns, can_id, sender):
                continue
            f = b.fault
            if b.rng.random() < f.p:  # type: ignore[attr-defined]
                if isinstance(f, ErrorFrames):
                    return b.rng.randint(1, max(1, total_bits - CRC_ERROR_TAIL_BITS))
                return total_bits - CRC_ERROR_TAIL_BITS
        return -1

    def duplicate(self, t_ns: int, can_id: int, sender: str | None) -> bool:
        """True if the frame that just ended must be received a second time."""
        hit = False
        for b in self._dup:
            if b.matches(t_ns, can_id, sender) and b.rng.random() < b.fault.p:  # type: ignore
                hit = True
        return hit

    def route(self, t_ns: int, can_id: int, sender: str | None, data: bytes | bytearray,
              receivers: Sequence[str]) -> list[tuple[int, bytearray | None] | None] | None:
        """Delivery of one frame ended at ``t_ns`` to ``receivers`` (names, deterministic order).

        Returns None when no fault acts on this frame (deliver unchanged to all, now), else one
        entry per receiver: None = lost, or ``(release_ns, data)`` with ``data`` None for the
        unchanged payload or a corrupted copy.
        """
        active = [b for b in self._rx if b.matches(t_ns, can_id, sender)]
        last_release = self._last_release
        if not active:
            if self._ordered_until <= t_ns:
                return None
            return [(max(t_ns, last_release.get(r, 0)), None) for r in receivers]
        # whole-bus faults: one draw per frame, shared by every receiver in scope
        shared: list[Any] = []
        for b in active:
            kind = b.kind
            if b.per_receiver or kind == _LATENCY:
                shared.append(None)
            elif kind == _CORRUPT:
                f = b.fault
                shared.append(_corrupt_draw(b.rng, f.p, f.n_bits, len(data)))  # type: ignore
            else:
                shared.append(_loss_draw(b, None))
        keep_order = self._keep_order
        out: list[tuple[int, bytearray | None] | None] = []
        for r in receivers:
            lost = False
            payload: bytearray | None = None
            delay = 0
            for b, common in zip(active, shared, strict=True):
                if b.receivers is not None and r not in b.receivers:
                    continue
                kind = b.kind
                if kind == _LATENCY:
                    d = b.latency_ns
                    if b.jitter_ns:
                        d += int((2.0 * b.rng.random() - 1.0) * b.jitter_ns)
                    if d > 0:
                        delay += d
                elif kind == _CORRUPT:
                    flips = common
                    if flips is None:
                        f = b.fault
                        flips = _corrupt_draw(b.rng, f.p, f.n_bits, len(data))  # type: ignore
                    if flips:
                        payload = bytearray(data) if payload is None else payload
                        for bit in flips:
                            payload[bit >> 3] ^= 1 << (bit & 7)
                elif common if common is not None else _loss_draw(b, r):
                    lost = True
            if lost:
                out.append(None)
                continue
            release = t_ns + delay
            if keep_order:
                last = last_release.get(r, 0)
                if release < last:
                    release = last
                if release > t_ns:
                    last_release[r] = release
                    if release > self._ordered_until:
                        self._ordered_until = release
            out.append((release, payload))
        return out


def _corrupt_draw(rng: random.Random, p: float, n_bits: int, n_bytes: int) -> list[int]:
    if rng.random() >= p:
        return []
    return rng.sample(range(8 * n_bytes), min(n_bits, 8 * n_bytes))


def _loss_draw(b: _Bound, receiver: str | None) -> bool:
    f = b.fault
    rng = b.rng
    if isinstance(f, IidLoss):
        return rng.random() < f.p
    assert isinstance(f, GilbertElliottLoss)
    key = receiver if b.per_receiver else None
    bad = b.state.get(key, False)
    if bad:
        bad = rng.random() >= f.p_bad_to_good
    else:
        bad = rng.random() < f.p_good_to_bad
    b.state[key] = bad
    return rng.random() < (f.loss_bad if bad else f.loss_good)


class SensorFilter:
    """Applies the plan's StuckSensor and NoiseBurst faults to sensor readings (seeded)."""

    def __init__(self, faults: list[tuple[int, StuckSensor | NoiseBurst]], seed: int) -> None:
        self._faults = faults
        self._rng = {i: _stream(seed, i, "sensor") for i, _ in faults}
        self._held: dict[tuple[int, int, str], list[float]] = {}

    def apply(self, t_s: float, module: int, sensor: str, values: Iterable[float]
              ) -> Iterable[float]:
        """Reading ``values`` of sensor ``sensor`` (a name the caller chooses, e.g.
        ``"tip_position"``) of module ``module`` at time ``t_s`` [s] as the faulty sensor gives
        it: the input object itself when no fault acts, else a new list of floats."""
        out: list[float] | None = None
        for i, f in self._faults:
            if not f.start_s <= t_s < f.end_s:
                continue
            if f.module is not None and f.module != module:
                continue
            if f.sensor is not None and f.sensor != sensor:
                continue
            if isinstance(f, StuckSensor):
                key = (i, module, sensor)
                held = self._held.get(key)
                if held is None:
                    held = self._held[key] = [float(v) for v in (out or values)]
                out = list(held)
            else:
                gauss = self._rng[i].gauss
                out = [float(v) + gauss(0.0, f.sigma) for v in (out or values)]
        return values if out is None else out


@dataclass
class FaultPlan:
    """A list of faults and the master seed of their random streams (see module doc)."""

    faults: Sequence[Scope] = ()
    seed: int = 0
    _installed: set[int] = field(default_factory=set, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.seed, int):
            raise ValueError(f"seed: must be an int, got {self.seed!r}")
        self.faults = tuple(self.faults)
        for k, f in enumerate(self.faults):
            if not isinstance(f, Scope):
                raise ValueError(f"faults[{k}]: {f!r} is not a fault of hil_sim.faults")

    @classmethod
    def from_config(cls, entries: Sequence[Mapping[str, Any]], seed: int = 0,
                    where: str = "faults") -> FaultPlan:
        """A plan from a list of config tables (see :func:`fault_from_dict`)."""
        if not isinstance(entries, Sequence) or isinstance(entries, (str, bytes)):
            raise ValueError(f"{where}: must be a list of fault tables, got {entries!r}")
        return cls([fault_from_dict(e, f"{where}[{k}]") for k, e in enumerate(entries)], seed)

    def _of(self, kinds: tuple[type, ...]) -> list[tuple[int, Any]]:
        return [(i, f) for i, f in enumerate(self.faults) if isinstance(f, kinds)]

    def frame_faults(self, channel: str, stream: str | None = None, *,
                     live: bool = False) -> FrameFaults:
        """The per-frame engine for ``channel`` (faults whose ``channel`` is None or equal).
        ``stream`` names the random streams (default: the channel). ``live``: reject faults a
        live bus cannot do and node-name scopes a live bus cannot test (ValueError)."""
        bound = []
        for i, f in self._of(FRAME_FAULTS):
            if f.channel is not None and f.channel != channel:
                continue
            if live:
                if isinstance(f, ErrorFrames) or (isinstance(f, BitCorruption)
                                                  and f.mode == "bus"):
                    raise ValueError(f"faults[{i}]: {type(f).__name__} needs the simulated "
                                     "bus (error frames cannot be injected on a live bus)")
                if f.senders is not None:
                    raise ValueError(f"faults[{i}]: senders: a live bus does not know the "
                                     "sending node; scope the fault by ids instead")
            bound.append(_Bound(f, _stream(self.seed, i, stream or channel)))
        return FrameFaults(bound)

    def babblers(self, channel: str) -> list[Babbler]:
        """The Babbler faults acting on ``channel``."""
        return [f for _, f in self._of((Babbler,)) if f.channel in (None, channel)]

    def live_unsupported(self) -> list[str]:
        """Names of the faults in the plan that no live bus wrapper can inject."""
        return [f"faults[{i}]: {type(f).__name__}" for i, f in self._of(SIM_ONLY_FAULTS)]

    def install(self, sched: Scheduler) -> None:
        """Schedule every NodeDropout on ``sched`` (its nodes must exist). Once per scheduler."""
        if id(sched) in self._installed:
            return
        for i, f in self._of((NodeDropout,)):
            if f.node not in sched.nodes:
                raise ValueError(f"faults[{i}]: node: no node named {f.node!r} "
                                 f"(known: {sorted(sched.nodes)})")
        self._installed.add(id(sched))
        for _, f in self._of((NodeDropout,)):
            node = sched.nodes[f.node]
            sched.at(max(_to_ns(f.start_s), sched.now), node.set_down)
            if f.end_s != INF:
                sched.at(max(int(_to_ns(f.end_s)), sched.now), node.set_up)

    def sensor_filter(self) -> SensorFilter:
        """A seeded filter for sensor readings (StuckSensor, NoiseBurst)."""
        return SensorFilter(self._of((StuckSensor, NoiseBurst)), self.seed)

    def tracker_available(self, t_s: float) -> bool:
        """False inside any TrackerDropout window [s]."""
        return not any(f.active_at(t_s) for _, f in self._of((TrackerDropout,)))

    def node_dropouts(self) -> list[NodeDropout]:
        """The NodeDropout faults of the plan."""
        return [f for _, f in self._of((NodeDropout,))]
