"""How much of what the counterfactual re-runs show a saved dynamics model reproduces, by kind of intervention.

A re-run (`collect_counterfactual.py --reruns`) starts from a visited state with one factor intervened.
Each one whose start differs from a factual transition's start (same episode, same skill) only in one
factor's position is paired with it. For each case below, the table gives the median over those pairs of
the child's next-position change between re-run and factual, projected on the shift: 1 = the child
moved with the shift, 0 = it did not. The "true" column reads the simulator's next states. The
"model" column reads the ensemble-mean predictions from the two starts. A model that fit the
re-runs it was trained on shows the same figures as the simulator.

    .venv/bin/python benchmarks/rerun_fit.py --model runs/cf/reruns40k/elden.pt \\
        --factual docs/results/kitchen_cf/reruns_1000.npz --reruns docs/results/kitchen_cf/reruns_1000.reruns.npz
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from elden_kitchen.agent.data import TransitionDataset, rerun_starts
from elden_kitchen.agent.model import EnsembleDynamics
from elden_kitchen.factors import FactorSpec


def paired_reruns(
    factual: TransitionDataset,
    reruns: TransitionDataset,
    factor: slice,
    moved: slice,
    rows: np.ndarray,
    starts: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(re-run indices, factual indices), ordered by factual row: re-runs whose start
    (`agent.data.rerun_starts`, or `starts` when already computed) is one of the factual `rows` and
    differs from it in `moved` (by more than 0.1 mm) and nowhere outside `factor`."""
    if starts is None:
        starts = rerun_starts(factual, reruns)
    ir = np.flatnonzero(np.isin(starts, rows))
    jf = starts[ir]
    outside = np.ones(factual.obs.shape[1], bool)
    outside[factor] = False
    d = np.abs(reruns.obs[ir] - factual.obs[jf])
    keep = (d[:, outside].max(1, initial=0.0) < 1e-9) & (d[:, moved].max(1) > 1e-4)
    ir, jf = ir[keep], jf[keep]
    order = np.lexsort((ir, jf))
    return ir[order], jf[order]


def along(change: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """Each row of `change` projected on its row of `shift`, in units of the shift."""
    return (change * shift).sum(1) / (shift * shift).sum(1)


Case = tuple[str, Callable[[np.ndarray], np.ndarray], str, str]


def melted(spec: FactorSpec) -> Callable[[np.ndarray], np.ndarray]:
    """Which flat states hold melted butter (melt 1: the puddle welded to its pot)."""
    melt = spec.slice_of("butter", "melt")
    return lambda o: o[:, melt][:, 0] >= 0.999


def kitchen_cases(spec: FactorSpec) -> list[Case]:
    is_melted = melted(spec)
    bp, mp, pp = (spec.slice_of(f, "pos") for f in ("butter", "meatball", "pot"))

    def in_pot(p: slice) -> Callable[[np.ndarray], np.ndarray]:
        return lambda o: np.linalg.norm(o[:, p][:, :2] - o[:, pp][:, :2], axis=1) < 0.08

    return [
        ("melted butter (melt 1)", is_melted, "pot", "butter"),
        ("solid butter in the pot", lambda o: in_pot(bp)(o) & ~is_melted(o), "pot", "butter"),
        ("meatball in the pot", in_pot(mp), "pot", "meatball"),
        ("every state", lambda o: np.ones(len(o), bool), "pot", "pot"),
        ("every state", lambda o: np.ones(len(o), bool), "meatball", "meatball"),
        ("every state", lambda o: np.ones(len(o), bool), "eef", "eef"),
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", required=True, type=Path, help="a saved elden.pt (detect_budget.py)")
    ap.add_argument("--factual", required=True, type=Path, help="the factual transitions of the re-runs")
    ap.add_argument(
        "--reruns", required=True, type=Path, help="their re-runs (collect_counterfactual.py --reruns)"
    )
    ap.add_argument("--out", type=Path, default=None, help="also write the table here")
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    factual, reruns = TransitionDataset.load(a.factual), TransitionDataset.load(a.reruns)
    model = EnsembleDynamics.load(a.model)
    model.eval()
    spec = FactorSpec.from_dict(factual.spec_dict)
    lines = [
        f"Re-runs {a.reruns} of {a.factual}; model {a.model}. Median next-position change of the child, "
        "re-run against factual, along the parent's shift (1: moves with it):\n",
        "| factual states | parent shifted | child | pairs | true | model |",
        "|---|---|---|---|---|---|",
    ]
    starts = rerun_starts(factual, reruns)
    for label, where, parent, child in kitchen_cases(spec):
        pp, cp = spec.slice_of(parent, "pos"), spec.slice_of(child, "pos")
        rows = np.flatnonzero(where(factual.obs))
        ir, jf = paired_reruns(factual, reruns, spec.slice_of(parent), pp, rows, starts)
        if not len(ir):
            lines.append(f"| {label} | {parent} | {child} | 0 | - | - |")
            continue
        shift = reruns.obs[ir, pp] - factual.obs[jf, pp]
        with torch.no_grad():
            pred_r = model.predict(reruns.obs[ir], reruns.action[ir]).mean(0).numpy()
            pred_f = model.predict(factual.obs[jf], factual.action[jf]).mean(0).numpy()
        true = np.median(along(reruns.next_obs[ir, cp] - factual.next_obs[jf, cp], shift))
        fit = np.median(along(pred_r[:, cp] - pred_f[:, cp], shift))
        lines.append(f"| {label} | {parent} | {child} | {len(ir)} | {true:.3f} | {fit:.3f} |")
    text = "\n".join(lines) + "\n"
    print(text)
    if a.out is not None:
        a.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
