"""Intrinsic rewards for a transition (s, a, s') from the online dynamics ensemble, one per sample.

| method | reward (before the coefficient) | range |
|---|---|---|
| `elden` | ensemble variance of the binary local dependency graph G = [score >= epsilon] (agent/graph.py), averaged over the N x (N+1) - N off-diagonal entries; rows of child factors whose next value every member predicts alike are zeroed (the original's dynamics-uncertainty gate, which matters for categorical factors only) | [0, 0.3] for 5 members |
| `curiosity` | prediction error: 1 - exp(-NLL) per member and factor, averaged (the original's 1 - e^{-CE}, with continuous NLLs squashed the same way so the scale is bounded) | [0, 1) |
| `disagreement` | ensemble variance of the predicted standardized change of each continuous slot, entropy [nats] of the members' votes for each categorical one, averaged over slots | >= 0 |
| `cai` | pCMI of the action token (Seitzer et al.'s causal action influence), clipped at 0, averaged over members and child factors [nats] | >= 0 |

`elden` and `cai` also report graph statistics: edge density (off-diagonal edges present, mean over
members) and, for elden, the disagreement itself and the threshold used. The elden threshold is fixed
or a `DensityThreshold` that follows the score's scale; `RunningCentre` centres any of the rewards. All functions take raw flat states (B, D) and
actions (B,) or (B, A) and return float64 numpy arrays of shape (B,).
"""

from __future__ import annotations

import math
from typing import Any, cast

import numpy as np
import torch
from torch import Tensor

from ..baselines import PCMI
from ..graph import dependency_graph, graph_disagreement, scores_and_outputs
from ..model import EnsembleDynamics
from ..spec import SpecView

RewardStats = dict[str, float]


def _off_diagonal(n: int, t: int, device: torch.device) -> Tensor:
    return ~torch.eye(n, t, dtype=torch.bool, device=device)


def uncertain_factors(
    model: EnsembleDynamics, spec: SpecView, obs: Any, action: Any, raw: Tensor | None = None
) -> Tensor:
    """(B, N) bool: some member predicts a different next value for some variable of the factor.
    `raw`: the model's raw outputs at (obs, action), if a forward already computed them."""
    pred = model.predict(obs, action) if raw is None else model.prediction_from_raw(obs, raw)  # (E, B, D)
    varies = pred.var(0, unbiased=False) > 0  # (B, D)
    return torch.stack([varies[:, s].any(-1) for s in spec.slices], dim=-1)


class DensityThreshold:
    """An edge threshold that follows the score's scale, keeping the graph's density near a target.

    Why: the Jacobian scores' scale drifts about 25x while the online model trains (science audit,
    §1 row 4: 90 % quantile 0.20 at 2k steps, 5.4 at 8k), so a fixed epsilon gives a graph 8-19x
    denser than the interactions it should mark at one point and an empty one at another. A threshold
    at the (1 - target) quantile of the off-diagonal scores (pooled over samples, members, children
    and parents) marks the `target` share of entries with the largest scores as edges, so the graph
    stays sparse whatever the scale, and child rows whose scores are all small get no edges. It reads
    only the model's own scores: no ground truth.

    The batch quantile is smoothed in log space (scores span decades) with a half-life of `half_life`
    transitions, each transition weighing the same however rewards are batched; the first batch sets
    it. Short, as the scale moves fast early: a lagging threshold gave density 0.41 for a 0.1 target.
    """

    def __init__(self, target: float, half_life: float = 200.0, start: float | None = None):
        if not 0.0 < target < 1.0:
            raise ValueError(f"target density must lie in (0, 1), got {target}")
        if not half_life > 0:
            raise ValueError(f"half_life must be > 0 transitions, got {half_life}")
        self.target = float(target)
        self.decay = 0.5 ** (1.0 / float(half_life))
        self.epsilon = float(start) if start is not None else math.nan
        self.count = 0

    def update(self, scores: Tensor) -> float:
        """Fold a batch of scores (B, E, N, N+1) into the threshold; returns the new threshold."""
        b, n = scores.shape[0], scores.shape[2]
        off = _off_diagonal(n, scores.shape[3], scores.device)
        vals = scores[:, :, off].detach().reshape(-1).to(torch.float64)
        vals = vals[torch.isfinite(vals)]
        if b == 0 or vals.numel() == 0:
            return self.epsilon
        q = max(float(torch.quantile(vals, 1.0 - self.target)), 1e-12)
        if self.count == 0:
            self.epsilon = q
        else:
            keep = self.decay**b
            self.epsilon = math.exp(keep * math.log(self.epsilon) + (1 - keep) * math.log(q))
        self.count += b
        return self.epsilon

    def state_dict(self) -> dict[str, float]:
        return {"epsilon": self.epsilon, "count": self.count}

    def load_state_dict(self, state: dict[str, float]) -> None:
        self.epsilon, self.count = float(state["epsilon"]), int(state["count"])


def elden_reward(
    model: EnsembleDynamics,
    obs: Any,
    action: Any,
    epsilon: float | DensityThreshold,
    parents: str = "all",
) -> tuple[np.ndarray, RewardStats]:
    """ELDEN's reward; `epsilon` a fixed threshold or a `DensityThreshold` (updated with the batch);
    `parents` which columns of the graph it reads (`graph_reward`)."""
    scores, raw = scores_and_outputs(model, obs, action)  # (B, E, N, T); the score's own forward
    gate = uncertain_factors(model, model.spec, obs, action, raw)  # no second forward for the gate
    return graph_reward(scores, gate, epsilon, parents)


