"""The detection baselines of appendix D.1, on the same encoders and attention code as ELDEN.

| name         | trained with                                         | score for child j, parent i                          |
|--------------|------------------------------------------------------|------------------------------------------------------|
| `pcmi`       | NLL, one random input token (or none) dropped per     | NLL without i minus NLL with all (point-wise CMI)    |
|              | (member, sample, child)                              | [nats]; N+2 forward passes (each token, and none)    |
| `attn`       | exactly ELDEN's model (shared when both are run)     | attention rollout, heads averaged:                   |
|              |                                                      | sum_k c(g_i -> h_k) c(h_k -> s'_j)                   |
| `input_mask` | NLL + annealed L1 on a learned mask over input tokens | the mask probability sigmoid(logit)                  |
|              | (Gumbel-sigmoid, hard straight-through)              |                                                      |
| `attn_mask`  | NLL + annealed L1 on a learned mask on attention     | strongest path of mask values from i to j's readout  |
|              | scores (signature kernel, relaxed Gumbel-sigmoid)    |                                                      |

A dropped token (pCMI) has its feature zeroed and is removed from every attention's keys, so
"without i" really is without i (the original left zero vectors that still drew attention).
The mask networks read the encoder features detached, as in the original, so the dynamics encoder
is not shaped by the mask. A child's own token is never masked (self edges are not evaluated).
Deployed thresholds: pCMI `BaselineConfig.pcmi_epsilon` nats, masks 0.5, Attn 1/(N+1) (above a
uniform attention share).
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import Tensor, nn

from .config import DETECTION_METHODS, BaselineConfig, DynamicsConfig, LinearSchedule, window_schedule
from .errors import AgentConfigError
from .method import DetectionMethod, Elden, nll_total
from .model import NEG, ChannelAttention, EnsembleDynamics, Targets, _uniform
from .spec import FactorSpecLike
from .training import StepContext


def _self_eye(model: EnsembleDynamics, device: torch.device) -> Tensor:
    n, t = model.layout.n, model.layout.t
    return torch.eye(n, t, dtype=torch.bool, device=device)  # (N, T): child j's own token


class PCMI(DetectionMethod):
    """Point-wise conditional mutual information (Wang et al.), by masking one input token."""

    name = "pcmi"
    needs_next_obs = True

    @property
    def threshold(self) -> float:
        return self.baseline.pcmi_epsilon

    @staticmethod
    def _masks(keep: Tensor) -> dict[str, Tensor]:
        bias = torch.where(keep > 0, 0.0, NEG).to(keep.dtype).unsqueeze(-2)  # (E, B, N, 1, T)
        return {"feature_scale": keep, "bias_self": bias, "bias_read": bias}

    def loss(self, x: Tensor, targets: Targets, ctx: StepContext) -> tuple[Tensor, dict[str, float]]:
        e, b = x.shape[:2]
        n, t = self.model.layout.n, self.model.layout.t
        drop = torch.randint(0, t + 1, (e, b, n), generator=ctx.gen).to(x.device)
        keep = torch.ones(e, b, n, t + 1, dtype=x.dtype, device=x.device)
        keep.scatter_(-1, drop.unsqueeze(-1), 0.0)
        keep = keep[..., :t]  # dropping index t means "drop nothing"
        raw = self.model(x, **self._masks(keep)).raw
        total = nll_total(self.model.nll(raw, targets))
        return total, {"nll": float(total.detach()) / e}

    @torch.no_grad()
    def member_scores(self, obs: Any, action: Any, next_obs: Any = None) -> Tensor:
        if next_obs is None:
            raise AgentConfigError("pCMI scores need next_obs: the score is a log-likelihood ratio")
        m = self.model
        e, n, t = m.config.ensemble_size, m.layout.n, m.layout.t
        x = m.encode(obs, action)  # (B, T, D)
        tg = m.targets(obs, next_obs)
        b = x.shape[0]
        v = t + 1  # variants: drop token 0..T-1, then drop nothing
        keep = torch.ones(v, t, dtype=x.dtype, device=x.device)
        keep[torch.arange(t), torch.arange(t)] = 0.0
        keep = keep[None, :, None, None, :].expand(e, v, b, n, t).reshape(e, v * b, n, t)
        xv = x.repeat(v, 1, 1)
        tv = Targets(tg.cont.repeat(v, 1), tg.cat.repeat(v, 1, 1))
        nll = m.nll(m(xv, **self._masks(keep)).raw, tv)
        nll = nll.view(e, v, b, n)
        cmi = nll[:, :t] - nll[:, t:]  # (E, T, B, N): loss without i minus loss with all
        return cmi.permute(2, 0, 3, 1)  # (B, E, N, T)


class Attn(Elden):
    """Attention-score rollout on ELDEN's own model (Fig. 4a): trained exactly as ELDEN."""

    name = "attn"

    @classmethod
    def sharing(cls, elden: Elden) -> Attn:
        """An Attn scorer on an already fitted ELDEN model (the same model by definition)."""
        a = cls(elden.spec, elden.config, elden.baseline, elden.seed)
        a.model = elden.model
        a.log = elden.log
        return a

    @property
    def threshold(self) -> float:
        return 1.0 / self.model.layout.t

    @torch.no_grad()
    def member_scores(self, obs: Any, action: Any, next_obs: Any = None) -> Tensor:
        out = self.model(self.model.encode(obs, action), need_weights=True)
        if out.attn_read is None:
            raise RuntimeError("the network returned no attention weights")
        roll = out.attn_read.mean(3)  # (E, B, N, 1, T)
        for w in reversed(out.attn_self):
            roll = roll @ w.mean(3)  # (E, B, N, 1, T) @ (E, B, N, T, T)
        return roll.squeeze(-2).permute(1, 0, 2, 3)


