"""The online dynamics model of an exploration run: the ensemble, its replay, its training, its reward.

Life cycle (all counts in env steps, over all envs):
1. warm-up: transitions go into the prioritized replay; the model does not train and the intrinsic
   reward is exactly 0 (the original: 20k steps, with PPO training all the while);
2. start, once `warmup_steps` transitions are in: input/change normalization is fitted on them (for
   a bounded continuous variable the input scale is at least 10 % and the change scale at least 2 %
   of its declared range, see `_declared_ranges`) and the model makes `pretrain_updates` updates, so the first rewards come from a model that has
   seen the data rather than from random weights;
3. online: `updates_per_step` updates per vectorized env step (Table 4: one per policy step), each
   (member, factor) network on its own prioritized batch; priorities follow that factor's
   per-sample loss (see `replay`), so a rare event in one factor is replayed for its network.

`elden`, `curiosity` and `disagreement` share ELDEN's model and loss (NLL, mixup on categorical
data, the annealed partial-derivative penalty); `cai` trains the pCMI model (random input token
dropped per sample), whose masked forward passes its reward needs.
"""

from __future__ import annotations

import time
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, cast

import numpy as np
import torch

from ..baselines import PCMI
from ..config import BaselineConfig, DynamicsConfig
from ..data import spec_to_dict
from ..errors import AgentConfigError
from ..graph import dependency_graph, dependency_scores, score_variant
from ..method import DetectionMethod, Elden
from ..model import Targets
from ..spec import FactorSpecLike, SpecView
from ..training import Trainer
from .config import TrainConfig
from .replay import PrioritizedReplay
from .rewards import (
    DensityThreshold,
    RewardStats,
    cai_reward,
    curiosity_reward,
    disagreement_reward,
    elden_reward,
)

# Floors of the input and change scales, as fractions of a variable's declared range (see
# DynamicsLearner._declared_ranges).
INPUT_FLOOR = 0.1
CHANGE_FLOOR = 0.02


def dynamics_config(spec: SpecView, config: TrainConfig, n_batches: int) -> DynamicsConfig:
    """The ensemble for an exploration run: Table 2's column for the spec's kind of data (grid
    column when every variable is categorical, else Kitchen's) at `config.dyn_width`."""
    w = config.dyn_width
    categorical = all(v.kind == "categorical" for f in spec.factors for v in f.variables)
    make = DynamicsConfig.grid if categorical else DynamicsConfig.kitchen
    return make(
        ensemble_size=config.ensemble,
        encoder_mlp=(w, w),
        attn_dim=w // 4,
        attn_out=w,
        post_attn_mlp=(w, w),
        lr=config.dyn_lr,
        batch_size=config.dyn_batch,
        n_batches=n_batches,
        lam=config.dyn_lam,
        penalty_every=config.dyn_penalty_every,
        mixup_alpha=config.mixup_alpha if categorical else 0.0,
        mixup_anchor=config.per_priority == "step",
        epsilon=config.epsilon,
        categorical_output=config.categorical_output,
        **score_variant(config.graph_score),
    )


def expected_updates(config: TrainConfig) -> int:
    """Dynamics updates a run of `config.total_steps` makes (sets the penalty's annealing window)."""
    online = max(0, config.total_steps - config.warmup_steps) // config.n_envs // config.update_every
    return config.pretrain_updates + online * config.updates_per_step


