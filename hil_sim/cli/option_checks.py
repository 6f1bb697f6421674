"""Range checks of the command lines' numeric options, before anything runs.

Each command names its options and their rules (hil_sim.run_schema.Number: type, finite,
[low, high], unit); a bad value stops with one line naming ``--option``.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping

from hil_sim.run_schema import MAX_DURATION_S, MAX_LATENCY_MS, MAX_SEED, Number

#: the modules' loop rates and timeouts (softarm node, launch, calibrate)
RATES: dict[str, Number] = {
    "kinematic_hz": Number(1, 1000, unit="Hz"),
    "dynamic_hz": Number(1, 10_000, unit="Hz"),
    "plant_dt_ms": Number(0.01, 100, unit="ms"),
    "timeout_cycles": Number(1, 100, integer=True),
}
DURATION = Number(1e-3, MAX_DURATION_S, unit="s")
SEED = Number(0, MAX_SEED, integer=True)
LATENCY_MS = Number(0, MAX_LATENCY_MS, unit="ms")
BITRATE = Number(1_000, 100_000_000, unit="bit/s")


def check_options(args: argparse.Namespace, rules: Mapping[str, Number]) -> None:
    """ValueError naming ``--option`` for the first given option that breaks its rule."""
    for dest, rule in rules.items():
        value = getattr(args, dest, None)
        if value is not None:
            rule.check(value, "--" + dest.replace("_", "-"))
