"""`elden-kitchen evaluate POLICY`: success rate and normalized stage over N seeded episodes.

POLICY is what `elden-kitchen record --policy` takes too: a `train` run folder, its checkpoint.pt or
its policy.zip (one rule: `agent.explore.policy.load_policy`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..agent.atomic import atomic_write_text, strict_json
from ..errors import ConfigError, require
from .checks import check_output_file, check_seed
from .train import SETUP_MODULES, agent_errors_as_config_errors


@dataclass(frozen=True)
class Config:
    policy: str = field(
        metadata={"help": "a `train` run folder, its checkpoint.pt or its policy.zip", "positional": True}
    )
    episodes: int = field(default=20, metadata={"help": "episodes; episode k is reset with seed + k"})
    seed: int = field(default=0, metadata={"help": "first episode seed (also seeds action sampling)"})
    deterministic: bool = field(
        default=False, metadata={"help": "take the most likely action (default: sample it, as in training)"}
    )
    json: bool = field(default=False, metadata={"help": "print the result as JSON"})
    out: str = field(default="", metadata={"help": "also write the result as JSON to this file"})

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ConfigError(f"--episodes must be >= 1, got {self.episodes}")
        check_seed(self.seed, span=self.episodes)
        if self.out:
            check_output_file(self.out)  # now, not after every episode has run


def _fmt(v: float) -> str:
    return "n/a" if math.isnan(v) else f"{v:.3f}"


def run(config: Config) -> int:
    require("stable_baselines3", "agent", "elden-kitchen evaluate")
    from ..agent.explore.evaluate import evaluate

    ev = agent_errors_as_config_errors(evaluate)(
        config.policy, config.episodes, config.seed, config.deterministic, SETUP_MODULES
    )
    d = ev.to_dict()
    if config.out:
        atomic_write_text(config.out, strict_json(d, indent=2))
    if config.json:
        print(strict_json({k: v for k, v in d.items() if k != "per_episode"}, indent=2))
        return 0
    print(
        f"{ev.method} on {ev.env_label}, checkpoint at {ev.step} steps, {ev.episodes} episodes (seeds {config.seed}..{config.seed + ev.episodes - 1})"
    )
    print(f"success rate      {_fmt(ev.success_rate)}")
    print(f"normalized stage  {_fmt(ev.normalized_stage)}  (prefix-based: stages reached in order)")
    print(f"extrinsic return  {_fmt(ev.ext_return)}")
    print(f"episode length    {_fmt(ev.length)}")
    if ev.stage_rates:
        print("stages reached at some step, each on its own (in any order):")
    for name, rate in ev.stage_rates.items():
        print(f"  stage {name:<24} reached in {rate:.0%}")
    return 0
