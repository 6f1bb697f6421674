"""Static bus budget of a DBC configuration: loads, response times, and how far it scales.

The configuration is a DBC (:mod:`host.bus.dbc_spec`), a module count N (per-module frames of
modules
1..N plus every global frame), optional rate overrides (``{"kinematic": 200}`` or name globs),
and the bus bitrates. :func:`budget` gives the expected and worst-case load and the worst-case
response time of every periodic frame (:mod:`host.bus.schedulability`); the searches find the
largest
N and the largest kinematic rate [Hz] that keep every frame schedulable and the worst-case load
under a ceiling. Searches assume monotonicity (more modules or a faster rate never makes an
unschedulable set schedulable), which holds for these frame sets because adding frames or
shortening periods only adds interference; the answer is re-verified.

:func:`static_expected_load` is the number a co-simulation's measured load (the ``load.
measured_mean`` field of :func:`host.bus.log_analysis.analyse`) is compared with.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from fractions import Fraction

from host.bus import dbc_spec, schedulability
from host.bus.dbc_spec import BusSpec
from host.bus.schedulability import Bus, Verdict

#: upper end of the kinematic-rate search [Hz]
MAX_RATE_HZ: int = 10_000


@dataclass(frozen=True)
class Config:
    """One bus configuration. Rates in Hz, jitter in seconds, load ceiling a fraction of 1."""

    modules: int | None = None
    rates: Mapping[str, float] | None = None
    bitrate: float = 1_000_000
    data_bitrate: float | None = None
    jitter_s: float = 0.0
    load_ceiling: float = 0.8

    @property
    def bus(self) -> Bus:
        """The bitrates as a schedulability Bus."""
        return Bus(self.bitrate, self.data_bitrate)


def flows(spec: BusSpec, config: Config) -> list[schedulability.Flow]:
    """The periodic flows of this configuration (bit-rate switch as the DBC's CANFD_BRS)."""
    selected = dbc_spec.select_flows(spec, config.modules, config.rates)
    if not selected:
        raise ValueError(f"dbc: {spec.path} has no periodic frame (GenMsgCycleTime) to analyse")
    if config.jitter_s:
        jitter = Fraction(repr(float(config.jitter_s)))
        selected = [replace(f, jitter=jitter) for f in selected]
    return selected


def budget(spec: BusSpec, config: Config) -> Verdict:
    """Loads and response-time analysis of the configuration."""
    return schedulability.verdict(flows(spec, config), config.bus, config.load_ceiling)


def static_expected_load(
    spec: BusSpec, config: Config, frame_seconds: Mapping[int, float] | None = None
) -> float:
    """Expected load (fraction of 1) of the configuration, for comparison with a log.

    Each frame's time on the wire is its expectation with random payload bits, or, for the IDs
    in ``frame_seconds``, the given mean duration [s] (e.g. a report's ``mean_duration_s``): that
    isolates the rates from the payload-stuffing model, which is off by up to a few percent for
    payloads far from random (mostly-zero status frames).
    """
    selected = flows(spec, config)
    bus = config.bus
    seconds = dict(frame_seconds or {})
    total = Fraction(0)
    for flow in selected:
        if flow.can_id in seconds:
            c = Fraction(repr(float(seconds[flow.can_id])))
        else:
            c = schedulability.expected_transmission_time(flow, bus)
        total += c / schedulability.as_fraction(flow.period, f"{flow.name}.period")
    return float(total)


def _kinematic_config(config: Config, hz: int) -> Config:
    rates = dict(config.rates or {})
    rates[dbc_spec.KINEMATIC] = float(hz)
    return replace(config, rates=rates)


def largest_modules(spec: BusSpec, config: Config) -> int | None:
    """Largest N <= the DBC's module count that is schedulable under the ceiling (None: not 1)."""
    if spec.modules < 1:
        raise ValueError(f"dbc: {spec.path} has no per-module frames (names ending in _<i>)")
    return schedulability.largest_ok(
        lambda n: budget(spec, replace(config, modules=n)).ok, 1, spec.modules
    )


def largest_kinematic_rate(spec: BusSpec, config: Config, max_hz: int = MAX_RATE_HZ) -> int | None:
    """Largest integer kinematic rate [Hz] (frames with the DBC's shortest cycle time) that is
    schedulable under the ceiling with ``config.modules`` modules; None if not even 1 Hz."""
    return schedulability.largest_ok(
        lambda hz: budget(spec, _kinematic_config(config, hz)).ok, 1, max_hz
    )
