"""Worst-case response times of periodic CAN frames (Davis, Burns, Bril, Lukkien 2007).

"Controller Area Network (CAN) schedulability analysis: refuted, revisited and revised",
Real-Time Systems 35(3), 2007, section 3 (exact analysis, no errors):

    C_m   = (g + 8 s_m + 13 + floor((g + 8 s_m - 1) / 4)) tau_bit      g = 34 (11-bit), 54 (29-bit)
    B_m   = max_{k in lp(m)} C_k                                        (0 for the lowest priority)
    t_m   = B_m + sum_{k in hep(m)} ceil((t_m + J_k) / T_k) C_k         level-m busy period
    Q_m   = ceil((t_m + J_m) / T_m)                                     instances in the busy period
    w_m(q) = B_m + q C_m + sum_{k in hp(m)} ceil((w_m(q) + J_k + tau_bit) / T_k) C_k
    R_m(q) = J_m + w_m(q) - q T_m + C_m,  R_m = max_{q < Q_m} R_m(q),  schedulable iff R_m <= D_m

Priority is the identifier (lower ID wins arbitration; 11-bit and 29-bit IDs compare by their
base-ID bits first, then IDE, which this module implements as the arbitration-field order).
C of CAN FD frames is the worst-case length of :mod:`host.bus.bitlen` with its two bitrate phases;
tau_bit is always the nominal (arbitration) bit time.

Inputs are exact rational seconds (:class:`fractions.Fraction`; floats via their repr); the
iterations run on integers scaled by the common denominator, so the ceilings of the worked
examples are exact. Results are returned as floats in seconds.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from fractions import Fraction

from host.bus import bitlen

Number = int | float | Fraction


def as_fraction(value: Number, name: str) -> Fraction:
    """Exact rational of a time or rate; floats via their shortest repr (0.01 -> 1/100)."""
    if isinstance(value, Fraction):
        return value
    if isinstance(value, int):
        return Fraction(value)
    if isinstance(value, float):
        return Fraction(repr(value))
    raise ValueError(f"{name}: not a number: {value!r}")


@dataclass(frozen=True)
class Flow:
    """One periodic (or sporadic, minimum inter-arrival) CAN frame stream.

    period, deadline, jitter in seconds; deadline None means deadline = period.
    """

    name: str
    can_id: int
    n_bytes: int
    period: Number
    deadline: Number | None = None
    jitter: Number = 0
    extended: bool = False
    fd: bool = False
    brs: bool = False
    sender: str = ""

    def __post_init__(self) -> None:
        if as_fraction(self.period, f"{self.name}.period") <= 0:
            raise ValueError(f"{self.name}.period: must be > 0 s, got {self.period!r}")
        if self.deadline is not None and as_fraction(self.deadline, f"{self.name}.deadline") <= 0:
            raise ValueError(f"{self.name}.deadline: must be > 0 s, got {self.deadline!r}")
        if as_fraction(self.jitter, f"{self.name}.jitter") < 0:
            raise ValueError(f"{self.name}.jitter: must be >= 0 s, got {self.jitter!r}")
        if self.fd:
            bitlen.fd_padded_length(self.n_bytes)
        elif not 0 <= self.n_bytes <= 8:
            raise ValueError(f"{self.name}.n_bytes: classic CAN carries 0..8, got {self.n_bytes}")

    @property
    def priority_key(self) -> tuple[int, int, int]:
        """Arbitration order: base-ID bits, then IDE (standard wins), then the ID extension."""
        if self.extended:
            return (self.can_id >> 18, 1, self.can_id & 0x3FFFF)
        return (self.can_id, 0, 0)


@dataclass(frozen=True)
class Bus:
    """Bitrates [bit/s]; data_bitrate only for CAN FD frames with bit-rate switch."""

    bitrate: Number
    data_bitrate: Number | None = None

    def __post_init__(self) -> None:
        if as_fraction(self.bitrate, "bitrate") <= 0:
            raise ValueError(f"bitrate: must be > 0 bit/s, got {self.bitrate!r}")
        if self.data_bitrate is not None and as_fraction(self.data_bitrate, "data_bitrate") <= 0:
            raise ValueError(f"data_bitrate: must be > 0 bit/s, got {self.data_bitrate!r}")

    @property
    def tau_bit(self) -> Fraction:
        """Nominal bit time [s]."""
        return 1 / as_fraction(self.bitrate, "bitrate")

    def seconds(self, length: bitlen.FrameLength) -> Fraction:
        """Exact duration [s] of a frame length at these bitrates."""
        return self.split_seconds(Fraction(length.nominal_bits), Fraction(length.data_bits))

    def split_seconds(self, nominal_bits: Fraction, data_bits: Fraction) -> Fraction:
        """Duration [s] of ``nominal_bits`` at the bitrate plus ``data_bits`` at the data rate."""
        t = nominal_bits * self.tau_bit
        if data_bits:
            if self.data_bitrate is None:
                raise ValueError("data_bitrate: required for CAN FD frames with bit-rate switch")
            t += data_bits / as_fraction(self.data_bitrate, "data_bitrate")
        return t


@dataclass(frozen=True)
class FlowResult:
    """Analysis result of one flow; times in seconds."""

    flow: Flow
    transmission_time: float  # C
    blocking: float  # B
    busy_period: float  # t (inf when the level-m utilisation is >= 1)
    instances: int  # Q (0 when the busy period is unbounded)
    response_time: float  # R (inf when unbounded)
    deadline: float  # D
    schedulable: bool


def transmission_time(flow: Flow, bus: Bus) -> Fraction:
    """Worst-case transmission time C [s] of a flow's frames (Davis et al. eq. 2 for classic)."""
    length = bitlen.worst_case_length(
        flow.n_bytes, extended=flow.extended, fd=flow.fd, brs=flow.brs
    )
    return bus.seconds(length)


