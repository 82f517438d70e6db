"""Methods over seeds: a markdown table (mean +- std over seeds) and the curves, from `train` folders.

    python benchmarks/compare_methods.py --root runs17/Thawing --out docs/results/thawing_3seeds \
        [--windows 0-10000 10000-20000 20000-30400] [--smooth 3]

ROOT holds METHOD/seedS/ run folders (each `progress.csv`, `config.json`, and optionally `eval.json`
from `elden-kitchen evaluate RUN --json --out RUN/eval.json`). Per method and seed:

- eval success and eval stage: the trained policy's success rate and mean normalized stage on the
  evaluation episodes (`eval.json`);
- training success in each step window: the episode-weighted mean of the rollouts' success rates;
- steps to the first training success (the first rollout with a successful episode), and to a
  training success of 0.5 and of 0.8: the first rollout whose success rate, averaged over `smooth`
  consecutive rollouts, reaches it (censored at the run's last step, shown as "k/n reached");
- wall time of the run [s] (shared machine: compare within a row, not across sessions).

`--metric stage`: the windows and the curves show the rollouts' mean normalized stage instead of the
success rate (for a world where no method succeeds yet, such as CarWash-v0 at 100k steps); the
steps-to columns stay on success.

Writes OUT.md (the table, the seeds, the budgets) and OUT.png (per-seed curves thin, the mean thick).
"""

from __future__ import annotations

import argparse
import json
import math
import warnings
from pathlib import Path

import numpy as np

from elden_kitchen.agent.atomic import save_figure
from elden_kitchen.agent.explore.runlog import read_csv


def _window(rows: list[dict], lo: int, hi: int, column: str = "success_rate") -> float:
    num = den = 0.0
    for r in rows:
        if lo < r["step"] <= hi and r["episodes"] and not math.isnan(r[column]):
            n = r["episodes_in_rollout"]
            num += r[column] * n
            den += n
    return num / den if den else math.nan


def _first(step: np.ndarray, sr: np.ndarray, level: float, smooth: int) -> float:
    if len(sr) < smooth:
        return math.nan
    kernel = np.ones(smooth) / smooth
    run = np.convolve(np.nan_to_num(sr, nan=0.0), kernel, mode="valid")
    hit = np.flatnonzero(run >= level)
    return float(step[hit[0] + smooth - 1]) if len(hit) else math.inf


def _load(run: Path) -> dict:
    rows = read_csv(run / "progress.csv")
    prev = 0
    for r in rows:  # episodes is cumulative: the rollout's own count weighs its success rate
        r["episodes_in_rollout"] = r["episodes"] - prev
        prev = r["episodes"]
    ev = run / "eval.json"
    result = json.loads(ev.read_text()) if ev.is_file() else {}
    return {
        "rows": rows,
        "eval": result.get("success_rate", math.nan),
        "eval_stage": result.get("normalized_stage", math.nan),
        "steps": rows[-1]["step"] if rows else 0,
        "wall": rows[-1]["wall_s"] if rows else math.nan,
    }


def _ms(values: list[float], digits: int = 2) -> str:
    v = [x for x in values if not math.isnan(x)]
    if not v:
        return "-"
    if any(math.isinf(x) for x in v):
        return _censored(v)
    return f"{np.mean(v):.{digits}f} ± {np.std(v):.{digits}f}" if len(v) > 1 else f"{v[0]:.{digits}f}"


def _censored(v: list[float]) -> str:
    done = [x for x in v if not math.isinf(x)]
    return f"{len(done)}/{len(v)} reached" + (f" (mean of those {np.mean(done):.0f})" if done else "")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--root", required=True, type=Path)
    p.add_argument("--out", required=True, type=Path, help="OUT.md and OUT.png are written")
    p.add_argument("--windows", nargs="+", default=["0-10000", "10000-20000", "20000-30400"])
    p.add_argument("--smooth", type=int, default=3, help="rollouts averaged for steps-to-level")
    p.add_argument(
        "--metric", choices=["success", "stage"], default="success",
        help="what the windows and curves show: training success rate or mean normalized stage",
    )  # fmt: skip
    a = p.parse_args()
    column = "success_rate" if a.metric == "success" else "normalized_stage"
    label = "success" if a.metric == "success" else "stage"
    windows = [tuple(int(x) for x in w.split("-")) for w in a.windows]
    runs: dict[str, dict[int, dict]] = {}
    for method_dir in sorted(d for d in a.root.iterdir() if d.is_dir()):
        for seed_dir in sorted(method_dir.glob("seed*")):
            if (seed_dir / "progress.csv").is_file():
                runs.setdefault(method_dir.name, {})[int(seed_dir.name[4:])] = _load(seed_dir)
    if not runs:
        raise SystemExit(f"no METHOD/seedS/progress.csv under {a.root}")
    head = ["method", "seeds", "steps", "eval success", "eval stage"]
    head += [f"train {label} {lo // 1000}k-{hi // 1000}k" for lo, hi in windows]
    head += ["steps to first success", "steps to 0.5", "steps to 0.8", "wall [s]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for method, by_seed in runs.items():
        seeds = sorted(by_seed)
        rs = [by_seed[s] for s in seeds]
        cells = [method, ",".join(map(str, seeds)), "/".join(sorted({str(r["steps"]) for r in rs}))]
        cells.append(_ms([r["eval"] for r in rs]))
        cells.append(_ms([r["eval_stage"] for r in rs]))
        cells += [_ms([_window(r["rows"], lo, hi, column) for r in rs]) for lo, hi in windows]
        for level, smooth in ((1e-9, 1), (0.5, a.smooth), (0.8, a.smooth)):
            firsts = []
            for r in rs:
                step = np.array([x["step"] for x in r["rows"]], float)
                sr = np.array([x["success_rate"] for x in r["rows"]], float)
                firsts.append(_first(step, sr, level, smooth))
            cells.append(_ms(firsts, 0))
        cells.append(_ms([r["wall"] for r in rs], 0))
        lines.append("| " + " | ".join(cells) + " |")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for i, (method, by_seed) in enumerate(runs.items()):
        colour = f"C{i}"
        grid = np.linspace(0, max(r["steps"] for r in by_seed.values()), 60)
        curves = []
        for r in by_seed.values():
            step = np.array([x["step"] for x in r["rows"]], float)
            sr = np.array([x[column] for x in r["rows"]], float)
            ok = np.isfinite(sr)
            ax.plot(step[ok], sr[ok], color=colour, alpha=0.25, linewidth=0.8)
            curves.append(np.interp(grid, step[ok], sr[ok], left=np.nan, right=np.nan))
        with warnings.catch_warnings():  # grid points past a run's end are NaN in every seed
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmean(np.array(curves), axis=0)
        ax.plot(grid, mean, color=colour, linewidth=2,
                label=f"{method} (mean of {len(curves)} seeds)")  # fmt: skip
    ax.set_xlabel("env steps")
    ax.set_ylabel(
        f"training {'success rate' if a.metric == 'success' else 'mean normalized stage'} per rollout"
    )
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    ax.set_title(str(a.root.name))
    save_figure(fig, a.out.with_suffix(".png"))
    plt.close(fig)


if __name__ == "__main__":
    main()
