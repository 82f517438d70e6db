"""Does the pooled ROC AUC lose to the pairs' score scales? Label-free rescalings of a saved model's
graph scores, chosen on the validation split, reported on the test split.

The pooled ROC AUC ranks every (transition, child, parent) entry against every other; a pair whose
scores sit high for reasons that are not dependence (a continuous child's Jacobian against a
categorical one's) puts its negatives above other pairs' positives even when each pair alone is
ranked well. This script rescales the scores with statistics of the model's own *training* inputs
(no label is read), then scores validation and test as eval-detection does:

- `raw`: the score as ELDEN thresholds it;
- `pair_median`, `pair_q90`: each (child, parent) pair's score over that pair's median / 90th
  percentile on the training split;
- `pair_cdf`: each pair's empirical CDF on the training split (every pair uniform there);
- `child_median`: each child's scores over the median of that child's scores (all parents);
- `rank_mean(a, b)`: the mean of two scores' pooled ranks (e.g. the Jacobian and the intervention
  score of the same model).

Labels are read only to score the rescalings (validation: which one to pick; test: the figure), as
eval-detection picks its F1 threshold on validation.

    .venv/bin/python benchmarks/score_calibration.py --data docs/results/kitchen_cf/kitchen_cf_4000.npz \
        --load runs/cf/elden10k/elden.pt --scores jacobian intervention --out docs/results/kitchen_cf/calibration.md
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from elden_kitchen.agent.baselines import Attn
from elden_kitchen.agent.data import TransitionDataset
from elden_kitchen.agent.detection import DetectionConfig
from elden_kitchen.agent.method import Elden
from elden_kitchen.agent.metrics import average_ranks, edge_mask, evaluate_detection, roc_auc
from elden_kitchen.agent.model import EnsembleDynamics

EPS = 1e-12


def pair_stat(ref: np.ndarray, q: float) -> np.ndarray:
    """(N, N+1) quantile q of each pair's scores over the reference transitions (floored above 0)."""
    return np.maximum(np.quantile(ref, q, axis=0), EPS)


def pair_cdf(ref: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    srt = np.sort(ref, axis=0)  # (M, N, N+1)

    def cdf(s: np.ndarray) -> np.ndarray:
        out = np.empty_like(s, dtype=float)
        m = srt.shape[0]
        for j in range(s.shape[1]):
            for i in range(s.shape[2]):
                out[:, j, i] = np.searchsorted(srt[:, j, i], s[:, j, i], side="right") / m
        return out

    return cdf


def child_median(ref: np.ndarray) -> np.ndarray:
    n = ref.shape[1]
    med = np.empty((n, 1))
    for j in range(n):
        cols = [i for i in range(n + 1) if i != j]
        med[j, 0] = max(float(np.median(ref[:, j, cols])), EPS)
    return med


def pooled_ranks(s: np.ndarray) -> np.ndarray:
    """Each entry's rank among all entries of its split, scaled to [0, 1]."""
    flat = average_ranks(s.reshape(-1))
    return (flat / max(len(flat), 1)).reshape(s.shape)


def rescalings(ref: np.ndarray) -> dict[str, Callable[[np.ndarray], np.ndarray]]:
    med, q90, cm, cdf = pair_stat(ref, 0.5), pair_stat(ref, 0.9), child_median(ref), pair_cdf(ref)
    return {
        "raw": lambda s: s,
        "pair_median": lambda s: s / med,
        "pair_q90": lambda s: s / q90,
        "pair_cdf": cdf,
        "child_median": lambda s: s / cm,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--load", required=True, type=Path, help="a saved elden.pt (benchmarks/detect_budget.py)")
    ap.add_argument(
        "--scores", nargs="+", default=["jacobian", "intervention"], help="graph score variants, or attn"
    )
    ap.add_argument("--seed", type=int, default=0, help="the split's seed (detect_budget's --seed)")
    ap.add_argument(
        "--ref", type=int, default=800, help="training transitions the rescalings' statistics come from"
    )
    ap.add_argument("--out", type=Path, default=None, help="write the table here (.md) and beside it .json")
    args = ap.parse_args()
    torch.set_num_threads(1)
    data = TransitionDataset.load(args.data)
    model = EnsembleDynamics.load(args.load)
    det = DetectionConfig(methods=("elden",), dynamics=model.config, seed=args.seed)
    train, val, test = data.split(det.split, seed=det.seed)
    rng = np.random.default_rng(args.seed)
    train = train.subset(np.sort(rng.choice(len(train), min(args.ref, len(train)), replace=False)))
    elden = Elden(data.spec_dict, model.config, seed=det.seed)
    elden.model = model
    elden.eval()
    keep = edge_mask(data.spec.n_factors)

    def row(score: str, rescaling: str, fv: np.ndarray, ft: np.ndarray) -> dict:
        m = evaluate_detection(fv, val.deps, ft, test.deps, np.inf)
        val_auc = roc_auc(fv[:, keep], np.asarray(val.deps, bool)[:, keep])
        return {"score": score, "rescaling": rescaling, "val_roc_auc": val_auc, "test_roc_auc": m.roc_auc,
                "f1": m.f1, "pair_roc_auc": m.pair_roc_auc}  # fmt: skip

    rows: list[dict] = []
    ranked: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {}  # rescaling -> score -> ranks
    for variant in args.scores:
        method = Attn.sharing(elden) if variant == "attn" else elden.with_score(variant)
        ref, sv, st = (method.dataset_scores(d) for d in (train, val, test))
        for name, f in rescalings(ref).items():
            fv, ft = f(sv), f(st)
            rows.append(row(variant, name, fv, ft))
            ranked.setdefault(name, {})[variant] = (pooled_ranks(fv), pooled_ranks(ft))
    for name, by_score in ranked.items():
        scores = list(by_score)
        for a in range(len(scores)):
            for b in range(a + 1, len(scores)):
                (va, ta), (vb, tb) = by_score[scores[a]], by_score[scores[b]]
                rows.append(row(f"rank_mean({scores[a]}, {scores[b]})", name, (va + vb) / 2, (ta + tb) / 2))
    best = max(rows, key=lambda r: r["val_roc_auc"])
    lines = [
        f"Model {args.load}; data {args.data}: {len(train)} training transitions (the rescalings' "
        "reference, no labels), "
        f"validation {len(val)}, test {len(test)} transitions (split by episode, seed {args.seed}).\n",
        "| score | rescaling | validation ROC AUC | test ROC AUC | test F1 (val thr) | test pair ROC AUC |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        mark = "**" if r is best else ""
        lines.append(
            f"| {r['score']} | {r['rescaling']} | {mark}{r['val_roc_auc']:.3f}{mark} | {r['test_roc_auc']:.3f} | "
            f"{r['f1']:.3f} | {r['pair_roc_auc']:.3f} |"
        )
    lines.append(f"\nChosen on validation: {best['score']} / {best['rescaling']} (bold).")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
        args.out.with_suffix(".json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