class _MaskNet(nn.Module):
    """A per-channel attention layer over detached encoder features and a linear map per token."""

    def __init__(self, cfg: DynamicsConfig, n: int, out: int, gen: torch.Generator):
        super().__init__()
        e, f = cfg.ensemble_size, cfg.attn_out
        self.attn = ChannelAttention(e, n, f, cfg.attn_heads, cfg.attn_dim, f, cfg.attn_bias, gen)
        self.w = _uniform(gen, (e, n, f, out), f)
        self.b = _uniform(gen, (e, n, out), f)

    def forward(self, g: Tensor) -> Tensor:  # (E, B, N, T, F) -> (E, B, N, T, out)
        g = g.detach()
        a, _ = self.attn(g, g)
        h = torch.relu(g + a)
        return torch.einsum("ebntf,enfo->ebnto", h, self.w) + self.b[:, None, :, None]


def _logistic_noise(shape: torch.Size, gen: torch.Generator, ref: Tensor) -> Tensor:
    u = torch.rand(shape, generator=gen).clamp(1e-6, 1 - 1e-6).to(ref)
    return torch.log(u) - torch.log1p(-u)


class _Masked(DetectionMethod):
    """A learned mask trained with the model: `_masking` turns the token features into the head's
    mask arguments and the mask's regularizer; the loss around it is shared."""

    def __init__(self, *args: Any, **kw: Any):
        super().__init__(*args, **kw)
        self._gen = torch.Generator().manual_seed(self.seed + 7919)

    @property
    def threshold(self) -> float:
        return 0.5

    def _schedules(self, n_batches: int) -> tuple[LinearSchedule, LinearSchedule]:
        bc = self.baseline
        reg = window_schedule(bc.mask_anneal, n_batches, bc.mask_reg)
        tau = LinearSchedule(0, max(n_batches, 1), bc.gumbel_tau[1], start_value=bc.gumbel_tau[0])
        return reg, tau

    def _masking(self, g: Tensor, ctx: StepContext, tau: float) -> tuple[dict[str, Any], Tensor]:
        """Token features (E, B, N, T, F) -> (keyword arguments of `net.head`, regularizer (E,))."""
        raise NotImplementedError

    def loss(self, x: Tensor, targets: Targets, ctx: StepContext) -> tuple[Tensor, dict[str, float]]:
        reg_s, tau_s = self._schedules(ctx.n_batches)
        m = self.model
        g = m.net.features(m.per_channel(x, m.config.ensemble_size, m.layout.n))
        head_kw, reg = self._masking(g, ctx, tau_s(ctx.step))
        total = nll_total(m.nll(m.net.head(g, **head_kw).raw, targets))
        coef = reg_s(ctx.step)
        e = m.config.ensemble_size
        return total + coef * reg, {"nll": float(total.detach()) / e, "mask": float(reg.detach()) / e}

    def _features(self, obs: Any, action: Any) -> Tensor:
        """The token features of raw (obs, action), one copy per child: (E, B, N, T, F)."""
        m = self.model
        return m.net.features(m.per_channel(m.encode(obs, action), m.config.ensemble_size, m.layout.n))


