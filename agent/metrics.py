"""Detection metrics against ground-truth local dependencies (numpy only).

Conventions:
- Entries are (transition, child j, parent i) with i over the N factors and the action; self edges
  (i == j) are excluded everywhere: no method is asked about them and labels never set them.
- The headline ROC AUC and F1 pool every remaining entry of the test split (entries of pairs that
  never vary included: a pair that is always off must score low, one that is always on high).
- F1 uses a threshold chosen on the validation split (the one maximizing validation F1), never on
  the test set; F1 at the method's deployed threshold (ELDEN's epsilon) is reported beside it.
- Per-pair ROC AUC averages over the (j, i) pairs whose test labels take both values; pairs whose
  labels never vary are listed in `constant_pairs` with their constant label instead.
- ROC AUC handles ties by average ranks (the Mann-Whitney statistic); it is NaN when the labels
  have a single class.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from .errors import AgentConfigError


def average_ranks(x: np.ndarray) -> np.ndarray:
    """1-based ranks of a 1-D array, ties given the mean of their ranks."""
    x = np.asarray(x, np.float64).ravel()
    order = np.argsort(x, kind="mergesort")
    xs = x[order]
    starts = np.flatnonzero(np.r_[True, xs[1:] != xs[:-1]])
    ends = np.r_[starts[1:], len(xs)]
    avg = (starts + ends + 1) / 2.0  # mean of 1-based ranks starts+1 .. ends
    ranks = np.empty(len(x))
    ranks[order] = np.repeat(avg, ends - starts)
    return ranks


def roc_auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the ROC curve: P(score of a positive > score of a negative), ties counting 1/2."""
    s = np.asarray(scores, np.float64).ravel()
    y = np.asarray(labels, bool).ravel()
    if s.shape != y.shape:
        raise AgentConfigError(f"scores and labels differ in size: {s.shape} vs {y.shape}")
    n_pos = int(y.sum())
    n_neg = len(y) - n_pos
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    r = average_ranks(s)
    return float((r[y].sum() - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))


def roc_curve(scores: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(false positive rate, true positive rate, thresholds), thresholds descending, starting at
    (0, 0) with threshold +inf; predicted positive means score >= threshold."""
    s = np.asarray(scores, np.float64).ravel()
    y = np.asarray(labels, bool).ravel()
    order = np.argsort(-s, kind="mergesort")
    s, y = s[order], y[order]
    last = np.r_[np.flatnonzero(s[1:] != s[:-1]), len(s) - 1]
    tp = np.cumsum(y)[last]
    fp = (last + 1) - tp
    p, n = max(int(y.sum()), 1), max(len(y) - int(y.sum()), 1)
    return np.r_[0.0, fp / n], np.r_[0.0, tp / p], np.r_[np.inf, s[last]]


def precision_recall_f1(pred: np.ndarray, labels: np.ndarray) -> tuple[float, float, float]:
    """Precision, recall and F1 of boolean predictions (0 where undefined)."""
    p = np.asarray(pred, bool).ravel()
    y = np.asarray(labels, bool).ravel()
    tp = int((p & y).sum())
    prec = tp / max(int(p.sum()), 1)
    rec = tp / max(int(y.sum()), 1)
    f1 = 2 * prec * rec / (prec + rec) if prec + rec > 0 else 0.0
    return prec, rec, f1


def best_f1_threshold(scores: np.ndarray, labels: np.ndarray) -> tuple[float, float]:
    """The threshold (predict score >= threshold) with the highest F1 on these labels, and that F1.
    Returns (+inf, 0) when there are no positives."""
    s = np.asarray(scores, np.float64).ravel()
    y = np.asarray(labels, bool).ravel()
    if not y.any():
        return float("inf"), 0.0
    order = np.argsort(-s, kind="mergesort")
    s, y = s[order], y[order]
    last = np.r_[np.flatnonzero(s[1:] != s[:-1]), len(s) - 1]
    tp = np.cumsum(y)[last]
    predicted = last + 1
    prec = tp / predicted
    rec = tp / y.sum()
    f1 = np.where(prec + rec > 0, 2 * prec * rec / np.maximum(prec + rec, 1e-300), 0.0)
    k = int(np.argmax(f1))
    return float(s[last[k]]), float(f1[k])


def edge_mask(n: int) -> np.ndarray:
    """(N, N+1) bool: every (child, parent) entry except self edges."""
    return ~np.eye(n, n + 1, dtype=bool)


@dataclass
class DetectionMetrics:
    """One method's detection quality on the test split (see the module docstring)."""

    roc_auc: float
    f1: float
    precision: float
    recall: float
    threshold: float  # chosen on the validation split
    f1_deployed: float
    precision_deployed: float
    recall_deployed: float
    deployed_threshold: float
    pair_roc_auc: float  # mean over pairs whose test labels vary
    n_varying_pairs: int
    constant_pairs: list[tuple[int, int, bool]] = field(default_factory=list)  # (child, parent, label)
    n_test: int = 0
    positive_rate: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["constant_pairs"] = [list(p) for p in self.constant_pairs]
        return d


def _pooled(scores: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s, y = np.asarray(scores), np.asarray(labels, bool)
    if s.shape != y.shape or s.ndim != 3 or s.shape[2] != s.shape[1] + 1:
        raise AgentConfigError(f"scores and labels must both be (T, N, N+1), got {s.shape} and {y.shape}")
    keep = edge_mask(s.shape[1])
    return s[:, keep], y[:, keep]


def evaluate_detection(
    val_scores: np.ndarray,
    val_labels: np.ndarray,
    test_scores: np.ndarray,
    test_labels: np.ndarray,
    deployed_threshold: float,
) -> DetectionMetrics:
    """Metrics of one method: scores and labels (T, N, N+1) for the validation and test splits."""
    vs, vy = _pooled(val_scores, val_labels)
    ts, ty = _pooled(test_scores, test_labels)
    thr, _ = best_f1_threshold(vs, vy)
    prec, rec, f1 = precision_recall_f1(ts >= thr, ty)
    dp, dr, df1 = precision_recall_f1(ts >= deployed_threshold, ty)
    n = test_labels.shape[1]
    pair_aucs, constant = [], []
    for j in range(n):
        for i in range(n + 1):
            if i == j:
                continue
            y = np.asarray(test_labels[:, j, i], bool)
            if y.all() or not y.any():
                constant.append((j, i, bool(y[0]) if len(y) else False))
            else:
                pair_aucs.append(roc_auc(test_scores[:, j, i], y))
    return DetectionMetrics(
        roc_auc=roc_auc(ts, ty),
        f1=f1,
        precision=prec,
        recall=rec,
        threshold=thr,
        f1_deployed=df1,
        precision_deployed=dp,
        recall_deployed=dr,
        deployed_threshold=float(deployed_threshold),
        pair_roc_auc=float(np.mean(pair_aucs)) if pair_aucs else float("nan"),
        n_varying_pairs=len(pair_aucs),
        constant_pairs=constant,
        n_test=len(test_labels),
        positive_rate=float(ty.mean()) if ty.size else 0.0,
    )