def reward_parent_columns(scores: Tensor, parents: str = "all") -> Tensor:
    """The parent columns of `scores` (..., N, N+1) that ELDEN's reward reads (`graph_reward`):
    every one with `parents="all"`, the N state parents (the action column left out) with `"state"`."""
    if parents == "state":
        return scores[..., : scores.shape[-2]]
    if parents != "all":
        raise ValueError(f"parents must be 'all' or 'state', got {parents!r}")
    return scores


def graph_reward(
    scores: Tensor, gate: Tensor, epsilon: float | DensityThreshold, parents: str = "all"
) -> tuple[np.ndarray, RewardStats]:
    """The members' disagreement on the thresholded graph of `scores` (B, E, N, N+1), rows of the
    factors `gate` (B, N) marks uncertain only. `parents="all"` reads every parent column, the action
    last (the original); `"state"` leaves the action column out of the threshold, the graph and the
    disagreement, so the reward follows the dependencies among state factors only."""
    scores = reward_parent_columns(scores, parents)
    eps = epsilon.update(scores) if isinstance(epsilon, DensityThreshold) else float(epsilon)
    graph = dependency_graph(scores, eps)
    r = graph_disagreement(graph & gate[:, None, :, None])
    off = _off_diagonal(scores.shape[2], scores.shape[3], graph.device)
    density = graph[:, :, off].to(torch.float64).mean()
    r_np = r.detach().cpu().double().numpy()
    return r_np, {
        "graph_density": float(density), "graph_disagreement": float(r_np.mean()), "epsilon": eps,
    }  # fmt: skip


@torch.no_grad()
def curiosity_reward(
    model: EnsembleDynamics, obs: Any, action: Any, next_obs: Any
) -> tuple[np.ndarray, RewardStats]:
    nll = model.nll(model(model.encode(obs, action)).raw, model.targets(obs, next_obs))  # (E, B, N)
    r = (-torch.expm1(-nll.clamp(min=0))).mean(dim=(0, 2))
    return r.cpu().double().numpy(), {}


@torch.no_grad()
def disagreement_reward(model: EnsembleDynamics, obs: Any, action: Any) -> tuple[np.ndarray, RewardStats]:
    spec = model.spec
    d_std = cast(Tensor, model.d_std)
    obs_t = torch.as_tensor(np.asarray(obs), dtype=d_std.dtype, device=model.device)
    pred = model.predict(obs_t, action)  # (E, B, D) raw units
    parts: list[Tensor] = []
    slot = 0
    for f in spec.factors:
        for v in f.variables:
            sl = slice(slot, slot + v.size)
            if v.kind == "continuous":
                z = (pred[..., sl] - obs_t[:, sl]) / d_std[sl]
                parts.append(z.var(0))  # (B, size)
            else:
                votes = torch.nn.functional.one_hot(
                    pred[..., slot].round().long().clamp(0, v.n_classes - 1), v.n_classes
                )
                p = votes.to(obs_t.dtype).mean(0)  # (B, C)
                parts.append(-(p * torch.log(p.clamp(min=1e-12))).sum(-1, keepdim=True))
            slot += v.size
    r = torch.cat(parts, dim=-1).mean(-1)
    return r.cpu().double().numpy(), {}


def cai_reward(
    method: PCMI, obs: Any, action: Any, next_obs: Any, epsilon: float
) -> tuple[np.ndarray, RewardStats]:
    cmi = method.member_scores(obs, action, next_obs)  # (B, E, N, T)
    r = cmi[..., -1].clamp(min=0).mean(dim=(1, 2))
    n = cmi.shape[2]
    off = _off_diagonal(n, n + 1, cmi.device)
    density = (cmi[:, :, off] >= epsilon).to(torch.float64).mean()
    return r.detach().cpu().double().numpy(), {"graph_density": float(density)}


class RunningCentre:
    """Subtracts a running mean from the intrinsic reward, so that it never pays for staying alive.

    Why: success ends an episode and SB3 bootstraps time-outs with gamma, so a per-step bonus of mean
    c is worth about c / (1 - gamma) for as long as the episode goes on; with gamma 0.99 any c above
    0.01 makes succeeding (+1, then nothing) the worse choice (the science audit's E3: a constant
    bonus of ELDEN's early size, 0.06, takes PPO's Thawing success from 0.29 to 0.005). A centred
    reward has mean 0 under the current data, so continuing is worth no more than stopping, and a
    constant reward becomes exactly 0: it cannot change which policy is optimal.

    The mean is exponential with a half-life of `half_life` transitions, each transition weighing the
    same whether rewards come one vector step or one rollout at a time; it is updated with a batch
    before the batch is centred (the first batch sets it). The half-life is short because the reward
    drifts fast while the model learns (Thawing: 0.09 -> 0.145 per step within 800 transitions); an
    exponential mean lags a trend by about slope x half_life / ln 2, and that lag is a living bonus.
    """

    def __init__(self, half_life: float = 100.0):
        if not half_life > 0:
            raise ValueError(f"half_life must be > 0 transitions, got {half_life}")
        self.decay = 0.5 ** (1.0 / float(half_life))  # per transition
        self.mean = 0.0
        self.count = 0

    def update(self, r: np.ndarray) -> None:
        r = np.asarray(r, np.float64).reshape(-1)
        if not len(r):
            return
        keep = self.decay ** len(r)
        self.mean = float(r.mean()) if self.count == 0 else keep * self.mean + (1 - keep) * float(r.mean())
        self.count += len(r)

    def __call__(self, r: np.ndarray) -> np.ndarray:
        """The batch's rewards minus the running mean (updated with the batch first)."""
        self.update(r)
        return np.asarray(r, np.float64) - self.mean

    def state_dict(self) -> dict[str, float]:
        return {"mean": self.mean, "count": self.count}

    def load_state_dict(self, state: dict[str, float]) -> None:
        self.mean, self.count = float(state["mean"]), int(state["count"])