class DynamicsLearner:
    """The ensemble, its optimizer, its replay and the intrinsic reward of one run."""

    def __init__(self, spec: FactorSpecLike | Any, config: TrainConfig):
        if not config.uses_model:
            raise AgentConfigError("method 'none' trains no dynamics model; build no DynamicsLearner for it")
        self.spec = SpecView.of(spec)
        self.spec_dict = spec_to_dict(spec)
        self.config = config
        self.n_batches = expected_updates(config)
        dyn = dynamics_config(self.spec, config, self.n_batches)
        self.method: DetectionMethod
        if config.method == "cai":
            self.method = PCMI(spec, dyn, BaselineConfig(pcmi_epsilon=config.cai_epsilon), seed=config.seed)
        else:
            self.method = Elden(spec, dyn, seed=config.seed)
            self.method.record_sample_nll = config.per_priority == "step"
        self._step_nll = isinstance(self.method, Elden) and self.method.record_sample_nll
        self.method.eval()
        self.model = self.method.model
        self.trainer = Trainer(self.method, seed=config.seed, n_batches=self.n_batches)
        act_shape: tuple[int, ...] = () if self.spec.action_n else (self.spec.action_size,)
        act_dtype = np.int64 if self.spec.action_n else np.float32
        self.replay = PrioritizedReplay(
            self.spec.flat_size, act_shape, act_dtype, config.replay_capacity, config.ensemble,
            alpha=config.per_alpha, seed=config.seed, n_factors=self.spec.n_factors,
        )  # fmt: skip
        lay = self.model.layout
        self._cat_factor = torch.as_tensor(lay.out_cat_factor, dtype=torch.long)
        self.threshold: DensityThreshold | None = None
        if config.threshold == "density":
            self.threshold = DensityThreshold(config.target_density)
        self.started = False
        self.seconds = {"reward": 0.0, "dynamics": 0.0}
        self._loss_sum = 0.0
        self._loss_n = 0
        self._pool: ThreadPoolExecutor | None = None
        self._future: Future[None] | None = None
        self._staged: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # adds during an update
        self.waited_s = 0.0  # time callers spent blocked on background updates (not saved)

    # --- background updates (TrainConfig.overlap_updates) ------------------------------------
    def update_in_background(self, n: int) -> None:
        """`update(n)` in this learner's one background thread, so that the caller's next work (the
        policy forward, the env step: waiting on env workers, whose cores then share the update;
        with `train_at="rollout"` PPO's own update and the next rollout's collection) runs beside it.
        `add` meanwhile stages its transitions, and they enter the replay, in order, once the update
        is done; every other method of the learner waits for it first (`wait`), and so does the next
        update: the same updates run on the same data in the same order as `update(n)`, with the
        learner's own random streams, so results are identical. Whoever reads `model`, `method` or
        `replay` directly calls `wait()` first."""
        self.wait()
        if not self.started or n <= 0:
            return
        if self._pool is None:
            threads = torch.get_num_threads()
            self._pool = ThreadPoolExecutor(
                max_workers=1, thread_name_prefix="dynamics-update",
                initializer=torch.set_num_threads, initargs=(threads,),  # a new thread's own setting
            )  # fmt: skip
        self._future = self._pool.submit(self._update, n)

    def wait(self) -> None:
        """Block until the background update is done (its error, if any, is raised here), then put
        the transitions `add` staged meanwhile into the replay."""
        future, self._future = self._future, None
        if future is not None:
            t0 = time.perf_counter()
            try:
                future.result()
            finally:
                self.waited_s += time.perf_counter() - t0
        staged, self._staged = self._staged, []
        for batch in staged:
            self._add(*batch)

    def close(self) -> None:
        """Wait for the background update and stop its thread (a later one starts a new thread)."""
        self.wait()
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    # --- data and training -------------------------------------------------------------------
    def add(self, obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray) -> None:
        """Store a batch of transitions; starts the model once the warm-up is collected. While a
        background update runs (it samples the replay) the batch is staged and stored after it."""
        if self._future is not None:
            self._staged.append((np.array(obs), np.array(action), np.array(next_obs)))
            return
        self.wait()
        self._add(obs, action, next_obs)

    def _add(self, obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray) -> None:
        act = (
            np.asarray(action)
            .astype(self.replay.action.dtype)
            .reshape(len(obs), *self.replay.action.shape[1:])
        )
        self.replay.add(np.asarray(obs, np.float32), act, np.asarray(next_obs, np.float32))
        if not self.started and self.replay.added >= max(self.config.warmup_steps, 2):
            self._start()

    def _start(self) -> None:
        n = len(self.replay)
        self.model.fit_normalization(self.replay.obs[:n], self.replay.action[:n], self.replay.next_obs[:n])
        span = self._declared_ranges()
        for name, frac in (("in_std", INPUT_FLOOR), ("d_std", CHANGE_FLOOR)):
            buf = cast(torch.Tensor, getattr(self.model, name))
            buf.copy_(torch.maximum(buf, torch.as_tensor(frac * span, dtype=buf.dtype, device=buf.device)))
        self.started = True
        self.update(self.config.pretrain_updates)

    def _declared_ranges(self) -> np.ndarray:
        """(D,) high - low of each bounded continuous slot, 0 for unbounded and categorical ones.

        The model scales inputs and changes by their std in the data it is fitted on. In warm-up data
        a variable the agent has not yet affected (melt progress, an object not yet touched) barely
        varies, so later values get standardized sizes of 10^2-10^5: such inputs blow the network's
        outputs up, such changes swamp the loss and, through the priorities, the batches after them.
        So the scales are floored at a fraction of the declared range (INPUT_FLOOR, CHANGE_FLOOR),
        as the original normalized by fixed ranges."""
        span = np.zeros(self.spec.flat_size)
        slot = 0
        for f in self.spec_dict["factors"]:
            for v in f["variables"]:
                size = int(v["size"])
                lo, hi = v.get("low"), v.get("high")
                if (
                    v["kind"] == "continuous"
                    and lo is not None
                    and hi is not None
                    and np.isfinite([lo, hi]).all()
                ):
                    span[slot : slot + size] = float(hi) - float(lo)
                slot += size
        return span

    def batch(self, idx: np.ndarray) -> tuple[torch.Tensor, Targets]:
        """Replay indices (E, N, B), one batch per (member, factor) network, -> per-channel token
        inputs (E, B, N, T, D) (channel j holds batch j) and the targets with each factor's slots
        taken from its own batch."""
        m = self.model
        e, n, b = idx.shape
        flat = idx.reshape(-1)
        obs, nxt = self.replay.obs[flat], self.replay.next_obs[flat]
        with torch.no_grad():
            x = m.encode(obs, self.replay.action[flat])  # (E*N*B, T, D)
            tg = m.targets(obs, nxt)
        x = x.view(e, n, b, *x.shape[1:]).transpose(1, 2)  # (E, B, N, T, D)
        o = m.layout.o_max
        cont = tg.cont.view(e, n, b, n, o).transpose(1, 2)  # (E, B, batch of j, factor k, O)
        jj = torch.arange(n)
        cont = cont[:, :, jj, jj].reshape(e, b, n * o)  # factor j's slots from batch j
        cat = tg.cat.view(e, n, b, *tg.cat.shape[1:]).transpose(1, 2)  # (E, B, N, G, C)
        g = torch.arange(cat.shape[3])
        cat = cat[:, :, self._cat_factor, g]  # (E, B, G, C): group g from its factor's batch
        return x, Targets(cont, cat)

    def update(self, n: int) -> None:
        """n updates, each (member, factor) network on its own prioritized batch; then those
        batches' priorities from each factor's own NLL: with `per_priority="step"` the NLL of the
        update's own forward (the weights before the step, as PER takes the errors its update
        computes; `Elden.sample_nll`), with `"after"` a second forward after the step (the pCMI
        model, whose training forward drops a token, always takes the second forward)."""
        self.wait()
        self._update(n)

    def _update(self, n: int) -> None:
        if not self.started or n <= 0:
            return
        t0 = time.perf_counter()
        b = self.config.dyn_batch
        m = self.model
        self.method.train()
        for _ in range(n):
            idx = self.replay.sample(b)  # (E, N, B)
            x, targets = self.batch(idx)
            stats = self.trainer.step(x, targets)
            if self._step_nll:
                nll = cast(Elden, self.method).sample_nll  # (E, B, N): factor j's NLL on batch j
                assert nll is not None
            else:
                with torch.no_grad():
                    nll = m.nll(m(x).raw, targets)
            self.replay.update(idx, nll.transpose(1, 2).cpu().double().numpy())
            if stats is not None:
                self._loss_sum += float(nll.sum(-1).mean())
                self._loss_n += 1
        self.method.eval()
        self.seconds["dynamics"] += time.perf_counter() - t0

    @property
    def updates(self) -> int:
        self.wait()
        return self.trainer.log.steps

    @property
    def skipped(self) -> int:
        self.wait()
        return self.trainer.log.skipped

    def pop_loss(self) -> float:
        """Mean per-sample NLL (summed over factors) of the updates since the last call [nats]."""
        self.wait()
        out = self._loss_sum / self._loss_n if self._loss_n else float("nan")
        self._loss_sum, self._loss_n = 0.0, 0
        return out

    # --- reward ------------------------------------------------------------------------------
    def reward(
        self, obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray
    ) -> tuple[np.ndarray, RewardStats]:
        """The intrinsic reward of each transition (B,), before the coefficient; 0 before the start."""
        n = len(obs)
        self.wait()
        if not self.started:
            return np.zeros(n), {}
        t0 = time.perf_counter()
        c = self.config
        if c.method == "elden":
            r, stats = elden_reward(self.model, obs, action, self.threshold or c.epsilon, c.reward_parents)
        elif c.method == "curiosity":
            r, stats = curiosity_reward(self.model, obs, action, next_obs)
        elif c.method == "disagreement":
            r, stats = disagreement_reward(self.model, obs, action)
        elif isinstance(self.method, PCMI):
            r, stats = cai_reward(self.method, obs, action, next_obs, c.cai_epsilon)
        else:
            raise RuntimeError(f"method {c.method!r} has no reward")
        self.seconds["reward"] += time.perf_counter() - t0
        return np.nan_to_num(r, nan=0.0, posinf=0.0, neginf=0.0), stats

    @property
    def epsilon(self) -> float:
        """The edge threshold in use: the density rule's current value (before its first batch,
        `config.epsilon`), or the fixed `config.epsilon`."""
        t = self.threshold
        return t.epsilon if t is not None and t.count else self.config.epsilon

    def graphs(self, obs: np.ndarray, action: np.ndarray) -> np.ndarray:
        """The model's local dependency graphs for raw flat states (B, D) and actions: (B, N, N+1)
        edge frequencies over the ensemble members, an edge being score >= `epsilon` (the Jacobian
        graph of agent/graph.py, whatever the reward method; the threshold is read, not updated).
        Needs a started learner."""
        self.wait()
        if not self.started:
            raise RuntimeError("the dynamics model has not started training; no graphs yet")
        g = dependency_graph(dependency_scores(self.model, obs, action), self.epsilon)
        return g.to(torch.float64).mean(1).cpu().numpy()

    # --- checkpoints -------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        self.wait()
        tr = self.trainer
        return {
            "method": {k: v.detach().clone() for k, v in self.method.state_dict().items()},
            "optimizer": tr.opt.state_dict(),
            "trainer_rng": tr.rng.bit_generator.state,
            "trainer_gen": tr.gen.get_state(),
            # Trainer has no state_dict of its own; its step counter drives the penalty schedule.
            "trainer_step": tr._step,
            "trainer_log": (tr.log.steps, tr.log.skipped, tr.log.seconds, tr.log.samples),
            "replay": self.replay.state_dict(),
            "started": self.started,
            "seconds": dict(self.seconds),
            "loss": (self._loss_sum, self._loss_n),
            "threshold": None if self.threshold is None else self.threshold.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.wait()
        tr = self.trainer
        self.method.load_state_dict(state["method"])
        tr.opt.load_state_dict(state["optimizer"])
        tr.rng.bit_generator.state = state["trainer_rng"]
        tr.gen.set_state(state["trainer_gen"])
        tr._step = int(state["trainer_step"])
        tr.log.steps, tr.log.skipped, tr.log.seconds, tr.log.samples = state["trainer_log"]
        self.replay.load_state_dict(state["replay"])
        self.started = bool(state["started"])
        self.seconds = dict(state["seconds"])
        self._loss_sum, self._loss_n = state["loss"]
        if self.threshold is not None and state.get("threshold") is not None:
            self.threshold.load_state_dict(state["threshold"])
        self.method.eval()
