"""Collect transition datasets from any factored env by running its scripted policy.

The env must follow the package conventions: `env.unwrapped.factor_spec` (read through
`SpecView`), a Dict observation keyed by factor name, `info["local_dependencies"]` of shape
(N, N+1) after every step, and `env.unwrapped.make_scripted_policy()`.

With probability `random_fraction` per step the policy's action is replaced by a uniform sample
from the action space (the policy is still called, so a stateful policy keeps its state). The
default 0.2 sits in the 0.1-0.3 range that exposes dependencies the scripted solution never shows
(the original used 0.1 for evaluation) while keeping most episodes on the task's path.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from .data import TransitionDataset, spec_to_dict
from .errors import AgentConfigError, DatasetError
from .spec import SpecView

DEFAULT_RANDOM_FRACTION = 0.2
DEFAULT_TRANSITIONS = 20_000
PAPER_TRANSITIONS = 500_000

# Names accepted besides registered Gymnasium ids: the agent's own synthetic system.
ENV_ALIASES: dict[str, Callable[[], Any]] = {}


def env_aliases() -> dict[str, Callable[[], Any]]:
    """Env names the collector accepts besides registered Gymnasium ids."""
    if not ENV_ALIASES:
        from .synthetic import SyntheticConfig, SyntheticPushEnv

        ENV_ALIASES["synthetic"] = lambda: SyntheticPushEnv(SyntheticConfig())
        ENV_ALIASES["synthetic-continuous"] = lambda: SyntheticPushEnv(SyntheticConfig(action="continuous"))
    return ENV_ALIASES


def make_env(env: str | Callable[[], Any] | Any, env_kwargs: Mapping[str, Any] | None = None) -> Any:
    """An env from a registered Gymnasium id (made with `env_kwargs`), an alias ("synthetic"), a factory
    or an env."""
    if env_kwargs and not isinstance(env, str):
        raise AgentConfigError(
            "env_kwargs apply to a registered env id; pass a factory or an env already made"
        )
    if isinstance(env, str):
        if env in env_aliases():
            if env_kwargs:
                raise AgentConfigError(f"env {env!r} takes no arguments, got {sorted(env_kwargs)}")
            return ENV_ALIASES[env]()
        import gymnasium as gym

        try:
            return gym.make(env, **dict(env_kwargs or {}))
        except gym.error.Error as e:
            raise AgentConfigError(
                f"cannot make env {env!r} ({e}); use a registered Gymnasium id (import the package "
                f"that registers it first) or one of {sorted(ENV_ALIASES)}"
            ) from e
    if callable(env) and not hasattr(env, "step"):
        return env()
    return env


def flatten_obs(spec: SpecView, obs: Mapping[str, Any]) -> np.ndarray:
    """A Dict observation keyed by factor name -> (D,) float32 in the spec's factor order."""
    try:
        parts = [np.asarray(obs[name], np.float32).reshape(-1) for name in spec.names]
    except KeyError as e:
        raise DatasetError(
            f"observation lacks factor {e.args[0]!r}; it has {sorted(obs)}, the spec needs {list(spec.names)}"
        ) from None
    for p, f in zip(parts, spec.factors):
        if p.shape != (f.size,):
            raise DatasetError(f"factor {f.name!r} has {p.size} entries, the spec says {f.size}")
    return np.concatenate(parts)


