"""What a run's settings may be: type, range and meaning of every [run] field, checked before
anything runs or is written.

Every value comes from somewhere: a scenario file (``paper_3_consensus.toml:run.loss``), a
command-line option (``--loss``) or the default (``run.loss (default)``). The checks name that
source, so the user knows what to change. :func:`check_run` checks one [run] table field by
field, then the fields against each other; :func:`check_reachable` checks that the target is
within reach of the arm's shape family; :func:`check_faults` that every fault names a part of
this arm and acts within the run.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from firmware import frames
from firmware.commands import GRAPH_NAMES, LAW_NAMES, STRATEGY_NAMES
from firmware.node import DYNAMIC_LAWS
from hil_sim.closed_loop import CHANNELS, FAULTY_SENSORS
from hil_sim.faults import Babbler, Latency, NodeDropout, NoiseBurst, Scope, StuckSensor
from hil_sim.firmwares import FIRMWARES
from host.nodes.commander import TARGET_LIMIT_M
from host.plant.kernels import KERNELS

#: longest simulated run [s] (an hour of arm time takes over an hour here)
MAX_DURATION_S: float = 3600.0
#: largest added latency [ms]: beyond it no receive timeout of the arm is ever met
MAX_LATENCY_MS: float = 1000.0
#: the arm buses' bitrates [bit/s]
BITRATES: tuple[int, ...] = (125_000, 250_000, 500_000, 1_000_000)
#: a target is in reach when the strategy's shape family gets the tip this near [m]
REACH_TOLERANCE_M: float = 1e-3
#: the seed range of numpy's generators
MAX_SEED: int = 2**32 - 1


@dataclass(frozen=True)
class Number:
    """A number in [low, high] (``integer``: an int; ``open_high``: high excluded)."""

    low: float
    high: float
    integer: bool = False
    open_high: bool = False
    unit: str = ""

    def check(self, value: Any, source: str) -> None:
        """ValueError naming ``source`` unless ``value`` is such a number."""
        kind = "an integer" if self.integer else "a number"
        wanted = int if self.integer else (int, float)
        if isinstance(value, bool) or not isinstance(value, wanted):
            raise ValueError(f"{source}: must be {kind}, got {value!r}")
        if not math.isfinite(value):
            raise ValueError(f"{source}: must be finite, got {value!r}")
        above = value >= self.high if self.open_high else value > self.high
        if value < self.low or above:
            close = ")" if self.open_high else "]"
            unit = f" {self.unit}" if self.unit else ""
            low, high = (f"{self.low:d}", f"{self.high:d}") if self.integer else (
                f"{self.low:g}", f"{self.high:g}")
            raise ValueError(f"{source}: must be in [{low}, {high}{close}{unit}, got {value!r}")


@dataclass(frozen=True)
class Choice:
    """One of ``names``."""

    names: tuple[Any, ...]

    def check(self, value: Any, source: str) -> None:
        """ValueError naming ``source`` unless ``value`` is one of the names."""
        if isinstance(value, bool) or value not in self.names:
            raise ValueError(f"{source}: must be one of {', '.join(map(str, self.names))}, "
                             f"got {value!r}")


@dataclass(frozen=True)
class Flag:
    """true or false."""

    def check(self, value: Any, source: str) -> None:
        """ValueError naming ``source`` unless ``value`` is a bool."""
        if not isinstance(value, bool):
            raise ValueError(f"{source}: must be true or false, got {value!r}")


@dataclass(frozen=True)
class Vector3:
    """Three finite numbers within +-``limit``."""

    limit: float
    unit: str

    def check(self, value: Any, source: str) -> None:
        """ValueError naming ``source`` unless ``value`` is three such numbers."""
        if (not isinstance(value, (list, tuple)) or len(value) != 3
                or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)):
            raise ValueError(f"{source}: must be three numbers x, y, z [{self.unit}], "
                             f"got {value!r}")
        if not all(math.isfinite(v) and abs(v) < self.limit for v in value):
            raise ValueError(f"{source}: must be three finite numbers within +-{self.limit:g} "
                             f"{self.unit}, got {value!r}")


def _ms(high: float) -> Number:
    return Number(1, high, integer=True, unit="ms")


#: every [run] field of a scenario and what it may be
RUN_FIELDS: dict[str, Number | Choice | Flag | Vector3] = {
    "modules": Number(1, frames.MAX_MODULES, integer=True),
    "strategy": Choice(STRATEGY_NAMES),
    "graph": Choice(GRAPH_NAMES),
    "law": Choice(LAW_NAMES),
    "firmware": Choice(FIRMWARES),
    "plant_kernel": Choice(KERNELS),
    "target": Vector3(TARGET_LIMIT_M, "m"),
    "duration_s": Number(1e-3, MAX_DURATION_S, unit="s"),
    "seed": Number(0, MAX_SEED, integer=True),
    "bitrate": Choice(BITRATES),
    "fd": Flag(),
    "data_bitrate": Number(500_000, 8_000_000, integer=True, unit="bit/s"),
    "kinematic_period_ms": _ms(1000),
    "dynamic_period_ms": _ms(100),
    "status_period_ms": _ms(10_000),
    "tracker_period_ms": _ms(1000),
    "host_period_ms": _ms(10_000),
    "plant_dt_ms": _ms(100),
    "record_period_ms": _ms(1000),
    "start_delay_s": Number(0, MAX_DURATION_S, unit="s"),
    "loss": Number(0, 1, open_high=True),
    "latency_ms": Number(0, MAX_LATENCY_MS, unit="ms"),
    "jitter_ms": Number(0, MAX_LATENCY_MS, unit="ms"),
    "clock_drift_ppm": Number(0, 10_000, unit="ppm"),
    "clock_jitter_us": Number(0, 10_000, unit="us"),
    "gravity": Choice(("hanging", "upright", "none")),
    "dynamic_law": Choice(DYNAMIC_LAWS),
}


#: a Latency fault's delay [s] (as MAX_LATENCY_MS) and a NoiseBurst's sigma [m]
LATENCY_S = Number(0, MAX_LATENCY_MS / 1e3, unit="s")
SIGMA_M = Number(0, 1, unit="m")


def check_run(run: Mapping[str, Any], source: Mapping[str, str]) -> None:
    """Check every field of a [run] table (with its defaults filled in), then the fields
    against each other; ``source[key]`` names where the value came from."""
    for key, rule in RUN_FIELDS.items():
        if key in run and not (key == "data_bitrate" and run[key] is None):
            rule.check(run[key], source[key])
    if run["jitter_ms"] > run["latency_ms"]:
        raise ValueError(f"{source['jitter_ms']}: must be <= the latency "
                         f"({run['latency_ms']:g} ms, {source['latency_ms']}), "
                         f"got {run['jitter_ms']!r}")
    if run["start_delay_s"] >= run["duration_s"]:
        raise ValueError(f"{source['start_delay_s']}: the host starts the arm at "
                         f"{run['start_delay_s']:g} s, not before the run ends "
                         f"({run['duration_s']:g} s, {source['duration_s']})")
    if run["latency_ms"] >= 1e3 * run["duration_s"]:
        raise ValueError(f"{source['latency_ms']}: no frame arrives within the run "
                         f"({run['duration_s']:g} s, {source['duration_s']})")
    if run["dynamic_period_ms"] > run["kinematic_period_ms"]:
        raise ValueError(f"{source['dynamic_period_ms']}: must be <= the kinematic period "
                         f"({run['kinematic_period_ms']} ms, {source['kinematic_period_ms']})")
    if run["fd"] and run.get("data_bitrate") is None:
        raise ValueError(f"{source['fd']}: a CAN FD run needs a data_bitrate")


def check_reachable(run: Mapping[str, Any], source: Mapping[str, str]) -> None:
    """ValueError unless the strategy's shape family (within the laws' limits) brings the tip
    within REACH_TOLERANCE_M of the target (Consensus and Bipartite), or, for a Formation (whose
    drawn reference is checked where it is drawn), unless the target lies within N s_max of the
    base."""
    from host.reference.laws import default_config, plan_leader

    n, target = run["modules"], np.asarray(run["target"], dtype=float)
    cfg = default_config(run["strategy"])
    if run["strategy"] == "formation":  # its reference is checked where it is drawn or given
        longest = n * cfg.s_max
        if np.linalg.norm(target) > longest:
            raise ValueError(
                f"{source['target']}: {tuple(float(v) for v in target)} m is out of reach of "
                f"{n} module(s) ({source['modules']}): further than {longest:.3f} m from the "
                "base")
        return
    start = np.array([1e-4, 0.0, cfg.module_length])
    _, miss = plan_leader(cfg, n, target, start, good_enough=REACH_TOLERANCE_M)
    if miss > REACH_TOLERANCE_M:
        raise ValueError(
            f"{source['target']}: {tuple(float(v) for v in target)} m is out of reach of "
            f"{n} module(s) ({source['modules']}) in a {run['strategy']} shape: the nearest "
            f"tip is {miss * 1e3:.0f} mm away")


def check_faults(faults: list[Scope], run: Mapping[str, Any], where: str) -> None:
    """Every fault names a part of this arm and starts before the run ends."""
    n = run["modules"]
    arm_nodes = {frames.module_node(i) for i in range(1, n + 1)} | {
        frames.TRACKER, frames.HOST, frames.PLANT}
    nodes = arm_nodes | {f.node for f in faults if isinstance(f, Babbler)}
    for i, fault in enumerate(faults):
        at = f"{where}:faults[{i}]"
        if fault.channel is not None and fault.channel not in CHANNELS:
            raise ValueError(f"{at}.channel: must be one of {', '.join(CHANNELS)}, "
                             f"got {fault.channel!r}")
        if isinstance(fault, Babbler):
            if fault.channel != "arm":
                raise ValueError(f"{at}.channel: a Babbler needs the arbitrated arm bus: "
                                 f"give channel = \"arm\", got {fault.channel!r}")
            if fault.node in arm_nodes:
                raise ValueError(f"{at}.node: {fault.node!r} is a node of this arm: a babbler "
                                 "needs a name of its own")
        if isinstance(fault, Latency):
            LATENCY_S.check(fault.latency_s, f"{at}.latency_s")
        if isinstance(fault, (StuckSensor, NoiseBurst)) and fault.sensor is not None \
                and fault.sensor not in FAULTY_SENSORS:
            raise ValueError(f"{at}.sensor: must be one of {', '.join(FAULTY_SENSORS)}, "
                             f"got {fault.sensor!r}")
        if isinstance(fault, NoiseBurst):
            SIGMA_M.check(fault.sigma, f"{at}.sigma")
        if fault.start_s >= run["duration_s"]:
            raise ValueError(f"{at}.start_s: {fault.start_s:g} s is not before the run ends "
                             f"({run['duration_s']:g} s)")
        if isinstance(fault, (StuckSensor, NoiseBurst)) and fault.module is not None:
            if not (isinstance(fault.module, int) and 1 <= fault.module <= n):
                raise ValueError(f"{at}.module: must be in 1..{n}, got {fault.module!r}")
        if isinstance(fault, NodeDropout) and fault.node not in nodes:
            raise ValueError(f"{at}.node: {fault.node!r} is not a node of this arm "
                             f"({', '.join(sorted(nodes))})")
        for name in ("senders", "receivers"):
            names = getattr(fault, name)
            unknown = sorted(set(names) - nodes) if names is not None else []
            if unknown:
                raise ValueError(f"{at}.{name}: {unknown} are not nodes of this arm")
