"""Intrinsic rewards for a transition (s, a, s') from the online dynamics ensemble, one per sample.

| method | reward (before the coefficient) | range |
|---|---|---|
| `elden` | ensemble variance of the binary local dependency graph G = [score >= epsilon] (agent/graph.py), averaged over the N x (N+1) - N off-diagonal entries; rows of child factors whose next value every member predicts alike are zeroed (the original's dynamics-uncertainty gate, which matters for categorical factors only) | [0, 0.3] for 5 members |
| `curiosity` | prediction error: 1 - exp(-NLL) per member and factor, averaged (the original's 1 - e^{-CE}, with continuous NLLs squashed the same way so the scale is bounded) | [0, 1) |
| `disagreement` | ensemble variance of the predicted standardized change of each continuous slot, entropy [nats] of the members' votes for each categorical one, averaged over slots | >= 0 |
| `cai` | pCMI of the action token (Seitzer et al.'s causal action influence), clipped at 0, averaged over members and child factors [nats] | >= 0 |

`elden` and `cai` also report graph statistics: edge density (off-diagonal edges present, mean over
members) and, for elden, the disagreement itself. All functions take raw flat states (B, D) and
actions (B,) or (B, A) and return float64 numpy arrays of shape (B,).
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np
import torch
from torch import Tensor

from ..baselines import PCMI
from ..graph import dependency_graph, dependency_scores, graph_disagreement
from ..model import EnsembleDynamics
from ..spec import SpecView

RewardStats = dict[str, float]


def _off_diagonal(n: int, t: int, device: torch.device) -> Tensor:
    return ~torch.eye(n, t, dtype=torch.bool, device=device)


def _uncertain_factors(model: EnsembleDynamics, spec: SpecView, obs: Any, action: Any) -> Tensor:
    """(B, N) bool: some member predicts a different next value for some variable of the factor."""
    pred = model.predict(obs, action)  # (E, B, D)
    varies = pred.var(0, unbiased=False) > 0  # (B, D)
    return torch.stack([varies[:, s].any(-1) for s in spec.slices], dim=-1)


def elden_reward(
    model: EnsembleDynamics, obs: Any, action: Any, epsilon: float
) -> tuple[np.ndarray, RewardStats]:
    spec = model.spec
    graph = dependency_graph(dependency_scores(model, obs, action), epsilon)  # (B, E, N, T)
    gate = _uncertain_factors(model, spec, obs, action)
    r = graph_disagreement(graph & gate[:, None, :, None])
    off = _off_diagonal(spec.n_factors, spec.n_factors + 1, graph.device)
    density = graph[:, :, off].to(torch.float64).mean()
    r_np = r.detach().cpu().double().numpy()
    return r_np, {"graph_density": float(density), "graph_disagreement": float(r_np.mean())}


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
