"""Detection on a saved dataset (eval-detection's `run_detection`) plus the per-(child, parent) ROC AUC
of every method on the test split, the table the pooled numbers hide.

    .venv/bin/python benchmarks/detect_pairs.py --data runs/cf/kitchen_cf.npz --out runs/cf/det \
        --preset grid --ensemble 2 --steps 600
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from elden_kitchen.agent.config import DynamicsConfig
from elden_kitchen.agent.data import TransitionDataset
from elden_kitchen.agent.detection import DetectionConfig, format_table, run_detection
from elden_kitchen.agent.metrics import roc_auc


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--methods", nargs="+", default=["elden", "pcmi", "attn", "input_mask", "attn_mask"])
    ap.add_argument("--preset", choices=["kitchen-cpu", "grid-cpu", "kitchen", "grid"], default="grid")
    ap.add_argument("--ensemble", type=int, default=2)
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--elden-scores", nargs="*", default=[], help="further scores of ELDEN's model (e.g. intervention)"
    )
    args = ap.parse_args()
    torch.set_num_threads(1)
    data = TransitionDataset.load(args.data)
    preset = getattr(DynamicsConfig, args.preset.replace("-", "_"))()
    dyn = preset.replace(n_batches=args.steps, ensemble_size=args.ensemble)
    cfg = DetectionConfig(
        methods=tuple(args.methods), dynamics=dyn, seed=args.seed, elden_scores=tuple(args.elden_scores)
    )
    t0 = time.time()
    result = run_detection(data, cfg, out_dir=args.out, progress=False)
    secs = time.time() - t0
    table = format_table(result)

    _, _, test = data.split(cfg.split, seed=cfg.seed)
    names = (*data.spec.names, "action")
    n = data.spec.n_factors
    scores = {m: result.trained[m].dataset_scores(test) for m in result.methods if m in result.trained}
    rows, per_pair = [], {}
    for j in range(n):
        for i in range(n + 1):
            y = test.deps[:, j, i].astype(bool)
            if i == j or y.all() or not y.any():
                continue
            aucs = {m: roc_auc(s[:, j, i], y) for m, s in scores.items()}
            per_pair[f"{names[j]}<-{names[i]}"] = {"positive_rate": float(y.mean()), **aucs}
            rows.append(
                f"| {names[j]} <- {names[i]} | {y.mean():.3f} | "
                + " | ".join(f"{aucs[m]:.2f}" for m in scores)
                + " |"
            )
    constant = [
        f"{names[j]}<-{names[i]}={int(test.deps[0, j, i])}"
        for j in range(n)
        for i in range(n + 1)
        if i != j and (test.deps[:, j, i].all() or not test.deps[:, j, i].any())
    ]
    md = (
        f"{table}\n\nWall time {secs:.0f} s (one torch thread, shared machine). Dataset: {len(data)} transitions, "
        f"{data.n_episodes} episodes, labels: {data.meta.get('env_kwargs', {})}.\n\n"
        "Per-pair ROC AUC on the test split (pairs whose test labels vary):\n\n"
        "| pair | positive rate | "
        + " | ".join(scores)
        + " |\n|---|---|"
        + "---|" * len(scores)
        + "\n"
        + "\n".join(rows)
        + f"\n\nConstant on the test split: {', '.join(constant)}\n"
    )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "pairs.md").write_text(md)
    (args.out / "pairs.json").write_text(json.dumps(per_pair, indent=1))
    print(md)


if __name__ == "__main__":
    main()
