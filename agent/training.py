"""Training the dynamics ensemble (and the baselines built on it): batches, mixup, the
partial-derivative penalty, and steps that never corrupt the weights.

- Members train on different batches: each step draws an (E, B) index array, one batch per member.
- A step whose loss or gradient norm is not finite is skipped and counted: no optimizer update, so
  weights and Adam state stay as they were.
- Mixup (Beta(alpha, alpha), per sample, partner from a per-member permutation) mixes token inputs
  and targets; meant for discrete data, where it turns one-hot inputs into the interpolation paths
  the gradient score reads. The penalty is evaluated on the unmixed batch.
- The penalty lambda * sum_{i,j} |d p_j / d s_i| (appendix B, Eq. 3) is the L1 norm of the
  prediction's input Jacobian over every output slot of every factor and every input slot of
  every token (state factors and action), averaged over the batch. Its value is estimated without
  bias from one random output slot per factor and sample (times the factor's output count), so it
  costs one double backward instead of one per output slot, and on `penalty_batch` samples per
  member (default 8 of 32), which cuts a penalized step from about 3x to 1.75x a plain one.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol

import numpy as np
import torch
from torch import Tensor

from .data import TransitionDataset
from .errors import AgentConfigError
from .memory import keep_freed_memory
from .model import EnsembleDynamics, Targets


@dataclass
class EncodedData:
    """A training set encoded once as tensors: token inputs and targets."""

    x: Tensor  # (M, T, Dmax)
    cont: Tensor  # (M, N * Omax)
    cat: Tensor  # (M, G, Cmax)

    @classmethod
    def of(cls, model: EnsembleDynamics, data: TransitionDataset, chunk: int = 65_536) -> EncodedData:
        xs, cs, ks = [], [], []
        with torch.no_grad():
            for s in range(0, len(data), chunk):
                sl = slice(s, s + chunk)
                xs.append(model.encode(data.obs[sl], data.action[sl]))
                t = model.targets(data.obs[sl], data.next_obs[sl])
                cs.append(t.cont)
                ks.append(t.cat)
        return cls(torch.cat(xs), torch.cat(cs), torch.cat(ks))

    def __len__(self) -> int:
        return len(self.x)

    def batch(self, idx: Tensor) -> tuple[Tensor, Targets]:
        """idx (E, B) -> inputs (E, B, T, D) and targets with leading (E, B)."""
        return self.x[idx], Targets(self.cont[idx], self.cat[idx])


class StepContext(NamedTuple):
    step: int
    n_batches: int
    rng: np.random.Generator
    gen: torch.Generator


class Trainable(Protocol):
    model: EnsembleDynamics

    def loss(self, x: Tensor, targets: Targets, ctx: StepContext) -> tuple[Tensor, dict[str, float]]: ...

    def parameters(self) -> Any: ...


def mixup(
    x: Tensor, targets: Targets, alpha: float, rng: np.random.Generator, anchor: bool = False
) -> tuple[Tensor, Targets]:
    """Mix each sample with a partner from the same member's batch: lam ~ Beta(alpha, alpha).

    With `anchor`, lam is folded to max(lam, 1 - lam) (as MixMatch does), so mixed sample i is at
    least half sample i: the mixed points have the same distribution (a symmetric Beta, a random
    partner), and each sample's own targets at its mixed input tell how hard it is (the replay's
    priorities, `Elden.sample_nll`). The random draws are the same either way."""
    e, b = x.shape[:2]
    lam_np = rng.beta(alpha, alpha, (e, b))
    if anchor:
        lam_np = np.maximum(lam_np, 1.0 - lam_np)
    lam = torch.as_tensor(lam_np, dtype=x.dtype, device=x.device)
    perm = torch.as_tensor(np.argsort(rng.random((e, b)), axis=1), device=x.device)

    def mix(t: Tensor) -> Tensor:
        other = t.gather(1, perm.view(e, b, *([1] * (t.dim() - 2))).expand_as(t))
        lv = lam.view(e, b, *([1] * (t.dim() - 2)))
        return lv * t + (1 - lv) * other

    return mix(x), Targets(mix(targets.cont), mix(targets.cat))


def jacobian_penalty(model: EnsembleDynamics, x: Tensor, gen: torch.Generator) -> tuple[Tensor, Tensor]:
    """Estimate of sum_{j,i} |d prediction_j / d x_i| per member, averaged over the batch, summed
    over members, differentiable w.r.t. the weights. x: (E, B, T, D).

    Also returns the forward's raw outputs (E, B, N, Omax), so an unmixed step needs one forward."""
    e, n = model.config.ensemble_size, model.layout.n
    xc = model.per_channel(x, e, n).detach().clone().requires_grad_(True)
    raw = model(xc).raw
    pred = model.prediction(raw)
    sizes = torch.as_tensor(model.layout.out_sizes, device=x.device, dtype=x.dtype)
    u = torch.rand(pred.shape[:-1], generator=gen).to(x.device)
    k = (u * sizes).long().clamp(max=pred.shape[-1] - 1)
    sel = pred.gather(-1, k.unsqueeze(-1)).sum()
    (g,) = torch.autograd.grad(sel, xc, create_graph=True)
    pen = (g.abs().sum((-1, -2)) * sizes).sum(-1).mean(1).sum(0)
    return pen, raw


