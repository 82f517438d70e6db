"""`elden-kitchen quickstart`: a short training run that shows learning, in minutes, on CPU.

By default it trains ELDEN (stock PPO with ELDEN's intrinsic reward) on the lowest rung of the
kitchen's task ladder, Kitchen-v0 with `task=butter_in_pot` (grasp the butter, carry it to the pot,
drop it in: 4 scripted skills; uniformly random skills manage it in a fifth to a third of the
100-skill episodes), for `--steps` skill steps with the envs in one worker process per core. It prints the
learning curve (success rate and normalized stage per stretch of training), then evaluates the
trained policy and uniformly random skills on the same seeded episodes. `--env-kwargs` picks another
rung (`task=pot_on_stove`, ...), `--env elden_kitchen/Thawing-v0` the seed's small grid world, and
`--method none` PPO alone. Unset options take the env's preset (`PRESETS`). The run folder holds the
usual checkpoint, logs and curves.png; running the command again with the same arguments resumes
(a finished run is only re-evaluated).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from ..agent.explore.config import Method
from ..errors import ConfigError, require
from .checks import check_output_folder, check_seed
from .train import (
    SETUP_MODULES,
    agent_errors_as_config_errors,
    check_env,
    check_env_kwargs,
    default_ground_truth,
    default_workers,
    rounding_note,
)

QUICK_ENV = "elden_kitchen/Kitchen-v0"


@dataclass(frozen=True)
class Preset:
    """What quickstart runs on an env unless told otherwise: env arguments, budget, rollout length
    and PPO minibatch (`TrainConfig.n_steps`, `batch_size`: a divisor of the 8-env rollout) and
    evaluation episodes."""

    env_kwargs: tuple[str, ...] = ()
    steps: int = 20_000
    n_steps: int = 100
    batch_size: int = 32
    episodes: int = 100


PRESETS: dict[str, Preset] = {
    # 113 s of training on 2 quiet cores (399 s beside three other jobs), ~3.5 min with the
    # evaluation: random skills 0.24, the trained policy 0.86 on episodes 0-49 at the intrinsic
    # coefficient 0.1 (docs/results/kitchen_ladder/quickstart.txt)
    "elden_kitchen/Kitchen-v0": Preset(
        ("task=butter_in_pot",), steps=8_000, n_steps=50, batch_size=40, episodes=50
    ),
    # ~1 min for PPO alone, ~7 min with ELDEN
    "elden_kitchen/Thawing-v0": Preset(steps=60_000),
}
"""Per-env defaults; any other registered factored env gets `Preset()`."""


@dataclass(frozen=True)
class Config:
    method: Method = field(default="elden", metadata={"help": "intrinsic reward (none: PPO alone)"})
    steps: int | None = field(
        default=None,
        metadata={
            "help": "environment steps (default: the env's preset, 8000 on Kitchen-v0, 60000 on Thawing-v0)"
        },
    )
    seed: int = field(default=0, metadata={"help": "seed of training and of the evaluation episodes"})
    episodes: int | None = field(
        default=None,
        metadata={"help": "evaluation episodes per policy (default: 50 on Kitchen-v0, else 100)"},
    )
    env: str = field(default=QUICK_ENV, metadata={"help": "registered env id"})
    env_kwargs: tuple[str, ...] | None = field(
        default=None,
        metadata={
            "help": "env arguments, KEY=VALUE each (default: the env's preset, task=butter_in_pot on "
            "Kitchen-v0: the task ladder's lowest rung)"
        },
    )
    out: str = field(
        default="", metadata={"help": "run folder (default runs/quickstart/<env>/<method>-seed<S>)"}
    )
    progress: bool = field(default=True, metadata={"help": "show a progress bar"})

    def __post_init__(self) -> None:
        p = self.preset
        steps = p.steps if self.steps is None else self.steps
        episodes = p.episodes if self.episodes is None else self.episodes
        object.__setattr__(self, "steps", steps)
        object.__setattr__(self, "episodes", episodes)
        if self.env_kwargs is None:
            object.__setattr__(self, "env_kwargs", p.env_kwargs)
        if steps < 1:
            raise ConfigError(f"--steps must be >= 1, got {steps}")
        if episodes < 1:
            raise ConfigError(f"--episodes must be >= 1, got {episodes}")
        check_seed(self.seed, span=episodes)
        if self.out:
            check_output_folder(self.out)

    @property
    def preset(self) -> Preset:
        return PRESETS.get(self.env, Preset())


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
    from ..agent.explore.config import TrainConfig, run_name
    from ..agent.explore.evaluate import evaluate, evaluate_random
    from ..agent.explore.runlog import read_csv
    from ..agent.explore.train import train, training_env_kwargs

    folder = Path("runs/quickstart") / run_name(config.env, config.env_kwargs or ())
    out = config.out or str(folder / f"{config.method}-seed{config.seed}")
    check_output_folder(out)
    steps, episodes = int(config.steps or 0), int(config.episodes or 0)
    # A re-run with another --steps continues the run: keep its checkpoint cadence, which the user never
    # set (it derives from the first run's --steps), so only what they changed can differ.
    every = max(steps // 5, 1)
    saved = Path(out) / "config.json"
    if saved.is_file():
        try:
            every = int(json.loads(saved.read_text())["checkpoint_every"])
        except (ValueError, KeyError, TypeError):
            pass  # unreadable: train reports the folder's state
    tc = agent_errors_as_config_errors(TrainConfig)(
        env=config.env, env_kwargs=tuple(config.env_kwargs or ()), method=config.method, seed=config.seed,
        steps=steps, out=out, resume=True, progress=config.progress, checkpoint_every=every,
        n_steps=config.preset.n_steps, batch_size=config.preset.batch_size,
        workers=default_workers(config.env),
        ground_truth=default_ground_truth(config.env, Path(out), resume=True),  # nothing here reads labels
    )  # fmt: skip
    check_env_kwargs(tc.env, agent_errors_as_config_errors(training_env_kwargs)(tc))
    print(f"training {config.method} on {tc.env_label} for {steps} steps -> {out}")
    note = rounding_note(tc)
    if note:
        print(note)
    result = agent_errors_as_config_errors(train)(tc, SETUP_MODULES)
    print(f"\n{result.steps} steps in {result.wall_s:.0f} s of training\n")
    print("learning curve (training episodes, actions sampled from the policy)")
    print("   env steps        success  stage")
    for a, b, s, st in curve_rows(read_csv(result.out / "progress.csv")):
        print(f"  {a:6d}-{b:<8d}   {_fmt(s)}  {_fmt(st)}")
    trained = agent_errors_as_config_errors(evaluate)(result.out, episodes, config.seed, False, SETUP_MODULES)
    rand = agent_errors_as_config_errors(evaluate_random)(
        config.env, episodes, config.seed, SETUP_MODULES, tc.env_kwargs_map
    )
    print(f"\nevaluation, the same {episodes} seeded episodes (seeds {config.seed}..):")
    print("  policy            success  stage")
    print(f"  random actions     {_fmt(rand.success_rate)}  {_fmt(rand.normalized_stage)}")
    print(f"  trained ({result.steps:>6d})   {_fmt(trained.success_rate)}  {_fmt(trained.normalized_stage)}")
    print(f"\ncurves: {result.out / 'curves.png'}; longer runs: elden-kitchen train --help")
    return 0
