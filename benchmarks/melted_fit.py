"""Can a model fit the melted butter following its pot, given only the transitions where it does?

The re-runs that shift the pot of a melted-butter state show the puddle following the pot (0.991 of
the shift, `rerun_fit.py`), yet ELDEN's models reproduce ~1 % of it even on their training re-runs.
This trains one model on the melted-butter transitions alone (melt 1: the factual ones and their
re-runs, ~11k, of which the 721 pot-shift re-runs are 6.6 % instead of ~2 % of a detection run's
training set) and reports the median share of the shift its predictions follow on those 721 pairs:

- `--model elden`: ELDEN's ensemble, `DynamicsConfig.kitchen_cpu()` at `--width` (its loss, penalty
  and schedule), every factor predicted;
- `--model mlp`: a plain two-hidden-layer ReLU MLP of `--width` on the whole standardized state and
  the one-hot skill, predicting only the butter's position change (MSE, Adam): what the same budget
  buys a model with no factored structure.

    .venv/bin/python benchmarks/melted_fit.py --model elden --steps 4000
    .venv/bin/python benchmarks/melted_fit.py --model mlp --width 32 --steps 4000 --lr 3e-4 --batch 32
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from elden_kitchen.agent.config import DynamicsConfig
from elden_kitchen.agent.data import TransitionDataset
from elden_kitchen.agent.method import Elden
from elden_kitchen.agent.training import EncodedData, Trainer
from elden_kitchen.factors import FactorSpec

HERE = Path(__file__).resolve().parent
DATA = HERE.parent / "docs/results/kitchen_cf"
sys.path.insert(0, str(HERE))
from rerun_fit import along, melted, paired_reruns  # noqa: E402


def melted_pairs(
    factual: TransitionDataset, reruns: TransitionDataset, spec: FactorSpec
) -> tuple[np.ndarray, np.ndarray]:
    """(re-run rows, factual rows) of the pot-shift re-runs of melted-butter states."""
    rows = np.flatnonzero(melted(spec)(factual.obs))
    return paired_reruns(factual, reruns, spec.slice_of("pot"), spec.slice_of("pot", "pos"), rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", choices=["elden", "mlp"], required=True)
    ap.add_argument("--steps", type=int, default=4000, help="training batches")
    ap.add_argument("--width", type=int, default=32)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--batch", type=int, default=32, help="transitions per batch (per member for elden)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--factual", type=Path, default=DATA / "reruns_1000.npz")
    ap.add_argument("--reruns", type=Path, default=DATA / "reruns_1000.reruns.npz")
    ap.add_argument("--out", type=Path, default=None, help="also write the row (JSON) here")
    a = ap.parse_args(argv)
    for name in ("steps", "width", "batch"):
        if getattr(a, name) < 1:
            ap.error(f"--{name} must be >= 1, got {getattr(a, name)}")
    if not a.lr > 0:
        ap.error(f"--lr must be > 0, got {a.lr}")
    torch.set_num_threads(1)
    torch.manual_seed(a.seed)
    factual, reruns = TransitionDataset.load(a.factual), TransitionDataset.load(a.reruns)
    spec = FactorSpec.from_dict(factual.spec_dict)
    both = TransitionDataset.concat([factual, reruns])
    train = both.subset(np.flatnonzero(melted(spec)(both.obs)))
    ir, jf = melted_pairs(factual, reruns, spec)
    bp, pp = spec.slice_of("butter", "pos"), spec.slice_of("pot", "pos")
    rng = np.random.default_rng(a.seed)
    t0 = time.perf_counter()
    if a.model == "elden":
        w = a.width
        dyn = DynamicsConfig.kitchen_cpu(
            n_batches=a.steps, lr=a.lr, batch_size=a.batch, encoder_mlp=(w, w), attn_dim=max(1, w // 4),
            attn_out=w, post_attn_mlp=(w, w),
        )  # fmt: skip
        elden = Elden(factual.spec_dict, dyn, seed=a.seed)
        elden.model.fit_normalization(train.obs, train.action, train.next_obs)
        enc = EncodedData.of(elden.model, train)
        trainer = Trainer(elden, seed=a.seed, n_batches=a.steps)
        elden.train()
        stats: dict[str, float] | None = None
        for _ in range(a.steps):
            idx = torch.as_tensor(trainer.rng.integers(0, len(enc), (dyn.ensemble_size, a.batch)))
            stats = trainer.step(*enc.batch(idx)) or stats
        elden.eval()
        final = {"nll": (stats or {}).get("nll", float("nan"))}
        with torch.no_grad():
            pred_r = elden.model.predict(reruns.obs[ir], reruns.action[ir]).mean(0).numpy()[:, bp]
            pred_f = elden.model.predict(factual.obs[jf], factual.action[jf]).mean(0).numpy()[:, bp]
    else:
        mu, sd = train.obs.mean(0), np.maximum(train.obs.std(0), 1e-3)
        n_act = int(factual.spec.action_n)
        y = train.next_obs[:, bp] - train.obs[:, bp]
        ysd = y.std(0)

        def features(obs: np.ndarray, action: np.ndarray) -> torch.Tensor:
            onehot = np.eye(n_act)[action.astype(int)]
            return torch.tensor(np.concatenate([(obs - mu) / sd, onehot], 1), dtype=torch.float32)

        x_t, y_t = features(train.obs, train.action), torch.tensor(y / ysd, dtype=torch.float32)
        net = torch.nn.Sequential(
            torch.nn.Linear(x_t.shape[1], a.width), torch.nn.ReLU(), torch.nn.Linear(a.width, a.width),
            torch.nn.ReLU(), torch.nn.Linear(a.width, y_t.shape[1]),
        )  # fmt: skip
        opt = torch.optim.Adam(net.parameters(), a.lr)
        loss = torch.tensor(float("nan"))
        for _ in range(a.steps):
            idx = torch.as_tensor(rng.integers(0, len(x_t), a.batch))
            loss = ((net(x_t[idx]) - y_t[idx]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        final = {"mse": float(loss.detach())}
        with torch.no_grad():
            pred_r = net(features(reruns.obs[ir], reruns.action[ir])).numpy() * ysd + reruns.obs[ir][:, bp]
            pred_f = net(features(factual.obs[jf], factual.action[jf])).numpy() * ysd + factual.obs[jf][:, bp]
    shift = reruns.obs[ir][:, pp] - factual.obs[jf][:, pp]
    true = reruns.next_obs[ir][:, bp] - factual.next_obs[jf][:, bp]
    row = {
        "model": a.model, "width": a.width, "lr": a.lr, "batch": a.batch, "steps": a.steps, "seed": a.seed,
        "train transitions": len(train), "pairs": len(ir), **final,
        "true": float(np.median(along(true, shift))), "fitted": float(np.median(along(pred_r - pred_f, shift))),
        "train_seconds": time.perf_counter() - t0,
    }  # fmt: skip
    print(json.dumps(row))
    if a.out is not None:
        a.out.write_text(json.dumps(row, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
