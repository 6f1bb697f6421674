"""The paper's Fig. 3, measured: instructions per 100 Hz control period of one module of the
distributed framework (our default law and the paper's law, leader and follower) against the
centralized baseline computing the same arm (hil_sim/c/central_controller.c), on an emulated
Cortex-M0+ or M4F, N = 2..64.

    python3 bench/fig3_complexity.py                 # M4F, N = 2 4 8 16 32 64
    python3 bench/fig3_complexity.py --core m0plus --modules 2 4 8

A period's control computation is one kinematic step and ten dynamic steps (K + 10 D): for a
module, its recorded period replayed on the core (hil_sim/cortexm/workload.py, replay.py;
Consensus, checked against the host build; its dynamic tasks include measuring its own pose);
for the baseline, its kinematic law over the 3 x 3N Jacobian, eq. (14) for all N modules and
measuring all N poses, ten times (hil_sim/cortexm/baseline.py). The receive handlers of
a module's period (every frame of the bus: a module hears every tip frame) are listed apart.
Writes docs/figures/fig3_complexity.png and prints the table with the paper's claim
(distributed constant, centralized growing with N) checked for each curve: "constant" means
within +-10 % of its N = 2 value at every N.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from hil_sim.cortexm import baseline, replay, toolchain, workload

ROOT = Path(__file__).resolve().parents[1]
FLAT = 0.10


def verdict(values: list[float], constant: bool) -> str:
    """The claim (constant, or growing with N) against the measured curve: constant means
    within +-10 % of the N = 2 value everywhere; growing, at least 2x from first to last."""
    spread = max(abs(v / values[0] - 1) for v in values)
    grows = values[-1] / values[0]
    if constant:
        word = "confirmed" if spread <= FLAT else "refuted"
        return f"{word}: at most {100 * spread:.0f} % from N = {{first}}, last/first {grows:.2f}"
    word = "confirmed" if grows >= 2 else "refuted"
    return f"{word}: last/first {grows:.2f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--core", default="m4f", choices=list(toolchain.TARGETS))
    parser.add_argument("--modules", type=int, nargs="+", default=[2, 4, 8, 16, 32, 64])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "figures" /
                        "fig3_complexity.png")
    args = parser.parse_args(argv)
    reason = toolchain.available()
    if reason:
        print(reason, file=sys.stderr)
        return 2
    folder = Path(tempfile.mkdtemp(prefix="softarm-fig3-"))
    curves: dict[str, list[float]] = {}
    receive: dict[str, list[int]] = {}
    for law in ("default", "paper"):
        for role in ("follower", "leader"):
            name = f"distributed, {law} law, {role}"
            for n in args.modules:
                index = 1 if role == "follower" else n
                period = workload.record(workload.Arm.reachable(n, index, law=law))
                cost = replay.period_cost(period, args.core, folder, f"{law}_{role}_{n}")
                curves.setdefault(name, []).append(cost.control)
                receive.setdefault(name, []).append(cost.receive)
    central = [baseline.measure(n, args.core, folder) for n in args.modules]
    curves["centralized baseline"] = [c.per_period for c in central]
    target = toolchain.TARGETS[args.core]
    print(f"## Instructions per control period (K + 10 D), {target.name}\n")
    print("| curve | " + " | ".join(f"N = {n}" for n in args.modules) + " | the paper's claim |")
    print("|---|" + "---|" * (len(args.modules) + 1))
    for name, values in curves.items():
        constant = name.startswith("distributed")
        claim = "constant" if constant else "grows with N"
        found = verdict(values, constant).replace("{first}", str(args.modules[0]))
        print(f"| {name} | " + " | ".join(f"{v:,.0f}" for v in values) +
              f" | {claim}: {found} |")
    print("\nReceive handlers per period (every frame on the bus): " + "; ".join(
        f"{name}: " + ", ".join(f"{v:,}" for v in values) for name, values in receive.items()))
    plot(args.modules, curves, target.name, args.out)
    print(f"\nwrote {args.out}")
    return 0


def plot(modules: list[int], curves: dict[str, list[float]], core: str, out: Path) -> None:
    """The figure: one line per curve, both axes logarithmic."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name, values in curves.items():
        style = "k-o" if name.startswith("centralized") else "-s"
        ax.plot(modules, values, style, label=name, markersize=4)
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xticks(modules, [str(n) for n in modules])
    ax.set_xlabel("modules N")
    ax.set_ylabel(f"instructions per 10 ms period ({core})")
    ax.set_title("Fig. 3 measured: one module's control computation vs. centralized")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
