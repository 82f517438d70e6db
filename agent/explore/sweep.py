"""Methods x seeds on Ray, and the comparison of their learning curves (the paper's Fig. 7).

`run_sweep` submits one Ray task (1 CPU) per (method, seed), each a full `train` run in
`<out>/<method>/seed<seed>`, on a local Ray instance (`num_cpus` CPUs, no dashboard) or on the
cluster at `address`. Runs are independent: one that fails is reported and the others go on;
with `resume=True` each run continues from its checkpoint, so a sweep interrupted at any moment
restarts where it stopped.

`compare` reads the runs' `progress.csv` files and writes, into the sweep folder:

| file | what |
|---|---|
| `comparison.csv`, `comparison.md` | one row per method: seeds, steps, final success rate and normalized stage (each run's mean over its last 10 % of rollouts, then mean ± std over seeds), the best seed-mean success rate, the first step with a success (mean over the seeds that had one), wall time and steps/s |
| `curves.csv` | per method and step: mean and std over seeds of success rate and normalized stage |
| `curves.png` | those curves, mean ± std bands |

Curves are put on a common step grid by linear interpolation of each run's finite values, within
that run's own range (rollouts in which no episode ended are skipped, not counted as zero).
"""

from __future__ import annotations

import csv
import json
import math
import os
import socket
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import atomic_write_text, save_figure, strict_json
from ..errors import AgentConfigError
from .config import METHODS, TrainConfig
from .runlog import read_csv

CURVE_METRICS = (("success_rate", "success rate"), ("normalized_stage", "normalized stage"))


def _run_one(config: dict[str, Any], setup_modules: tuple[str, ...]) -> dict[str, Any]:
    from .train import train

    return train(TrainConfig.from_dict(config), setup_modules).to_dict()


@dataclass(frozen=True)
class SweepResult:
    out: Path
    runs: list[dict[str, Any]]  # per run: method, seed, out, status ("ok" | error text), result
    table: list[dict[str, Any]]


def check_address(address: str, timeout: float = 3.0) -> None:
    """AgentConfigError unless `address` ("host:port" or "ray://host:port"; "auto" is left to Ray)
    accepts a TCP connection within `timeout` seconds: Ray itself retries for about a minute."""
    if address == "auto":
        return
    hostport = address.split("://", 1)[-1]
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        raise AgentConfigError(
            f"--address {address!r} is not host:port (e.g. 10.0.0.5:6379 or ray://10.0.0.5:10001)"
        )
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as e:
        raise AgentConfigError(
            f"cannot reach the Ray cluster at {address!r} ({e.strerror or type(e).__name__}); start it with "
            "`ray start --head` there, check the address, or leave --address out for a local instance"
        ) from None


