"""Which (child, parent) pairs hold a detector's pooled ROC AUC down: the pooled AUC without each pair.

    .venv/bin/python benchmarks/pair_ceiling.py --data docs/results/kitchen_cf/kitchen_cf_4000.npz \
        --scores runs/cf/budget/test_scores.npy --names jacobian intervention --out pair_ceiling.md

`--scores` is `benchmarks/detect_budget.py`'s `test_scores.npy` (one (T, N, N+1) array per score
variant, on the test split of `--data` split as eval-detection splits it: by episode, 0.8/0.1/0.1,
`--seed`). For each variant: the pooled ROC AUC over every off-diagonal entry, then per pair its
positive rate, its own ROC AUC, its share of the pooled positives and the pooled ROC AUC with that
pair's entries left out (the gain is what that pair costs), sorted by cost; and the pooled ROC AUC
with every pair whose own ROC AUC is below `--below` left out. Evaluation only: the labels are the
dataset's ground truth, read after training, never by a model.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from elden_kitchen.agent.data import TransitionDataset
from elden_kitchen.agent.detection import DetectionConfig
from elden_kitchen.agent.metrics import edge_mask, roc_auc


def pooled_auc(scores: np.ndarray, labels: np.ndarray, keep: np.ndarray) -> float:
    """ROC AUC over the entries of the (N, N+1) mask `keep`, pooled over transitions."""
    return roc_auc(scores[:, keep], labels[:, keep].astype(bool))


def report(name: str, scores: np.ndarray, labels: np.ndarray, names: list[str], below: float) -> str:
    n = labels.shape[1]
    base = edge_mask(n)
    pooled = pooled_auc(scores, labels, base)
    total_pos = int(labels[:, base].sum())
    rows = []
    weak = base.copy()  # every pair but those whose own ROC AUC is below `below`
    dropped = []
    for j in range(n):
        for i in range(n + 1):
            if i == j:
                continue
            y = labels[:, j, i].astype(bool)
            if not y.any():
                continue
            pair = f"{names[j]} <- {names[i]}"
            own = roc_auc(scores[:, j, i], y) if not y.all() else float("nan")
            if own < below:  # NaN (a pair with no negatives) compares False: kept
                weak[j, i] = False
                dropped.append(pair)
            keep = base.copy()
            keep[j, i] = False
            rows.append((pooled_auc(scores, labels, keep) - pooled, pair, y.mean(), own, y.sum() / total_pos))
    rows.sort(key=lambda r: -r[0])
    lines = [
        f"### {name}\n",
        f"Pooled ROC AUC {pooled:.3f} over {int(base.sum())} pairs x {len(labels)} test transitions "
        f"({total_pos} positives). Without the {len(dropped)} pairs whose own ROC AUC is below {below}: "
        f"{pooled_auc(scores, labels, weak):.3f} ({', '.join(dropped) or 'none'}).\n",
        "| pair | positive rate | pair ROC AUC | share of positives | pooled ROC AUC without it | gain |",
        "|---|---|---|---|---|---|",
    ]
    for gain, pair, rate, own, share in rows:
        lines.append(f"| {pair} | {rate:.3f} | {own:.2f} | {share:.3f} | {pooled + gain:.3f} | {gain:+.3f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="the labelled dataset the scores were computed on (.npz)")
    ap.add_argument("--scores", required=True, help="test_scores.npy of benchmarks/detect_budget.py")
    ap.add_argument("--names", nargs="+", required=True, help="the score variants, in the file's order")
    ap.add_argument("--seed", type=int, default=0, help="the split's seed (detect_budget's --seed)")
    ap.add_argument(
        "--below", type=float, default=0.5, help="leave out pairs whose own ROC AUC is below this"
    )
    ap.add_argument("--out", type=Path, default=None, help="markdown file to write")
    a = ap.parse_args(argv)
    data = TransitionDataset.load(a.data)
    _, _, test = data.split(DetectionConfig().split, seed=a.seed)  # eval-detection's split
    scores = np.load(a.scores)
    if scores.ndim == 3:
        scores = scores[None]
    if len(scores) != len(a.names):
        raise SystemExit(f"{a.scores} holds {len(scores)} score arrays; --names gives {len(a.names)}")
    if scores.shape[1:] != test.deps.shape:
        raise SystemExit(
            f"scores {scores.shape[1:]} do not match the test split's labels {test.deps.shape}: "
            "give the dataset and --seed the scores were computed with"
        )
    names = [*data.spec.names, "action"]
    text = f"Data {a.data}, test split (seed {a.seed}), scores {a.scores}.\n\n" + "\n".join(
        report(v, s, test.deps, names, a.below) for v, s in zip(a.names, scores)
    )
    print(text)
    if a.out:
        a.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
