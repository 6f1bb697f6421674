"""The end-of-run summary of a closed loop: shape residuals, bus figures, per-node counts."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from hil_sim.closed_loop import LoopResult
from host.reference import position

MIRROR = np.array([-1.0, -1.0, 1.0])


def shape_residual(strategy: str, q: np.ndarray, p_ref: np.ndarray | None) -> float:
    """How far the shape is from its strategy's property (0 = exact).

    consensus: max |q_i - q_j| / max |q| per component; bipartite: the same for q_{i+1} against
    the mirror (-k, -phi, s) of q_i; formation: max |(p_i - p_j) - (p_i,ref - p_j,ref)| [m].
    """
    if strategy == "formation":
        p = position(q)
        rel = p[:, None, :] - p[None, :, :]
        ref = p_ref[:, None, :] - p_ref[None, :, :]
        return float(np.abs(rel - ref).max())
    scale = np.maximum(np.abs(q).max(axis=0), 1e-9)
    if strategy == "bipartite":
        if len(q) < 2:
            return 0.0
        return float((np.abs(q[1:] * MIRROR - q[:-1]) / scale).max())
    return float((np.abs(q - q.mean(axis=0)) / scale).max())


def summarize(result: LoopResult) -> dict[str, Any]:
    """JSON-ready summary (see docs/closed_loop.md for every field)."""
    cfg = result.config
    t1 = result.time_to(1e-3)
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
        "target_m": list(cfg.target),
        "seed": cfg.seed,
        "duration_s": cfg.duration_s,
        "final_tip_m": result.tip.tolist(),
        "final_tip_error_m": result.final_error,
        "time_to_1mm_s": None if math.isinf(t1) else t1,
        "final_q": result.q[-1].tolist(),
        "final_q_planned": result.q_cmd[-1].tolist(),
        "shape_residual": shape_residual(cfg.strategy, result.q[-1], cfg.p_ref),
        "shape_residual_planned": shape_residual(cfg.strategy, result.q_cmd[-1], cfg.p_ref),
        "shape_residual_unit": "m" if cfg.strategy == "formation" else "relative",
        "final_pressures_kpa": result.pressures_kpa[-1].tolist(),
        "max_pressure_kpa": float(result.pressures_kpa.max()),
        "min_pressure_kpa": float(result.pressures_kpa.min()),
        "bus_load": result.arm_stats["load"],
        "bus_frames": result.arm_stats["frames"],
        "bus_error_frames": result.arm_stats["error_frames"],
        "nodes": nodes,
        "realtime_factor": result.realtime_factor,
        "wall_s": result.wall_s,
    }


def table(summary: dict[str, Any]) -> str:
    """A human-readable summary table."""
    t1 = summary["time_to_1mm_s"]
    t1_text = f"{t1:.2f} s" if t1 is not None else "never"
    unit = "mm" if summary["shape_residual_unit"] == "m" else ""
    scale = 1e3 if unit else 1.0
    lines = [
        f"{summary['modules']} modules, {summary['strategy']}, {summary['law']} law, "
        f"{summary['graph']} graph, seed {summary['seed']}",
        f"  final tip error     {summary['final_tip_error_m'] * 1e3:10.4f} mm",
        f"  time to 1 mm        {t1_text:>13}",
        f"  shape residual      {summary['shape_residual'] * scale:10.4g} {unit} (measured), "
        f"{summary['shape_residual_planned'] * scale:.4g} {unit} (planned)",
        f"  pressures           {summary['min_pressure_kpa']:.0f} .. "
        f"{summary['max_pressure_kpa']:.0f} kPa",
        f"  arm bus load        {summary['bus_load'] * 100:10.2f} %  "
        f"({summary['bus_frames']} frames)",
        f"  realtime factor     {summary['realtime_factor']:10.2f} x",
        "  final q_i = [k 1/m, phi rad, s m]:",
    ]
    for i, q in enumerate(summary["final_q"], start=1):
        lines.append(f"    module {i:2d}: [{q[0]: .4f}, {q[1]: .4f}, {q[2]: .4f}]")
    lines.append("  node      sent   lost  rejected  accepted")
    for name, n in summary["nodes"].items():
        lines.append(f"  {name:9s} {n['sent']:6d} {n['lost']:6d} {n.get('rejected', 0):9d} "
                     f"{n.get('accepted', 0):9d}")
    return "\n".join(lines)
