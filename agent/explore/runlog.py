"""A run's metrics: one CSV row per PPO rollout, the same values in TensorBoard, a learning-curve PNG.

Columns of `progress.csv` (one row per rollout, `step` = env steps so far, over all envs):

| column | meaning |
|---|---|
| `episodes` | episodes finished so far |
| `success_rate`, `normalized_stage`, `ext_return`, `int_return`, `ep_length` | means over the episodes that finished during this rollout (NaN if none did); stage = the episode's largest `info["normalized_stage"]` |
| `r_int_mean` | mean scaled intrinsic reward per env step in this rollout |
| `dyn_loss` | mean NLL per sample (summed over factors) of this rollout's dynamics updates, each on its own batch right after the update [nats] |
| `dyn_updates`, `dyn_skipped`, `replay_size` | dynamics updates so far, non-finite steps skipped, transitions in replay |
| `graph_density`, `graph_disagreement` | off-diagonal edges present (mean over members) and ELDEN's reward before the coefficient, per step |
| `r_int_raw_mean`, `epsilon` | the intrinsic reward per step before centring and the coefficient (`r_int_mean` is what PPO gets: centred, scaled), and ELDEN's edge threshold, per step |
| `ppo_*` | the losses, approx. KL and clip fraction of the PPO update that preceded this rollout |
| `rollout_digest` | a hash of the rollout's actions and rewards: equal digests, equal rollouts |
| `steps_per_s`, `wall_s`, `reward_s`, `dynamics_s` | throughput of this rollout, cumulative wall time, and this rollout's seconds spent on intrinsic rewards and dynamics updates (the only columns that vary between identical runs) |
"""

from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path
from typing import Any

from ..atomic import atomic_write_text, save_figure

COLUMNS: tuple[str, ...] = (
    "step", "episodes", "success_rate", "normalized_stage", "ext_return", "int_return", "ep_length",
    "r_int_mean", "dyn_loss", "dyn_updates", "dyn_skipped", "replay_size", "graph_density",
    "graph_disagreement", "r_int_raw_mean", "epsilon", "ppo_policy_loss", "ppo_value_loss", "ppo_entropy_loss", "ppo_approx_kl",
    "ppo_clip_fraction", "rollout_digest", "steps_per_s", "wall_s", "reward_s", "dynamics_s",
)  # fmt: skip
TIMING_COLUMNS = frozenset({"steps_per_s", "wall_s", "reward_s", "dynamics_s"})
TEXT_COLUMNS = frozenset({"rollout_digest"})


def _format(v: Any) -> str:
    if isinstance(v, str):
        return v
    if v is None:
        return "nan"
    if isinstance(v, bool | int):
        return str(int(v))
    return repr(float(v))


class CsvLog:
    """Appends rows of COLUMNS to a CSV file; `truncate(step)` drops rows after a resume point."""

    def __init__(self, path: str | os.PathLike[str]):
        self.path = Path(path)
        if not self.path.exists() or self.path.stat().st_size == 0:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with self.path.open("w", newline="") as f:
                csv.writer(f).writerow(COLUMNS)

    def write(self, row: dict[str, Any]) -> None:
        with self.path.open("a", newline="") as f:
            csv.writer(f).writerow([_format(row.get(c)) for c in COLUMNS])
            f.flush()

    def truncate(self, step: int) -> None:
        """Keep only rows with step <= `step` (rows a killed run wrote after its last checkpoint)."""
        rows = read_csv(self.path)
        buf = io.StringIO(newline="")
        w = csv.writer(buf)
        w.writerow(COLUMNS)
        for r in rows:
            if r["step"] <= step:
                w.writerow([_format(r.get(c)) for c in COLUMNS])
        atomic_write_text(self.path, buf.getvalue())


def _number(text: str | None) -> int | float:
    """A cell as written by `_format`: an int stays an int (so a rewrite keeps "32", not "32.0")."""
    try:
        return int(text)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        pass
    try:
        return float(text)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return math.nan


def read_csv(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Rows of a progress.csv with numbers parsed: ints as int, others float (NaN for missing values)."""
    out = []
    with Path(path).open(newline="") as f:
        for r in csv.DictReader(f):
            row: dict[str, Any] = {}
            for k, v in r.items():
                if k in TEXT_COLUMNS:
                    row[k] = v
                else:
                    row[k] = _number(v)
            row["step"] = int(row["step"])
            out.append(row)
    return out


def plot_run(csv_path: str | os.PathLike[str], png_path: str | os.PathLike[str], title: str = "") -> Path:
    """Learning curves of one run (success, stage, returns, dynamics) as a PNG, written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = read_csv(csv_path)
    steps = [r["step"] for r in rows]

    def col(name: str) -> list[float]:
        return [r.get(name, math.nan) for r in rows]

    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5), sharex=True)
    panels = (
        (axes[0, 0], (("success_rate", "success rate"),), (0, 1.02)),
        (axes[0, 1], (("normalized_stage", "normalized stage"),), (0, 1.02)),
        (axes[1, 0], (("ext_return", "extrinsic return"), ("int_return", "intrinsic return")), None),
        (axes[1, 1], (("dyn_loss", "dynamics NLL [nats]"),), None),
    )
    for ax, series, ylim in panels:
        for name, label in series:
            ax.plot(steps, col(name), marker=".", label=label)
        if ylim:
            ax.set_ylim(*ylim)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
    density = axes[1, 1].twinx()  # a fraction beside a loss in nats: its own axis
    density.plot(steps, col("graph_density"), marker=".", color="tab:orange", label="graph density")
    density.set_ylim(0, 1.02)
    density.legend(loc="upper right", fontsize=8)
    for ax in axes[1]:
        ax.set_xlabel("environment steps")
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, png_path, dpi=90)
