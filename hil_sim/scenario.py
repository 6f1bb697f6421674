"""Scenario files (TOML, scenarios/*.toml) -> LoopConfig, with errors that name the field.

A scenario file has a [run] table (any LoopConfig field: modules, strategy, graph, law,
target, duration_s, seed, bitrate, loss, latency_ms, jitter_ms, gravity, periods, firmware =
"python" or "c", dynamic_law = "eq14" or "gravity" ...), an optional [formation] table
(p_ref = [[x, y, z], ...] per module, or seed = K to draw a feasible reference shape for the
target; with held = true one the hanging plant holds within the chamber limits), optional
[agent] and [dynamic] tables (firmware gains, passed to firmware.agent.AgentConfig /
firmware.dynamic_control.DynamicConfig), and [[faults]] entries (hil_sim.faults vocabulary,
e.g. {type = "NodeDropout", node = "MODULE_02", start_s = 5.0, end_s = 6.0}), and [[events]]
entries, the arm's topology events in time order (hil_sim.closed_loop.TopologyEvent; either
firmware): {type = "add_module", t_s = 20.0}, {type = "remove_module", t_s = 40.0},
{type = "replace_module", t_s = 30.0, module = 2, swap_s = 0.5}; a Formation's add or remove
also gives the references of the arm after it, p_ref = [[x, y, z], ...] or seed = K (drawn
feasible for the target, as [formation] seed, and held).
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from hil_sim.closed_loop import EVENT_KINDS, LoopConfig, TopologyEvent
from hil_sim.faults import FaultPlan
from hil_sim.run_schema import MAX_SEED, check_faults, check_reachable, check_run

_RUN_FIELDS = {f.name for f in dataclasses.fields(LoopConfig)} - {
    "p_ref", "faults", "agent", "dynamic", "sensors", "events"}
_TABLES = {"run", "formation", "agent", "dynamic", "faults", "events", "description"}
_EVENT_FIELDS = {"type", "t_s", "module", "swap_s", "p_ref", "seed", "held"}
#: a [formation] table's (or a Formation event's) reference fields
_REFERENCE_FIELDS = ("p_ref", "seed", "held")


def load_scenario(path: str | Path) -> tuple[LoopConfig, dict[str, Any]]:
    """Read a scenario file; returns the config and the raw tables (for the summary)."""
    p = Path(path)
    data = read_scenario(p)
    return config_from_tables(data, p.name), data


def read_scenario(path: Path) -> dict[str, Any]:
    """The tables of a scenario file; ValueError naming the file if it cannot be read, is not
    UTF-8 TOML, or has no [run] table."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ValueError(f"scenario: no such file {str(path)!r}") from None
    except IsADirectoryError:
        raise ValueError(f"scenario: {str(path)!r} is a folder, not a scenario file") from None
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path.name}: not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise ValueError(f"scenario: cannot read {str(path)!r}: {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path.name}: not valid TOML: {exc}") from None
    if "run" not in data:
        raise ValueError(f"{path.name}: no [run] table (an empty scenario runs nothing; "
                         "give at least [run] modules, strategy and target)")
    return data


def config_from_tables(data: dict[str, Any], name: str = "scenario",
                       overrides: dict[str, Any] | None = None,
                       options: dict[str, str] | None = None) -> LoopConfig:
    """Build and check a LoopConfig from parsed TOML tables plus command-line overrides.

    ``options`` names the command-line option of each override (default ``--key``); every
    error names the source of the value it is about: ``NAME:run.key``, the option, or
    ``run.key (default)``.
    """
    unknown = set(data) - _TABLES
    if unknown:
        raise ValueError(f"{name}: unknown table(s) {sorted(unknown)}; expected {sorted(_TABLES)}")
    if not isinstance(data.get("run", {}), dict):
        raise ValueError(f"{name}:run: must be a table [run], got {data['run']!r}")
    file_run = dict(data.get("run", {}))
    bad = set(file_run) - _RUN_FIELDS
    if bad:
        raise ValueError(f"{name}: [run] has unknown field(s) {sorted(bad)}")
    given = {k: v for k, v in (overrides or {}).items() if v is not None}
    defaults = LoopConfig()
    run = {key: getattr(defaults, key) for key in _RUN_FIELDS} | file_run | given
    source = {key: f"run.{key} (default)" for key in _RUN_FIELDS}
    source |= {key: f"{name}:run.{key}" for key in file_run}
    source |= {key: (options or {}).get(key, "--" + key.replace("_", "-")) for key in given}
    run["target"] = vector3(run["target"], source["target"])
    check_run(run, source)
    for key in ("agent", "dynamic", "formation"):
        if not isinstance(data.get(key, {}), dict):
            raise ValueError(f"{name}:{key}: must be a table [{key}]")
    cfg = LoopConfig(**run, agent=dict(data.get("agent", {})),
                     dynamic=dict(data.get("dynamic", {})))
    faults = data.get("faults", [])
    if not isinstance(faults, list):
        raise ValueError(f"{name}:faults: must be an array of tables [[faults]]")
    try:
        cfg.faults = list(FaultPlan.from_config(faults, seed=cfg.seed).faults) if faults else []
    except ValueError as exc:
        raise ValueError(f"{name}:{exc}") from None
    check_faults(cfg.faults, run, name)
    check_reachable(run, source)
    if cfg.strategy == "formation":
        cfg.p_ref = _formation_reference(data.get("formation", {}), cfg, name, source)
    cfg.events = _events(data.get("events", []), cfg, name, source)
    try:
        cfg.check()
    except ValueError as exc:
        if str(exc).startswith(("events[", "events:")):
            raise ValueError(f"{name}:{exc}") from None
        raise
    _check_firmware_options(cfg, name)
    return cfg