def expected_transmission_time(flow: Flow, bus: Bus) -> Fraction:
    """Mean transmission time [s] with random payload bits (:func:`bitlen.expected_length`).

    SOF..BRS holds only identifier and control bits, so the nominal phase of an FD frame with
    bit-rate switch is exact and all the expected payload stuffing falls in the data phase.
    """
    mean_bits = Fraction(
        bitlen.expected_length(
            flow.can_id, flow.n_bytes, extended=flow.extended, fd=flow.fd, brs=flow.brs
        )
    )
    if not (flow.fd and flow.brs):
        return mean_bits * bus.tau_bit
    padded = bytes(bitlen.fd_padded_length(flow.n_bytes))
    nominal = bitlen.frame_length(
        flow.can_id, padded, extended=flow.extended, fd=True, brs=True
    ).nominal_bits
    return bus.split_seconds(Fraction(nominal), mean_bits - nominal)


def analyse(flows: Sequence[Flow], bus: Bus) -> list[FlowResult]:
    """Response-time analysis of every flow, in priority order (highest first).

    Exact: all times are scaled to integers on the common denominator of every C, T, J, D and
    tau_bit (same results as rational arithmetic, many times faster).
    """
    ordered = sorted(flows, key=lambda f: f.priority_key)
    keys = [f.priority_key for f in ordered]
    if len(set(keys)) != len(keys):
        dup = sorted({f.can_id for f, k in zip(ordered, keys, strict=True) if keys.count(k) > 1})
        raise ValueError(f"can_id: identifiers used by more than one flow: {[hex(i) for i in dup]}")
    cost_f = [transmission_time(f, bus) for f in ordered]
    period_f = [as_fraction(f.period, f"{f.name}.period") for f in ordered]
    jitter_f = [as_fraction(f.jitter, f"{f.name}.jitter") for f in ordered]
    deadline_f = [
        period_f[m] if f.deadline is None else as_fraction(f.deadline, f"{f.name}.deadline")
        for m, f in enumerate(ordered)
    ]
    every = [bus.tau_bit, *cost_f, *period_f, *jitter_f, *deadline_f]
    scale = math.lcm(*(x.denominator for x in every))
    tau = int(bus.tau_bit * scale)
    cost = [int(x * scale) for x in cost_f]
    period = [int(x * scale) for x in period_f]
    jitter = [int(x * scale) for x in jitter_f]
    results: list[FlowResult] = []
    utilisation = Fraction(0)
    for m, flow in enumerate(ordered):
        blocking = max(cost[m + 1 :], default=0)
        utilisation += cost_f[m] / period_f[m]  # of hep(m)
        if utilisation >= 1:
            results.append(
                FlowResult(
                    flow,
                    float(cost_f[m]),
                    blocking / scale,
                    math.inf,
                    0,
                    math.inf,
                    float(deadline_f[m]),
                    False,
                )
            )
            continue
        busy = cost[m]
        while True:
            nxt = blocking + sum(
                -(-(busy + jitter[k]) // period[k]) * cost[k] for k in range(m + 1)
            )
            if nxt == busy:
                break
            busy = nxt
        q_count = -(-(busy + jitter[m]) // period[m])
        worst = 0
        for q in range(q_count):
            own = blocking + q * cost[m]
            w = own
            while True:
                nxt = own + sum(-(-(w + jitter[k] + tau) // period[k]) * cost[k] for k in range(m))
                if nxt == w:
                    break
                w = nxt
            worst = max(worst, jitter[m] + w - q * period[m] + cost[m])
        results.append(
            FlowResult(
                flow,
                float(cost_f[m]),
                blocking / scale,
                busy / scale,
                q_count,
                worst / scale,
                float(deadline_f[m]),
                Fraction(worst, scale) <= deadline_f[m],
            )
        )
    return results


def worst_case_load(flows: Sequence[Flow], bus: Bus) -> float:
    """Bus utilisation with every frame at its worst-case length: sum C / T (fraction of 1)."""
    return float(sum(transmission_time(f, bus) / as_fraction(f.period, "period") for f in flows))


def expected_load(flows: Sequence[Flow], bus: Bus) -> float:
    """Bus utilisation with the expected stuffing of random payloads (fraction of 1).

    This is the static expectation a measured load (:mod:`host.bus.log_analysis`) is compared with.
    """
    return float(
        sum(expected_transmission_time(f, bus) / as_fraction(f.period, "period") for f in flows)
    )


@dataclass(frozen=True)
class Verdict:
    """Schedulability of one configuration under a load ceiling."""

    results: list[FlowResult]
    worst_case_load: float
    expected_load: float
    load_ceiling: float

    @property
    def ok(self) -> bool:
        """All flows meet their deadlines and the worst-case load is within the ceiling."""
        return self.worst_case_load <= self.load_ceiling and all(
            r.schedulable for r in self.results
        )


def verdict(flows: Sequence[Flow], bus: Bus, load_ceiling: float = 1.0) -> Verdict:
    """Analyse ``flows`` and their loads against ``load_ceiling`` (fraction of 1)."""
    if not 0 < load_ceiling <= 1:
        raise ValueError(f"load_ceiling: must be in (0, 1], got {load_ceiling!r}")
    return Verdict(
        analyse(flows, bus), worst_case_load(flows, bus), expected_load(flows, bus), load_ceiling
    )


def largest_ok(check: Callable[[int], bool], low: int, high: int) -> int | None:
    """Largest integer x in [low, high] with check(x) true, assuming check is monotone
    (true up to some x, false above); None when check(low) is false."""
    if low > high or not check(low):
        return None
    if check(high):
        return high
    good, bad = low, high
    while bad - good > 1:
        mid = (good + bad) // 2
        if check(mid):
            good = mid
        else:
            bad = mid
    return good
