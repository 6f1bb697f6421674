"""The end-of-run summary of a closed loop: shape residuals, bus figures, per-node counts."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from hil_sim.closed_loop import LoopResult
from host.reference.kinematics import position
from host.reference.laws import BIPARTITE_W


def shape_residual(strategy: str, q: np.ndarray, p_ref: np.ndarray | None) -> float:
    """How far the shape is from its strategy's property [m] (0 = exact), on the local tip
    positions the laws act on (p_i = p(q_i), each in its module's base frame).

    consensus: max_i |p_i - mean p|; bipartite: max_i |p_{i+1} - w * p_i| with w = [1, -1, 1]
    (the mirror (k, phi) -> (-k, -phi)); formation: max_ij |(p_i - p_j) - (p_i,ref - p_j,ref)|.
    NaN when q is not finite (a plant that diverged, a history with no sample).
    """
    if not np.all(np.isfinite(q)):
        return math.nan
    p = position(q)
    if strategy == "formation":
        rel = p[:, None, :] - p[None, :, :]
        ref = p_ref[:, None, :] - p_ref[None, :, :]
        return float(np.linalg.norm(rel - ref, axis=-1).max())
    if strategy == "bipartite":
        if len(q) < 2:
            return 0.0
        return float(np.linalg.norm(p[1:] - BIPARTITE_W * p[:-1], axis=-1).max())
    return float(np.linalg.norm(p - p.mean(axis=0), axis=-1).max())


def summarize(result: LoopResult) -> dict[str, Any]:
    """JSON-ready summary (see docs/closed_loop.md for every field)."""
    cfg = result.config
    t1 = result.time_to(1e-3)
    # the arm as it is at the end (topology events change N: the records are NaN-padded)
    n_end = cfg.modules if result.modules is None else int(result.modules[-1])
    p_ref = cfg.p_ref
    for ev in cfg.events:
        if ev.p_ref is not None:
            p_ref = np.asarray(ev.p_ref, dtype=float)
    q_end, q_cmd_end = result.q[-1][:n_end], result.q_cmd[-1][:n_end]
    nodes = {}
    for name, stats in result.node_stats.items():
        entry = {"sent": stats["tx_frames"], "lost": stats["rx_lost"],
                 "corrupted": stats["rx_corrupted"]}
        entry.update(result.rx_counts.get(name, {}))
        nodes[name] = entry
    return {
        "modules": cfg.modules,
        "strategy": cfg.strategy,
        "graph": cfg.graph,
        "law": cfg.law,
        "firmware": cfg.firmware,
        "plant_kernel": result.plant_kernel,
        "target_m": list(cfg.target),
        "seed": cfg.seed,
        "duration_s": cfg.duration_s,
        "final_tip_m": result.tip.tolist(),
        "final_tip_error_m": result.final_error,
        "time_to_1mm_s": None if math.isinf(t1) else t1,
        "final_q": q_end.tolist(),
        "final_q_planned": q_cmd_end.tolist(),
        "shape_residual": _finite_or_none(shape_residual(cfg.strategy, q_end, p_ref)),
        "shape_residual_planned": _finite_or_none(
            shape_residual(cfg.strategy, q_cmd_end, p_ref)),
        "final_pressures_kpa": result.pressures_kpa[-1][:n_end].tolist(),
        "max_pressure_kpa": float(np.nanmax(result.pressures_kpa)),
        "min_pressure_kpa": float(np.nanmin(result.pressures_kpa)),
        "final_modules": n_end,
        "events": [{"t_s": t, "type": kind, "modules": n,
                    "back_below_1mm_s": _finite_or_none(back)}
                   for (t, kind, n), back in zip(result.events, result.settles_after_events(),
                                                 strict=True)],
        # one per event (softarm run: every dynamic period of the window; softarm launch: per
        # plant record, hil_sim/pressure_steps.py; null where no record fell in the window)
        "event_pressure_step_kpa": [_finite_or_none(step)
                                    for step in result.event_pressure_step_kpa],
        "bus_load": result.arm_stats["load"],
        "bus_frames": result.arm_stats["frames"],
        "bus_error_frames": result.arm_stats["error_frames"],
        "nodes": nodes,
        "realtime_factor": result.realtime_factor,
        "wall_s": result.wall_s,
    }


def _finite_or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _mm(value: float | None) -> str:
    return "n/a" if value is None else f"{value * 1e3:.4f}"


def table(summary: dict[str, Any]) -> str:
    """A human-readable summary table."""
    t1 = summary["time_to_1mm_s"]
    t1_text = f"{t1:.2f} s" if t1 is not None else "never"
    lines = [
        f"{summary['modules']} modules, {summary['strategy']}, {summary['law']} law, "
        f"{summary['graph']} graph, seed {summary['seed']}, {summary['firmware']} firmware, "
        f"{summary['plant_kernel']} plant",
        f"  final tip error     {summary['final_tip_error_m'] * 1e3:10.4f} mm",
        f"  time to 1 mm        {t1_text:>13}",
        f"  shape residual      {_mm(summary['shape_residual']):>10s} mm (measured), "
        f"{_mm(summary['shape_residual_planned'])} mm (planned)",
        f"  pressures           {summary['min_pressure_kpa']:.0f} .. "
        f"{summary['max_pressure_kpa']:.0f} kPa",
        f"  arm bus load        {summary['bus_load'] * 100:10.2f} %  "
        f"({summary['bus_frames']} frames)",
        f"  realtime factor     {summary['realtime_factor']:10.2f} x",
    ]
    steps = summary["event_pressure_step_kpa"]
    for k, ev in enumerate(summary["events"]):
        back = ev["back_below_1mm_s"]
        step = "" if steps[k] is None else f", largest pressure step {steps[k]:.1f} kPa"
        lines.append(f"  {ev['type']} at {ev['t_s']:.2f} s ({ev['modules']} modules): back below "
                     f"1 mm {'never' if back is None else f'after {back:.2f} s'}{step}")
    lines.append("  final q_i = [k 1/m, phi rad, s m]:")
    for i, q in enumerate(summary["final_q"], start=1):
        lines.append(f"    module {i:2d}: [{q[0]: .4f}, {q[1]: .4f}, {q[2]: .4f}]")
    lines.append("  node      sent   lost  rejected  accepted")
    for name, n in summary["nodes"].items():
        lines.append(f"  {name:9s} {n['sent']:6d} {n['lost']:6d} {n.get('rejected', 0):9d} "
                     f"{n.get('accepted', 0):9d}")
    return "\n".join(lines)
