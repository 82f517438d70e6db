"""ELDEN's detection quality against its training budget, in one run: one model trained for `--steps`
batches, scored with each `--scores` variant (a graph score of `graph.score_variant`, or `attn`: the
Attn baseline, read from the same model; `intervention:labels`: the intervention score with the
counterfactual labels' own intervention sizes) at every `--eval-at` budget on the same split.

    .venv/bin/python benchmarks/detect_budget.py --data runs/cf/kitchen_cf.npz --out runs/cf/budget \
        --preset kitchen-cpu --steps 20000 --eval-at 2000 5000 10000 20000 --scores jacobian intervention

The split, batches and schedule are eval-detection's (`run_detection`): episodes split 80/10/10 with
`--seed`, the F1 threshold chosen on the validation split, every number on the test split; the penalty's
annealing window is a fraction of `--steps`, so an intermediate budget is a point on the way, not a
shorter run of its own. After each budget `budget.json` and `budget.md` (pooled table) are rewritten,
and after the last one `pairs.md` (per (child, parent) ROC AUC of each score) and `elden.pt`.
`--seen N` also scores N transitions drawn from the training split (threshold still from the
validation split): detection on data the model was fit on beside the held-out test split, which tells
a model that cannot generalize from its data (seen >> test) from a score that cannot express the
labels even where the model fits (seen ~ test).
`--load OUT/elden.pt` trains nothing: it scores that saved model with `--scores` on the same split,
prints one row per score (e.g. `attn` on a model trained without it) and writes them to
`--out`'s `scored.json`, with `pairs.md` and `test_scores.npy` as after training.
`--extra-train A.npz ...` adds those datasets' transitions to the training split (the normalization
is fit on all of it; their labels are never read): whether more, cheaply collected data (rule labels,
no re-runs) lifts detection on the counterfactual test split.
`--pair-weight W` (with `--extra-train FACTUAL RERUNS`, the re-runs last): every step also draws
`--pairs-per-batch` re-runs per member with their factual starts (`agent.data.rerun_starts`) and adds W
times the error of the model's predicted change between the two against the simulated one
(`EnsembleDynamics.change_error`): the re-runs' interventions fitted as differences, not only as
transitions. Not ELDEN's training (nor the paper's): a test of whether the model's response to an
intervention is what the data lacks. The `budget.json` records it.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
import torch

from elden_kitchen.agent.baselines import Attn
from elden_kitchen.agent.config import DynamicsConfig
from elden_kitchen.agent.data import TransitionDataset, rerun_starts
from elden_kitchen.agent.detection import DetectionConfig
from elden_kitchen.agent.errors import AgentConfigError, DatasetError
from elden_kitchen.agent.method import Elden, nll_total
from elden_kitchen.agent.metrics import edge_mask, evaluate_detection, roc_auc
from elden_kitchen.agent.model import EnsembleDynamics, Targets
from elden_kitchen.agent.training import EncodedData, StepContext, Trainer
from elden_kitchen.counterfactual import intervention_sizes

LABEL_SIZED = "intervention:labels"
"""The `intervention` score with the counterfactual labels' own intervention sizes per slot
(`elden_kitchen.counterfactual.intervention_sizes`: 1 and 4 cm, 5 and 20 mm, 0.02 and 0.5 rad, ...)
instead of 0.05 and 0.2 input stds on every continuous slot."""


class PairedReruns:
    """ELDEN's loss plus `weight` x the paired re-run error (`EnsembleDynamics.change_error`) of
    `per_batch` (re-run, factual start) pairs per member, drawn from the step's own generator after
    its batch. `rerun_rows` and `start_rows` index the encoded training set."""

    def __init__(
        self, elden: Elden, enc: EncodedData, rerun_rows: np.ndarray, start_rows: np.ndarray, weight: float,
        per_batch: int,
    ):  # fmt: skip
        self.elden, self.model, self.enc = elden, elden.model, enc
        self.rerun_rows, self.start_rows = torch.as_tensor(rerun_rows), torch.as_tensor(start_rows)
        self.weight, self.per_batch = weight, per_batch

    def parameters(self):
        return self.elden.parameters()

    def train(self) -> None:
        self.elden.train()

    def eval(self) -> None:
        self.elden.eval()

    def loss(
        self, x: torch.Tensor, targets: Targets, ctx: StepContext
    ) -> tuple[torch.Tensor, dict[str, float]]:
        loss, stats = self.elden.loss(x, targets, ctx)
        e, p = self.model.config.ensemble_size, self.per_batch
        k = torch.as_tensor(ctx.rng.integers(0, len(self.rerun_rows), (e, p)))
        xr, tr = self.enc.batch(self.rerun_rows[k])
        xf, tf = self.enc.batch(self.start_rows[k])
        raw = self.model(torch.cat([xr, xf], 1)).raw
        paired = nll_total(self.model.change_error(raw[:, :p], raw[:, p:], tr, tf))
        stats["paired"] = float(paired.detach()) / e
        return loss + self.weight * paired, stats


def pair_rows(extra: list[TransitionDataset], offset: int) -> tuple[np.ndarray, np.ndarray]:
    """(re-run rows, factual start rows) in the training set `[split, *extra]`, whose split has
    `offset` transitions: the last extra dataset's re-runs of the one before it."""
    factual, reruns = extra[-2], extra[-1]
    starts = rerun_starts(factual, reruns)
    found = np.flatnonzero(starts >= 0)
    base = offset + sum(len(d) for d in extra[:-2])
    return base + len(factual) + found, base + starts[found]


