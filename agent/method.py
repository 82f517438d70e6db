"""A local-dependency detection method: a dynamics ensemble, how it is trained, how it scores.

Every method (ELDEN here, the baselines in `baselines.py`) shares one interface:

    method = Elden(spec, DynamicsConfig(), seed=0)
    log = method.fit(train_dataset)                      # TrainLog
    s = method.scores(obs, action, next_obs)             # (B, N, N+1) numpy, mean over members
    g = s >= method.threshold                            # the deployed graph

`member_scores` gives the per-member (B, E, N, N+1) tensor. `next_obs` is needed only by methods
whose score is a likelihood (pCMI); the others ignore it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
import torch
from torch import Tensor, nn

from .config import BaselineConfig, DynamicsConfig
from .data import TransitionDataset
from .errors import AgentConfigError
from .graph import dependency_scores, intervention_scores, score_variant
from .model import EnsembleDynamics, Targets
from .spec import FactorSpecLike, SpecView
from .training import EncodedData, StepContext, Trainer, TrainLog, jacobian_penalty, mixup


class DetectionMethod(nn.Module):
    """Base class: owns the dynamics ensemble, fits it on a dataset, scores dependencies."""

    name: ClassVar[str] = "base"
    needs_next_obs: ClassVar[bool] = False

    def __init__(
        self,
        spec: FactorSpecLike | Any,
        config: DynamicsConfig | None = None,
        baseline: BaselineConfig | None = None,
        seed: int = 0,
    ):
        super().__init__()
        self.spec = SpecView.of(spec)
        self.config = config or DynamicsConfig()
        self.baseline = baseline or BaselineConfig()
        self.seed = int(seed)
        self.model = EnsembleDynamics(spec, self.config, seed=self.seed)
        self.log: TrainLog | None = None

    @property
    def threshold(self) -> float:
        """The deployed threshold on this method's score."""
        raise NotImplementedError

    def loss(self, x: Tensor, targets: Targets, ctx: StepContext) -> tuple[Tensor, dict[str, float]]:
        raise NotImplementedError

    def member_scores(self, obs: Any, action: Any, next_obs: Any = None) -> Tensor:
        """Per-member scores (B, E, N, N+1) for raw flat states and actions."""
        raise NotImplementedError

    def fit(self, train: TransitionDataset, n_batches: int | None = None, progress: bool = True) -> TrainLog:
        """Train on `train` for n_batches (default: config.n_batches). Normalization statistics are
        taken from the first dataset a method is fitted on."""
        if train.spec.names != self.spec.names or train.spec.sizes != self.spec.sizes:
            raise AgentConfigError(
                f"dataset spec (factors {train.spec.names}, sizes {train.spec.sizes}) differs from the "
                f"method's ({self.spec.names}, {self.spec.sizes})"
            )
        if not bool(self.model.normalized):
            self.model.fit_normalization(train.obs, train.action, train.next_obs)
        data = EncodedData.of(self.model, train)
        trainer = Trainer(self, seed=self.seed, n_batches=n_batches)
        self.log = trainer.fit(data, progress=progress, desc=f"train {self.name}")
        return self.log

    def scores(self, obs: Any, action: Any, next_obs: Any = None, chunk: int = 256) -> np.ndarray:
        """Scores (B, N, N+1), averaged over ensemble members, as float64 numpy."""
        if self.needs_next_obs and next_obs is None:
            raise AgentConfigError(f"method {self.name!r} scores need next_obs (its score is a likelihood)")
        out = []
        n = len(obs)
        for s in range(0, n, chunk):
            sl = slice(s, s + chunk)
            nxt = None if next_obs is None else np.asarray(next_obs)[sl]
            out.append(self.member_scores(np.asarray(obs)[sl], np.asarray(action)[sl], nxt).mean(1))
        return torch.cat(out).detach().cpu().double().numpy()

    def dataset_scores(self, data: TransitionDataset, chunk: int = 256) -> np.ndarray:
        return self.scores(data.obs, data.action, data.next_obs, chunk)


def nll_total(nll: Tensor) -> Tensor:
    """(E, B, N) -> summed over factors, averaged over the batch, summed over members."""
    return nll.sum(-1).mean(1).sum(0)


