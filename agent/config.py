"""Hyperparameters of the dynamics model and of the detection baselines (the seed's Table 2).

`DynamicsConfig()` is Table 2's Kitchen column with a training budget that fits this machine;
`DynamicsConfig.grid()` is the Thawing/CarWash column; `.with_paper_budget()` restores the paper's
500K batches. `kitchen_cpu()` / `grid_cpu()` are the same columns at width 32 with the penalty on
every 4th step: about a tenth / a third of a Table 2 step on one CPU core, and eval-detection's
default (`--preset kitchen-cpu`), because width 32 matched Table 2's width 128 on the kitchen. Annealing windows are fractions of the training budget, so the paper's 100k -> 200k
(Kitchen) and 50k -> 100k (grid) of 500K batches are recovered exactly and a shorter run anneals
in the same proportion instead of never reaching its penalty.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal, TypeVar

from .errors import AgentConfigError

PAPER_BATCHES = 500_000
DETECTION_METHODS: tuple[str, ...] = ("elden", "pcmi", "attn", "input_mask", "attn_mask")
"""The local-dependency detection methods, in report order: the one list of their names
(`agent.baselines.METHODS` maps them to their classes; the CLI validates against this, torch-free)."""


C = TypeVar("C")


def config_from_dict(cls: type[C], d: dict[str, Any], tuple_fields: tuple[str, ...] = ()) -> C:
    """A frozen config dataclass from its `to_dict()` (e.g. read back from JSON): unknown keys are an
    AgentConfigError naming the valid ones; `tuple_fields` (lists after a JSON round trip) become
    tuples again."""
    known = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(d) - known)
    if unknown:
        raise AgentConfigError(f"unknown {cls.__name__} fields {unknown}; valid: {sorted(known)}")
    kw = {k: tuple(v) if k in tuple_fields else v for k, v in d.items()}
    return cls(**kw)


def score_variant(name: str) -> dict[str, Any]:
    """A graph score by name -> the `DynamicsConfig` fields it sets: `jacobian`, `jacobian:top2`
    (only the 2 likeliest classes of each categorical output), `probe:P`, `probe:P:top2`, or
    `intervention` (the model's own counterfactuals, `graph.intervention_scores`)."""
    parts = name.split(":")
    top = 0
    if len(parts) > 1 and parts[-1].startswith("top") and parts[-1][3:].isdigit():
        top = int(parts.pop()[3:])
    if parts == ["jacobian"]:
        return {"graph_score": "jacobian", "graph_top_classes": top}
    if parts == ["intervention"] and not top:
        return {"graph_score": "intervention", "graph_top_classes": 0}
    if len(parts) == 2 and parts[0] == "probe" and parts[1].isdigit() and int(parts[1]) >= 1:
        return {"graph_score": "probe", "graph_probes": int(parts[1]), "graph_top_classes": top}
    raise ValueError(
        f"unknown graph score {name!r}; use jacobian, jacobian:topK, probe:P, probe:P:topK "
        "(e.g. probe:1:top2) or intervention"
    )


@dataclass(frozen=True)
class LinearSchedule:
    """A value that is `start_value` until step `start`, then moves linearly to `end_value` at step
    `end` and stays there. Steps are training batches."""

    start: int
    end: int
    end_value: float
    start_value: float = 0.0

    def __post_init__(self) -> None:
        if not 0 <= self.start <= self.end:
            raise AgentConfigError(
                f"schedule needs 0 <= start <= end, got start={self.start}, end={self.end}"
            )

    def __call__(self, step: int) -> float:
        if step >= self.end:
            return self.end_value
        if step <= self.start:
            return self.start_value
        f = (step - self.start) / (self.end - self.start)
        return self.start_value + f * (self.end_value - self.start_value)


def window_schedule(window: tuple[float, float], n_batches: int, end_value: float) -> LinearSchedule:
    """0 -> end_value over the given fractions of a run of n_batches."""
    return LinearSchedule(int(window[0] * n_batches), int(window[1] * n_batches), end_value)


def _window(name: str, w: tuple[float, float]) -> None:
    if len(w) != 2 or not 0.0 <= w[0] <= w[1] <= 1.0:
        raise AgentConfigError(
            f"{name} must be two fractions of the training budget with 0 <= start <= end <= 1, got {w}"
        )


def _positive_sizes(name: str, sizes: tuple[int, ...]) -> None:
    if not sizes or any(int(s) < 1 for s in sizes):
        raise AgentConfigError(f"{name} must be a non-empty tuple of layer widths >= 1, got {sizes}")


def _cpu_overrides(width: int) -> dict[str, Any]:
    return dict(
        encoder_mlp=(width, width),
        attn_dim=width // 4,
        attn_out=width,
        post_attn_mlp=(width, width),
        penalty_every=4,
    )


@dataclass(frozen=True)
class DynamicsConfig:
    """The ELDEN dynamics ensemble and its training.

    Defaults: Table 2, Kitchen column, except the budget (`n_batches`), which is sized so that one
    model trains in well under 30 minutes on a 2-core CPU; `with_paper_budget()` restores 500K.
    """

    ensemble_size: int = field(default=5, metadata={"help": "ensemble members E"})
    encoder_mlp: tuple[int, ...] = field(
        default=(128, 128), metadata={"help": "widths of each input factor's MLP encoder"}
    )
    attn_heads: int = field(default=4, metadata={"help": "attention heads"})
    attn_dim: int = field(default=32, metadata={"help": "key/query/value size per head"})
    attn_out: int = field(default=128, metadata={"help": "attention output size (= feature size)"})
    post_attn_mlp: tuple[int, ...] = field(
        default=(128, 128), metadata={"help": "widths of the residual MLP after each attention"}
    )
    n_self_attn: int = field(
        default=1, metadata={"help": "self-attention layers before the readout (the original used 2)"}
    )
    attn_bias: bool = field(
        default=False,
        metadata={"help": "biases in the q/k/v/output projections (Table 2: 'use bias: False')"},
    )
    lr: float = field(default=3e-4, metadata={"help": "Adam learning rate"})
    batch_size: int = field(default=32, metadata={"help": "transitions per member per batch"})
    n_batches: int = field(
        default=2_000, metadata={"help": "training batches (paper: 500K); 2000 take ~15 min here"}
    )
    lam: float = field(
        default=1e-3, metadata={"help": "partial-derivative penalty coefficient after annealing"}
    )
    lam_anneal: tuple[float, float] = field(
        default=(0.2, 0.4),
        metadata={"help": "fractions of n_batches where lam ramps 0 -> lam (Kitchen: 100k -> 200k)"},
    )
    penalty_batch: int = field(
        default=8,
        metadata={"help": "samples per member on which the penalty is evaluated (0 = the whole batch)"},
    )
    penalty_every: int = field(
        default=1,
        metadata={
            "help": "steps between penalized steps; a penalized step weighs the penalty this many "
            "times, so the expected gradient is unchanged (1 = every step)"
        },
    )
    mixup_alpha: float = field(
        default=0.0, metadata={"help": "mixup Beta(alpha, alpha) parameter; 0 turns mixup off"}
    )
    mixup_anchor: bool = field(
        default=False,
        metadata={
            "help": "fold mixup's lam to max(lam, 1 - lam), so each mixed sample is mostly its own "
            "(the same distribution of mixed points; `training.mixup`)"
        },
    )
    categorical_output: Literal["log_prob", "sqrt_prob", "prob"] = field(
        default="log_prob",
        metadata={"help": "what a categorical child's score differentiates: log p, 2 sqrt(p) or p"},
    )
    epsilon: float = field(
        default=0.5,
        metadata={
            "help": "deployed threshold on |d prediction / d input|: the child's predicted change "
            "(in its std) per std of the parent"
        },
    )
    reduce: Literal["max", "norm"] = field(
        default="max", metadata={"help": "how a factor's Jacobian entries become one score"}
    )
    graph_score: Literal["jacobian", "probe", "intervention"] = field(
        default="jacobian",
        metadata={
            "help": "ELDEN's graph: 'jacobian' (exact, one backward per output slot), 'probe' "
            "(graph_probes random projections of the outputs, one backward each; an estimate) or "
            "'intervention' (the prediction's change under input interventions, one forward each)"
        },
    )
    graph_probes: int = field(default=1, metadata={"help": "random projections for graph_score='probe'"})
    graph_top_classes: int = field(
        default=0,
        metadata={
            "help": "differentiate only the k most likely classes of each categorical output (0 = all)"
        },
    )
    grad_clip: float = field(default=10.0, metadata={"help": "gradient-norm clip (0 turns it off)"})
    delta_std_floor: float = field(
        default=1e-2,
        metadata={"help": "floor of a change's std, as a fraction of the variable's own std"},
    )
    device: str = field(default="cpu", metadata={"help": "torch device"})

    def __post_init__(self) -> None:
        for name in ("ensemble_size", "attn_heads", "attn_dim", "attn_out", "n_self_attn", "batch_size"):
            if int(getattr(self, name)) < 1:
                raise AgentConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.penalty_every < 1:
            raise AgentConfigError(f"penalty_every must be >= 1 (1 = every step), got {self.penalty_every}")
        if self.penalty_batch < 0:
            raise AgentConfigError(f"penalty_batch must be >= 0 (0 = whole batch), got {self.penalty_batch}")
        if self.n_batches < 0:
            raise AgentConfigError(f"n_batches must be >= 0, got {self.n_batches}")
        _positive_sizes("encoder_mlp", self.encoder_mlp)
        _positive_sizes("post_attn_mlp", self.post_attn_mlp)
        if not (self.encoder_mlp[-1] == self.attn_out == self.post_attn_mlp[-1]):
            raise AgentConfigError(
                "the residual paths need encoder_mlp[-1] == attn_out == post_attn_mlp[-1], got "
                f"{self.encoder_mlp[-1]}, {self.attn_out}, {self.post_attn_mlp[-1]}; "
                "make the three equal"
            )
        for name in ("lr", "lam", "mixup_alpha", "epsilon", "grad_clip", "delta_std_floor"):
            v = float(getattr(self, name))
            if not v >= 0.0 or v == float("inf"):
                raise AgentConfigError(f"{name} must be finite and >= 0, got {v}")
        if self.lr == 0:
            raise AgentConfigError("lr must be > 0, got 0")
        _window("lam_anneal", self.lam_anneal)
        if self.categorical_output not in ("sqrt_prob", "log_prob", "prob"):
            raise AgentConfigError(
                "categorical_output must be 'sqrt_prob', 'log_prob' or 'prob', "
                f"got {self.categorical_output!r}"
            )
        if self.graph_score not in ("jacobian", "probe", "intervention"):
            raise AgentConfigError(
                f"graph_score must be 'jacobian', 'probe' or 'intervention', got {self.graph_score!r}"
            )
        if self.graph_probes < 1 or self.graph_top_classes < 0:
            raise AgentConfigError(
                f"graph_probes must be >= 1 and graph_top_classes >= 0 (0 = all classes), got "
                f"{self.graph_probes}, {self.graph_top_classes}"
            )
        if self.reduce not in ("max", "norm"):
            raise AgentConfigError(f"reduce must be 'max' or 'norm', got {self.reduce!r}")
        object.__setattr__(self, "encoder_mlp", tuple(int(s) for s in self.encoder_mlp))
        object.__setattr__(self, "post_attn_mlp", tuple(int(s) for s in self.post_attn_mlp))
        object.__setattr__(self, "lam_anneal", tuple(float(s) for s in self.lam_anneal))

    @classmethod
    def kitchen(cls, **overrides: Any) -> DynamicsConfig:
        """Table 2, Kitchen column (the default)."""
        return cls(**overrides)

    @classmethod
    def grid(cls, **overrides: Any) -> DynamicsConfig:
        """Table 2, Thawing/CarWash column: [64, 64] MLPs, k/q/v 16, output 64, annealing
        50k -> 100k of 500K, mixup Beta(1, 1)."""
        base: dict[str, Any] = dict(
            encoder_mlp=(64, 64),
            attn_dim=16,
            attn_out=64,
            post_attn_mlp=(64, 64),
            lam_anneal=(0.1, 0.2),
            mixup_alpha=1.0,
        )
        base.update(overrides)
        return cls(**base)

    @classmethod
    def kitchen_cpu(cls, **overrides: Any) -> DynamicsConfig:
        """The Kitchen column at width 32 (k/q/v 8) with the penalty on every 4th step (weighted 4x),
        and 10x the default budget: eval-detection's Kitchen default on CPU. Width 32 matched width
        128's kitchen ROC AUC at equal batches (0.737 vs 0.733, the science audit's E5), and a step
        costs about a tenth (`benchmarks/dyn_throughput.py`), so the same wall time buys 10x the
        batches."""
        return cls.kitchen(**{**_cpu_overrides(32), "n_batches": 20_000, **overrides})

    @classmethod
    def grid_cpu(cls, **overrides: Any) -> DynamicsConfig:
        """The grid column at width 32 (k/q/v 8), the penalty on every 4th step, 5x the default
        budget: the Thawing/CarWash counterpart of `kitchen_cpu`."""
        return cls.grid(**{**_cpu_overrides(32), "n_batches": 10_000, **overrides})

    def with_paper_budget(self) -> DynamicsConfig:
        """The same model trained for the paper's 500K batches."""
        return dataclasses.replace(self, n_batches=PAPER_BATCHES)

    def replace(self, **changes: Any) -> DynamicsConfig:
        return dataclasses.replace(self, **changes)

    def lam_schedule(self, n_batches: int | None = None) -> LinearSchedule:
        """The penalty coefficient's schedule for a run of `n_batches` (default: this config's)."""
        return window_schedule(self.lam_anneal, self.n_batches if n_batches is None else n_batches, self.lam)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DynamicsConfig:
        return config_from_dict(cls, d, ("encoder_mlp", "post_attn_mlp", "lam_anneal"))


@dataclass(frozen=True)
class BaselineConfig:
    """The detection baselines' own parameters (Table 2; their dynamics model is `DynamicsConfig`).

    pcmi_epsilon: deployed pCMI threshold [nats]
    mask_reg: Input/Attn Mask sparsity coefficient after annealing (Table 2: 1e-2)
    mask_anneal: fractions of n_batches where mask_reg ramps up (Kitchen: 100k -> 200k of 500K)
    gumbel_tau: Gumbel-sigmoid temperature, linearly from the first to the second over training
    signature_dim: Attn Mask signature size (Table 2: 64)
    bandwidth_init: initial kernel bandwidth of Attn Mask (Table 2: 1), learned when learn_bandwidth
    """

    pcmi_epsilon: float = 0.1
    mask_reg: float = 1e-2
    mask_anneal: tuple[float, float] = (0.2, 0.4)
    gumbel_tau: tuple[float, float] = (1.0, 0.1)
    signature_dim: int = 64
    bandwidth_init: float = 1.0
    learn_bandwidth: bool = True

    def __post_init__(self) -> None:
        _window("mask_anneal", self.mask_anneal)
        if self.mask_reg < 0 or self.pcmi_epsilon < 0:
            raise AgentConfigError(
                f"mask_reg and pcmi_epsilon must be >= 0, got {self.mask_reg}, {self.pcmi_epsilon}"
            )
        if len(self.gumbel_tau) != 2 or min(self.gumbel_tau) <= 0:
            raise AgentConfigError(f"gumbel_tau must be two temperatures > 0, got {self.gumbel_tau}")
        if self.signature_dim < 1 or self.bandwidth_init <= 0:
            raise AgentConfigError(
                f"signature_dim must be >= 1 and bandwidth_init > 0, got {self.signature_dim}, "
                f"{self.bandwidth_init}"
            )
