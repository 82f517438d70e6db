"""Wall time per training step of ELDEN against PPO alone, with its breakdown, in one run.

    python benchmarks/train_step.py --env elden_kitchen/Thawing-v0
    python benchmarks/train_step.py --env elden_kitchen/Kitchen-v0 --rollouts 2 --n-steps 25

Builds the runs exactly as `elden-kitchen train` does (`agent.explore.train.Run`: stock SB3 PPO, the
intrinsic-reward VecEnv wrapper, the dynamics callback), lets each finish its warm-up untimed, then
times whole rollouts + PPO updates of every variant in turns (none, elden, elden, ... so that load
from other jobs falls on all alike). Per vectorized env step (n_envs transitions):

- env: the envs' own step (`VecEnv.step_wait` under the wrapper);
- reward: the intrinsic reward (`DynamicsLearner.reward`);
- dynamics: the dynamics model's updates (`DynamicsLearner.update`); with `overlap_updates` the time
  the main thread waited for them (the rest ran beside the env step; with `train_at="rollout"` beside
  PPO's update and the next rollout's collection), and `dyn thread` their own time;
- PPO: SB3's `train()` (the policy and value updates after each rollout), per step of the rollout;
- other: the rest (policy forward while collecting, observation encoding, replay, the callback).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from elden_kitchen.agent.explore.config import TrainConfig
from elden_kitchen.agent.explore.train import Run

PARTS = ("env", "reward", "dynamics", "ppo", "other")


class Timed:
    """One run with timers around the env step and PPO's train()."""

    def __init__(self, config: TrainConfig):
        import elden_kitchen  # noqa: F401  (registers the envs)

        self.run = Run(config)
        self.config = config
        self.env_s = 0.0
        self.ppo_s = 0.0
        venv, model = self.run.raw_venv, self.run.model
        self._wrap(venv, "step_wait", "env_s")
        self._wrap(model, "train", "ppo_s")
        self.run.callback.progress = None

    def _wrap(self, obj: Any, name: str, acc: str) -> None:
        inner: Callable[..., Any] = getattr(obj, name)

        def timed(*a: Any, **kw: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return inner(*a, **kw)
            finally:
                setattr(self, acc, getattr(self, acc) + time.perf_counter() - t0)

        setattr(obj, name, timed)

    def learn(self, steps: int) -> None:
        self.run.model.learn(steps, callback=self.run.callback, reset_num_timesteps=False)

    def rollout(self, count: int = 1) -> dict[str, float]:
        """`count` timed rollouts with their PPO updates, and the wait for a dynamics block still
        running after them (`train_at="rollout"` with `overlap_updates`: it would otherwise run
        during the next variant's turn) -> seconds per vector step of each part."""
        lr = self.run.learner
        sec0 = dict(lr.seconds) if lr is not None else {"reward": 0.0, "dynamics": 0.0}
        wait0 = lr.waited_s if lr is not None else 0.0
        env0, ppo0 = self.env_s, self.ppo_s
        t0 = time.perf_counter()
        self.learn(count * self.config.rollout_size)
        if lr is not None:
            lr.wait()
        wall = time.perf_counter() - t0
        sec = lr.seconds if lr is not None else sec0
        n = count * self.config.n_steps
        dyn = (sec["dynamics"] - sec0["dynamics"]) / n
        overlap = lr is not None and self.config.overlap_updates
        parts = {
            "env": (self.env_s - env0) / n,
            "reward": (sec["reward"] - sec0["reward"]) / n,
            "dynamics": (lr.waited_s - wait0) / n if overlap and lr is not None else dyn,
            "ppo": (self.ppo_s - ppo0) / n,
        }
        parts["other"] = wall / n - sum(parts.values())
        parts["dyn thread"] = dyn if overlap else 0.0
        parts["total"] = wall / n
        return parts

    def close(self) -> None:
        self.run.close()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="elden_kitchen/Thawing-v0")
    p.add_argument(
        "--variants",
        nargs="+",
        default=[
            "none",
            "elden:probe:1:top2",
            "elden:probe:1:top2+update_every=1",
            "elden:probe:1:top2+update_every=1+per_priority=after",
        ],
        help="none, or elden:<graph score> (agent.graph.score_variant names), each optionally with "
        "+field=value TrainConfig overrides; the defaults: PPO alone, ELDEN's defaults, with one dynamics "
        "update per vector step (Table 4), and also with the second priority forward (session 4's default)",
    )
    p.add_argument("--rollouts", type=int, default=3, help="timed turns per variant")
    p.add_argument(
        "--per-turn", type=int, default=1,
        help="rollouts per timed turn (a turn ends when the dynamics updates it started are done: with "
        "train_at=rollout and overlap_updates the first rollout of a turn runs beside no block)",
    )  # fmt: skip
    p.add_argument("--n-envs", type=int, default=8)
    p.add_argument("--n-steps", type=int, default=100, help="steps per env per rollout")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--penalty", action=argparse.BooleanOptionalAction, default=True,
        help="time the dynamics updates after the partial-derivative penalty's annealing window, where a "
        "run spends most of its updates (every dyn_penalty_every-th one with a double backward); "
        "--no-penalty: before it (lambda 0, how this benchmark timed them before session 11)",
    )  # fmt: skip
    a = p.parse_args(argv)
    torch.set_num_threads(1)

    tmp = Path(tempfile.mkdtemp(prefix="train_step_"))
    base = TrainConfig(
        env=a.env, n_envs=a.n_envs, n_steps=a.n_steps, seed=a.seed, progress=False,
        warmup_steps=a.n_envs * a.n_steps, pretrain_updates=20, checkpoint_every=10**9,
        # the run's length sets the penalty's annealing window (fractions of its updates): a budget of
        # the two untimed rollouts puts every timed update past it, as in the bulk of a real run
        steps=2 * a.n_envs * a.n_steps if a.penalty else 10**9,
    )  # fmt: skip
    runs: dict[str, Timed] = {}
    lam: dict[str, float] = {}  # the penalty coefficient when the timed updates begin
    for i, v in enumerate(a.variants):
        name, *overrides = v.split("+")
        method, _, score = name.partition(":")
        cfg = base.replace(method=method, out=str(tmp / str(i)))  # type: ignore[arg-type]
        if score:
            cfg = cfg.replace(graph_score=score)
        for kv in overrides:
            key, _, value = kv.partition("=")
            kind = type(getattr(cfg, key))
            cfg = cfg.replace(**{key: value.lower() in ("1", "true") if kind is bool else kind(value)})
        runs[v] = Timed(cfg)
        runs[v].learn(2 * base.rollout_size)  # warm-up rollout (model starts at its end) + one more
        lr = runs[v].run.learner
        if lr is not None and hasattr(lr.method.config, "lam_schedule"):
            lam[v] = lr.method.config.lam_schedule(lr.n_batches)(lr.trainer.log.steps)
    times: dict[str, list[dict[str, float]]] = {v: [] for v in runs}
    for _ in range(a.rollouts):
        for v, r in runs.items():
            times[v].append(r.rollout(a.per_turn))
    for r in runs.values():
        r.close()

    cols = (*PARTS, "dyn thread")
    med = {v: {k: statistics.median(t[k] for t in ts) for k in (*cols, "total")} for v, ts in times.items()}
    ref = med.get("none", {}).get("total")
    print(
        f"env {a.env}: {a.n_envs} envs x {a.n_steps} steps per rollout, {a.rollouts} timed turns of "
        f"{a.per_turn} rollout(s) per variant, median ms per vector step, torch threads 1, updates "
        f"{'after' if a.penalty else 'before'} the penalty's annealing window"
    )
    print(f"| variant | {' | '.join(cols)} | total | steps/s | x PPO alone |")
    print("|---|" + "---|" * (len(cols) + 3))
    for v, m in med.items():
        ratio = f"{m['total'] / ref:.2f}" if ref else "-"
        cells = " | ".join(f"{m[k] * 1e3:.1f}" for k in cols)
        print(f"| {v} | {cells} | {m['total'] * 1e3:.1f} | {a.n_envs / m['total']:.0f} | {ratio} |")
    if lam:
        print(
            "penalty lambda at the first timed update: " + ", ".join(f"{v} {x:.3g}" for v, x in lam.items())
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
