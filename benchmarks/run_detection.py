"""Detection quality of exploration runs' dynamics models on a labelled dataset of the same env.

    python benchmarks/run_detection.py --data runs/det/Thawing/dataset.npz \
        --runs runs/ue/u1/seed0 runs/ue/u4/seed0 --transitions 3000 --scores probe:1:top2 jacobian

Each run's final model (`RUN/dynamics.pt`, written by `train`) scores the validation and test splits
of the dataset (split by episode as eval-detection splits it: 0.8 / 0.1 / 0.1, seed 0; the first
`--transitions` of each), scores averaged over the ensemble; the table gives the pooled ROC AUC, the
F1 at the threshold chosen on the validation split and the mean pair ROC AUC (`agent.metrics`).
The ground truth is the dataset's labels, never the run's (the model never saw them).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from elden_kitchen.agent.data import TransitionDataset
from elden_kitchen.agent.graph import dependency_scores, score_variant
from elden_kitchen.agent.metrics import evaluate_detection
from elden_kitchen.agent.model import EnsembleDynamics


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--data", required=True, help="a labelled dataset (.npz, e.g. eval-detection's dataset.npz)"
    )
    p.add_argument("--runs", nargs="+", required=True, help="train run folders (each with dynamics.pt)")
    p.add_argument("--transitions", type=int, default=3000, help="of the validation and of the test split")
    p.add_argument("--scores", nargs="+", default=["probe:1:top2"], help="graph scores (score_variant names)")
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    data = TransitionDataset.load(a.data)
    _, val, test = data.split((0.8, 0.1, 0.1), seed=0)
    val = val.subset(np.arange(min(a.transitions, len(val))))
    test = test.subset(np.arange(min(a.transitions, len(test))))
    print(f"data {a.data}: validation {len(val)}, test {len(test)} transitions")
    print("| run | score | ROC AUC | F1 (val thr) | pair ROC AUC |")
    print("|---|---|---|---|---|")
    for run in a.runs:
        model = EnsembleDynamics.load(Path(run) / "dynamics.pt")
        model.eval()
        for name in a.scores:
            v = score_variant(name)
            kw = dict(score=v["graph_score"], top=v["graph_top_classes"], probes=v.get("graph_probes", 1))

            def mean_scores(
                d: TransitionDataset, model: EnsembleDynamics = model, kw: dict = kw
            ) -> np.ndarray:
                s = dependency_scores(model, d.obs, d.action, **kw)  # (B, E, N, N+1)
                return s.mean(1).double().numpy()

            m = evaluate_detection(
                mean_scores(val), val.deps, mean_scores(test), test.deps, model.config.epsilon
            )
            print(f"| {run} | {name} | {m.roc_auc:.3f} | {m.f1:.3f} | {m.pair_roc_auc:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