class Elden(DetectionMethod):
    """ELDEN: the partial-derivative score |d prediction_j / d s_i| (graph.py), trained with NLL,
    mixup (when config.mixup_alpha > 0) and the annealed penalty lambda * sum |d p / d s|."""

    name = "elden"
    record_sample_nll: bool = False
    """When set, each `loss` call leaves `sample_nll`: every sample's own NLL (E, B, N) under the
    weights before the step, from the step's own forward (detached). Unmixed, it is exactly the
    training NLL; under mixup it is the sample's own targets at its mixed input, which with
    `config.mixup_anchor` is at least half the sample itself. The prioritized replay of an
    exploration run reads it instead of a second forward (`DynamicsLearner.update`)."""
    sample_nll: Tensor | None = None

    @property
    def threshold(self) -> float:
        return self.config.epsilon

    def loss(self, x: Tensor, targets: Targets, ctx: StepContext) -> tuple[Tensor, dict[str, float]]:
        cfg = self.config
        lam_now = cfg.lam_schedule(ctx.n_batches)(ctx.step)
        # Every penalty_every-th step carries the penalty, weighted penalty_every times: the same
        # expected gradient for a fraction of its double backward.
        every = cfg.penalty_every
        lam = lam_now * every if ctx.step % every == 0 else 0.0
        pen: Tensor | float = 0.0
        pb = cfg.penalty_batch
        shared = lam > 0 and cfg.mixup_alpha == 0 and (pb == 0 or pb >= x.shape[1])
        mixed = False
        if shared:  # one forward serves both terms
            pen, raw = jacobian_penalty(self.model, x, ctx.gen)
            nll = self.model.nll(raw, targets)
        else:
            if cfg.mixup_alpha > 0:
                xm, tm = mixup(x, targets, cfg.mixup_alpha, ctx.rng, anchor=cfg.mixup_anchor)
                raw = self.model(xm).raw
                nll = self.model.nll(raw, tm)
                mixed = True
            else:
                raw = self.model(x).raw
                nll = self.model.nll(raw, targets)
            if lam > 0:  # batches are random, so the first pb samples are a random subset
                pen, _ = jacobian_penalty(self.model, x[:, :pb] if pb else x, ctx.gen)
        if self.record_sample_nll:
            with torch.no_grad():
                self.sample_nll = self.model.nll(raw.detach(), targets) if mixed else nll.detach()
        total = nll_total(nll)
        loss = total + lam * pen
        e = cfg.ensemble_size
        pen_v = float(pen.detach()) if isinstance(pen, Tensor) else pen
        stats = {"nll": float(total.detach()) / e, "lam": lam_now}
        if lam > 0:  # steps without the penalty leave its running mean alone
            stats["penalty"] = pen_v / e
        return loss, stats

    def member_scores(self, obs: Any, action: Any, next_obs: Any = None) -> Tensor:
        return dependency_scores(self.model, obs, action)

    def with_score(self, variant: str, slot_shifts: Sequence[Sequence[float]] | None = None) -> EldenScore:
        """This trained model scored with another graph score (`graph.score_variant`: e.g.
        `jacobian`, `probe:1:top2`), sharing the weights: compare scores at no training cost.
        `slot_shifts` (only with `intervention`): the interventions' sizes per flat state slot in
        its own unit (`graph.intervention_scores`)."""
        return EldenScore(self, variant, slot_shifts)


class EldenScore(Elden):
    """An ELDEN model (shared, already trained) scored with a given graph score variant."""

    def __init__(self, elden: Elden, variant: str, slot_shifts: Sequence[Sequence[float]] | None = None):
        self.variant_config = score_variant(variant)  # raises on an unknown name, before any work
        if slot_shifts is not None and self.variant_config["graph_score"] != "intervention":
            raise ValueError(
                f"slot_shifts sizes the interventions of the `intervention` score, not {variant!r}"
            )
        super().__init__(elden.spec, elden.config.replace(**self.variant_config), elden.baseline, elden.seed)
        self.model = elden.model
        self.log = elden.log
        self.slot_shifts = slot_shifts
        self.name = f"elden:{variant}" + (":sized" if slot_shifts is not None else "")  # type: ignore[misc]

    def member_scores(self, obs: Any, action: Any, next_obs: Any = None) -> Tensor:
        v = self.variant_config
        if self.slot_shifts is not None:
            return intervention_scores(self.model, obs, action, slot_shifts=self.slot_shifts)
        return dependency_scores(
            self.model, obs, action, score=v["graph_score"], top=v["graph_top_classes"],
            probes=v.get("graph_probes", 1),
        )  # fmt: skip