@dataclass
class TrainLog:
    """What a training run did: steps taken and skipped, loss curve, throughput."""

    steps: int = 0
    skipped: int = 0
    seconds: float = 0.0
    samples: int = 0
    history: list[dict[str, float]] = field(default_factory=list)

    @property
    def steps_per_second(self) -> float:
        return self.steps / self.seconds if self.seconds > 0 else float("nan")

    @property
    def samples_per_second(self) -> float:
        """Transitions consumed per second, over all members (steps x E x batch)."""
        return self.samples / self.seconds if self.seconds > 0 else float("nan")

    def to_dict(self) -> dict[str, Any]:
        return {
            "steps": self.steps,
            "skipped": self.skipped,
            "seconds": self.seconds,
            "steps_per_second": self.steps_per_second,
            "samples_per_second": self.samples_per_second,
            "final": self.history[-1] if self.history else {},
        }


class Trainer:
    """Adam over a method's parameters, one batch per ensemble member per step."""

    def __init__(self, method: Trainable, seed: int = 0, n_batches: int | None = None):
        keep_freed_memory()  # the next batch reuses this one's freed activations (agent.memory)
        self.method = method
        cfg = method.model.config
        self.config = cfg
        self.n_batches = cfg.n_batches if n_batches is None else int(n_batches)
        if self.n_batches < 0:
            raise AgentConfigError(f"n_batches must be >= 0, got {self.n_batches}")
        self.params = [p for p in method.parameters() if p.requires_grad]
        # The fused kernel: one pass over all weights instead of a dozen foreach ops (the same
        # update; ~2.5x cheaper on the small ensembles here, ~5 % of an exploration update).
        fused = all(
            p.device.type in ("cpu", "cuda") and p.dtype in (torch.float32, torch.float64)
            for p in self.params
        )
        self.opt = torch.optim.Adam(self.params, lr=cfg.lr, fused=fused or None)
        self.rng = np.random.default_rng(seed)
        self.gen = torch.Generator().manual_seed(seed)
        self.log = TrainLog()
        self._step = 0

    def step(self, x: Tensor, targets: Targets) -> dict[str, float] | None:
        """One update from a batch with leading (E, B); None if it was skipped."""
        ctx = StepContext(self._step, self.n_batches, self.rng, self.gen)
        self._step += 1
        loss, stats = self.method.loss(x, targets, ctx)
        if not torch.isfinite(loss):
            self.log.skipped += 1
            return None
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        clip = self.config.grad_clip or float("inf")
        norm = torch.nn.utils.clip_grad_norm_(self.params, clip)
        if not torch.isfinite(norm):
            self.opt.zero_grad(set_to_none=True)
            self.log.skipped += 1
            return None
        self.opt.step()
        self.log.steps += 1
        stats = {"loss": float(loss.detach()), "grad_norm": float(norm), **stats}
        return stats

    def fit(
        self, data: EncodedData, progress: bool = True, desc: str = "train", log_every: int = 100
    ) -> TrainLog:
        e, b = self.config.ensemble_size, self.config.batch_size
        if len(data) < 1:
            raise AgentConfigError("the training set is empty")
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=self.n_batches, desc=desc, unit="batch")
        self.method.train()  # type: ignore[attr-defined]
        t0 = time.perf_counter()
        running: dict[str, float] = {}
        try:
            for k in range(self.n_batches):
                idx = torch.as_tensor(self.rng.integers(0, len(data), (e, b)), device=data.x.device)
                stats = self.step(*data.batch(idx))
                self.log.samples += e * b
                if stats is not None:
                    for key, v in stats.items():
                        running[key] = running.get(key, 0.0) * 0.95 + v * 0.05 if key in running else v
                if (k + 1) % log_every == 0 or k + 1 == self.n_batches:
                    self.log.history.append({"step": k + 1, **running})
                    if bar is not None:
                        bar.set_postfix(
                            loss=f"{running.get('loss', float('nan')):.3g}", skipped=self.log.skipped
                        )
                if bar is not None:
                    bar.update(1)
        finally:
            if bar is not None:
                bar.close()
            self.log.seconds += time.perf_counter() - t0
            self.method.eval()  # type: ignore[attr-defined]
        return self.log
