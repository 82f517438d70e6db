"""The living-bonus check (science audit E3) through the training wrapper: PPO on Thawing-v0 with an
uninformative constant intrinsic reward, centred (the default) or not.

A constant bonus c per step with gamma 0.99 and SB3's time-out bootstrapping makes never succeeding
worth c / (1 - gamma); above c = 0.01 success is the worse choice. The wrapper's running-mean centre
turns a constant into 0, so success should be learned as without any bonus. Prints, per variant, the
success rate and mean episode length over the last 8k steps, and writes a CSV of per-rollout rows.

Run: `python benchmarks/living_bonus.py [--steps 32000] [--bonus 0.06] [--seeds 0] [--out PATH]`.
"""

from __future__ import annotations

import argparse
import csv
import os
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback

import elden_kitchen  # noqa: F401  (registers the envs)
from elden_kitchen.agent.explore.config import TrainConfig
from elden_kitchen.agent.explore.policy_obs import PolicyFeatures, extras_of
from elden_kitchen.agent.explore.train import build_ppo, make_venv
from elden_kitchen.agent.explore.vec_env import IntrinsicRewardVecEnv


class ConstantBonus:
    """A stand-in for the dynamics learner: the same reward `bonus` for every transition."""

    started = True

    def __init__(self, bonus: float):
        self.bonus = bonus

    def reward(self, obs: Any, action: Any, next_obs: Any) -> tuple[np.ndarray, dict]:
        return np.full(len(obs), self.bonus), {}


class Episodes(BaseCallback):
    def __init__(self, wrapper: IntrinsicRewardVecEnv):
        super().__init__()
        self.wrapper, self.rows = wrapper, []

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        eps = self.wrapper.pop_completed()
        self.rows.append(
            {
                "step": self.num_timesteps,
                "success_rate": float(np.mean([e["success"] for e in eps])) if eps else float("nan"),
                "ep_length": float(np.mean([e["length"] for e in eps])) if eps else float("nan"),
            }
        )


def run(bonus: float, centre: bool, seed: int, steps: int) -> list[dict]:
    cfg = TrainConfig(env="elden_kitchen/Thawing-v0", method="none", seed=seed, steps=steps, progress=False)
    raw = make_venv(cfg)
    enc = PolicyFeatures(raw.get_attr("factor_spec", [0])[0], extras_of(raw.observation_space))
    learner: Any = ConstantBonus(bonus) if bonus else None
    venv = IntrinsicRewardVecEnv(raw, learner=learner, centre=centre, encoder=enc)
    model = build_ppo(cfg, venv)
    cb = Episodes(venv)
    model.learn(cfg.total_steps, callback=cb)
    venv.close()
    return cb.rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=32_000)
    p.add_argument("--bonus", type=float, default=0.06)
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--out", default="living_bonus.csv")
    a = p.parse_args()
    torch.set_num_threads(1)
    variants = [
        ("no bonus", 0.0, True),
        ("bonus, centred", a.bonus, True),
        ("bonus, not centred", a.bonus, False),
    ]
    with open(a.out, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["variant", "seed", "step", "success_rate", "ep_length"])
        for name, bonus, centre in variants:
            for seed in a.seeds:
                rows = run(bonus, centre, seed, a.steps)
                for r in rows:
                    w.writerow([name, seed, r["step"], r["success_rate"], r["ep_length"]])
                f.flush()
                late = [r for r in rows if r["step"] > a.steps - 8_000]
                sr = np.nanmean([r["success_rate"] for r in late])
                ln = np.nanmean([r["ep_length"] for r in late])
                print(
                    f"{name:20s} seed {seed}: success {sr:.3f}, episode length {ln:.1f} (last 8k steps)",
                    flush=True,
                )


if __name__ == "__main__":
    main()
