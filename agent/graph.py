"""ELDEN's local dependency graph: |d prediction_j / d input factor i| for all j and i at once.

What is differentiated is the model's *prediction* (standardized change of a continuous variable,
log class probability of a categorical one by default, see `EnsembleDynamics.prediction`), not
the loss: the original differentiated the loss, whose gradient shrinks as the model fits, so a
fixed threshold drifted in meaning.

One batched backward gives the whole Jacobian. The network sees per-channel input copies
X (E, B, N, T, D), and output j of member e depends only on its own copy, so the gradient of the
k-th output slot summed over (e, b, j) w.r.t. X holds every (e, b, j) row separately; the Omax
output slots are handled by one `is_grads_batched` (vmapped) backward over one-hot cotangents.

Cheaper scores (`DynamicsConfig.graph_score`, `graph_top_classes`; the science audit, §2.4):
- `graph_top_classes=2` differentiates, of each categorical output, only its two most likely
  classes (Thawing: 24 output slots -> 6 backward passes). The log-probabilities of classes the
  model rules out respond strongly to inputs and would win the max with spurious scores.
- `graph_score="probe"` pulls back `graph_probes` random +-1 combinations of the selected outputs
  instead of each output slot: one backward per probe, an unbiased estimate of each input slot's
  squared column norm (see `reduce_jacobian`), so the score is an l2 norm over outputs, not a max.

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

from .config import score_variant
from .model import EnsembleDynamics

__all__ = [
    "dependency_graph", "dependency_scores", "graph_disagreement", "input_jacobian", "output_cotangents",
    "reduce_jacobian", "score_variant", "selected_outputs",
]  # fmt: skip


def selected_outputs(model: EnsembleDynamics, raw: Tensor, top: int = 0) -> Tensor:
    """(E, B, N, Omax) bool: the output slots a graph differentiates. Every real slot when
    `top` is 0; else every continuous slot and, of each categorical output variable, only the slots
    of its `top` most likely classes (ties broken by class order)."""
    sel = model.net.out_mask.bool().expand(raw.shape)
    groups = model._cat_gather
    if top <= 0 or not len(model._out_cat_src) or top >= groups.shape[-1]:
        return sel
    logits = model._cat_logits(raw.detach())  # (E, B, G, Cmax), padded classes at NEG
    keep = torch.zeros_like(logits).scatter_(-1, logits.topk(top, dim=-1).indices, 1.0)
    valid = ~model._cat_pad
    flat = sel.flatten(-2).to(raw.dtype).index_copy(-1, groups[valid], keep[..., valid])
    return flat.view(raw.shape) > 0


def output_cotangents(
    model: EnsembleDynamics,
    raw: Tensor,
    score: str = "jacobian",
    top: int = 0,
    probes: int = 1,
    gen: torch.Generator | None = None,
) -> Tensor:
    """The K output directions one batched backward pulls back, (K, E, B, N, Omax).

    `jacobian`: one one-hot direction per selected output slot (K = Omax when every slot is
    selected, else the most any child has selected; a child with fewer gets zero rows). `probe`:
    K = `probes` Rademacher directions over the selected slots (+-1 each, from `gen`)."""
    sel = selected_outputs(model, raw, top)
    k = sel.shape[-1]
    if score == "probe":
        signs = torch.randint(0, 2, (probes, *sel.shape), generator=gen).to(raw.device, raw.dtype)
        return (2 * signs - 1) * sel
    if score != "jacobian":
        raise ValueError(f"score must be 'jacobian' or 'probe', got {score!r}")
    if bool(sel.all()):
        eye = torch.eye(k, dtype=raw.dtype, device=raw.device)
        return eye.view(k, 1, 1, 1, k).expand(k, *raw.shape)
    order = torch.argsort((~sel).to(torch.int8), dim=-1, stable=True)  # selected slots first
    k_used = int(sel.sum(-1).max())
    order = order[..., :k_used]
    on = sel.gather(-1, order).to(raw.dtype)  # (E, B, N, K)
    cot = torch.nn.functional.one_hot(order, k).to(raw.dtype) * on.unsqueeze(-1)
    return cot.movedim(-2, 0)


def input_jacobian(
    model: EnsembleDynamics,
    x: Tensor,
    score: str = "jacobian",
    top: int = 0,
    probes: int = 1,
    gen: torch.Generator | None = None,
) -> Tensor:
    """d prediction / d token inputs for token inputs x (B, T, D) along the output directions of
    `output_cotangents`: (K, E, B, N, T, D). With the defaults, the full Jacobian (K = Omax)."""
    e, n = model.config.ensemble_size, model.layout.n
    with torch.enable_grad():
        xc = model.per_channel(x.detach(), e, n).clone().requires_grad_(True)
        raw = model(xc).raw
        pred = model.prediction(raw)  # (E, B, N, Omax)
        cot = output_cotangents(model, raw, score, top, probes, gen)
        if cot.shape[0] == 1:
            (jac,) = torch.autograd.grad(pred, xc, grad_outputs=cot[0])
            return jac.unsqueeze(0)
        (jac,) = torch.autograd.grad(pred, xc, grad_outputs=cot, is_grads_batched=True)
    return jac


def reduce_jacobian(
    model: EnsembleDynamics, jac: Tensor, x: Tensor, reduce: str = "max", probe: bool = False
) -> Tensor:
    """Jacobian rows (K, E, B, N, T, D) at token inputs x (B, T, D) -> scores (B, E, N, T).

    With `probe`, the K rows are random projections v_k^T J: over them the sensitivity of an input
    slot is the root mean square, an unbiased estimate of the squared l2 norm of that slot's column
    over the selected outputs (Hutchinson), so `max` gives max over the parent's input slots of the
    column norm and `norm` the Frobenius norm of the block."""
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
    if probe:
        sq = sens.square().mean(0)  # (E, B, N, T, D)
        if reduce == "max":
            out = sq.amax(-1).sqrt()
        elif reduce == "norm":
            out = sq.sum(-1).sqrt()
        else:
            raise ValueError(f"reduce must be 'max' or 'norm', got {reduce!r}")
    elif reduce == "max":
        out = sens.amax(dim=(0, -1))
    elif reduce == "norm":
        out = sens.square().sum(dim=(0, -1)).sqrt()
    else:
        raise ValueError(f"reduce must be 'max' or 'norm', got {reduce!r}")
    return out.permute(1, 0, 2, 3)  # (B, E, N, T)


def dependency_scores(
    model: EnsembleDynamics,
    obs: Any,
    action: Any,
    reduce: str | None = None,
    chunk: int = 64,
    score: str | None = None,
    top: int | None = None,
    probes: int | None = None,
) -> Tensor:
    """Each member's dependency scores (B, E, N, N+1) for raw flat states (B, D) and actions.

    `score` (default `config.graph_score`): `jacobian`, the exact |d prediction / d input| over
    the selected outputs (one backward per output slot), or `probe`, its `config.graph_probes`
    random-projection estimate (one backward per probe; the probes come from a generator seeded
    with the model's seed for every call, so equal inputs give equal scores). `top` (default
    `config.graph_top_classes`) selects the outputs (see `selected_outputs`); `probes` defaults to
    `config.graph_probes`. `chunk` bounds memory: the batched backward holds
    K copies of the activations."""
    cfg = model.config
    reduce = reduce or cfg.reduce
    score = score or cfg.graph_score
    top = cfg.graph_top_classes if top is None else top
    probes = cfg.graph_probes if probes is None else probes
    if score not in ("jacobian", "probe"):
        raise ValueError(f"score must be 'jacobian' or 'probe', got {score!r}")
    gen = torch.Generator().manual_seed(model.seed) if score == "probe" else None
    x_all = model.encode(obs, action)
    out = []
    for s in range(0, len(x_all), chunk):
        x = x_all[s : s + chunk]
        jac = input_jacobian(model, x, score, top, probes, gen)
        out.append(reduce_jacobian(model, jac, x, reduce, probe=score == "probe").detach())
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
