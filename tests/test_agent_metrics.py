"""Detection metrics: ROC AUC with ties, F1, the validation-chosen threshold, self edges."""

import numpy as np
import pytest

from elden_kitchen.agent.errors import AgentConfigError
from elden_kitchen.agent.metrics import (
    average_ranks,
    best_f1_threshold,
    edge_mask,
    evaluate_detection,
    precision_recall_f1,
    roc_auc,
    roc_curve,
)


def _brute_auc(s, y):
    pos, neg = s[y], s[~y]
    diff = pos[:, None] - neg[None, :]
    return ((diff > 0).sum() + 0.5 * (diff == 0).sum()) / diff.size


def test_roc_auc_matches_the_pairwise_definition_with_ties():
    rng = np.random.default_rng(0)
    s = rng.integers(0, 5, 300).astype(float)  # many ties
    y = rng.random(300) < 0.3
    assert roc_auc(s, y) == pytest.approx(_brute_auc(s, y))
    assert roc_auc(np.ones(10), np.arange(10) < 3) == 0.5
    assert roc_auc([0.1, 0.9], [False, True]) == 1.0
    assert np.isnan(roc_auc([0.1, 0.2], [True, True]))
    assert average_ranks(np.array([3.0, 1.0, 3.0])).tolist() == [2.5, 1.0, 2.5]


def test_roc_curve_area_equals_auc():
    rng = np.random.default_rng(1)
    y = rng.random(500) < 0.4
    s = y + rng.normal(0, 1, 500)
    fpr, tpr, thr = roc_curve(s, y)
    assert fpr[0] == tpr[0] == 0 and fpr[-1] == tpr[-1] == 1 and np.isinf(thr[0])
    area = float(np.sum(np.diff(fpr) * (tpr[1:] + tpr[:-1]) / 2))
    assert area == pytest.approx(roc_auc(s, y))


def test_f1_and_best_threshold():
    assert precision_recall_f1([True, True, False, False], [True, False, True, False]) == (0.5, 0.5, 0.5)
    assert precision_recall_f1([False, False], [True, False]) == (0.0, 0.0, 0.0)
    thr, f1 = best_f1_threshold(np.array([0.9, 0.8, 0.3, 0.1]), np.array([True, True, False, True]))
    assert (thr, f1) == (0.1, pytest.approx(6 / 7))  # all positive: P 3/4, R 1
    thr, f1 = best_f1_threshold(np.array([0.9, 0.8, 0.3, 0.1]), np.array([True, True, False, False]))
    assert (thr, f1) == (0.8, 1.0)
    assert best_f1_threshold(np.array([0.1]), np.array([False])) == (float("inf"), 0.0)


def test_evaluation_picks_the_threshold_on_validation_and_drops_self_edges():
    n, t = 2, 200
    rng = np.random.default_rng(2)
    labels = rng.random((t, n, n + 1)) < 0.3
    labels[:, [0, 1], [0, 1]] = False
    scores = labels + rng.normal(0, 0.3, labels.shape)
    scores[:, [0, 1], [0, 1]] = 100.0  # self entries must not count
    val_scores = scores + 1.0  # a shifted validation split: its best threshold differs from test's
    m = evaluate_detection(val_scores, labels, scores, labels, deployed_threshold=0.5)
    keep = edge_mask(n)
    assert m.roc_auc == pytest.approx(roc_auc(scores[:, keep], labels[:, keep]))
    thr_val, _ = best_f1_threshold(val_scores[:, keep], labels[:, keep])
    assert m.threshold == thr_val
    assert m.f1 == pytest.approx(precision_recall_f1(scores[:, keep] >= thr_val, labels[:, keep])[2])
    assert m.f1_deployed == pytest.approx(precision_recall_f1(scores[:, keep] >= 0.5, labels[:, keep])[2])
    assert m.n_varying_pairs == 4 and m.constant_pairs == []


def test_pairs_that_never_vary_are_listed_not_averaged():
    labels = np.zeros((50, 2, 3), bool)
    labels[:, 0, 2] = True  # always on
    labels[::2, 1, 0] = True  # varies
    scores = labels.astype(float)
    m = evaluate_detection(scores, labels, scores, labels, 0.5)
    assert m.n_varying_pairs == 1 and m.pair_roc_auc == 1.0
    assert sorted(m.constant_pairs) == [(0, 1, False), (0, 2, True), (1, 2, False)]
    assert m.roc_auc == 1.0 and m.f1 == 1.0
    with pytest.raises(AgentConfigError, match="must both be \\(T, N, N\\+1\\)"):
        evaluate_detection(scores[:, :, :2], labels[:, :, :2], scores, labels, 0.5)