def score_variant_on(
    elden: Elden,
    variant: str,
    val: TransitionDataset,
    test: TransitionDataset,
    seen: TransitionDataset | None = None,
):
    """(metrics, test scores, metrics on `seen` or None, pooled ROC AUC on `val`) of one `--scores`
    variant of a trained ELDEN model (`attn`: the Attn baseline read from the same model); thresholds
    from `val`. The validation ROC AUC is what a choice between runs (a penalty coefficient, a budget)
    may read without looking at the test split."""
    if variant == "attn":
        method = Attn.sharing(elden)
    elif variant == LABEL_SIZED:  # the model asked the labels' own interventions, sized as they are
        method = elden.with_score("intervention", slot_shifts=intervention_sizes(val.spec_dict))
    else:
        method = elden.with_score(variant)
    sv, st = method.dataset_scores(val), method.dataset_scores(test)
    on_seen = None
    if seen is not None:
        on_seen = evaluate_detection(sv, val.deps, method.dataset_scores(seen), seen.deps, method.threshold)
    keep = edge_mask(val.spec.n_factors)  # the entries evaluate_detection pools: no self edges
    val_auc = roc_auc(sv[:, keep], val.deps[:, keep].astype(bool))
    return evaluate_detection(sv, val.deps, st, test.deps, method.threshold), st, on_seen, val_auc


def _metric_fields(m) -> dict[str, float]:
    """The pooled detection figures of one `evaluate_detection` result, as a table row's fields."""
    return {"roc_auc": m.roc_auc, "f1": m.f1, "precision": m.precision, "recall": m.recall,
            "pair_roc_auc": m.pair_roc_auc}  # fmt: skip


def write_pairs(out: Path, test: TransitionDataset, scores: dict[str, np.ndarray], header: str) -> list[str]:
    """`pairs.md` (per (child, parent) test ROC AUC of each score, pairs whose test labels vary) and
    `test_scores.npy` (the scores stacked in `scores`' order) under `out`; returns the table's lines."""
    names = (*test.spec.names, "action")
    n = test.spec.n_factors
    lines = [
        "| pair | positive rate | " + " | ".join(scores) + " |",
        "|---|---|" + "---|" * len(scores),
    ]
    for j in range(n):
        for i in range(n + 1):
            y = test.deps[:, j, i].astype(bool)
            if i == j or y.all() or not y.any():
                continue
            aucs = [roc_auc(s[:, j, i], y) for s in scores.values()]
            lines.append(
                f"| {names[j]} <- {names[i]} | {y.mean():.3f} | "
                + " | ".join(f"{a:.2f}" for a in aucs)
                + " |"
            )
    (out / "pairs.md").write_text(header + "\n\n" + "\n".join(lines) + "\n")
    np.save(out / "test_scores.npy", np.stack(list(scores.values())))
    return lines