def run_sweep(
    base: TrainConfig,
    methods: Sequence[str],
    seeds: Sequence[int],
    out: str | os.PathLike[str],
    address: str | None = None,
    num_cpus: int = 2,
    setup_modules: Sequence[str] = (),
    progress: bool = True,
    per_run: Callable[[TrainConfig], TrainConfig] | None = None,
) -> SweepResult:
    """Train every (method, seed) on Ray and compare them (see the module docstring). `per_run`, if
    given, adjusts each run's config (its method, seed and out set) before it starts."""
    bad = [m for m in methods if m not in METHODS]
    if bad or not methods:
        raise AgentConfigError(
            f"unknown methods {bad or '(none given)'}; valid methods: {', '.join(METHODS)}"
        )
    if not seeds:
        raise AgentConfigError("give at least one seed")
    if num_cpus < 1:
        raise AgentConfigError(f"num_cpus must be >= 1, got {num_cpus}")
    for name, values in (("methods", [str(m) for m in methods]), ("seeds", [str(int(s)) for s in seeds])):
        twice = sorted({v for v in values if values.count(v) > 1})
        if twice:
            raise AgentConfigError(f"{name} lists {', '.join(twice)} more than once; give each once")
    import ray

    if address and not ray.is_initialized():
        check_address(address)
    out = Path(out).resolve()
    configs = [
        base.replace(method=m, seed=int(s), out=str(out / m / f"seed{int(s)}"), progress=False)
        for m in methods
        for s in seeds
    ]
    if per_run is not None:
        configs = [per_run(c) for c in configs]
    started_here = not ray.is_initialized()
    if started_here:
        try:
            if address:
                ray.init(address=address, log_to_driver=False)
            else:
                ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
        except (ConnectionError, RuntimeError, ValueError) as e:
            where = f"the Ray cluster at {address!r}" if address else "a local Ray instance"
            raise AgentConfigError(f"cannot start or join {where}: {str(e).splitlines()[0][:200]}") from None
    out.mkdir(parents=True, exist_ok=True)
    task = ray.remote(num_cpus=1)(_run_one)
    refs = {task.remote(c.to_dict(), tuple(setup_modules)): c for c in configs}
    runs: dict[int, dict[str, Any]] = {}
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(refs), unit="run", desc=f"sweep {len(methods)} methods x {len(seeds)} seeds")
    try:
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                c = refs[ref]
                entry: dict[str, Any] = {"method": c.method, "seed": c.seed, "out": c.out}
                try:
                    entry.update(status="ok", result=ray.get(ref))
                except Exception as e:  # a failed run is reported; the others go on
                    entry.update(status=f"failed: {type(e).__name__}: {str(e).splitlines()[-1][:300]}")
                runs[configs.index(c)] = entry
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix_str(f"{c.method} seed {c.seed}: {entry['status'][:40]}")
    finally:
        if bar is not None:
            bar.close()
        if started_here:
            ray.shutdown()
    ordered = [runs[i] for i in sorted(runs)]
    atomic_write_text(out / "runs.json", strict_json(ordered, indent=2))
    ok = [Path(r["out"]) for r in ordered if r["status"] == "ok"]
    table = compare(ok, out) if ok else []
    return SweepResult(out, ordered, table)


# --- comparison ------------------------------------------------------------------------------------
def _load_run(run_dir: Path) -> dict[str, Any]:
    cfg_path, csv_path = run_dir / "config.json", run_dir / "progress.csv"
    if not cfg_path.is_file() or not csv_path.is_file():
        raise AgentConfigError(f"{run_dir} is not a run folder (needs config.json and progress.csv)")
    cfg = json.loads(cfg_path.read_text())
    rows = read_csv(csv_path)
    summary_path = run_dir / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    return {"method": cfg["method"], "seed": cfg["seed"], "rows": rows, "summary": summary}


def _series(rows: list[dict[str, Any]], key: str) -> tuple[np.ndarray, np.ndarray]:
    s = np.asarray([r["step"] for r in rows], float)
    v = np.asarray([r.get(key, math.nan) for r in rows], float)
    ok = np.isfinite(v)
    return s[ok], v[ok]


def _on_grid(rows: list[dict[str, Any]], key: str, grid: np.ndarray) -> np.ndarray:
    s, v = _series(rows, key)
    out = np.full(len(grid), np.nan)
    if len(s):
        inside = (grid >= s[0]) & (grid <= s[-1])
        out[inside] = np.interp(grid[inside], s, v)
    return out


def _tail_mean(rows: list[dict[str, Any]], key: str) -> float:
    _, v = _series(rows, key)
    if not len(v):
        return math.nan
    k = max(1, round(0.1 * len(v)))
    return float(v[-k:].mean())


def _pm(values: list[float]) -> tuple[float, float]:
    v = np.asarray([x for x in values if not math.isnan(x)], float)
    if not len(v):
        return math.nan, math.nan
    return float(v.mean()), float(v.std())