class InputMask(_Masked):
    """A learned, input-conditioned mask M over input tokens (Fig. 4c), L1-regularized."""

    name = "input_mask"

    def __init__(self, *args: Any, **kw: Any):
        super().__init__(*args, **kw)
        self.mask_net = _MaskNet(self.config, self.model.layout.n, 1, self._gen).to(self.config.device)

    def _logits(self, g: Tensor) -> Tensor:
        return self.mask_net(g).squeeze(-1)  # (E, B, N, T)

    def _masking(self, g: Tensor, ctx: StepContext, tau: float) -> tuple[dict[str, Any], Tensor]:
        logits = self._logits(g)
        soft = torch.sigmoid((logits + _logistic_noise(logits.shape, ctx.gen, logits)) / tau)
        mask = (soft > 0.5).to(soft) + soft - soft.detach()  # hard, straight-through
        own = _self_eye(self.model, g.device)
        mask = torch.where(own, 1.0, mask)
        prob = torch.sigmoid(logits).masked_fill(own, 0.0)
        return {"feature_scale": mask}, prob.sum((-1, -2)).mean(1).sum(0)

    @torch.no_grad()
    def member_scores(self, obs: Any, action: Any, next_obs: Any = None) -> Tensor:
        p = torch.sigmoid(self._logits(self._features(obs, action)))
        p = torch.where(_self_eye(self.model, p.device), 1.0, p)
        return p.permute(1, 0, 2, 3)


class AttnMask(_Masked):
    """A learned mask on the attention scores (Fig. 4d): token signatures define a kernel
    K = exp(-(1 - cos) / bandwidth) with a learned bandwidth (a stochastic kernel-modulated
    dot-product, after Weiss et al.); log K is added to every attention's logits."""

    name = "attn_mask"

    def __init__(self, *args: Any, **kw: Any):
        super().__init__(*args, **kw)
        bc = self.baseline
        self.sig_net = _MaskNet(self.config, self.model.layout.n, bc.signature_dim, self._gen)
        e, n = self.config.ensemble_size, self.model.layout.n
        self.log_bw = nn.Parameter(
            torch.full((e, n), math.log(bc.bandwidth_init)), requires_grad=bc.learn_bandwidth
        )
        self.to(self.config.device)

    def _kernel(self, g: Tensor) -> Tensor:  # (E, B, N, T, F) -> (E, B, N, T, T)
        sig = torch.nn.functional.normalize(self.sig_net(g), dim=-1)
        cos = sig @ sig.transpose(-1, -2)
        bw = self.log_bw.exp()[:, None, :, None, None]
        return torch.exp((cos - 1.0) / bw)

    def _biases(self, mask: Tensor) -> dict[str, Any]:
        bias = torch.log(mask + 1e-6)
        d = self.model.net.diag
        return {"bias_self": bias, "bias_read": bias[:, :, d, d].unsqueeze(-2)}

    def _masking(self, g: Tensor, ctx: StepContext, tau: float) -> tuple[dict[str, Any], Tensor]:
        k = self._kernel(g).clamp(1e-6, 1 - 1e-6)
        logit = torch.log(k) - torch.log1p(-k)
        mask = torch.sigmoid((logit + _logistic_noise(k.shape, ctx.gen, k)) / tau)
        off = ~torch.eye(self.model.layout.t, dtype=torch.bool, device=g.device)
        return self._biases(mask), (k * off).sum((-1, -2, -3)).mean(1).sum(0)

    @torch.no_grad()
    def member_scores(self, obs: Any, action: Any, next_obs: Any = None) -> Tensor:
        m = self.model
        k = self._kernel(self._features(obs, action))  # (E, B, N, T, T)
        t = m.layout.t
        eye = torch.eye(t, dtype=torch.bool, device=k.device)
        hop = torch.where(eye, 1.0, k)  # a self-attention layer also passes a token's own feature
        d = m.net.diag
        read = k[:, :, d, d]  # (E, B, N, T): child j's readout row
        paths = (read.unsqueeze(-1) * hop[:, :, d]).amax(-2)  # max_k read[k] * hop[k, i]
        return torch.where(_self_eye(m, k.device), 1.0, paths).permute(1, 0, 2, 3)


_CLASSES: tuple[type[DetectionMethod], ...] = (Elden, PCMI, Attn, InputMask, AttnMask)
METHODS: dict[str, type[DetectionMethod]] = {c.name: c for c in _CLASSES}
if tuple(METHODS) != DETECTION_METHODS:  # a new method needs its name in agent.config too
    raise AgentConfigError(
        f"detection classes {tuple(METHODS)} do not match DETECTION_METHODS {DETECTION_METHODS}"
    )


def make_method(
    name: str,
    spec: FactorSpecLike | Any,
    config: DynamicsConfig | None = None,
    baseline: BaselineConfig | None = None,
    seed: int = 0,
) -> DetectionMethod:
    """A detection method by name; unknown names list the valid ones."""
    try:
        cls = METHODS[name]
    except KeyError:
        raise AgentConfigError(
            f"unknown detection method {name!r}; valid methods: {', '.join(METHODS)}"
        ) from None
    return cls(spec, config, baseline, seed)
