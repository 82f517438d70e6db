"""Success-rate curves of several run folders on one figure, and a table of each run's success rate
over a step window: `python benchmarks/plot_curves.py --runs label=RUN_DIR ... --out curves.png
[--window 10400 12000]`. Each RUN_DIR is a `train` output folder (its `progress.csv`).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from elden_kitchen.agent.atomic import save_figure
from elden_kitchen.agent.explore.runlog import read_csv


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", nargs="+", required=True, help="label=run_dir")
    p.add_argument("--out", required=True)
    p.add_argument("--window", nargs=2, type=int, default=None, help="steps [lo, hi] of the table")
    p.add_argument("--title", default="")
    a = p.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for spec in a.runs:
        label, path = spec.rsplit("=", 1)
        rows = read_csv(f"{path}/progress.csv")
        step = np.array([r["step"] for r in rows], float)
        sr = np.array([r["success_rate"] for r in rows], float)
        ok = np.isfinite(sr)
        ax.plot(step[ok], sr[ok], label=label)
        if a.window:
            lo, hi = a.window
            sel = ok & (step >= lo) & (step <= hi)
            v = float(np.mean(sr[sel])) if sel.any() else math.nan
            print(f"| {label} | {lo}-{hi} | {v:.3f} | {int(step.max())} |")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("success rate (episodes ending per rollout)")
    ax.set_title(a.title)
    ax.grid(alpha=0.3)
    ax.legend()
    save_figure(fig, a.out)
    plt.close(fig)


if __name__ == "__main__":
    main()
