"""PNG figures of a closed-loop run, like the paper's Figs. 4-8, and the final 3D shape.

matplotlib is imported here only (the Agg backend: no display needed).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hil_sim.closed_loop import LoopResult

LABELS = ("k [1/m]", "phi [rad]", "s [m]")


def write_figures(result: LoopResult, out_dir: Path) -> list[Path]:
    """Write q_components.png, tip_error.png, shape_3d.png into out_dir; returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    cfg = result.config
    t = result.t
    paths = []
    fig, axes = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    for c, ax in enumerate(axes):
        for i in range(cfg.modules):
            ax.plot(t, result.q[:, i, c], label=f"module {i + 1}")
            ax.plot(t, result.q_cmd[:, i, c], "--", lw=0.8, color=ax.lines[-1].get_color())
        ax.set_ylabel(LABELS[c])
        ax.grid(True, alpha=0.3)
    axes[0].legend(ncol=min(cfg.modules, 4), fontsize=8)
    axes[0].set_title(f"{cfg.strategy}, {cfg.modules} modules: measured (solid), planned (dashed)")
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    paths.append(_save(fig, out_dir / "q_components.png"))
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.semilogy(t, np.maximum(result.tip_error, 1e-6) * 1e3)
    ax.axhline(1.0, color="k", lw=0.8, ls=":")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|E| tip error [mm]")
    ax.grid(True, which="both", alpha=0.3)
    ax.set_title("tip position error (ground truth)")
    fig.tight_layout()
    paths.append(_save(fig, out_dir / "tip_error.png"))
    plt.close(fig)
    fig = plt.figure(figsize=(6, 6))
    ax = fig.add_subplot(projection="3d")
    b = result.backbone
    ax.plot(b[:, 0], b[:, 1], b[:, 2], lw=3, label="backbone")
    f = result.frame_pos
    ax.scatter(f[:, 0], f[:, 1], f[:, 2], color="k", s=12, label="module tips")
    tgt = np.asarray(cfg.target)
    ax.scatter(*tgt, marker="*", s=150, color="r", label="target")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.invert_zaxis()  # the arm hangs along +z
    ax.legend(fontsize=8)
    ax.set_title(f"final shape, error {result.final_error * 1e3:.3f} mm")
    paths.append(_save(fig, out_dir / "shape_3d.png"))
    plt.close(fig)
    return paths


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    return path
