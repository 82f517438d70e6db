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

`graph_score="intervention"` is no derivative: the model answers the counterfactual question the
simulator's labels ask (`intervention_scores`). Each parent is intervened on in the input (every
continuous slot shifted by +-`INTERVENTION_SHIFTS` of its input std, or by sizes given per slot in
its own unit (`slot_shifts`: e.g. the kitchen's counterfactual labels' own 1 and 4 cm, 0.02 and 0.5 rad),
every other class of a categorical input, every other discrete action) and the child's score is the largest change of its
predicted next value (standardized change; class probabilities for categorical outputs) over the
parent's interventions. It sees a threshold dependency (the pot on the burner, melt reaching 1),
where a derivative of a saturated prediction vanishes, at the cost of one forward per intervention.

A factor's entries are reduced to one score per (child j, parent i):
- per input slot, the sensitivity is |dp/dx| for a continuous slot; for a categorical input (and a
  discrete action), one-hot encoded, it is max_c |dp/dx_c - dp/dx_active|: the derivative along the
  simplex edge from the active class towards class c (the path mixup trains on). The original took
  the gradient at the active class alone (grad x one-hot); the max over the C - 1 edges is larger:
  on a trained kitchen model the action column (9 skills) scores ~2x the state parents on average
  and holds most of the density rule's edges (docs/results/README.md, kitchen ladder at 24k steps);
- `reduce="max"` (default) takes the largest sensitivity over the child's output slots and the
  parent's input slots, so a factor's size does not inflate its score; `"norm"` takes the
  Frobenius norm of the same block.
Scores have shape (B, E, N, N+1): child factor x (parent factors, action last), self entries
included (metrics drop them).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor

from .config import score_variant
from .model import EnsembleDynamics

__all__ = [
    "INTERVENTION_SHIFTS", "dependency_graph", "dependency_scores", "graph_disagreement", "input_jacobian",
    "intervention_scores", "member_variance", "output_cotangents", "reduce_jacobian", "score_variant",
    "scores_and_outputs", "selected_outputs",
]  # fmt: skip

INTERVENTION_SHIFTS = (0.05, 0.2)
"""Shifts of a continuous input slot for `intervention_scores`, each way [the slot's input std]."""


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
    return _jacobian_and_outputs(model, x, score, top, probes, gen)[0]


def _jacobian_and_outputs(
    model: EnsembleDynamics,
    x: Tensor,
    score: str = "jacobian",
    top: int = 0,
    probes: int = 1,
    gen: torch.Generator | None = None,
) -> tuple[Tensor, Tensor]:
    """`input_jacobian` and the forward's raw outputs (E, B, N, Omax), detached: every channel saw
    the same input, so they are the model's outputs at x."""
    e, n = model.config.ensemble_size, model.layout.n
    with torch.enable_grad():
        xc = model.per_channel(x.detach(), e, n).clone().requires_grad_(True)
        raw = model(xc).raw
        pred = model.prediction(raw)  # (E, B, N, Omax)
        cot = output_cotangents(model, raw, score, top, probes, gen)
        if cot.shape[0] == 1:
            (jac,) = torch.autograd.grad(pred, xc, grad_outputs=cot[0])
            return jac.unsqueeze(0), raw.detach()
        (jac,) = torch.autograd.grad(pred, xc, grad_outputs=cot, is_grads_batched=True)
    return jac, raw.detach()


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


