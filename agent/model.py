"""The ELDEN dynamics model: an ensemble of per-factor attention networks, batched in one module.

For each ensemble member e and each predicted factor j there is one network (appendix B, Fig. 4a):

1. a separate MLP encoder per input token i (the N factors and the action): g_i = MLP_{e,j,i}(x_i);
2. `n_self_attn` multi-head self-attention layers across the N+1 features, each followed by a
   residual MLP: h = g + Attn(g); h = h + MLP(h);
3. a multi-head attention readout queried by factor j's own feature h_j over all h, a residual
   MLP, and a linear head to factor j's outputs.

Every weight has leading dims (E, N) (the encoders (E, N, N+1)); one einsum evaluates all E x N
networks at once. Inputs are built once per batch as tokens x (B, N+1, Dmax): continuous variables
standardized, categorical ones (and a discrete action) one-hot, zero-padded to the widest token;
padded input rows and output columns are masked out of the weights, so they never carry signal
or gradient. Networks take per-channel input copies X (E, B, N, N+1, Dmax): channel j only ever
sees X[:, :, j], which is what lets one backward give every output's Jacobian (see graph.py).

Outputs per factor j: for a continuous variable the standardized change (s'_j - s_j) / std(change),
scored by a Gaussian NLL with unit variance, 0.5 * sum (pred - target)^2; for a categorical one,
logits with cross-entropy (soft targets, so mixup works). `prediction` maps them to the quantity
graphs differentiate. Normalization statistics come from the
training data and are buffers of the module (saved with it).
"""

from __future__ import annotations

import itertools
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple, cast

import numpy as np
import torch
from torch import Tensor, nn

from .atomic import atomic_open
from .config import DynamicsConfig
from .data import spec_to_dict
from .errors import AgentConfigError, DatasetError
from .spec import FactorSpecLike, SpecView

NEG = -1e9  # a finite "minus infinity": keeps 0 * log p free of NaNs


@dataclass(frozen=True)
class Layout:
    """Index maps between the flat state/action and the token inputs and factor outputs.

    Positions index the flattened token input (N+1) * Dmax or the flattened output N * Omax.
    """

    n: int
    d_max: int
    o_max: int
    in_mask: np.ndarray  # (T, Dmax) bool: real input slots
    out_mask: np.ndarray  # (N, Omax) bool: real output slots
    out_sizes: tuple[int, ...]  # (N,) outputs per factor
    in_cont_src: np.ndarray  # flat state slots of continuous variables
    in_cont_dst: np.ndarray  # their token positions
    in_cat_src: np.ndarray  # flat state slots of categorical variables
    in_cat_base: np.ndarray  # token position of class 0
    in_cat_groups: np.ndarray  # (G_in, Cmax) token positions of each categorical input (state and
    # discrete action), -1 padded
    act_base: int  # token position of the action's first slot
    out_cont_src: np.ndarray  # flat state slots of continuous variables
    out_cont_dst: np.ndarray  # their output positions
    out_cat_src: np.ndarray  # flat state slots of categorical variables
    out_cat_groups: np.ndarray  # (G_out, Cmax) output positions, -1 padded
    out_cat_factor: np.ndarray  # (G_out,) factor of each categorical output

    @property
    def t(self) -> int:
        return self.n + 1

    @classmethod
    def of(cls, spec: SpecView) -> Layout:
        n = spec.n_factors
        in_w, out_w = [], []
        for f in spec.factors:
            w = sum(v.size if v.kind == "continuous" else v.n_classes for v in f.variables)
            in_w.append(w)
            out_w.append(w)
        in_w.append(spec.action_dim)
        d_max, o_max = max(in_w), max(out_w)
        in_mask = np.zeros((n + 1, d_max), bool)
        for t, w in enumerate(in_w):
            in_mask[t, :w] = True
        out_mask = np.zeros((n, o_max), bool)
        for j, w in enumerate(out_w):
            out_mask[j, :w] = True
        ics, icd, ics_cat, icb, groups_in = [], [], [], [], []
        ocs, ocd, ocat, groups_out, gfac = [], [], [], [], []
        flat = 0
        for j, f in enumerate(spec.factors):
            col = 0
            for v in f.variables:
                if v.kind == "continuous":
                    for k in range(v.size):
                        ics.append(flat + k)
                        icd.append(j * d_max + col + k)
                        ocs.append(flat + k)
                        ocd.append(j * o_max + col + k)
                    col += v.size
                else:
                    ics_cat.append(flat)
                    icb.append(j * d_max + col)
                    groups_in.append([j * d_max + col + c for c in range(v.n_classes)])
                    ocat.append(flat)
                    groups_out.append([j * o_max + col + c for c in range(v.n_classes)])
                    gfac.append(j)
                    col += v.n_classes
                flat += v.size
        act_base = n * d_max
        if spec.action_n:
            groups_in.append([act_base + c for c in range(spec.action_n)])

        def pad(groups: list[list[int]]) -> np.ndarray:
            c = max((len(g) for g in groups), default=1)
            out = np.full((len(groups), c), -1, np.int64)
            for i, g in enumerate(groups):
                out[i, : len(g)] = g
            return out

        ints = lambda x: np.asarray(x, np.int64)  # noqa: E731
        return cls(
            n,
            d_max,
            o_max,
            in_mask,
            out_mask,
            tuple(out_w),
            ints(ics),
            ints(icd),
            ints(ics_cat),
            ints(icb),
            pad(groups_in),
            act_base,
            ints(ocs),
            ints(ocd),
            ints(ocat),
            pad(groups_out),
            ints(gfac),
        )


