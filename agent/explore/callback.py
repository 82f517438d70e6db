"""The SB3 callback that feeds and trains the dynamics model online and writes the run's metrics.

Per env step (`_on_step`, after the wrapper has scored the transition with the current model): the
step's transitions (s, a, true s') go into the replay, and with `train_at="step"` the model makes
`updates_per_step` updates (every `update_every` steps), so the next step's reward comes from the updated model, as in the
original's interleaved loop. With `train_at="rollout"` the same number of updates runs in one block at
`_on_rollout_end`, which SB3 calls after the advantages are computed, so it can train the model but
never change this rollout's rewards (unless `reward_at="rollout"`: then the rollout's intrinsic
rewards are computed first, in one batch, added to SB3's rollout buffer, and the returns and advantages
recomputed from the buffer with SB3's own method). Both make the same updates on the same schedule of data;
`train_at="step"` keeps the reward fresh. With `train_at="rollout"` the block starts after the
rollout's row is written, so a row's dynamics columns (`dyn_loss`, `dyn_updates`, `dyn_skipped`,
`dynamics_s`) describe the updates through the previous block: those behind this rollout's reward.
With `overlap_updates` the block runs in the learner's background thread beside PPO's update and the
next rollout's collection (its transitions are staged until the block is done); the next use of the
model waits for it, at the latest the next rollout's scoring: the same run, bit for bit.

At each rollout's end a row of metrics goes to the CSV log and to SB3's logger (TensorBoard), and
the progress bar shows the success rate and normalized stage. Each of `rollout_hooks` (see
`RolloutHook`) then gets the row, and once the model has started, the predicted local dependency
graphs of up to `graph_sample` of the rollout's transitions (evenly spaced, so no RNG is drawn and a
resumed run stays identical) beside their ground truth from `info["local_dependencies"]` when every
env reports it: how `elden-kitchen train --graph-rrd` logs the graphs over training.
"""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Mapping, Sequence
from typing import Any, Protocol, cast

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

from .config import TrainConfig
from .learner import DynamicsLearner
from .runlog import CsvLog
from .vec_env import IntrinsicRewardVecEnv

_PPO_KEYS = {
    "ppo_policy_loss": "train/policy_gradient_loss",
    "ppo_value_loss": "train/value_loss",
    "ppo_entropy_loss": "train/entropy_loss",
    "ppo_approx_kl": "train/approx_kl",
    "ppo_clip_fraction": "train/clip_fraction",
}


def _mean(values: list[float]) -> float:
    v = [x for x in values if not math.isnan(x)]
    return float(np.mean(v)) if v else math.nan


class RolloutHook(Protocol):
    """Called at each rollout's end with the env steps so far, the CSV row, and (None before the
    model starts, or for PPO alone) the predicted graphs (B, N, N+1) as edge frequencies over the
    ensemble, with the ground-truth graphs (B, N, N+1) when the envs report them."""

    def __call__(
        self, step: int, row: Mapping[str, Any], graphs: np.ndarray | None, ground_truth: np.ndarray | None
    ) -> None: ...


