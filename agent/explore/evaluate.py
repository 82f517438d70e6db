"""Evaluate a trained policy: success rate and normalized stage over N seeded episodes.

Episode k is reset with seed `seed + k`, and the policy's action sampling (unless deterministic) is
seeded with `seed`, so two evaluations with the same arguments give the same numbers. Actions are
sampled from the policy by default, as during training (the learning curves); `deterministic=True`
takes the most likely action. An episode's stage is its largest `info["normalized_stage"]`; a stage
counts as reached when `info["stages"][name]` held at some step; success when `info["success"]` did.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..collect import make_env
from ..errors import AgentConfigError
from .policy import load_policy
from .train import import_modules


@dataclass(frozen=True)
class Evaluation:
    """episodes: count; success_rate, normalized_stage, ext_return, length: means over episodes;
    stage_rates: {stage: fraction of episodes that reached it}; step: the checkpoint's env steps"""

    env: str
    method: str
    step: int
    episodes: int
    success_rate: float
    normalized_stage: float
    ext_return: float
    length: float
    stage_rates: dict[str, float]
    per_episode: list[dict[str, float]]
    env_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)
    """the keyword arguments the env was made with (a trained policy's: its run's)"""

    @property
    def env_label(self) -> str:
        """The env id with its keyword arguments, for printouts."""
        args = ", ".join(f"{k}={v}" for k, v in self.env_kwargs.items())
        return self.env + (f" ({args})" if args else "")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def evaluate(
    policy: str | Path,
    episodes: int = 20,
    seed: int = 0,
    deterministic: bool = False,
    setup_modules: Sequence[str] = (),
) -> Evaluation:
    """Run a trained policy for `episodes` seeded episodes of its env (see the module docstring).

    policy: a `train` run folder, its checkpoint.pt or its policy.zip (`policy.load_policy`)"""
    if episodes < 1:
        raise AgentConfigError(f"episodes must be >= 1, got {episodes}")
    import_modules(setup_modules)
    trained = load_policy(policy)
    torch.manual_seed(seed)

    def act(obs: Any) -> Any:
        return trained.act(obs, deterministic=deterministic)

    return _run_episodes(
        trained.env, trained.method, trained.step, act, episodes, seed, trained.wrap_env, trained.env_kwargs
    )


def evaluate_random(
    env_id: str,
    episodes: int = 20,
    seed: int = 0,
    setup_modules: Sequence[str] = (),
    env_kwargs: Mapping[str, Any] | None = None,
) -> Evaluation:
    """The same evaluation for uniformly random actions (the env's action space, seeded with
    `seed`): the baseline a trained policy has to beat. Its method is "random", its step 0.
    env_kwargs: the env's keyword arguments (a trained policy's run: `TrainedPolicy.env_kwargs`)."""
    if episodes < 1:
        raise AgentConfigError(f"episodes must be >= 1, got {episodes}")
    import_modules(setup_modules)
    probe = make_env(env_id, env_kwargs)
    space = probe.action_space
    probe.close()
    space.seed(seed)
    return _run_episodes(env_id, "random", 0, lambda obs: space.sample(), episodes, seed, None, env_kwargs)


def _run_episodes(
    env_id: str,
    method: str,
    step: int,
    act: Callable[[Any], Any],
    episodes: int,
    seed: int,
    wrap: Callable[[Any], Any] | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
) -> Evaluation:
    env = make_env(env_id, env_kwargs)
    if wrap is not None:  # the env as the policy saw it (TrainedPolicy.wrap_env)
        env = wrap(env)
    rows: list[dict[str, float]] = []
    reached: dict[str, int] = {}
    try:
        for k in range(episodes):
            obs, info = env.reset(seed=seed + k)
            done, ret, length, success, stage = False, 0.0, 0, False, math.nan
            seen: set[str] = set()
            while not done:
                obs, r, terminated, truncated, info = env.step(act(obs))
                ret += float(r)
                length += 1
                success = success or bool(info.get("success", False))
                if info.get("normalized_stage") is not None:
                    stage = float(np.fmax(stage, float(info["normalized_stage"])))
                seen |= {name for name, v in info.get("stages", {}).items() if v}
                done = bool(terminated or truncated)
            for name in info.get("stages", {}):
                reached[name] = reached.get(name, 0) + (name in seen)
            rows.append({"seed": seed + k, "success": float(success), "normalized_stage": stage,
                         "ext_return": ret, "length": float(length)})  # fmt: skip
    finally:
        env.close()

    def mean(key: str) -> float:
        v = [r[key] for r in rows if not math.isnan(r[key])]
        return float(np.mean(v)) if v else math.nan

    return Evaluation(
        env_id, method, step, episodes, mean("success"), mean("normalized_stage"), mean("ext_return"),
        mean("length"), {name: n / episodes for name, n in reached.items()}, rows, dict(env_kwargs or {}),
    )  # fmt: skip