class Targets(NamedTuple):
    cont: Tensor  # (..., N * Omax) standardized changes (0 at non-continuous slots)
    cat: Tensor  # (..., G_out, Cmax) class probabilities (one-hot, or mixed under mixup)


class NetOutput(NamedTuple):
    raw: Tensor  # (E, B, N, Omax) standardized changes and logits
    attn_self: list[Tensor]  # per layer (E, B, N, heads, T, T), when requested
    attn_read: Tensor | None  # (E, B, N, heads, 1, T), when requested


def _uniform(gen: torch.Generator, shape: tuple[int, ...], fan_in: int) -> nn.Parameter:
    bound = 1.0 / math.sqrt(max(fan_in, 1))
    return nn.Parameter((torch.rand(shape, generator=gen) * 2 - 1) * bound)


class ChannelMLP(nn.Module):
    """An MLP applied to every token with separate weights per channel (E, N), or per channel and
    token when `tokens` is given. ReLU between layers, and after the last when `last_relu`."""

    in_mask: Tensor | None

    def __init__(
        self,
        e: int,
        n: int,
        sizes: tuple[int, ...],
        gen: torch.Generator,
        tokens: int | None = None,
        last_relu: bool = False,
        in_mask: Tensor | None = None,
    ):
        super().__init__()
        lead = (e, n) if tokens is None else (e, n, tokens)
        self.last_relu = last_relu
        self.weights = nn.ParameterList(
            [_uniform(gen, (*lead, a, b), a) for a, b in itertools.pairwise(sizes)]
        )
        self.biases = nn.ParameterList([_uniform(gen, (*lead, b), a) for a, b in itertools.pairwise(sizes)])
        if in_mask is not None:
            self.register_buffer("in_mask", in_mask.to(torch.get_default_dtype())[..., None])
        else:
            self.in_mask = None

    def forward_cm(self, x: Tensor) -> Tensor:
        """The same MLP on channel-major activations: per-token weights take (E, N, T, B, F), the
        others (E, N, ..., F) with any middle dims; one fused bias-add matmul per layer, no copies."""
        last = len(self.weights) - 1
        for k, (w, b) in enumerate(zip(self.weights, self.biases)):
            if k == 0 and self.in_mask is not None:
                w = w * self.in_mask
            lead = w.shape[:-2]
            g = math.prod(lead)
            shape = x.shape
            x = torch.baddbmm(
                b.reshape(g, 1, -1), x.reshape(g, -1, shape[-1]), w.reshape(g, *w.shape[-2:])
            ).view(*shape[:-1], w.shape[-1])
            if k < last or self.last_relu:
                x = torch.relu(x)
        return x


