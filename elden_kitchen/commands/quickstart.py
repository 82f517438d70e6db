"""`elden-kitchen quickstart`: a short training run that shows learning, in minutes, on CPU.

Trains PPO on Thawing-v0 (the seed's small grid world: open the fridge, take the fish out, put it
in the sink) for `--steps` environment steps, prints the learning curve (success rate and normalized
stage per stretch of training), then evaluates the trained policy and a uniformly random policy on
the same seeded episodes. The default method is `none` (PPO alone): at a budget of minutes it is the
method that learns on this 2-core machine; `--method elden` runs the same with ELDEN's intrinsic
reward (each step ~15x dearer: ~1 min per 2k steps, see the README's "Training"). The run folder
holds the usual checkpoint, logs and curves.png; running the command again with the same arguments
resumes (a finished run is only re-evaluated).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from ..agent.explore.config import Method
from ..errors import ConfigError, require
from .checks import check_output_folder, check_seed
from .train import SETUP_MODULES, agent_errors_as_config_errors, check_env, rounding_note

QUICK_ENV = "elden_kitchen/Thawing-v0"


@dataclass(frozen=True)
class Config:
    method: Method = field(default="none", metadata={"help": "intrinsic reward (none: PPO alone)"})
    steps: int = field(default=60_000, metadata={"help": "environment steps (about 1 min for none here)"})
    seed: int = field(default=0, metadata={"help": "seed of training and of the evaluation episodes"})
    episodes: int = field(default=100, metadata={"help": "evaluation episodes per policy"})
    env: str = field(default=QUICK_ENV, metadata={"help": "registered env id"})
    out: str = field(default="", metadata={"help": "run folder (default runs/quickstart/<method>-seed<S>)"})
    progress: bool = field(default=True, metadata={"help": "show a progress bar"})

    def __post_init__(self) -> None:
        if self.steps < 1:
            raise ConfigError(f"--steps must be >= 1, got {self.steps}")
        if self.episodes < 1:
            raise ConfigError(f"--episodes must be >= 1, got {self.episodes}")
        check_seed(self.seed, span=self.episodes)
        if self.out:
            check_output_folder(self.out)


def _fmt(v: float) -> str:
    return "  n/a" if math.isnan(v) else f"{v:5.2f}"


def curve_rows(rows: list[dict], bins: int = 8) -> list[tuple[int, int, float, float]]:
    """progress.csv rows -> up to `bins` stretches (first step, last step, success, stage), each the
    episode-weighted mean of its rollouts (rollouts that finished no episode are skipped)."""
    rows = [r for r in rows if not math.isnan(r["success_rate"])]
    if not rows:
        return []
    size = math.ceil(len(rows) / bins)
    out = []
    prev_episodes = 0
    prev_end = 0
    for i in range(0, len(rows), size):
        chunk = rows[i : i + size]
        weights, succ, stage = [], [], []
        for r in chunk:
            w = max(int(r["episodes"]) - prev_episodes, 1)
            prev_episodes = int(r["episodes"])
            weights.append(w)
            succ.append(r["success_rate"])
            stage.append(r["normalized_stage"])
        total = sum(weights)
        s = sum(w * v for w, v in zip(weights, succ)) / total
        g = [(w, v) for w, v in zip(weights, stage) if not math.isnan(v)]
        st = sum(w * v for w, v in g) / sum(w for w, _ in g) if g else math.nan
        out.append((prev_end, int(chunk[-1]["step"]), s, st))
        prev_end = int(chunk[-1]["step"])
    return out


def run(config: Config) -> int:
    require("stable_baselines3", "agent", "elden-kitchen quickstart")
    check_env(config.env)
    from ..agent.explore.config import TrainConfig
    from ..agent.explore.evaluate import evaluate, evaluate_random
    from ..agent.explore.runlog import read_csv
    from ..agent.explore.train import train

    out = config.out or f"runs/quickstart/{config.method}-seed{config.seed}"
    check_output_folder(out)
    # A re-run with another --steps continues the run: keep its checkpoint cadence, which the user never
    # set (it derives from the first run's --steps), so only what they changed can differ.
    every = max(config.steps // 5, 1)
    saved = Path(out) / "config.json"
    if saved.is_file():
        try:
            every = int(json.loads(saved.read_text())["checkpoint_every"])
        except (ValueError, KeyError, TypeError):
            pass  # unreadable: train reports the folder's state
    tc = TrainConfig(
        env=config.env, method=config.method, seed=config.seed, steps=config.steps, out=out,
        resume=True, progress=config.progress, checkpoint_every=every,
    )  # fmt: skip
    print(f"training {config.method} on {config.env} for {config.steps} steps -> {out}")
    note = rounding_note(tc)
    if note:
        print(note)
    result = agent_errors_as_config_errors(train)(tc, SETUP_MODULES)
    print(f"\n{result.steps} steps in {result.wall_s:.0f} s of training\n")
    print("learning curve (training episodes, actions sampled from the policy)")
    print("   env steps        success  stage")
    for a, b, s, st in curve_rows(read_csv(result.out / "progress.csv")):
        print(f"  {a:6d}-{b:<8d}   {_fmt(s)}  {_fmt(st)}")
    trained = agent_errors_as_config_errors(evaluate)(
        result.out, config.episodes, config.seed, False, SETUP_MODULES
    )
    rand = agent_errors_as_config_errors(evaluate_random)(
        config.env, config.episodes, config.seed, SETUP_MODULES
    )
    print(f"\nevaluation, the same {config.episodes} seeded episodes (seeds {config.seed}..):")
    print("  policy            success  stage")
    print(f"  random actions     {_fmt(rand.success_rate)}  {_fmt(rand.normalized_stage)}")
    print(f"  trained ({result.steps:>6d})   {_fmt(trained.success_rate)}  {_fmt(trained.normalized_stage)}")
    print(f"\ncurves: {result.out / 'curves.png'}; longer runs: elden-kitchen train --help")
    return 0