class DynamicsCallback(BaseCallback):
    """Adds the agent's transitions to the learner's replay, trains it, logs a row per rollout."""

    def __init__(
        self,
        config: TrainConfig,
        wrapper: IntrinsicRewardVecEnv,
        learner: DynamicsLearner | None,
        log: CsvLog,
        progress: Any = None,
        rollout_hooks: Sequence[RolloutHook] = (),
        graph_sample: int = 256,
    ):
        super().__init__(verbose=0)
        self.config, self.wrapper, self.learner, self.log = config, wrapper, learner, log
        self.progress = progress
        self.rollout_hooks = list(rollout_hooks)
        self.graph_sample = int(graph_sample)
        self._probe: list[tuple[np.ndarray, np.ndarray, np.ndarray | None]] = []
        self.episodes = 0
        self.wall_s = 0.0
        self.last_row: dict[str, Any] = {}
        self._pending = 0
        self._since_update = 0  # started vector steps since the last update (config.update_every)
        self._ppo: dict[str, float] = {}
        self._t_rollout = time.perf_counter()
        self._t_wall = time.perf_counter()
        self._steps_at_start = 0
        self._r_int_sum = 0.0
        self._r_int_n = 0
        self._seconds0: dict[str, float] | None = None  # the learner's seconds at the row's start

    def _on_rollout_start(self) -> None:
        values = self.logger.name_to_value
        self._ppo = {col: float(values[key]) for col, key in _PPO_KEYS.items() if key in values}
        self._t_rollout = time.perf_counter()
        self._steps_at_start = self.num_timesteps
        self._r_int_sum, self._r_int_n = 0.0, 0
        if self.learner is not None and self._seconds0 is None:  # else taken before the block began
            self.learner.wait()
            self._seconds0 = dict(self.learner.seconds)

    def _on_step(self) -> bool:
        infos = self.locals["infos"]
        self._r_int_sum += float(sum(i["r_int"] for i in infos))
        self._r_int_n += len(infos)
        if self.learner is not None:
            if self.wrapper.last_transition is None:
                raise RuntimeError("the env wrapper recorded no transition for this step")
            self.learner.add(*self.wrapper.last_transition)
            if self.rollout_hooks:
                obs, action, _ = self.wrapper.last_transition
                deps = [i.get("local_dependencies") for i in infos]
                truth = None if any(d is None for d in deps) else np.stack([np.asarray(d) for d in deps])
                self._probe.append((np.array(obs), np.array(action), truth))
            if self.learner.started:
                self._since_update += 1
            if self.learner.started and self._since_update >= self.config.update_every:
                self._since_update = 0
                if self.config.train_at == "step" and self.config.overlap_updates:
                    self.learner.update_in_background(self.config.updates_per_step)
                elif self.config.train_at == "step":
                    self.learner.update(self.config.updates_per_step)
                else:
                    self._pending += self.config.updates_per_step
        if self.progress is not None:
            self.progress.update(len(infos))
        return True

    def _on_rollout_end(self) -> None:
        r_int = self.wrapper.score_rollout()  # reward_at="rollout": this rollout's rewards, now
        if r_int is not None:
            buf = cast(OnPolicyAlgorithm, self.model).rollout_buffer
            if r_int.shape != buf.rewards.shape:
                raise RuntimeError(
                    f"the deferred intrinsic rewards {r_int.shape} do not match the rollout {buf.rewards.shape}"
                )
            buf.rewards += r_int.astype(buf.rewards.dtype)
            # SB3 computed the returns before this callback: recompute them with the added reward.
            buf.compute_returns_and_advantage(last_values=self.locals["values"], dones=self.locals["dones"])
            self._r_int_sum += float(r_int.sum())
        if self.learner is not None:
            self.learner.wait()
        now = time.perf_counter()
        self.wall_s += now - self._t_wall
        self._t_wall = now
        eps = self.wrapper.pop_completed()
        self.episodes += len(eps)
        stats = self.wrapper.pop_step_stats()
        buf = cast(OnPolicyAlgorithm, self.model).rollout_buffer
        digest = hashlib.blake2b(
            np.ascontiguousarray(buf.actions).tobytes() + np.ascontiguousarray(buf.rewards).tobytes(),
            digest_size=8,
        ).hexdigest()
        lr = self.learner
        seconds0 = self._seconds0 or {"reward": 0.0, "dynamics": 0.0}
        seconds = lr.seconds if lr is not None else seconds0
        row: dict[str, Any] = {
            "step": self.num_timesteps,
            "episodes": self.episodes,
            "success_rate": _mean([e["success"] for e in eps]),
            "normalized_stage": _mean([e["normalized_stage"] for e in eps]),
            "ext_return": _mean([e["ext_return"] for e in eps]),
            "int_return": _mean([e["int_return"] for e in eps]),
            "ep_length": _mean([e["length"] for e in eps]),
            "r_int_mean": self._r_int_sum / self._r_int_n if self._r_int_n else math.nan,
            "dyn_loss": lr.pop_loss() if lr is not None else math.nan,
            "dyn_updates": lr.updates if lr is not None else 0,
            "dyn_skipped": lr.skipped if lr is not None else 0,
            "replay_size": len(lr.replay) if lr is not None else 0,
            "graph_density": stats.get("graph_density", math.nan),
            "graph_disagreement": stats.get("graph_disagreement", math.nan),
            "r_int_raw_mean": stats.get("r_int_raw", math.nan),
            "epsilon": stats.get("epsilon", math.nan),
            **{k: self._ppo.get(k, math.nan) for k in _PPO_KEYS},
            "rollout_digest": digest,
            "steps_per_s": (self.num_timesteps - self._steps_at_start) / max(now - self._t_rollout, 1e-9),
            "wall_s": self.wall_s,
            "reward_s": seconds["reward"] - seconds0["reward"],
            "dynamics_s": seconds["dynamics"] - seconds0["dynamics"],
        }
        self.log.write(row)
        self.last_row = row
        for k, v in row.items():
            if k not in ("step", "rollout_digest") and not k.startswith("ppo_"):
                self.logger.record(f"explore/{k}", v)
        if self.rollout_hooks:
            graphs, truth = self._probe_graphs()
            for hook in self.rollout_hooks:
                hook(int(self.num_timesteps), row, graphs, truth)
        self._probe = []
        if self.progress is not None:
            self.progress.set_postfix(
                success=f"{row['success_rate']:.2f}", stage=f"{row['normalized_stage']:.2f}",
                r_int=f"{row['r_int_mean']:.3g}", refresh=False,
            )  # fmt: skip
        self._seconds0 = None
        if lr is not None and self._pending:  # train_at="rollout": the block, after the row
            self._seconds0 = dict(lr.seconds)  # the next row's dynamics_s is this block's time
            if self.config.overlap_updates:
                lr.update_in_background(self._pending)
            else:
                lr.update(self._pending)
            self._pending = 0

    def _probe_graphs(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        lr = self.learner
        if lr is None or not lr.started or not self._probe:
            return None, None
        obs = np.concatenate([p[0] for p in self._probe])
        action = np.concatenate([p[1] for p in self._probe])
        idx = np.unique(np.linspace(0, len(obs) - 1, min(self.graph_sample, len(obs))).round().astype(int))
        graphs = lr.graphs(obs[idx], action[idx])
        truths = [p[2] for p in self._probe if p[2] is not None]
        if len(truths) < len(self._probe):
            return graphs, None
        return graphs, np.concatenate(truths)[idx].astype(np.float64)

    def mark_resumed(self) -> None:
        """Restart the wall clock (time between a checkpoint and a kill is not counted)."""
        self._t_wall = time.perf_counter()

    def state_dict(self) -> dict[str, Any]:
        return {
            "episodes": self.episodes,
            "wall_s": self.wall_s,
            "pending": self._pending,
            "since_update": self._since_update,
            "last_row": self.last_row,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.episodes, self.wall_s = int(state["episodes"]), float(state["wall_s"])
        self._pending, self.last_row = int(state["pending"]), dict(state["last_row"])
        self._since_update = int(state.get("since_update", 0))  # absent before update_every existed