class ChannelAttention(nn.Module):
    """Multi-head attention with separate projections per channel (E, N), shared across tokens."""

    def __init__(
        self, e: int, n: int, f: int, heads: int, dk: int, f_out: int, bias: bool, gen: torch.Generator
    ):
        super().__init__()
        self.heads, self.dk = heads, dk
        hk = heads * dk
        self.bq: nn.Parameter | None
        self.bk: nn.Parameter | None
        self.bv: nn.Parameter | None
        self.bo: nn.Parameter | None
        self.wq = _uniform(gen, (e, n, f, hk), f)
        self.wk = _uniform(gen, (e, n, f, hk), f)
        self.wv = _uniform(gen, (e, n, f, hk), f)
        self.wo = _uniform(gen, (e, n, hk, f_out), hk)
        if bias:
            self.bq, self.bk, self.bv = (_uniform(gen, (e, n, hk), f) for _ in range(3))
            self.bo = _uniform(gen, (e, n, f_out), hk)
        else:
            self.bq = self.bk = self.bv = self.bo = None

    def _proj(self, x: Tensor, w: Tensor, b: Tensor | None) -> Tensor:
        y = torch.einsum("ebntf,enfk->ebntk", x, w)
        if b is not None:
            y = y + b[:, None, :, None]
        return y.unflatten(-1, (self.heads, self.dk))  # (E, B, N, T, heads, dk)

    def forward(self, q_in: Tensor, kv_in: Tensor, bias: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """q_in (E, B, N, Q, F), kv_in (E, B, N, T, F), bias broadcastable to (E, B, N, Q, T) and added
        to the logits -> output (E, B, N, Q, F_out), weights (E, B, N, heads, Q, T)."""
        q = self._proj(q_in, self.wq, self.bq)
        k = self._proj(kv_in, self.wk, self.bk)
        v = self._proj(kv_in, self.wv, self.bv)
        logits = torch.einsum("ebnqhd,ebnthd->ebnhqt", q, k) / math.sqrt(self.dk)
        if bias is not None:
            logits = logits + bias.unsqueeze(-3)
        w = _softmax(logits)
        o = torch.einsum("ebnhqt,ebnthd->ebnqhd", w, v).flatten(-2)
        out = torch.einsum("ebnqk,enkf->ebnqf", o, self.wo)
        if self.bo is not None:
            out = out + self.bo[:, None, :, None]
        return out, w

    def forward_cm(self, q_in: Tensor, kv_in: Tensor, bias: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """`forward` on channel-major activations: q_in (E, N, Q, B, F), kv_in (E, N, T, B, F), bias
        (E, N, B, Q, T) -> output (E, N, Q, B, F_out), weights (E, N, Q, T, B, heads) (a view;
        `weights_cm_to_batch_major` gives `forward`'s layout).

        The projections are batched matmuls over the E x N channels, in the activations' own
        (token, sample) order, so q, k and v come out as (E N, L, B, heads, dk) without a transpose.
        The products over the few tokens (T = N+1 <= ~10) and a key size of 8-16 are broadcast
        multiply-and-sum over those blocks: as batched matmuls they were E N B heads tiny matrices,
        whose per-matrix overhead dominated (~0.4 GFLOP/s), and the transposes into that layout
        cost as much again in copies (1.4-2x faster forward and backward, `benchmarks/dyn_throughput.py`)."""
        e, n, nq, b, _ = q_in.shape
        t = kv_in.shape[2]
        hk = self.heads * self.dk
        g = e * n

        def proj(x: Tensor, w: Tensor, bb: Tensor | None) -> Tensor:  # -> (E N, L, B, heads, dk)
            x2 = x.reshape(g, -1, x.shape[-1])
            y = torch.bmm(x2, w.reshape(g, -1, hk)) if bb is None else torch.baddbmm(
                bb.reshape(g, 1, hk), x2, w.reshape(g, -1, hk)
            )  # fmt: skip
            return y.view(g, x.shape[2], b, self.heads, self.dk)

        if q_in is kv_in and self.bq is None:  # self-attention: one matmul for q, k and v
            qkv = torch.bmm(
                kv_in.reshape(g, -1, kv_in.shape[-1]),
                torch.cat([self.wq, self.wk, self.wv], dim=-1).reshape(g, -1, 3 * hk),
            ).view(g, t, b, 3, self.heads, self.dk)
            q, k, v = (y.contiguous() for y in qkv.unbind(3))
        else:
            q, k, v = (
                proj(q_in, self.wq, self.bq),
                proj(kv_in, self.wk, self.bk),
                proj(kv_in, self.wv, self.bv),
            )
        # logits (E N, Q, T, B, heads): q_t . k_s over the key dims
        logits = (q.unsqueeze(2) * k.unsqueeze(1)).sum(-1) * (1.0 / math.sqrt(self.dk))
        if bias is not None:  # (E, N, B, Q, T) -> (E N, Q, T, B, 1)
            logits = logits + bias.flatten(0, 1).permute(0, 2, 3, 1).unsqueeze(-1)
        w = _softmax(logits, 2)
        o = (w.unsqueeze(-1) * v.unsqueeze(1)).sum(2).reshape(g, nq * b, hk)  # (E N, Q B, heads dk)
        wo = self.wo.reshape(g, hk, -1)
        out = torch.bmm(o, wo) if self.bo is None else torch.baddbmm(self.bo.reshape(g, 1, -1), o, wo)
        return out.view(e, n, nq, b, -1), w.view(e, n, nq, t, b, self.heads)


def weights_cm_to_batch_major(w: Tensor) -> Tensor:
    """Attention weights of `ChannelAttention.forward_cm` (E, N, Q, T, B, heads) -> (E, B, N, heads, Q, T)."""
    return w.permute(0, 4, 1, 5, 2, 3)


def _softmax(x: Tensor, dim: int = -1) -> Tensor:
    """Softmax over `dim`, written out: over the few tokens here (N+1 <= ~10) it is several times
    faster on CPU than torch.softmax, whose per-row kernel overhead dominates."""
    z = (x - x.amax(dim, keepdim=True).detach()).exp()
    return z / z.sum(dim, keepdim=True)


class EnsembleNet(nn.Module):
    """The E x N networks. `features` and `head` are split so mask networks can read the features."""

    out_mask: Tensor  # (N, Omax)
    diag: Tensor  # (N,) child j's own token index

    def __init__(self, layout: Layout, cfg: DynamicsConfig, gen: torch.Generator):
        super().__init__()
        e, n, t = cfg.ensemble_size, layout.n, layout.t
        f = cfg.attn_out
        self.encoder = ChannelMLP(
            e,
            n,
            (layout.d_max, *cfg.encoder_mlp),
            gen,
            tokens=t,
            last_relu=True,
            in_mask=torch.as_tensor(layout.in_mask),
        )
        self.self_attn = nn.ModuleList(
            [
                ChannelAttention(e, n, f, cfg.attn_heads, cfg.attn_dim, f, cfg.attn_bias, gen)
                for _ in range(cfg.n_self_attn)
            ]
        )
        self.self_mlp = nn.ModuleList(
            [ChannelMLP(e, n, (f, *cfg.post_attn_mlp), gen) for _ in range(cfg.n_self_attn)]
        )
        self.readout = ChannelAttention(e, n, f, cfg.attn_heads, cfg.attn_dim, f, cfg.attn_bias, gen)
        self.read_mlp = ChannelMLP(e, n, (f, *cfg.post_attn_mlp), gen)
        self.w_head = _uniform(gen, (e, n, f, layout.o_max), f)
        self.b_head = _uniform(gen, (e, n, layout.o_max), f)
        self.register_buffer("out_mask", torch.as_tensor(layout.out_mask, dtype=torch.get_default_dtype()))
        self.register_buffer("diag", torch.arange(n), persistent=False)

    def features(self, x: Tensor) -> Tensor:
        """x (E, B, N, T, Dmax) -> encoder features g (E, B, N, T, F) (the channel-major path, permuted)."""
        return self._features_cm(x).permute(0, 3, 1, 2, 4)

    def head(
        self,
        g: Tensor,
        feature_scale: Tensor | None = None,
        bias_self: Tensor | None = None,
        bias_read: Tensor | None = None,
        need_weights: bool = False,
    ) -> NetOutput:
        """Features g (E, B, N, T, F) -> outputs. feature_scale (E, B, N, T) multiplies each token's
        feature; bias_self (E, B, N, T, T) and bias_read (E, B, N, 1, T) are added to attention logits."""
        return self._head_cm(g.permute(0, 2, 3, 1, 4), feature_scale, bias_self, bias_read, need_weights)

    def forward(self, x: Tensor, **kw: Any) -> NetOutput:
        """x (E, B, N, T, Dmax) per channel, or (E, B, T, Dmax) shared by every channel."""
        return self._head_cm(self._features_cm(x), **kw)

    # Channel-major internals: activations (E, N, T, B, F), so every per-channel matmul is one
    # batched matmul over E x N (x T for the encoders) of contiguous blocks, with the bias fused.
    def _features_cm(self, x: Tensor) -> Tensor:
        e, n = self.w_head.shape[:2]
        if x.dim() == 4:  # (E, B, T, D): the same input for every channel
            xc = x.transpose(1, 2).unsqueeze(1).expand(e, n, x.shape[2], x.shape[1], x.shape[3])
        else:
            xc = x.permute(0, 2, 3, 1, 4)
        return self.encoder.forward_cm(xc)

    def _head_cm(
        self,
        g: Tensor,
        feature_scale: Tensor | None = None,
        bias_self: Tensor | None = None,
        bias_read: Tensor | None = None,
        need_weights: bool = False,
    ) -> NetOutput:
        if feature_scale is not None:  # (E, B, N, T) -> (E, N, T, B, 1)
            g = g * feature_scale.permute(0, 2, 3, 1).unsqueeze(-1)
        b_self = None if bias_self is None else bias_self.transpose(1, 2)  # (E, N, B, T, T)
        b_read = None if bias_read is None else bias_read.transpose(1, 2)
        h = g
        weights = []
        for attn, mlp in zip(self.self_attn, self.self_mlp):
            a, w = cast(ChannelAttention, attn).forward_cm(h, h, b_self)
            h = h + a
            h = h + cast(ChannelMLP, mlp).forward_cm(h)
            if need_weights:
                weights.append(weights_cm_to_batch_major(w))  # (E, B, N, heads, T, T)
        hq = h[:, self.diag, self.diag].unsqueeze(2)  # (E, N, 1, B, F): factor j's own token
        r, wr = self.readout.forward_cm(hq, h, b_read)
        z = hq + r
        z = (z + self.read_mlp.forward_cm(z)).squeeze(2)  # (E, N, B, F)
        e, n = self.w_head.shape[:2]
        raw = torch.baddbmm(
            self.b_head.reshape(e * n, 1, -1), z.reshape(e * n, z.shape[2], -1),
            self.w_head.reshape(e * n, *self.w_head.shape[2:]),
        ).view(e, n, z.shape[2], -1).transpose(1, 2)  # fmt: skip
        return NetOutput(
            raw * self.out_mask, weights, weights_cm_to_batch_major(wr) if need_weights else None
        )


class EnsembleDynamics(nn.Module):
    """The ensemble dynamics model for one factor spec (see the module docstring)."""

    in_mean: Tensor  # (D,) raw-unit mean of each continuous state slot
    in_std: Tensor  # (D,)
    d_std: Tensor  # (D,) std of each slot's change s' - s
    act_mean: Tensor  # (A,) continuous action statistics
    act_std: Tensor
    normalized: Tensor  # () bool: statistics were fitted
    _in_cont_src: Tensor
    _in_cont_dst: Tensor
    _in_cat_src: Tensor
    _in_cat_base: Tensor
    _out_cont_src: Tensor
    _out_cont_dst: Tensor
    _out_cat_src: Tensor
    _cat_pad: Tensor
    _cat_gather: Tensor
    _cat_scatter: Tensor
    _cat_factor: Tensor
    _cont_out_mask: Tensor

    def __init__(self, spec: FactorSpecLike | Any, config: DynamicsConfig | None = None, seed: int = 0):
        super().__init__()
        self.spec = SpecView.of(spec)
        self.spec_dict = spec_to_dict(spec)
        self.config = config or DynamicsConfig()
        self.seed = int(seed)
        self.layout = lay = Layout.of(self.spec)
        d, a = self.spec.flat_size, max(self.spec.action_size, 1)
        self.register_buffer("in_mean", torch.zeros(d))
        self.register_buffer("in_std", torch.ones(d))
        self.register_buffer("d_std", torch.ones(d))
        self.register_buffer("act_mean", torch.zeros(a))
        self.register_buffer("act_std", torch.ones(a))
        self.register_buffer("normalized", torch.zeros((), dtype=torch.bool))
        for name, arr in (
            ("_in_cont_src", lay.in_cont_src),
            ("_in_cont_dst", lay.in_cont_dst),
            ("_in_cat_src", lay.in_cat_src),
            ("_in_cat_base", lay.in_cat_base),
            ("_out_cont_src", lay.out_cont_src),
            ("_out_cont_dst", lay.out_cont_dst),
            ("_out_cat_src", lay.out_cat_src),
        ):
            self.register_buffer(name, torch.as_tensor(arr), persistent=False)
        groups = torch.as_tensor(lay.out_cat_groups)
        self.register_buffer("_cat_pad", groups < 0, persistent=False)
        self.register_buffer("_cat_gather", groups.clamp(min=0), persistent=False)
        self.register_buffer(
            "_cat_scatter", torch.where(groups < 0, lay.n * lay.o_max, groups), persistent=False
        )
        self.register_buffer("_cat_factor", torch.as_tensor(lay.out_cat_factor), persistent=False)
        self.register_buffer(
            "_cont_out_mask", torch.zeros(lay.n * lay.o_max, dtype=torch.bool), persistent=False
        )
        self._cont_out_mask[self._out_cont_dst] = True
        gen = torch.Generator().manual_seed(self.seed)
        self.net = EnsembleNet(lay, self.config, gen)
        self.to(self.config.device)

    # --- normalization --------------------------------------------------------------------
    def fit_normalization(self, obs: Any, action: Any, next_obs: Any) -> None:
        """Set input and change statistics from training data (numpy arrays, raw units)."""
        obs, next_obs = np.asarray(obs, np.float64), np.asarray(next_obs, np.float64)
        if len(obs) < 2:
            raise DatasetError(f"normalization needs at least 2 transitions, got {len(obs)}")
        # A slot constant in the training data would otherwise blow up any other value it takes.
        std = np.maximum(obs.std(0), 1e-3)
        dstd = np.maximum((next_obs - obs).std(0), np.maximum(self.config.delta_std_floor * std, 1e-6))
        cat = self.layout.in_cat_src
        mean = obs.mean(0)
        mean[cat], std[cat], dstd[cat] = 0.0, 1.0, 1.0
        dev = self.in_mean.device
        self.in_mean.copy_(torch.as_tensor(mean, device=dev))
        self.in_std.copy_(torch.as_tensor(std, device=dev))
        self.d_std.copy_(torch.as_tensor(dstd, device=dev))
        if not self.spec.action_n:
            act = np.asarray(action, np.float64).reshape(len(obs), -1)
            self.act_mean.copy_(torch.as_tensor(act.mean(0), device=dev))
            self.act_std.copy_(torch.as_tensor(np.maximum(act.std(0), 1e-6), device=dev))
        self.normalized.fill_(True)

    # --- encoding -------------------------------------------------------------------------
    @property
    def device(self) -> torch.device:
        return self.in_mean.device

    def _tensor(self, x: Any, dtype: torch.dtype | None = None) -> Tensor:
        dtype = dtype or self.in_mean.dtype
        return torch.as_tensor(np.asarray(x) if not isinstance(x, Tensor) else x, device=self.device).to(
            dtype
        )

    def encode(self, obs: Any, action: Any) -> Tensor:
        """Raw flat states (B, D) and actions -> token inputs (B, N+1, Dmax)."""
        lay = self.layout
        obs = self._tensor(obs)
        b = obs.shape[0]
        x = obs.new_zeros(b, lay.t * lay.d_max)
        src = self._in_cont_src
        x[:, self._in_cont_dst] = (obs[:, src] - self.in_mean[src]) / self.in_std[src]
        if len(self._in_cat_src):
            cls = obs[:, self._in_cat_src].round().long()
            x.scatter_(1, self._in_cat_base + cls, 1.0)
        if self.spec.action_n:
            a = self._tensor(action, torch.long).reshape(b, 1)
            x.scatter_(1, lay.act_base + a, 1.0)
        else:
            a = self._tensor(action).reshape(b, -1)
            x[:, lay.act_base : lay.act_base + a.shape[1]] = (a - self.act_mean) / self.act_std
        return x.view(b, lay.t, lay.d_max)

    def targets(self, obs: Any, next_obs: Any) -> Targets:
        """Raw flat states -> standardized changes and one-hot classes of the next state."""
        lay = self.layout
        obs, next_obs = self._tensor(obs), self._tensor(next_obs)
        b = obs.shape[0]
        cont = obs.new_zeros(b, lay.n * lay.o_max)
        src = self._out_cont_src
        cont[:, self._out_cont_dst] = (next_obs[:, src] - obs[:, src]) / self.d_std[src]
        cat = obs.new_zeros(b, *self._cat_pad.shape)
        if len(self._out_cat_src):
            cls = next_obs[:, self._out_cat_src].round().long()
            cat.scatter_(2, cls.unsqueeze(-1), 1.0)
        return Targets(cont, cat)

    @staticmethod
    def per_channel(x: Tensor, e: int, n: int) -> Tensor:
        """Token inputs (B, T, D) or per-member (E, B, T, D) -> per-channel copies (E, B, N, T, D);
        per-channel inputs (E, B, N, T, D) (each channel its own batch) pass through."""
        if x.dim() == 5:
            return x
        if x.dim() == 3:
            x = x.unsqueeze(0).expand(e, *x.shape)
        return x.unsqueeze(2).expand(x.shape[0], x.shape[1], n, *x.shape[2:])

    # --- outputs --------------------------------------------------------------------------
    def forward(self, x: Tensor, **kw: Any) -> NetOutput:
        """x: token inputs (B, T, D), per member (E, B, T, D), or per channel (E, B, N, T, D)."""
        if x.dim() == 3:
            x = x.unsqueeze(0).expand(self.config.ensemble_size, *x.shape)
        return self.net(x, **kw)

    def _cat_logits(self, raw: Tensor) -> Tensor:  # (E, B, N, Omax) -> (E, B, G, Cmax)
        flat = raw.flatten(-2)
        logits = flat[..., self._cat_gather]
        return logits.masked_fill(self._cat_pad, NEG)

    def prediction(self, raw: Tensor) -> Tensor:
        """The predicted quantity that graphs differentiate and the penalty regularizes
        (E, B, N, Omax): standardized changes for continuous outputs; for categorical ones, per
        `config.categorical_output`, log p (default), 2 sqrt(p) or p.

        p saturates where the model is confident: its gradient vanishes even where a parent
        decides the outcome (the light near its switch, whatever the action). log p keeps that
        sensitivity and, unlike raw logits, ignores shifts that change no probability. 2 sqrt(p)
        (the Fisher-Rao embedding) lies in between. On the synthetic system log p gave the best
        pooled ROC AUC (0.98 / 0.97 against 0.96 / 0.96 for 2 sqrt(p) and 0.95 / 0.96 for p, two
        seeds)."""
        if not len(self._out_cat_src):
            return raw
        logp = torch.log_softmax(self._cat_logits(raw), dim=-1)
        mode = self.config.categorical_output
        if mode == "log_prob":
            probs = logp
        elif mode == "sqrt_prob":
            probs = 2.0 * torch.exp(0.5 * logp)
        else:
            probs = logp.exp()
        flat = raw.flatten(-2)
        ext = torch.cat([flat, flat.new_zeros(*flat.shape[:-1], 1)], dim=-1)
        idx = self._cat_scatter.expand(*probs.shape)
        ext = ext.scatter(-1, idx.flatten(-2), probs.flatten(-2))
        return ext[..., :-1].view_as(raw)

    def nll(self, raw: Tensor, targets: Targets) -> Tensor:
        """Negative log-likelihood per member, sample and factor (E, B, N), up to a constant."""
        loss = self._half_square(raw.flatten(-2) - targets.cont, raw.shape)
        if len(self._out_cat_src):
            logp = torch.log_softmax(self._cat_logits(raw), dim=-1)
            ce = -(targets.cat * logp).sum(-1)  # (E, B, G)
            loss = loss.index_add(-1, self._cat_factor, ce)
        return loss

    def change_error(self, raw: Tensor, raw_ref: Tensor, targets: Targets, ref: Targets) -> Tensor:
        """How far the predicted difference between two inputs' continuous outputs is from the true
        one: 0.5 |(raw - raw_ref) - (targets - ref)|^2 over the standardized continuous slots, per
        member, sample and factor (E, B, N), the same scale as `nll`'s continuous part. Categorical
        outputs are not compared. For paired inputs (an intervened start and its factual one) it
        fits the model's response to the intervention itself."""
        return self._half_square((raw - raw_ref).flatten(-2) - (targets.cont - ref.cont), raw.shape)

    def _half_square(self, err: Tensor, shape: torch.Size) -> Tensor:
        """0.5 err^2 over the continuous output slots of flat errors (..., N * Omax), summed per
        factor: (E, B, N) for raw outputs of `shape` (E, B, N, Omax)."""
        err = torch.where(self._cont_out_mask, err, 0.0)
        return 0.5 * (err**2).view(*shape).sum(-1)

    @torch.no_grad()
    def predict(self, obs: Any, action: Any) -> Tensor:
        """Each member's predicted next state in raw units (E, B, D): the mean for continuous
        variables, the most likely class for categorical ones."""
        obs_t = self._tensor(obs)
        return self.prediction_from_raw(obs_t, self(self.encode(obs_t, action)).raw)

    @torch.no_grad()
    def prediction_from_raw(self, obs: Any, raw: Tensor) -> Tensor:
        """`predict` from raw outputs (E, B, N, Omax) already computed for raw flat states obs."""
        obs_t = self._tensor(obs)
        flat = raw.flatten(-2)
        out = obs_t.unsqueeze(0).repeat(raw.shape[0], 1, 1)
        src = self._out_cont_src
        out[..., src] = obs_t[:, src] + flat[..., self._out_cont_dst] * self.d_std[src]
        if len(self._out_cat_src):
            out[..., self._out_cat_src] = self._cat_logits(raw).argmax(-1).to(out.dtype)
        return out

    # --- files ----------------------------------------------------------------------------
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write weights, config, spec and normalization atomically (torch format)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        payload = {
            "format": "elden_kitchen.agent.EnsembleDynamics",
            "version": 1,
            "config": self.config.to_dict(),
            "spec": json.dumps(self.spec_dict),
            "seed": self.seed,
            "state_dict": {k: v.detach().cpu() for k, v in self.state_dict().items()},
        }
        with atomic_open(path) as f:
            torch.save(payload, f)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike[str], device: str | None = None) -> EnsembleDynamics:
        path = Path(path)
        if not path.is_file():
            raise AgentConfigError(f"no model file at {str(path)!r}")
        try:
            payload = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as e:
            raise AgentConfigError(f"{path}: not a readable model file ({e})") from e
        if not isinstance(payload, dict) or payload.get("format") != "elden_kitchen.agent.EnsembleDynamics":
            raise AgentConfigError(f"{path}: not an EnsembleDynamics checkpoint")
        config = DynamicsConfig.from_dict(payload["config"])
        if device is not None:
            config = config.replace(device=device)
        model = cls(json.loads(payload["spec"]), config, seed=int(payload.get("seed", 0)))
        model.load_state_dict(payload["state_dict"])
        return model