def compare(run_dirs: Sequence[str | os.PathLike[str]], out: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Comparison table, curves CSV and plot of the runs in `run_dirs` (see the module docstring)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    runs = [_load_run(Path(d)) for d in run_dirs]
    if not runs:
        raise AgentConfigError("no runs to compare")
    by_method: dict[str, list[dict[str, Any]]] = {}
    for r in runs:
        by_method.setdefault(r["method"], []).append(r)
    table, curves = [], []
    for method, group in by_method.items():
        grid = np.unique(np.concatenate([[row["step"] for row in r["rows"]] for r in group]).astype(float))
        stacks = {key: np.stack([_on_grid(r["rows"], key, grid) for r in group]) for key, _ in CURVE_METRICS}
        with warnings.catch_warnings():  # a grid point no seed reached is NaN on purpose
            warnings.simplefilter("ignore", RuntimeWarning)
            stats = {key: (np.nanmean(a, 0), np.nanstd(a, 0)) for key, a in stacks.items()}
        for i, step in enumerate(grid):
            curves.append({"method": method, "step": int(step), "n_seeds": int(np.isfinite(stacks["success_rate"][:, i]).sum()),
                           **{f"{k}_{m}": float(stats[k][j][i]) for k, _ in CURVE_METRICS for j, m in enumerate(("mean", "std"))}})  # fmt: skip
        firsts = []
        for r in group:
            s, v = _series(r["rows"], "success_rate")
            hit = s[v > 0]
            firsts.append(float(hit[0]) if len(hit) else math.nan)
        walls = [float(r["summary"].get("wall_s", math.nan)) for r in group]
        steps = [float(r["rows"][-1]["step"]) if r["rows"] else math.nan for r in group]
        succ, stage = stats["success_rate"][0], stats["normalized_stage"][0]
        fs, fs_sd = _pm([_tail_mean(r["rows"], "success_rate") for r in group])
        st, st_sd = _pm([_tail_mean(r["rows"], "normalized_stage") for r in group])
        table.append({
            "method": method, "seeds": len(group), "steps": int(np.nanmax(steps)) if steps else 0,
            "final_success_mean": fs, "final_success_std": fs_sd, "final_stage_mean": st, "final_stage_std": st_sd,
            "best_success": float(np.nanmax(succ)) if np.isfinite(succ).any() else math.nan,
            "best_stage": float(np.nanmax(stage)) if np.isfinite(stage).any() else math.nan,
            "first_success_step": _pm(firsts)[0], "seeds_with_success": int(np.isfinite(firsts).sum()),
            "wall_s": _pm(walls)[0],
            "steps_per_s": _pm([s / w for s, w in zip(steps, walls) if w > 0])[0],
        })  # fmt: skip
    _write_csv(out / "comparison.csv", table)
    _write_csv(out / "curves.csv", curves)
    (out / "comparison.md").write_text(markdown_table(table))
    plot_comparison(curves, out / "curves.png")
    return table


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    if not rows:
        path.write_text("")
        return
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def _fmt(v: float, digits: int = 2) -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def markdown_table(table: list[dict[str, Any]]) -> str:
    lines = [
        "| method | seeds | steps | final success | final stage | best success | first success at | wall [s] | steps/s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in table:
        first = (
            "never"
            if math.isnan(r["first_success_step"])
            else (f"{r['first_success_step']:.0f} ({r['seeds_with_success']}/{r['seeds']} seeds)")
        )
        lines.append(
            f"| {r['method']} | {r['seeds']} | {r['steps']} "
            f"| {_fmt(r['final_success_mean'])} ± {_fmt(r['final_success_std'])} "
            f"| {_fmt(r['final_stage_mean'])} ± {_fmt(r['final_stage_std'])} | {_fmt(r['best_success'])} "
            f"| {first} | {_fmt(r['wall_s'], 0)} | {_fmt(r['steps_per_s'], 0)} |"
        )
    return "\n".join(lines) + "\n"


def plot_comparison(curves: list[dict[str, Any]], path: str | os.PathLike[str]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    methods = list(dict.fromkeys(c["method"] for c in curves))
    for ax, (key, label) in zip(axes, CURVE_METRICS):
        for m in methods:
            pts = [c for c in curves if c["method"] == m]
            x = np.asarray([c["step"] for c in pts], float)
            mu = np.asarray([c[f"{key}_mean"] for c in pts], float)
            sd = np.asarray([c[f"{key}_std"] for c in pts], float)
            (line,) = ax.plot(x, mu, label=m)
            ax.fill_between(x, mu - sd, mu + sd, color=line.get_color(), alpha=0.2, linewidth=0)
        ax.set_xlabel("environment steps")
        ax.set_ylabel(label)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle("mean ± std over seeds")
    fig.tight_layout()
    return save_figure(fig, path, dpi=90)
