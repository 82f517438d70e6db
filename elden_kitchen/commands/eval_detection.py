"""`elden-kitchen eval-detection`: train every detection method on the same data and report.

Collects a dataset with the scripted policy of `--env` (a registered id such as
`elden_kitchen/Kitchen-v0`, or `synthetic` for the agent's known-answer system) or reads `--data`,
trains ELDEN, pCMI, Attn, Input Mask and Attn Mask with one seed, and writes to `--out`:
`detection.json`, `detection.md` (the table, also printed), `roc.png`, `elden.pt`, and the
collected `dataset.npz`. `--paper` restores the paper's 500K transitions and 500K batches.
`--extra-train A.npz ...` adds those datasets' transitions to the training split (their labels are not
read; validation and test stay the dataset's own): e.g. the counterfactual labeller's re-runs, which
are interventional data (docs/results, session 13).

The default dynamics model is `--preset kitchen-cpu` (`DynamicsConfig.kitchen_cpu`): Table 2's Kitchen
column at width 32, the penalty on every 4th step, 20000 batches, which costs about what Table 2's
width 128 (`--preset kitchen`) costs for 2000 batches on one CPU core. `--preset grid` / `grid-cpu`
are the Thawing/CarWash counterparts.

Kitchen-v0 datasets carry counterfactual labels by default (`--labels counterfactual`: the ground truth
that means what the detectors estimate, `elden_kitchen.counterfactual`; about 30 skill re-runs per
transition); `--labels rules` collects the fast rule labels. Other envs have one kind of label.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from ..agent.config import DETECTION_METHODS
from ..errors import ConfigError
from .checks import check_output_folder, check_seed

_METHODS = DETECTION_METHODS
_LABELLED_ENVS = ("elden_kitchen/Kitchen-v0",)  # envs with a `labels` argument
_PRESETS = {  # --preset -> DynamicsConfig constructor name
    "kitchen-cpu": "kitchen_cpu",
    "grid-cpu": "grid_cpu",
    "kitchen": "kitchen",
    "grid": "grid",
}


@dataclass(frozen=True)
class Config:
    env: str | None = field(
        default=None,
        metadata={"help": "env id to collect from (e.g. elden_kitchen/Kitchen-v0, or 'synthetic')"},
    )
    data: str | None = field(default=None, metadata={"help": "a saved dataset (.npz) instead of --env"})
    extra_train: tuple[str, ...] = field(
        default=(),
        metadata={
            "help": "saved datasets of the same env whose transitions join the training split, labels "
            "unread (e.g. the counterfactual re-runs: benchmarks/collect_counterfactual.py --reruns)"
        },
    )
    out: str = field(default="runs/detection", metadata={"help": "output folder"})
    methods: tuple[str, ...] = field(default=_METHODS, metadata={"help": "methods to evaluate"})
    steps: int | None = field(
        default=None, metadata={"help": "training batches per method (default: the preset's)"}
    )
    seed: int = field(default=0, metadata={"help": "seed of the data, split, and every method"})
    lam: float | None = field(
        default=None, metadata={"help": "ELDEN's partial-derivative penalty (default: the preset's)"}
    )
    mixup: float | None = field(
        default=None, metadata={"help": "mixup Beta parameter, 0 = off (default: the preset's)"}
    )
    epsilon: float | None = field(
        default=None, metadata={"help": "ELDEN's deployed threshold (default: the preset's)"}
    )
    preset: Literal["kitchen-cpu", "grid-cpu", "kitchen", "grid"] = field(
        default="kitchen-cpu",
        metadata={
            "help": "dynamics model: 'kitchen' / 'grid' are Table 2's columns (width 128 / 64, 2000 "
            "batches); 'kitchen-cpu' (default) / 'grid-cpu' the same at width 32 with the penalty "
            "on every 4th step, about 10x / 3x cheaper per batch, with 20000 / 10000 batches",
            "choices": list(_PRESETS),
        },
    )
    transitions: int = field(default=20_000, metadata={"help": "transitions to collect with --env"})
    random_fraction: float = field(
        default=0.2, metadata={"help": "fraction of random actions while collecting"}
    )
    labels: Literal["counterfactual", "rules"] | None = field(
        default=None,
        metadata={
            "help": "ground truth of a Kitchen-v0 dataset: 'counterfactual' (default) or 'rules' (fast); "
            "other envs have one kind",
            "choices": ["counterfactual", "rules"],
        },
    )
    ensemble: int | None = field(default=None, metadata={"help": "ensemble size (default 5)"})
    paper: bool = field(
        default=False, metadata={"help": "the paper's budget: 500K transitions and 500K batches"}
    )
    threads: int = field(
        default=1,
        metadata={"help": "torch CPU threads; 1 is fastest for these small matrices on a busy machine"},
    )
    elden_scores: tuple[str, ...] = field(
        default=(),
        metadata={
            "help": "further graph scores of ELDEN's trained model, reported as rows elden:<score> "
            "(jacobian, jacobian:top2, probe:1, probe:1:top2, ...)"
        },
    )
    width: int | None = field(
        default=None, metadata={"help": "layer width of every MLP and attention (default: the preset's)"}
    )
    progress: bool = field(default=True, metadata={"help": "progress bars"})

    def __post_init__(self) -> None:
        if (self.env is None) == (self.data is None):
            raise ConfigError("give exactly one of --env (collect a dataset) and --data (read one)")
        bad = [m for m in self.methods if m not in _METHODS]
        if bad or not self.methods:
            raise ConfigError(f"unknown methods {bad or '(none)'}; valid methods: {', '.join(_METHODS)}")
        if self.steps is not None and self.steps < 1:
            raise ConfigError(f"--steps must be >= 1, got {self.steps}")
        if self.transitions < 10:
            raise ConfigError(f"--transitions must be >= 10, got {self.transitions}")
        if self.labels is not None and self.labels not in ("counterfactual", "rules"):
            raise ConfigError(f"--labels must be 'counterfactual' or 'rules', got {self.labels!r}")
        if self.labels is not None and self.env is not None and self.env not in _LABELLED_ENVS:
            raise ConfigError(
                f"--labels applies to {', '.join(_LABELLED_ENVS)}; {self.env!r} has one kind of label: "
                "leave --labels out"
            )
        if self.width is not None and (self.width < 4 or self.width % 4):
            raise ConfigError(f"--width must be a multiple of 4 (4 attention heads), got {self.width}")
        if self.preset not in _PRESETS:
            raise ConfigError(f"unknown --preset {self.preset!r}; valid: {', '.join(_PRESETS)}")
        if self.threads < 1:
            raise ConfigError(f"--threads must be >= 1, got {self.threads}")
        if not 0.0 <= self.random_fraction <= 1.0:
            raise ConfigError(f"--random-fraction must lie in [0, 1], got {self.random_fraction}")
        check_seed(self.seed)
        check_output_folder(self.out)


def run(config: Config) -> int:
    import torch

    from ..agent import collect as collect_mod
    from ..agent.config import DynamicsConfig
    from ..agent.data import TransitionDataset
    from ..agent.detection import DetectionConfig, format_table, run_detection
    from ..agent.errors import AgentError

    torch.set_num_threads(config.threads)
    out = Path(config.out)
    try:
        preset = getattr(DynamicsConfig, _PRESETS[config.preset])()
        if config.paper:
            preset = preset.with_paper_budget()
        changes: dict[str, object] = {}
        if config.steps is not None:
            changes["n_batches"] = config.steps
        if config.lam is not None:
            changes["lam"] = config.lam
        if config.mixup is not None:
            changes["mixup_alpha"] = config.mixup
        if config.epsilon is not None:
            changes["epsilon"] = config.epsilon
        if config.ensemble is not None:
            changes["ensemble_size"] = config.ensemble
        if config.width is not None:
            w = config.width
            changes.update(encoder_mlp=(w, w), attn_dim=max(w // 4, 1), attn_out=w, post_attn_mlp=(w, w))
        dyn = preset.replace(**changes)
        extra = [TransitionDataset.load(p) for p in config.extra_train]  # before a long collection
        if config.data is not None:
            data = TransitionDataset.load(config.data)
        else:
            env = str(config.env)
            n = collect_mod.PAPER_TRANSITIONS if config.paper else config.transitions
            if env not in collect_mod.env_aliases():
                import elden_kitchen  # noqa: F401  (registers the package's env ids)
            data = collect_mod.collect(
                env,
                max_transitions=n,
                random_fraction=config.random_fraction,
                seed=config.seed,
                progress=config.progress,
                env_kwargs={"labels": config.labels or "counterfactual"} if env in _LABELLED_ENVS else None,
            )
            data.save(out / "dataset.npz")
        det = DetectionConfig(
            methods=tuple(config.methods), dynamics=dyn, seed=config.seed,
            elden_scores=tuple(config.elden_scores),
        )  # fmt: skip
        result = run_detection(data, det, out_dir=out, progress=config.progress, extra_train=extra)
    except AgentError as e:
        raise ConfigError(str(e)) from e
    print(format_table(result))
    print(f"wrote {out / 'detection.json'}, {out / 'detection.md'}, {out / 'roc.png'}")
    return 0