def collect(
    env: str | Callable[[], Any] | Any,
    max_transitions: int = DEFAULT_TRANSITIONS,
    random_fraction: float = DEFAULT_RANDOM_FRACTION,
    seed: int = 0,
    progress: bool = True,
    out: str | None = None,
    env_id: str | None = None,
    variable_level: bool = False,
    env_kwargs: Mapping[str, Any] | None = None,
    reruns_out: str | None = None,
) -> TransitionDataset:
    """Run the env's scripted policy (with random actions mixed in) for `max_transitions` steps.

    Seeding: the first `reset(seed=seed)` seeds the env, `action_space.seed(seed)` the random
    actions, and a numpy Generator(seed) the coin flips, so two calls with the same seed give the
    same dataset. The last episode may be cut at `max_transitions`. Saved to `out` when given.
    `variable_level` is reserved for variable-level labels, which no env provides yet. `env_kwargs`
    are passed to `gymnasium.make` (e.g. `{"labels": "counterfactual"}` for Kitchen-v0) and recorded
    in the dataset's metadata.

    `reruns_out`: also save the interventional transitions an env reports in
    `info["counterfactual_reruns"]` (Kitchen-v0 with `labels="counterfactual"`: each valid re-run,
    (observation after the intervention, action, next observation)) as a dataset of their own at that
    path, each in the episode of the transition it re-ran, with no labels (`deps` all False,
    `meta["labels"] = "none"`). Training data only: its `deps` are not ground truth.
    """
    if max_transitions < 1:
        raise AgentConfigError(f"max_transitions must be >= 1, got {max_transitions}")
    if not 0.0 <= random_fraction <= 1.0:
        raise AgentConfigError(f"random_fraction must lie in [0, 1], got {random_fraction}")
    if variable_level:
        raise AgentConfigError(
            "variable_level=True: no env provides variable-level labels yet; collect at factor level"
        )
    name = env_id or (env if isinstance(env, str) else None)
    e = make_env(env, env_kwargs)
    owned = e is not env
    base = e.unwrapped
    if not hasattr(base, "factor_spec") or not hasattr(base, "make_scripted_policy"):
        raise AgentConfigError(
            f"env {name or type(base).__name__!r} lacks factor_spec or make_scripted_policy(); "
            "the collector needs both (see elden_kitchen.agent.collect)"
        )
    spec = SpecView.of(base.factor_spec)
    n = spec.n_factors
    policy = base.make_scripted_policy()
    rng = np.random.default_rng(seed)
    e.action_space.seed(seed)

    d = spec.flat_size
    obs_buf = np.empty((max_transitions, d), np.float32)
    next_buf = np.empty((max_transitions, d), np.float32)
    deps_buf = np.empty((max_transitions, n, n + 1), bool)
    ep_buf = np.empty(max_transitions, np.int64)
    act_buf = (
        np.empty(max_transitions, np.int64)
        if spec.action_n
        else np.empty((max_transitions, spec.action_size), np.float32)
    )

    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=max_transitions, desc=f"collect {name or ''}".strip(), unit="tr")
    t, episode, n_random = 0, 0, 0
    reruns: list[tuple[np.ndarray, Any, np.ndarray, int]] = []
    try:
        while t < max_transitions:
            obs, _ = e.reset(seed=seed if episode == 0 else None)
            policy.reset()
            flat = flatten_obs(spec, obs)
            done = False
            while not done and t < max_transitions:
                action = policy(obs)
                if rng.random() < random_fraction:
                    action = e.action_space.sample()
                    n_random += 1
                next_obs, _, terminated, truncated, info = e.step(action)
                if "local_dependencies" not in info:
                    raise DatasetError(
                        "the env reports no info['local_dependencies'] (e.g. a kitchen env made with "
                        "labels='none'); a detection dataset needs them: collect with labels='rules' "
                        "or 'counterfactual'"
                    )
                deps = np.asarray(info["local_dependencies"], dtype=bool)
                if deps.shape != (n, n + 1):
                    raise DatasetError(
                        f"info['local_dependencies'] must have shape ({n}, {n + 1}) (child x parents "
                        f"+ action), got {deps.shape}"
                    )
                if reruns_out is not None:
                    if "counterfactual_reruns" not in info:
                        raise DatasetError(
                            "reruns_out: the env reports no info['counterfactual_reruns']; make "
                            "Kitchen-v0 with labels='counterfactual' (env_kwargs)"
                        )
                    for r_obs, r_action, r_next in info["counterfactual_reruns"]:
                        reruns.append(
                            (flatten_obs(spec, r_obs), r_action, flatten_obs(spec, r_next), episode)
                        )
                next_flat = flatten_obs(spec, next_obs)
                obs_buf[t], next_buf[t], deps_buf[t], ep_buf[t] = flat, next_flat, deps, episode
                act_buf[t] = action
                t += 1
                if bar is not None:
                    bar.update(1)
                obs, flat = next_obs, next_flat
                done = bool(terminated or truncated)
            episode += 1
    finally:
        if bar is not None:
            bar.close()
        if owned:
            e.close()

    meta = {
        "env_id": name,
        "seed": seed,
        "random_fraction": random_fraction,
        "random_actions": n_random,
        "episodes": episode,
        "level": "factor",
        "env_kwargs": dict(env_kwargs or {}),
    }
    data = TransitionDataset.from_arrays(
        spec_to_dict(base.factor_spec), obs_buf, act_buf, next_buf, deps_buf, ep_buf, meta
    )
    if out is not None:
        data.save(out)
    if reruns_out is not None:
        k = len(reruns)
        rerun_data = TransitionDataset.from_arrays(
            spec_to_dict(base.factor_spec),
            np.array([r[0] for r in reruns], np.float32).reshape(k, d),
            np.array([r[1] for r in reruns]).reshape(k, *act_buf.shape[1:]),
            np.array([r[2] for r in reruns], np.float32).reshape(k, d),
            np.zeros((k, n, n + 1), bool),
            np.array([r[3] for r in reruns], np.int64),
            {**meta, "labels": "none", "reruns_of": out},
        )
        rerun_data.save(reruns_out)
    return data