def score_saved(args: argparse.Namespace, data: TransitionDataset) -> None:
    """Score a saved model (`--load`) with each `--scores` variant on `--data`'s validation/test split;
    the rows go to stdout and `OUT/scored.json`, the per-pair table to `OUT/pairs.md`."""
    model = EnsembleDynamics.load(args.load)
    det = DetectionConfig(methods=("elden",), dynamics=model.config, seed=args.seed)
    _, val, test = data.split(det.split, seed=det.seed)
    elden = Elden(data.spec_dict, model.config, seed=det.seed)
    elden.model = model
    elden.eval()
    args.out.mkdir(parents=True, exist_ok=True)
    rows, test_scores = [], {}
    for variant in args.scores:
        m, test_scores[variant], _, val_auc = score_variant_on(elden, variant, val, test)
        rows.append({"model": str(args.load), "score": variant, **_metric_fields(m), "val_roc_auc": val_auc})
        print(json.dumps(rows[-1]), flush=True)
        meta = {"data": args.data, "model": str(args.load), "seed": args.seed, "rows": rows}
        (args.out / "scored.json").write_text(json.dumps(meta, indent=1))
    write_pairs(args.out, test, test_scores, f"Per-pair test ROC AUC of the saved model {args.load}:")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--preset", choices=["kitchen-cpu", "grid-cpu", "kitchen", "grid"], default="kitchen-cpu")
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--eval-at", type=int, nargs="+", default=[2000, 5000, 10_000, 20_000])
    ap.add_argument("--scores", nargs="+", default=["jacobian", "intervention"])
    ap.add_argument("--ensemble", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--lam",
        type=float,
        default=None,
        help="the partial-derivative penalty's coefficient (default: the preset's)",
    )
    ap.add_argument("--lr", type=float, default=None, help="Adam's learning rate (default: the preset's)")
    ap.add_argument("--load", type=Path, default=None, help="score this saved elden.pt instead of training")
    ap.add_argument(
        "--seen", type=int, default=0, help="also score this many transitions of the training split"
    )
    ap.add_argument(
        "--extra-train",
        type=Path,
        nargs="+",
        default=[],
        help="datasets of the same env whose transitions join the training split (their labels are "
        "not read): e.g. a fast rule-labelled collection beside a counterfactual one",
    )
    ap.add_argument(
        "--pair-weight",
        type=float,
        default=0.0,
        help="weight of the paired re-run error (needs --extra-train FACTUAL RERUNS; 0: ELDEN's loss alone)",
    )
    ap.add_argument("--pairs-per-batch", type=int, default=8, help="paired re-runs per member and step")
    args = ap.parse_args()
    if not (math.isfinite(args.pair_weight) and args.pair_weight >= 0):
        ap.error(f"--pair-weight must be a finite number >= 0, got {args.pair_weight}")
    if args.pairs_per_batch < 1:
        ap.error(f"--pairs-per-batch must be >= 1, got {args.pairs_per_batch}")
    if args.pair_weight and (args.load is not None or len(args.extra_train) < 2):
        ap.error(
            "--pair-weight trains with re-runs: give --extra-train FACTUAL RERUNS (the re-runs last), "
            "and no --load"
        )
    if args.seen < 0:
        ap.error(f"--seen must be >= 0, got {args.seen}")
    torch.set_num_threads(1)
    data = TransitionDataset.load(args.data)
    if args.load is not None:
        for name, what in (("lam", "the penalty"), ("lr", "the learning rate")):
            if getattr(args, name) is not None:
                ap.error(
                    f"--{name} sets {what} of a training run; a --load model keeps the one it was trained with"
                )
        score_saved(args, data)
        return
    chosen = {k: getattr(args, k) for k in ("lam", "lr") if getattr(args, k) is not None}
    try:
        dyn = getattr(DynamicsConfig, args.preset.replace("-", "_"))(
            n_batches=args.steps, ensemble_size=args.ensemble, **chosen
        )
    except AgentConfigError as err:
        ap.error(str(err))
    det = DetectionConfig(methods=("elden",), dynamics=dyn, seed=args.seed)
    train, val, test = data.split(det.split, seed=det.seed)
    seen = None
    if args.seen:  # drawn from the labelled split only: the extra datasets' labels may mean otherwise
        pick = np.random.default_rng(det.seed).choice(len(train), min(args.seen, len(train)), replace=False)
        seen = train.subset(np.sort(pick))
    labelled_train = len(train)
    if args.extra_train:
        try:
            extra = [TransitionDataset.load(p) for p in args.extra_train]
            train = TransitionDataset.concat([train, *extra])
        except DatasetError as err:
            raise SystemExit(f"--extra-train: {err}") from None
    torch.manual_seed(det.seed)
    elden = Elden(data.spec_dict, dyn, seed=det.seed)
    elden.model.fit_normalization(train.obs, train.action, train.next_obs)
    enc = EncodedData.of(elden.model, train)
    method: Elden | PairedReruns = elden
    n_pairs = 0
    if args.pair_weight:
        rr, sr = pair_rows(extra, labelled_train)
        n_pairs = len(rr)
        if not n_pairs:
            raise SystemExit(
                f"--pair-weight: no transition of {args.extra_train[-1]} is a re-run of one of "
                f"{args.extra_train[-2]} (same episode, one factor or the action changed); give the factual "
                "data then its re-runs"
            )
        method = PairedReruns(elden, enc, rr, sr, args.pair_weight, args.pairs_per_batch)
    trainer = Trainer(method, seed=det.seed, n_batches=args.steps)  # the batches of Trainer.fit
    e, b = dyn.ensemble_size, dyn.batch_size
    args.out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, float | int | str]] = []
    t0, done = time.perf_counter(), 0
    for budget in sorted(set(args.eval_at)):
        elden.train()
        for _ in range(done, min(budget, args.steps)):
            idx = torch.as_tensor(trainer.rng.integers(0, len(enc), (e, b)))
            trainer.step(*enc.batch(idx))
        done = min(budget, args.steps)
        elden.eval()
        train_s = time.perf_counter() - t0
        test_scores = {}
        for variant in args.scores:
            s0 = time.perf_counter()
            m, test_scores[variant], on_seen, val_auc = score_variant_on(elden, variant, val, test, seen)
            rows.append(
                {"batches": done, "score": variant, "split": "test", **_metric_fields(m), "val_roc_auc": val_auc,
                 "train_seconds": train_s, "score_seconds": time.perf_counter() - s0}
            )  # fmt: skip
            print(json.dumps(rows[-1]), flush=True)
            if on_seen is not None:
                rows.append({**rows[-1], "split": f"train ({len(seen)} seen)", **_metric_fields(on_seen)})
                print(json.dumps(rows[-1]), flush=True)
        t0 = time.perf_counter() - train_s  # scoring time does not count as training
        meta = {
            "data": args.data, "extra_train": [str(p) for p in args.extra_train],
            "transitions": {"train": len(train), "labelled train": labelled_train, "val": len(val), "test": len(test)},
            "labels": data.meta.get("env_kwargs", {}), "preset": args.preset, "dynamics": dyn.to_dict(),
            "seed": args.seed, "rows": rows,
            "paired_reruns": {"weight": args.pair_weight, "per_batch": args.pairs_per_batch, "pairs": n_pairs},
        }  # fmt: skip
        (args.out / "budget.json").write_text(json.dumps(meta, indent=1))
        md = [
            f"Data {args.data}: train {len(train)}"
            + (
                f" ({labelled_train} of it, plus {', '.join(map(str, args.extra_train))})"
                if args.extra_train
                else ""
            )
            + f", validation {len(val)}, test {len(test)} transitions "
            f"(split by episode, seed {args.seed}), labels {meta['labels']}; preset {args.preset}, E={e}, "
            f"batch {b}, lr {dyn.lr:g}, penalty lam {dyn.lam:g}, {args.steps} batches in all"
            + (
                f"; paired re-run error x {args.pair_weight:g} ({args.pairs_per_batch} of {n_pairs} pairs per "
                "member and step)"
                if args.pair_weight
                else ""
            )
            + ".\n",
            "| batches | score | split | ROC AUC | F1 (val thr) | precision | recall | pair ROC AUC | val ROC AUC | train s |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        md += [
            f"| {r['batches']} | {r['score']} | {r['split']} | {r['roc_auc']:.3f} | {r['f1']:.3f} | {r['precision']:.3f} | "
            f"{r['recall']:.3f} | {r['pair_roc_auc']:.3f} | {r['val_roc_auc']:.3f} | {float(r['train_seconds']):.0f} |"
            for r in rows
        ]
        (args.out / "budget.md").write_text("\n".join(md) + "\n")
    elden.model.save(args.out / "elden.pt")
    lines = write_pairs(
        args.out,
        test,
        test_scores,
        f"Per-pair test ROC AUC after {done} batches (pairs whose test labels vary):",
    )
    print("\n".join(lines))


if __name__ == "__main__":
    main()
