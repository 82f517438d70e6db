"""Where ELDEN's reward comes from in a trained run: per skill and per graph entry, from its checkpoint.

    python benchmarks/reward_columns.py docs-or-runs/RUN --episodes 6 --steps 60

Loads the run's dynamics learner (model and density threshold) from `RUN/checkpoint.pt`, plays
`--episodes` seeded episodes (seeds 1000, 1001, ...) of uniformly random actions in the run's env (its
config's env and env_kwargs), and scores the transitions as the reward does (the graph score, the
threshold in use, the uncertainty gate, the members' disagreement). Prints per action its mean
disagreement and its four entries with the most, then the share of the summed disagreement that
sits in the action column against its share of the off-diagonal entries, the graph's density in the
action column and among the state parents, and the mean score per parent column.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import torch

import elden_kitchen  # noqa: F401  (registers the envs)
from elden_kitchen.agent.collect import flatten_obs
from elden_kitchen.agent.explore.checkpoint import load_checkpoint
from elden_kitchen.agent.explore.config import TrainConfig, parse_env_kwargs
from elden_kitchen.agent.explore.learner import DynamicsLearner
from elden_kitchen.agent.explore.rewards import _uncertain_factors
from elden_kitchen.agent.graph import dependency_graph, scores_and_outputs
from elden_kitchen.agent.spec import SpecView


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", help="a train run folder with checkpoint.pt (method elden)")
    p.add_argument("--episodes", type=int, default=6)
    p.add_argument("--steps", type=int, default=60, help="steps per episode at most")
    p.add_argument("--seed", type=int, default=0, help="seed of the random actions")
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    payload = load_checkpoint(a.run)
    cfg = TrainConfig.from_dict(payload["config"])
    if cfg.method != "elden":
        raise SystemExit(f"{a.run}: method {cfg.method!r}; this reads ELDEN's graph reward")
    env = gym.make(cfg.env, **parse_env_kwargs(cfg.env_kwargs)).unwrapped
    spec = SpecView.of(env.factor_spec)  # type: ignore[attr-defined]
    learner = DynamicsLearner(env.factor_spec, cfg)  # type: ignore[attr-defined]
    learner.load_state_dict(payload["learner"])
    names = getattr(env, "skill_names", None) or getattr(env, "action_names", None)
    rng = np.random.default_rng(a.seed)
    obs_l, act_l = [], []
    for ep in range(a.episodes):
        o, _ = env.reset(seed=1000 + ep)
        for _ in range(a.steps):
            act = int(rng.integers(env.action_space.n))  # type: ignore[attr-defined]
            obs_l.append(flatten_obs(spec, o))
            act_l.append(act)
            o, _, term, trunc, _ = env.step(act)
            if term or trunc:
                break
    obs, acts = np.stack(obs_l), np.array(act_l)
    m = learner.model
    scores, raw = scores_and_outputs(m, obs, acts)  # (B, E, N, N+1)
    graph = dependency_graph(scores, learner.epsilon)
    gate = _uncertain_factors(m, spec, obs, acts, raw)
    var = (graph & gate[:, None, :, None]).to(torch.float64).var(1, unbiased=True)  # (B, N, N+1)
    n = spec.n_factors
    cols = [*spec.names, "action"]
    off = ~torch.eye(n, n + 1, dtype=torch.bool)
    print(f"run {a.run}: {len(obs)} random-action transitions, threshold {learner.epsilon:.4g}")
    print("| action | n | mean disagreement (the raw reward) | entries with the most |")
    print("|---|---|---|---|")
    for k in range(int(env.action_space.n)):  # type: ignore[attr-defined]
        sel = torch.as_tensor(acts == k)
        if not bool(sel.any()):
            continue
        v = var[sel].mean(0) * off
        top = torch.topk(v.flatten(), 4)
        ents = ", ".join(
            f"{cols[int(i) // (n + 1)]} <- {cols[int(i) % (n + 1)]} {float(x):.2f}"
            for x, i in zip(top.values, top.indices)
        )
        label = names[k] if names else str(k)
        print(f"| {label} | {int(sel.sum())} | {float(var[sel][:, off].mean()):.4f} | {ents} |")
    share = float(var[:, :, n].sum() / var[:, off].sum())
    print(
        f"\naction column: {share:.2f} of the summed disagreement, {n}/{int(off.sum())} = "
        f"{n / int(off.sum()):.2f} of the off-diagonal entries"
    )
    state_off = ~torch.eye(n, dtype=torch.bool)
    print(
        f"graph density: action column {float(graph[..., n].float().mean()):.3f}, state parents "
        f"{float(graph[..., :n][:, :, state_off].float().mean()):.3f}"
    )
    mean = scores.mean(dim=(0, 1))
    print(
        "mean score per parent column: "
        + ", ".join(f"{c} {float(mean[:, i].mean()):.3f}" for i, c in enumerate(cols))
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
