"""Scenario files (TOML, scenarios/*.toml) -> LoopConfig, with errors that name the field.

A scenario file has a [run] table (any LoopConfig field: modules, strategy, graph, law,
target, duration_s, seed, bitrate, loss, latency_ms, jitter_ms, gravity, periods ...), an
optional [formation] table (p_ref = [[x, y, z], ...] per module, or seed = K to draw a
feasible reference shape for the target), optional [agent] and [dynamic] tables (firmware
gains, passed to firmware.agent.AgentConfig / firmware.dynamic_control.DynamicConfig), and
[[faults]] entries (hil_sim.faults vocabulary, e.g. {type = "NodeDropout", node =
"MODULE_02", start_s = 5.0, end_s = 6.0}).
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from hil_sim.closed_loop import LoopConfig
from hil_sim.faults import FaultPlan

_RUN_FIELDS = {f.name for f in dataclasses.fields(LoopConfig)} - {
    "p_ref", "faults", "agent", "dynamic", "sensors"}
_TABLES = {"run", "formation", "agent", "dynamic", "faults", "description"}


def load_scenario(path: str | Path) -> tuple[LoopConfig, dict[str, Any]]:
    """Read a scenario file; returns the config and the raw tables (for the summary)."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise ValueError(f"scenario: no such file {str(p)!r}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"scenario {p.name}: not valid TOML: {exc}") from None
    return config_from_tables(data, p.name), data


def config_from_tables(data: dict[str, Any], name: str = "scenario",
                       overrides: dict[str, Any] | None = None) -> LoopConfig:
    """Build and check a LoopConfig from parsed TOML tables plus command-line overrides."""
    unknown = set(data) - _TABLES
    if unknown:
        raise ValueError(f"{name}: unknown table(s) {sorted(unknown)}; expected {sorted(_TABLES)}")
    run = dict(data.get("run", {}))
    run.update({k: v for k, v in (overrides or {}).items() if v is not None})
    bad = set(run) - _RUN_FIELDS
    if bad:
        raise ValueError(f"{name}: [run] has unknown field(s) {sorted(bad)}")
    if "target" in run:
        run["target"] = vector3(run["target"], f"{name}: run.target")
    for key in ("agent", "dynamic"):
        if not isinstance(data.get(key, {}), dict):
            raise ValueError(f"{name}: [{key}] must be a table")
    cfg = LoopConfig(**run, agent=dict(data.get("agent", {})),
                     dynamic=dict(data.get("dynamic", {})))
    faults = data.get("faults", [])
    if not isinstance(faults, list):
        raise ValueError(f"{name}: faults must be an array of tables [[faults]]")
    cfg.faults = list(FaultPlan.from_config(faults, seed=cfg.seed).faults) if faults else []
    formation = data.get("formation", {})
    if cfg.strategy == "formation":
        cfg.p_ref = _formation_reference(formation, cfg, name)
    cfg.check()
    _check_firmware_options(cfg, name)
    return cfg


def vector3(value: Any, field: str) -> tuple[float, float, float]:
    """Three finite floats x, y, z from a sequence or a "x,y,z" string; ValueError naming
    ``field`` otherwise."""
    if isinstance(value, str):
        value = value.split(",")
    try:
        vec = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{field}: expected three numbers x, y, z, got {value!r}") from None
    if len(vec) != 3 or not all(np.isfinite(vec)):
        raise ValueError(f"{field}: expected three finite numbers x, y, z, got {value!r}")
    return vec  # type: ignore[return-value]


def _formation_reference(table: dict[str, Any], cfg: LoopConfig, name: str) -> np.ndarray:
    from host.reference.shapes import formation_for_target

    if "p_ref" in table:
        p = np.asarray(table["p_ref"], dtype=float)
        if p.shape != (cfg.modules, 3) or not np.all(np.isfinite(p)):
            raise ValueError(f"{name}: formation.p_ref must be {cfg.modules} rows of x, y, z")
        return p
    seed = table.get("seed", cfg.seed)
    if not isinstance(seed, int):
        raise ValueError(f"{name}: formation.seed must be an integer, got {seed!r}")
    return formation_for_target(np.asarray(cfg.target), cfg.modules,
                                np.random.default_rng(seed)).p_ref


def _check_firmware_options(cfg: LoopConfig, name: str) -> None:
    """Build one node configuration so bad [agent] / [dynamic] fields fail before the run."""
    from firmware.node import NodeConfig

    try:
        NodeConfig(modules=cfg.modules, index=cfg.modules, agent=dict(cfg.agent, law=cfg.law),
                   dynamic=dict(cfg.dynamic, rate_hz=1000.0 / cfg.dynamic_period_ms))
    except TypeError as exc:
        raise ValueError(f"{name}: [agent]/[dynamic]: {exc}") from None
