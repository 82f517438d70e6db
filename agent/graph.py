"""ELDEN's local dependency graph: |d prediction_j / d input factor i| for all j and i at once.

What is differentiated is the model's *prediction* (standardized change of a continuous variable,
log class probability of a categorical one by default, see `EnsembleDynamics.prediction`), not
the loss: the original differentiated the loss, whose gradient shrinks as the model fits, so a
fixed threshold drifted in meaning.

One batched backward gives the whole Jacobian. The network sees per-channel input copies
X (E, B, N, T, D), and output j of member e depends only on its own copy, so the gradient of the
k-th output slot summed over (e, b, j) w.r.t. X holds every (e, b, j) row separately; the Omax
output slots are handled by one `is_grads_batched` (vmapped) backward over one-hot cotangents.

A factor's entries are reduced to one score per (child j, parent i):
- per input slot, the sensitivity is |dp/dx| for a continuous slot; for a categorical input (and a
  discrete action), one-hot encoded, it is max_c |dp/dx_c - dp/dx_active|: the derivative along the
  simplex edge from the active class towards class c (the path mixup trains on);
- `reduce="max"` (default) takes the largest sensitivity over the child's output slots and the
  parent's input slots, so a factor's size does not inflate its score; `"norm"` takes the
  Frobenius norm of the same block.
Scores have shape (B, E, N, N+1): child factor x (parent factors, action last), self entries
included (metrics drop them).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from .model import EnsembleDynamics


def input_jacobian(model: EnsembleDynamics, x: Tensor) -> Tensor:
    """d prediction / d token inputs for token inputs x (B, T, D): (Omax, E, B, N, T, D)."""
    e, n = model.config.ensemble_size, model.layout.n
    with torch.enable_grad():
        xc = model.per_channel(x.detach(), e, n).clone().requires_grad_(True)
        pred = model.prediction(model(xc).raw)  # (E, B, N, Omax)
        k = pred.shape[-1]
        eye = torch.eye(k, dtype=pred.dtype, device=pred.device)
        cot = eye.view(k, 1, 1, 1, k).expand(k, *pred.shape)
        (jac,) = torch.autograd.grad(pred, xc, grad_outputs=cot, is_grads_batched=True)
    return jac


def reduce_jacobian(model: EnsembleDynamics, jac: Tensor, x: Tensor, reduce: str = "max") -> Tensor:
    """Jacobian (Omax, E, B, N, T, D) at token inputs x (B, T, D) -> scores (B, E, N, T)."""
    lay = model.layout
    sens = jac.abs().flatten(-2)  # (K, E, B, N, T*D)
    groups = torch.as_tensor(lay.in_cat_groups, device=jac.device)
    if groups.numel() and (groups >= 0).any():
        pad = groups < 0
        gidx = groups.clamp(min=0)
        g = jac.flatten(-2)[..., gidx]  # (K, E, B, N, G, C)
        onehot = x.flatten(-2)[:, gidx].masked_fill(pad, 0.0)  # (B, G, C)
        active = (g * onehot[None, None, :, None]).sum(-1, keepdim=True)
        edge = (g - active).abs()
        valid = ~pad.flatten()
        sens = sens.index_copy(-1, groups.flatten()[valid], edge.flatten(-2)[..., valid])
    sens = sens.unflatten(-1, (lay.t, lay.d_max))  # (K, E, B, N, T, D)
    if reduce == "max":
        out = sens.amax(dim=(0, -1))
    elif reduce == "norm":
        out = sens.square().sum(dim=(0, -1)).sqrt()
    else:
        raise ValueError(f"reduce must be 'max' or 'norm', got {reduce!r}")
    return out.permute(1, 0, 2, 3)  # (B, E, N, T)


def dependency_scores(
    model: EnsembleDynamics, obs: Any, action: Any, reduce: str | None = None, chunk: int = 64
) -> Tensor:
    """Each member's dependency scores (B, E, N, N+1) for raw flat states (B, D) and actions.
    `chunk` bounds memory: the batched backward holds Omax copies of the activations."""
    reduce = reduce or model.config.reduce
    x_all = model.encode(obs, action)
    out = []
    for s in range(0, len(x_all), chunk):
        x = x_all[s : s + chunk]
        out.append(reduce_jacobian(model, input_jacobian(model, x), x, reduce).detach())
    return torch.cat(out)


def dependency_graph(scores: Tensor, epsilon: float) -> Tensor:
    """Boolean graph: score >= epsilon (any shape)."""
    return scores >= epsilon


def graph_disagreement(graph: Tensor, exclude_self: bool = True) -> Tensor:
    """Ensemble disagreement on a binary graph (B, E, N, N+1) -> (B,): per entry the unbiased
    variance over members of the 0/1 votes, averaged over entries (self entries left out when
    `exclude_self`). ELDEN's intrinsic reward."""
    g = graph.to(torch.get_default_dtype())
    e = g.shape[1]
    var = g.var(dim=1, unbiased=True) if e > 1 else torch.zeros_like(g[:, 0])  # (B, N, N+1)
    if exclude_self:
        n = var.shape[1]
        keep = ~torch.eye(n, var.shape[2], dtype=torch.bool, device=var.device)
        return var[:, keep].mean(-1)
    return var.flatten(1).mean(-1)
