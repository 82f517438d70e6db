"""Collect a counterfactual-labelled Kitchen-v0 dataset in chunks, so a long collection keeps its work.

Each chunk k is `agent.collect.collect("elden_kitchen/Kitchen-v0", seed=seed + k, ...)` with
`labels="counterfactual"` (the collector eval-detection uses), saved as `<out>.chunk<k>.npz`; chunks
already on disk are kept. `--merge` joins every chunk found into `<out>` (episodes renumbered), ready
for `elden-kitchen eval-detection --data <out>`.

    MUJOCO_GL=egl .venv/bin/python benchmarks/collect_counterfactual.py --out runs/cf/kitchen_cf.npz --chunks 8 --chunk 200
    .venv/bin/python benchmarks/collect_counterfactual.py --out runs/cf/kitchen_cf.npz --merge

`--reruns` also keeps the labeller's valid re-runs as interventional transitions (`collect`'s
`reruns_out`): `<out stem>.reruns.chunk<k>.npz` per chunk, merged into `<out stem>.reruns.npz` (no
labels; training data for `detect_budget.py --extra-train`).
"""

from __future__ import annotations

import argparse
import glob
import re
import time
from pathlib import Path

import elden_kitchen  # noqa: F401
from elden_kitchen.agent.collect import collect
from elden_kitchen.agent.data import TransitionDataset


def _chunk_path(out: Path, k: int) -> Path:
    return out.with_name(f"{out.stem}.chunk{k}.npz")


def _reruns_path(out: Path) -> Path:
    return out.with_name(f"{out.stem}.reruns.npz")


def merge(out: Path, reruns_of: Path | None = None) -> TransitionDataset:
    """Join the chunks beside `out` into `out`; for a re-runs file, `reruns_of` is the merged factual
    dataset it belongs to (named in its metadata by file name: the two sit side by side)."""
    paths = sorted(
        glob.glob(str(out.with_name(f"{out.stem}.chunk*.npz"))),
        key=lambda p: int(re.findall(r"chunk(\d+)", p)[-1]),
    )
    if not paths:
        raise SystemExit(f"no chunks {out.stem}.chunk*.npz beside {out}")
    parts = [TransitionDataset.load(p) for p in paths]
    data = TransitionDataset.concat(parts)
    data.meta.update(chunks=len(parts), seeds=[d.meta.get("seed") for d in parts], episodes=data.n_episodes)
    if reruns_of is not None:
        data.meta["reruns_of"] = reruns_of.name  # not the first chunk's path
    data.save(out)
    print(f"merged {len(parts)} chunks, {len(data)} transitions, {data.n_episodes} episodes -> {out}")
    return data


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--chunks", type=int, default=4)
    ap.add_argument("--chunk", type=int, default=250, help="transitions per chunk")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--random-fraction", type=float, default=0.2)
    ap.add_argument("--merge", action="store_true", help="only merge the chunks on disk")
    ap.add_argument("--reruns", action="store_true", help="also keep the re-runs as transitions")
    args = ap.parse_args()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if not args.merge:
        for k in range(args.chunks):
            path = _chunk_path(args.out, k)
            if path.exists():
                continue
            t0 = time.time()
            collect(
                "elden_kitchen/Kitchen-v0",
                max_transitions=args.chunk,
                random_fraction=args.random_fraction,
                seed=args.seed + k,
                progress=False,
                out=str(path),
                env_kwargs={"labels": "counterfactual"},
                reruns_out=str(_chunk_path(_reruns_path(args.out), k)) if args.reruns else None,
            )
            print(f"chunk {k}: {args.chunk} transitions in {time.time() - t0:.0f} s -> {path}", flush=True)
    merge(args.out)
    if args.reruns or glob.glob(str(_chunk_path(_reruns_path(args.out), 0))):
        merge(_reruns_path(args.out), reruns_of=args.out)


if __name__ == "__main__":
    main()