def _events(entries: Any, cfg: LoopConfig, name: str,
            source: dict[str, str]) -> list[TopologyEvent]:
    """The [[events]] entries as TopologyEvents (their order and ranges are checked by
    LoopConfig.check); a Formation's add or remove gets its references (p_ref or seed)."""
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise ValueError(f"{name}:events: must be an array of tables [[events]]")
    out: list[TopologyEvent] = []
    n = cfg.modules
    for k, entry in enumerate(entries):
        at = f"{name}:events[{k}]"
        unknown = set(entry) - _EVENT_FIELDS
        if unknown:
            raise ValueError(f"{at}: unknown field(s) {sorted(unknown)}; expected "
                             f"{sorted(_EVENT_FIELDS)}")
        kind = entry.get("type")
        if kind not in EVENT_KINDS:
            raise ValueError(f"{at}.type: must be one of {', '.join(EVENT_KINDS)}, "
                             f"got {kind!r}")
        if "t_s" not in entry:
            raise ValueError(f"{at}.t_s: missing (the event's time [s])")
        n += {"add_module": 1, "remove_module": -1}.get(kind, 0)
        p_ref = None
        if cfg.strategy == "formation" and kind != "replace_module" and 1 <= n:
            after = dataclasses.replace(cfg, modules=n, events=[])
            p_ref = _formation_reference({key: entry[key] for key in _REFERENCE_FIELDS
                                          if key in entry}, after, f"{name}:events[{k}]",
                                         dict(source, modules=f"{at} ({n} modules)"))
        elif any(key in entry for key in _REFERENCE_FIELDS):
            raise ValueError(f"{at}: p_ref, seed and held belong to a Formation's add_module "
                             "or remove_module")
        out.append(TopologyEvent(kind=kind, t_s=entry["t_s"], module=entry.get("module"),
                                 swap_s=entry.get("swap_s", 0.5), p_ref=p_ref))
    return out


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


def _formation_reference(table: dict[str, Any], cfg: LoopConfig, name: str,
                         source: dict[str, str]) -> np.ndarray:
    """The formation's reference local tips (N, 3) [m]: given (formation.p_ref), or drawn for
    the target (formation.seed): within the laws' limits (host.reference.shapes
    .formation_for_target), or with held = true a shape the hanging plant holds 0.5 MPa inside
    the chamber limits (host.plant.feasibility.feasible_formations)."""
    from host.reference.laws import default_config
    from host.reference.shapes import formation_for_target

    unknown = set(table) - set(_REFERENCE_FIELDS)
    if unknown:
        raise ValueError(f"{name}:formation: unknown field(s) {sorted(unknown)}; expected p_ref "
                         "or seed (and held)")
    held = table.get("held", False)
    if not isinstance(held, bool):
        raise ValueError(f"{name}:formation.held: must be true or false, got {held!r}")
    if held and "p_ref" in table:
        raise ValueError(f"{name}:formation.held: draws the references; p_ref gives them "
                         "(one or the other)")
    if held and cfg.gravity != "hanging":
        raise ValueError(f"{name}:formation.held: the references are checked on the hanging "
                         f"plant; this run's gravity is {cfg.gravity!r}")
    if "p_ref" in table:
        try:
            p = np.asarray(table["p_ref"], dtype=float)
        except (TypeError, ValueError):
            p = np.zeros(0)
        if p.shape != (cfg.modules, 3) or not np.all(np.isfinite(p)):
            raise ValueError(f"{name}:formation.p_ref: must be {cfg.modules} rows of finite "
                             f"x, y, z [m]")
        s_max = default_config("formation").s_max
        for i, row in enumerate(p):
            if np.linalg.norm(row) > s_max:
                raise ValueError(f"{name}:formation.p_ref[{i}]: {tuple(map(float, row))} m is "
                                 f"further than a module reaches ({s_max:.4f} m)")
        return p
    seed = table.get("seed", cfg.seed)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
        raise ValueError(f"{name}:formation.seed: must be an integer in 0..{MAX_SEED}, "
                         f"got {seed!r}")
    try:
        if held:
            from host.plant.feasibility import feasible_formations
            drawn, _ = feasible_formations(cfg.target, cfg.modules, 1, seed)
            return drawn[0].p_ref
        return formation_for_target(np.asarray(cfg.target), cfg.modules,
                                    np.random.default_rng(seed)).p_ref
    except ValueError:
        raise ValueError(f"{source['target']}: {cfg.target} m is out of reach of "
                         f"{cfg.modules} module(s) ({source['modules']}): no feasible "
                         "formation found") from None


def _check_firmware_options(cfg: LoopConfig, name: str) -> None:
    """Build one node configuration so bad [agent] / [dynamic] fields fail before the run."""
    from firmware.node import NodeConfig

    try:
        NodeConfig(modules=cfg.modules, index=cfg.modules, agent=dict(cfg.agent, law=cfg.law),
                   dynamic=dict(cfg.dynamic, rate_hz=1000.0 / cfg.dynamic_period_ms),
                   dynamic_law=cfg.dynamic_law, mounting=cfg.gravity)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: [agent]/[dynamic]: {exc}") from None
