"""What the intrinsic reward pays for: its mean per action and per effect, over a training run.

    python benchmarks/reward_by_action.py --env elden_kitchen/CarWash-v0 --method elden --steps 30000 --split change
    python benchmarks/reward_by_action.py --env elden_kitchen/CarWash-v0 --method curiosity --steps 30000 --out runs/rba_curiosity
    python benchmarks/reward_by_action.py --env elden_kitchen/Kitchen-v0 --env-kwargs task=pot_on_stove --steps 24000 --workers 1 --n-steps 50

Trains one run exactly as `elden-kitchen train` does (`agent.explore.train.Run`, the training
defaults plus the flags given) and, at each rollout's end, reads the rollout's transitions and the
intrinsic rewards the wrapper adds to PPO's reward (scaled by the coefficient and centred, as PPO
sees them; `reward_at="rollout"`, the default). Per window of env steps it prints, for each action,
its share of the policy's actions and its mean intrinsic reward, split by whether the transition was
an interaction: an edge between two state factors in the env's ground truth
(`info["local_dependencies"]`, read here for the analysis only; envs without it: whether any factor's
value changed; `--split change` takes that for every env), and the same over all actions. A positive mean where nothing interacts, or a negative
one on what the task needs, says which behaviour the reward pays for. Steps before the model starts
(warm-up) are left out.
"""

from __future__ import annotations

import argparse
import tempfile
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from elden_kitchen.agent.explore.config import TrainConfig
from elden_kitchen.agent.explore.train import Run


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="elden_kitchen/CarWash-v0")
    p.add_argument("--method", default="elden", choices=["elden", "curiosity", "disagreement", "cai"])
    p.add_argument("--steps", type=int, default=30000)
    p.add_argument("--windows", type=int, default=3, help="equal windows of the run's steps")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--coef", type=float, default=1.0,
        help="intrinsic reward coefficient (1: the committed results'; train's default is 0.1 since session 8)",
    )  # fmt: skip
    p.add_argument(
        "--env-kwargs", nargs="*", default=[], help="KEY=VALUE env arguments (e.g. task=pot_on_stove)"
    )
    p.add_argument("--n-steps", type=int, default=None, help="steps per env per rollout (default: train's)")
    p.add_argument("--workers", type=int, default=None, help="env worker processes (default: train's)")
    p.add_argument(
        "--split", choices=["interaction", "change"], default="interaction",
        help="split each action's transitions by ground-truth interaction, or by whether the state changed",
    )  # fmt: skip
    p.add_argument("--out", default=None, help="run folder (default: a temporary one)")
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    import elden_kitchen  # noqa: F401  (registers the envs)

    out = a.out or tempfile.mkdtemp(prefix="reward_by_action_")
    cfg = TrainConfig(
        env=a.env, method=a.method, seed=a.seed, steps=a.steps, out=str(out), progress=False,
        intrinsic_coef=a.coef, checkpoint_every=10**9, env_kwargs=tuple(a.env_kwargs),
        **({"workers": a.workers} if a.workers is not None else {}),
        **({"n_steps": a.n_steps} if a.n_steps is not None else {}),
    )  # fmt: skip
    if cfg.reward_at != "rollout":
        raise SystemExit("reward_by_action.py reads the rollout-end rewards: run with reward_at='rollout'")
    run = Run(cfg)
    names: tuple[str, ...] = ()
    for attr in ("action_names", "skill_names"):  # the grid worlds' and the kitchen's
        try:
            names = tuple(run.raw_venv.get_attr(attr, indices=[0])[0])
            break
        except AttributeError:
            continue
    if not names:
        names = tuple(f"action {i}" for i in range(int(run.raw_venv.action_space.n)))
    wrapper = run.venv
    inner = wrapper.score_rollout
    # Ground truth, for this analysis only: per vector step, whether each transition had an edge between
    # two state factors (an interaction), from the envs' info["local_dependencies"].
    interactions: list[np.ndarray | None] = []
    raw_step_wait = run.raw_venv.step_wait

    def step_wait() -> Any:
        result = raw_step_wait()
        deps = [i.get("local_dependencies") for i in result[3]]
        if any(d is None for d in deps):
            interactions.append(None)
        else:
            g = np.stack([np.asarray(d, bool)[:, :-1] for d in deps])  # (envs, N, N): parents, no action
            n = g.shape[1]
            interactions.append(np.asarray((g & ~np.eye(n, dtype=bool)).any(axis=(1, 2))))
        return result

    run.raw_venv.step_wait = step_wait  # type: ignore[method-assign]
    # per window: action -> [count, r_int sum with interaction, n, sum without, n]
    stats: dict[int, dict[int, list[float]]] = defaultdict(lambda: defaultdict(lambda: [0, 0.0, 0, 0.0, 0]))
    width = max(1, a.steps // a.windows)

    def score_rollout() -> np.ndarray | None:
        steps: list[tuple[Any, ...]] = list(wrapper._deferred)
        r_int = inner()
        if r_int is None:
            return r_int
        t0 = int(run.model.num_timesteps) - len(steps) * cfg.n_envs
        truth = interactions[-len(steps) :]
        for t, (obs, act, nxt, started) in enumerate(steps):
            if not started:
                continue
            w = min((t0 + t * cfg.n_envs) // width, a.windows - 1)
            edge = truth[t]
            changed = (
                edge if edge is not None else np.abs(np.asarray(nxt) - np.asarray(obs)).max(axis=1) > 1e-6
            )
            for i, action in enumerate(np.asarray(act).reshape(-1)):
                row = stats[w][int(action)]
                row[0] += 1
                k = 1 if changed[i] else 3
                row[k] += float(r_int[t, i])
                row[k + 1] += 1
        interactions.clear()
        return r_int

    wrapper.score_rollout = score_rollout  # type: ignore[method-assign]
    try:
        run.model.learn(a.steps, callback=run.callback, reset_num_timesteps=False)
    finally:
        run.close()

    def mean(s: float, n: float) -> str:
        return f"{s / n:+.4f}" if n else "-"

    print(
        f"env {a.env}, method {a.method}, seed {a.seed}, {a.steps} steps, intrinsic coefficient {a.coef}; "
        "intrinsic reward as PPO gets it (scaled, centred), per transition"
    )
    for w in sorted(stats):
        rows = stats[w]
        total = sum(r[0] for r in rows.values())
        print(f"\nsteps {w * width}-{min((w + 1) * width, a.steps)} ({total} scored transitions)")
        yes, no = (
            ("interaction", "no interaction")
            if a.split == "interaction"
            else ("changes the state", "changes nothing")
        )
        print(f"| action | share | mean r_int, {yes} | n | mean r_int, {no} | n |")
        print("|---|---|---|---|---|---|")
        for k in sorted(rows):
            c, sc, nc, su, nu = rows[k]
            print(f"| {names[k]} | {c / total:.3f} | {mean(sc, nc)} | {nc} | {mean(su, nu)} | {nu} |")
        sc = sum(r[1] for r in rows.values())
        nc = sum(r[2] for r in rows.values())
        su = sum(r[3] for r in rows.values())
        nu = sum(r[4] for r in rows.values())
        print(f"| all | 1.000 | {mean(sc, nc)} | {nc} | {mean(su, nu)} | {nu} |")
    print(f"\nrun folder: {Path(out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
