"""Where ELDEN's reward comes from in a trained run: per skill, per graph entry and per child row.

    python benchmarks/reward_columns.py docs-or-runs/RUN --episodes 6 --steps 60
    python benchmarks/reward_columns.py runs/cw01/elden/seed0 --episodes 40 --steps 100 --seed 100000 --out rows.md

Loads the run's dynamics learner (model and density threshold) from `RUN/checkpoint.pt`, plays
`--episodes` seeded episodes (seeds 1000, 1001, ...) of uniformly random actions in the run's env (its
config's env and env_kwargs), and scores the transitions as the reward does (the graph score, the
threshold in use, the uncertainty gate, the members' disagreement). Prints per action its mean
disagreement and its four entries with the most, then the share of the summed disagreement that
sits in the action column against its share of the off-diagonal entries, the graph's density in the
action column and among the state parents, and the mean score per parent column. Last, per child row
(`graph.graph_disagreement_rows`): per action and whether the transition changed the state, the mean
raw reward, each row's share of it and how often the row's gate is on (the members disagree on that
factor's next value). `--out` also writes everything printed to a markdown file.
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
from elden_kitchen.agent.explore.rewards import DensityThreshold, reward_parent_columns, uncertain_factors
from elden_kitchen.agent.graph import (
    dependency_graph,
    graph_disagreement_rows,
    member_variance,
    scores_and_outputs,
)
from elden_kitchen.agent.spec import SpecView


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", help="a train run folder with checkpoint.pt (method elden)")
    p.add_argument("--episodes", type=int, default=6)
    p.add_argument("--steps", type=int, default=60, help="steps per episode at most")
    p.add_argument("--seed", type=int, default=0, help="seed of the random actions")
    p.add_argument("--out", default=None, help="also write the tables to this markdown file")
    p.add_argument(
        "--score",
        default=None,
        help="graph score to use instead of the run's (e.g. jacobian: the exact Jacobian; probe); the "
        "threshold is then a fresh density rule at the run's target on these transitions",
    )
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
    obs_l, act_l, changed_l = [], [], []
    for ep in range(a.episodes):
        o, _ = env.reset(seed=1000 + ep)
        for _ in range(a.steps):
            act = int(rng.integers(env.action_space.n))  # type: ignore[attr-defined]
            before = flatten_obs(spec, o)
            obs_l.append(before)
            act_l.append(act)
            o, _, term, trunc, _ = env.step(act)
            changed_l.append(bool((flatten_obs(spec, o) != before).any()))
            if term or trunc:
                break
    obs, acts, changed = np.stack(obs_l), np.array(act_l), np.array(changed_l)
    out: list[str] = []

    def say(line: str = "") -> None:
        print(line)
        out.append(line)

    m = learner.model
    n = spec.n_factors
    if a.score:  # the run's top-classes setting, another score, its own density threshold
        scores, raw = scores_and_outputs(m, obs, acts, score=a.score)
        # over the columns the run's reward thresholds (reward_parents "state": the state parents only)
        threshold = DensityThreshold(cfg.target_density).update(
            reward_parent_columns(scores, cfg.reward_parents)
        )
    else:
        scores, raw = scores_and_outputs(m, obs, acts)  # (B, E, N, N+1)
        threshold = learner.epsilon
    graph = dependency_graph(scores, threshold)
    gate = uncertain_factors(m, spec, obs, acts, raw)
    var = member_variance(graph & gate[:, None, :, None], torch.float64)  # (B, N, N+1)
    cols = [*spec.names, "action"]
    off = ~torch.eye(n, n + 1, dtype=torch.bool)
    score = a.score or f"the run's ({m.config.graph_score})"
    say(f"run {a.run}: {len(obs)} random-action transitions, score {score}, threshold {threshold:.4g}")
    say("| action | n | mean disagreement (the raw reward) | entries with the most |")
    say("|---|---|---|---|")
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
        say(f"| {label} | {int(sel.sum())} | {float(var[sel][:, off].mean()):.4f} | {ents} |")
    share = float(var[:, :, n].sum() / var[:, off].sum())
    say(
        f"\naction column: {share:.2f} of the summed disagreement, {n}/{int(off.sum())} = "
        f"{n / int(off.sum()):.2f} of the off-diagonal entries"
    )
    state_off = ~torch.eye(n, dtype=torch.bool)
    say(
        f"graph density: action column {float(graph[..., n].float().mean()):.3f}, state parents "
        f"{float(graph[..., :n][:, :, state_off].float().mean()):.3f}"
    )
    mean = scores.mean(dim=(0, 1))
    say(
        "mean score per parent column: "
        + ", ".join(f"{c} {float(mean[:, i].mean()):.3f}" for i, c in enumerate(cols))
    )
    # the reward's own columns (reward_parents "state" leaves the action out of the threshold and graph)
    if cfg.reward_parents == "state":
        g = dependency_graph(scores[..., :n], threshold)
    else:
        g = graph
    rows = graph_disagreement_rows(g & gate[:, None, :, None]).to(torch.float64)  # (B, N)
    reward = rows.sum(-1)
    by_action = [float(reward[torch.as_tensor(acts == k)].mean()) for k in np.unique(acts)]
    low, high = min(by_action), max(by_action)
    ratio = f"{high / low:.2f}" if low > 0 else "unbounded: an action earns nothing"
    say(
        f"\nmean raw reward {float(reward.mean()):.5f}: transitions that changed the state "
        f"{float(reward[torch.as_tensor(changed)].mean()):.5f}, that did not "
        f"{float(reward[torch.as_tensor(~changed)].mean()):.5f}; per action {low:.5f} to "
        f"{high:.5f} (max / min {ratio})"
    )
    say("\nper child row: mean raw reward, and per row its share of that reward / how often its gate is on")
    say(f"| action | state | n | mean reward | {' | '.join(spec.names)} |")
    say("|---|---|---|---|" + "---|" * n)
    groups = [(names[k] if names else str(k), acts == k) for k in range(int(env.action_space.n))]  # type: ignore[attr-defined]
    for label, sel in [*groups, ("all", np.ones(len(acts), bool))]:
        for state, mask in (("changed", changed), ("unchanged", ~changed)):
            idx = torch.as_tensor(np.flatnonzero(sel & mask))
            if len(idx) == 0:
                continue
            share = rows[idx].sum(0) / max(float(reward[idx].sum()), 1e-300)
            on = gate[idx].to(torch.float64).mean(0)
            cells = " | ".join(f"{float(x):.2f} / {float(g):.2f}" for x, g in zip(share, on))
            say(f"| {label} | {state} | {len(idx)} | {float(reward[idx].mean()):.5f} | {cells} |")
    if a.out:
        with open(a.out, "w") as fh:
            extra = f" --score {a.score}" if a.score else ""
            fh.write(f"`python benchmarks/reward_columns.py {a.run} --episodes {a.episodes} --steps {a.steps} "
                     f"--seed {a.seed}{extra}` (episode seeds 1000..)\n\n")  # fmt: skip
            fh.write("\n".join(out) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