def _interventions(
    model: EnsembleDynamics,
    shifts: tuple[float, ...],
    slot_shifts: Sequence[Sequence[float]] | None = None,
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Edits of the flat token input (T * Dmax): per intervention k its parent token (K,), and the
    slots it sets (K, T*D) bool, to what (K, T*D), and what it adds to the others (K, T*D).
    `slot_shifts` (one sequence per flat state slot, in the slot's own unit) replaces `shifts` (in
    input stds) on the continuous state slots; an empty one leaves its slot alone."""
    lay = model.layout
    width = lay.t * lay.d_max
    cont: list[tuple[int, Sequence[float]]] = [(pos, shifts) for pos in lay.in_cont_dst.tolist()]
    if slot_shifts is not None:  # the slot's own unit -> input stds
        std = model.in_std.detach().cpu().double().numpy()
        cont = [
            (pos, tuple(float(v) / float(std[src]) for v in slot_shifts[src]))
            for pos, src in zip(lay.in_cont_dst.tolist(), lay.in_cont_src.tolist())
        ]
    if not model.spec.action_n:
        cont += [(pos, shifts) for pos in range(lay.act_base, lay.act_base + model.spec.action_size)]
    parent, setm, setv, add = [], [], [], []
    for pos, own_sizes in cont:
        for d in own_sizes:
            for sign in (1.0, -1.0):
                a = torch.zeros(width, dtype=torch.float64)  # exact shifts in a float64 model
                a[pos] = sign * d
                parent.append(pos // lay.d_max)
                setm.append(torch.zeros(width, dtype=torch.bool))
                setv.append(torch.zeros(width, dtype=torch.float64))
                add.append(a)
    for group in lay.in_cat_groups:
        g = [int(q) for q in group if q >= 0]
        for c in g:  # every class: the active one's edit changes nothing, so scores nothing
            m, v = torch.zeros(width, dtype=torch.bool), torch.zeros(width, dtype=torch.float64)
            m[g] = True
            v[c] = 1.0
            parent.append(g[0] // lay.d_max)
            setm.append(m)
            setv.append(v)
            add.append(torch.zeros(width, dtype=torch.float64))
    dev, dt = model.device, model.in_mean.dtype
    return (
        torch.as_tensor(parent, device=dev),
        torch.stack(setm).to(dev),
        torch.stack(setv).to(dev, dt),
        torch.stack(add).to(dev, dt),
    )


def _output_values(model: EnsembleDynamics, raw: Tensor) -> Tensor:
    """Raw outputs (..., N, Omax) -> what an intervention score compares: the standardized change
    of a continuous slot, the probability of a categorical class (padded slots 0)."""
    flat = raw.flatten(-2)
    if len(model._out_cat_src):
        probs = torch.softmax(model._cat_logits(raw), dim=-1)
        ext = torch.cat([flat, flat.new_zeros(*flat.shape[:-1], 1)], dim=-1)
        idx = model._cat_scatter.expand(*probs.shape)
        flat = ext.scatter(-1, idx.flatten(-2), probs.flatten(-2))[..., :-1]
    return flat.view_as(raw) * model.net.out_mask


@torch.no_grad()
def intervention_scores(
    model: EnsembleDynamics,
    obs: Any,
    action: Any,
    shifts: tuple[float, ...] = INTERVENTION_SHIFTS,
    rows: int = 2048,
    slot_shifts: Sequence[Sequence[float]] | None = None,
) -> Tensor:
    """Each member's intervention scores (B, E, N, N+1) for raw flat states (B, D) and actions (see
    the module docstring): score[b, e, j, i] = max over parent i's interventions and child j's
    output slots of |value after the intervention - value at the visited input|. `rows` bounds the
    samples per forward (memory).

    `slot_shifts`: the interventions' sizes per flat state slot in the slot's own unit (metres,
    radians, progress), both ways, instead of `shifts` input stds on every continuous slot; an
    empty entry leaves its slot unintervened. E.g. the sizes a simulator's counterfactual labels
    use (`elden_kitchen.counterfactual.intervention_sizes`), so the model is asked the labels'
    own question. Categorical inputs and the action are intervened as without it."""
    if slot_shifts is not None and len(slot_shifts) != model.spec.flat_size:
        raise ValueError(
            f"slot_shifts needs one entry per flat state slot ({model.spec.flat_size}), got {len(slot_shifts)}"
        )
    x = model.encode(obs, action)  # (B, T, D)
    b, t, d = x.shape
    parent, setm, setv, add = _interventions(model, tuple(shifts), slot_shifts)
    base = _output_values(model, model(x).raw)  # (E, B, N, O)
    k = len(parent)
    flat = x.reshape(b, t * d)
    change = []  # per intervention (E, B, N)
    step = max(1, rows // max(b, 1))
    for s in range(0, k, step):
        sl = slice(s, s + step)
        xi = torch.where(setm[sl, None], setv[sl, None], flat[None] + add[sl, None])  # (k', B, T*D)
        kk = xi.shape[0]
        raw = model(xi.reshape(kk * b, t, d)).raw  # (E, k' B, N, O)
        v = _output_values(model, raw).unflatten(1, (kk, b))  # (E, k', B, N, O)
        change.append((v - base[:, None]).abs().amax(-1).transpose(0, 1))  # (k', E, B, N)
    dk = torch.cat(change)  # (K, E, B, N)
    e, n = dk.shape[1], dk.shape[3]
    out = x.new_zeros(e, b, n, t)
    for tok in range(t):
        sel = parent == tok
        if bool(sel.any()):
            out[..., tok] = dk[sel].amax(0)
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
    return scores_and_outputs(model, obs, action, reduce, chunk, score, top, probes)[0]


def scores_and_outputs(
    model: EnsembleDynamics,
    obs: Any,
    action: Any,
    reduce: str | None = None,
    chunk: int = 64,
    score: str | None = None,
    top: int | None = None,
    probes: int | None = None,
) -> tuple[Tensor, Tensor | None]:
    """`dependency_scores` and, for the derivative scores, the raw outputs (E, B, N, Omax) of the
    forward they differentiate (None for `intervention`): what the model predicts at (obs, action),
    for a caller that needs both (ELDEN's reward gate) without a second forward."""
    cfg = model.config
    reduce = reduce or cfg.reduce
    score = score or cfg.graph_score
    top = cfg.graph_top_classes if top is None else top
    probes = cfg.graph_probes if probes is None else probes
    if score == "intervention":
        return intervention_scores(model, obs, action), None
    if score not in ("jacobian", "probe"):
        raise ValueError(f"score must be 'jacobian', 'probe' or 'intervention', got {score!r}")
    gen = torch.Generator().manual_seed(model.seed) if score == "probe" else None
    x_all = model.encode(obs, action)
    out, raws = [], []
    for s in range(0, len(x_all), chunk):
        x = x_all[s : s + chunk]
        jac, raw = _jacobian_and_outputs(model, x, score, top, probes, gen)
        out.append(reduce_jacobian(model, jac, x, reduce, probe=score == "probe").detach())
        raws.append(raw)
    return torch.cat(out), torch.cat(raws, dim=1)


def dependency_graph(scores: Tensor, epsilon: float) -> Tensor:
    """Boolean graph: score >= epsilon (any shape)."""
    return scores >= epsilon


def member_variance(graph: Tensor, dtype: torch.dtype | None = None) -> Tensor:
    """(B, E, N, N+1) 0/1 votes -> (B, N, N+1) their unbiased variance over the members (0 for one),
    in `dtype` (default: torch's default dtype). Each entry's share of ELDEN's intrinsic reward."""
    g = graph.to(torch.get_default_dtype() if dtype is None else dtype)
    return g.var(dim=1, unbiased=True) if g.shape[1] > 1 else torch.zeros_like(g[:, 0])


def graph_disagreement_rows(graph: Tensor, exclude_self: bool = True) -> Tensor:
    """`graph_disagreement` split into the child rows it comes from: (B, E, N, N+1) -> (B, N), each
    row's summed member variance over the same entries' count, so the rows sum to
    `graph_disagreement` (up to rounding). Which factors' dependencies the members dispute."""
    var = member_variance(graph)
    n, p = var.shape[1], var.shape[2]
    keep = torch.ones(n, p, dtype=torch.bool, device=var.device)
    if exclude_self:
        keep &= ~torch.eye(n, p, dtype=torch.bool, device=var.device)
    return (var * keep).sum(-1) / keep.sum()


def graph_disagreement(graph: Tensor, exclude_self: bool = True) -> Tensor:
    """Ensemble disagreement on a binary graph (B, E, N, N+1) -> (B,): per entry the unbiased
    variance over members of the 0/1 votes, averaged over entries (self entries left out when
    `exclude_self`). ELDEN's intrinsic reward."""
    var = member_variance(graph)  # (B, N, N+1)
    if exclude_self:
        n = var.shape[1]
        keep = ~torch.eye(n, var.shape[2], dtype=torch.bool, device=var.device)
        return var[:, keep].mean(-1)
    return var.flatten(1).mean(-1)
