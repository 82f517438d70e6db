"""Evaluate local-dependency detection: every method on the same data, against the ground truth.

The dataset is split by episode into train/validation/test (default 80/10/10, seeded). Each method
is trained on the training split with the same seed; its scores on the validation split choose
the F1 threshold, and the test split (held-out episodes) gives every reported number: pooled
ROC AUC, F1 at that threshold, F1 at the method's deployed threshold, per-pair ROC AUC (see
`metrics.py` for self edges and never-varying pairs). Attn is read from ELDEN's own model when
both run (it is the same model by definition, appendix D.1), so it costs no extra training.

Outputs in `out_dir`: `detection.json` (everything), `detection.md` (the table), `roc.png` (test
ROC curves), `elden.pt` (ELDEN's trained ensemble).
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch

from .atomic import atomic_write_bytes, save_figure, strict_json
from .baselines import METHODS, Attn, make_method
from .config import DETECTION_METHODS, BaselineConfig, DynamicsConfig
from .data import TransitionDataset
from .errors import AgentConfigError, require
from .graph import score_variant
from .method import DetectionMethod, Elden
from .metrics import DetectionMetrics, edge_mask, evaluate_detection, roc_curve

METHOD_NAMES = DETECTION_METHODS

# The paper's own ELDEN figures (appendix D, Table 3, best lambda per env) for the report.
PAPER_ELDEN = {"kitchen": (0.66, 0.25), "carwash": (0.78, 0.66), "thawing": (0.71, 0.57)}


@dataclass(frozen=True)
class DetectionConfig:
    """What to train and how to evaluate.

    methods: subset of METHOD_NAMES, in report order
    dynamics: the shared dynamics-model config (its n_batches is each method's budget)
    baseline: the baselines' own parameters
    seed: seeds the split and every method's initialization and batches
    split: train/validation/test fractions of the episodes
    max_eval: cap on transitions scored per validation/test split (their first ones)
    elden_scores: further graph scores of ELDEN's trained model to report beside its own, each a
        row `elden:<score>` (`graph.score_variant` names, e.g. `jacobian`, `probe:1:top2`)
    """

    methods: tuple[str, ...] = METHOD_NAMES
    dynamics: DynamicsConfig = field(default_factory=DynamicsConfig)
    baseline: BaselineConfig = field(default_factory=BaselineConfig)
    seed: int = 0
    split: tuple[float, float, float] = (0.8, 0.1, 0.1)
    max_eval: int = 5_000
    elden_scores: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for v in self.elden_scores:
            try:
                score_variant(v)
            except ValueError as e:
                raise AgentConfigError(str(e)) from None
        if self.elden_scores and "elden" not in self.methods:
            raise AgentConfigError("elden_scores score ELDEN's model: add 'elden' to the methods")
        bad = [m for m in self.methods if m not in METHODS]
        if bad or not self.methods:
            raise AgentConfigError(
                f"unknown or no detection methods {bad or list(self.methods)}; valid methods: "
                f"{', '.join(METHOD_NAMES)}"
            )
        if len(set(self.methods)) != len(self.methods):
            raise AgentConfigError(f"methods listed twice: {list(self.methods)}")
        if len(self.split) != 3:
            raise AgentConfigError(f"split must be three fractions (train, val, test), got {self.split}")
        if self.max_eval < 1:
            raise AgentConfigError(f"max_eval must be >= 1, got {self.max_eval}")


@dataclass
class MethodResult:
    name: str
    metrics: DetectionMetrics
    train: dict[str, Any]
    score_seconds: float
    roc: tuple[np.ndarray, np.ndarray]  # test (fpr, tpr)
    shared_with: str | None = None


@dataclass
class DetectionResult:
    env_id: str | None
    spec_names: tuple[str, ...]
    n_transitions: dict[str, int]
    config: DetectionConfig
    methods: dict[str, MethodResult]
    trained: dict[str, DetectionMethod] = field(default_factory=dict, repr=False)

    def to_dict(self) -> dict[str, Any]:
        return {
            "env_id": self.env_id,
            "factors": list(self.spec_names),
            "transitions": self.n_transitions,
            "seed": self.config.seed,
            "split": list(self.config.split),
            "dynamics": self.config.dynamics.to_dict(),
            "baseline": asdict(self.config.baseline),
            "methods": {
                k: {
                    **r.metrics.to_dict(),
                    "train": r.train,
                    "score_seconds": r.score_seconds,
                    "shared_model_with": r.shared_with,
                }
                for k, r in self.methods.items()
            },
        }


def _cap(data: TransitionDataset, n: int) -> TransitionDataset:
    return data if len(data) <= n else data.subset(np.arange(n))


def run_detection(
    data: TransitionDataset,
    config: DetectionConfig | None = None,
    out_dir: str | os.PathLike[str] | None = None,
    progress: bool = True,
    extra_train: Sequence[TransitionDataset] = (),
) -> DetectionResult:
    """Train and evaluate every configured method on `data`; with `out_dir`, write the reports after
    each method (so a run stopped in a later method's training keeps the finished methods' reports).
    `extra_train`: datasets of the same env whose transitions join the training split (their labels
    are never read; e.g. interventional re-runs, `collect(reruns_out=...)`); the validation and test
    splits stay `data`'s. `n_transitions["train"]` counts them, `["extra train"]` them alone."""
    cfg = config or DetectionConfig()
    train, val, test = data.split(cfg.split, seed=cfg.seed)
    n_extra = sum(len(d) for d in extra_train)
    if extra_train:
        train = TransitionDataset.concat([train, *extra_train])
    val, test = _cap(val, cfg.max_eval), _cap(test, cfg.max_eval)
    for name, part in (("validation", val), ("test", test)):
        labels = part.deps[:, edge_mask(part.spec.n_factors)]
        if not labels.any() or labels.all():
            raise AgentConfigError(
                f"the {name} split has labels of one class only; collect more episodes or more "
                "random actions so that dependencies both occur and do not"
            )
    results: dict[str, MethodResult] = {}
    trained: dict[str, DetectionMethod] = {}
    report = [
        r
        for m in cfg.methods
        for r in ([m, *(f"elden:{v}" for v in cfg.elden_scores)] if m == "elden" else [m])
    ]
    order = sorted(report, key=lambda m: m == "attn")  # Attn after ELDEN, to share its model

    def result_so_far() -> DetectionResult:
        return DetectionResult(
            data.meta.get("env_id"),
            data.spec.names,
            {
                "train": len(train),
                "val": len(val),
                "test": len(test),
                **({"extra train": n_extra} if n_extra else {}),
            },
            cfg,
            {k: results[k] for k in report if k in results},
            trained,
        )

    for name in order:
        torch.manual_seed(cfg.seed)
        shared = None
        if name == "attn" and isinstance(trained.get("elden"), Elden):
            method: DetectionMethod = Attn.sharing(trained["elden"])  # type: ignore[arg-type]
            shared = "elden"
        elif name.startswith("elden:"):
            method = cast(Elden, trained["elden"]).with_score(name.split(":", 1)[1])
            shared = "elden"
        else:
            method = make_method(name, data.spec_dict, cfg.dynamics, cfg.baseline, cfg.seed)
            method.fit(train, progress=progress)
        t0 = time.perf_counter()
        sv = method.dataset_scores(val)
        st = method.dataset_scores(test)
        secs = time.perf_counter() - t0
        metrics = evaluate_detection(sv, val.deps, st, test.deps, method.threshold)
        keep = edge_mask(test.spec.n_factors)
        fpr, tpr, _ = roc_curve(st[:, keep], test.deps[:, keep])
        log = method.log.to_dict() if method.log is not None else {}
        results[name] = MethodResult(name, metrics, log, secs, (fpr, tpr), shared)
        trained[name] = method
        if out_dir is not None:  # after every method: an interrupted run keeps the finished ones
            write_reports(result_so_far(), out_dir, save_model=name == "elden")  # the model once
    return result_so_far()


def format_table(result: DetectionResult) -> str:
    """The results as a Markdown table (also readable as plain text)."""
    head = (
        "| method | ROC AUC | F1 (val thr) | precision | recall | F1 @ deployed | deployed thr | "
        "pair ROC AUC | train steps/s |"
    )
    rows = [head, "|" + "---|" * 9]
    for name, r in result.methods.items():
        m = r.metrics
        sps = r.train.get("steps_per_second", float("nan"))
        shared = f" (= {r.shared_with})" if r.shared_with else ""
        rows.append(
            f"| {name} | {m.roc_auc:.3f} | {m.f1:.3f} | {m.precision:.3f} | {m.recall:.3f} | "
            f"{m.f1_deployed:.3f} | {m.deployed_threshold:.3g} | {m.pair_roc_auc:.3f} | "
            f"{sps:.1f}{shared} |"
        )
    return "\n".join(rows)


def paper_reference(env_id: str | None) -> tuple[str, float, float] | None:
    """(task, ROC AUC, F1) of ELDEN in the paper's Table 3 for an env id, matched on the env's own
    name (`elden_kitchen/Thawing-v0` -> thawing: the namespace is not the task), or None."""
    key = (env_id or "").lower().rsplit("/", 1)[-1]
    for name, (auc, f1) in PAPER_ELDEN.items():
        if key.startswith(name):
            return name, auc, f1
    return None


def _reference(env_id: str | None) -> str:
    ref = paper_reference(env_id)
    if ref is None:
        return ""
    name, auc, f1 = ref
    return f"\nPaper (Table 3, ELDEN, best lambda) on {name}: ROC AUC {auc:.2f}, F1 {f1:.2f}.\n"


def write_reports(
    result: DetectionResult, out_dir: str | os.PathLike[str], save_model: bool = True
) -> dict[str, Path]:
    """detection.json, detection.md, roc.png and, with `save_model`, elden.pt (when ELDEN ran) in out_dir."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / "detection.json", "markdown": out / "detection.md", "plot": out / "roc.png"}
    atomic_write_bytes(paths["json"], strict_json(result.to_dict(), indent=2).encode())
    n = result.n_transitions
    md = (
        f"# Local dependency detection: {result.env_id or 'dataset'}\n\n"
        f"Factors: {', '.join(result.spec_names)}. Transitions: train {n['train']}, "
        f"validation {n['val']}, test {n['test']} (split by episode, seed {result.config.seed}). "
        f"Training batches per method: {result.config.dynamics.n_batches}.\n\n"
        + format_table(result)
        + "\n\nROC AUC and F1 pool every (transition, child, parent) entry of the test split except "
        "self edges; the F1 threshold is chosen on the validation split.\n" + _reference(result.env_id)
    )
    atomic_write_bytes(paths["markdown"], md.encode())
    plot_roc(result, paths["plot"])
    if save_model and "elden" in result.trained:
        paths["model"] = result.trained["elden"].model.save(out / "elden.pt")
    return paths


def plot_roc(result: DetectionResult, path: str | os.PathLike[str]) -> Path:
    """Test-split ROC curves of every method, one PNG (matplotlib, Agg backend)."""
    mpl = require("matplotlib", "the ROC plot")
    mpl.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 5), dpi=100)
    for name, r in result.methods.items():
        fpr, tpr = r.roc
        if len(fpr) > 2000:
            k = np.linspace(0, len(fpr) - 1, 2000).astype(int)
            fpr, tpr = fpr[k], tpr[k]
        ax.plot(fpr, tpr, label=f"{name} (AUC {r.metrics.roc_auc:.3f})")
    ax.plot([0, 1], [0, 1], color="0.7", lw=0.8, ls="--")
    ax.set(
        xlabel="false positive rate",
        ylabel="true positive rate",
        xlim=(0, 1),
        ylim=(0, 1),
        title=f"Local dependency detection: {result.env_id or 'dataset'}",
    )
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)
