"""Pair-by-pair agreement of the rule labels with the counterfactual labels on Kitchen-v0.

Runs the scripted policy with a fraction of uniformly random skills (as the detection datasets do),
with `labels="counterfactual"`, so every transition carries both matrices, and prints (and writes, with
`--out`) a table per (child, parent) pair: how often each kind is positive, both, only the rule, only
the counterfactual, and the agreement; plus which skills the disagreements came from. With `--out`,
the labels are saved beside it (`.npz`); `--rules-from-replay FILE.npz` re-runs the same episodes
(the same seeds and coin flips: labelling does not change a trajectory) with rule labels only and
compares them with that file's counterfactual labels: a rule change is measured in a minute.
`--dataset FILE.npz` does the same for a dataset of `benchmarks/collect_counterfactual.py` (chunks of
`agent.collect.collect`, one seed each, merged): each chunk is re-collected with rule labels, checked to
take the same transitions, and the rules are compared with the dataset's counterfactual labels.

    MUJOCO_GL=egl .venv/bin/python benchmarks/label_agreement.py --transitions 300 --out docs/results/label_agreement.md
    MUJOCO_GL=egl .venv/bin/python benchmarks/label_agreement.py --dataset docs/results/kitchen_cf/kitchen_cf_4000.npz \
        --out docs/results/kitchen_cf/label_agreement_4000.md
"""

from __future__ import annotations

import argparse
import collections
import json
import re
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import elden_kitchen  # noqa: F401
from elden_kitchen.observation import FACTORS

PARENTS = (*FACTORS, "action")


def collect(n: int, seed: int, random_fraction: float, max_steps: int, labels: str = "counterfactual"):
    env = gym.make("elden_kitchen/Kitchen-v0", labels=labels).unwrapped
    policy = env.make_scripted_policy()
    rng = np.random.default_rng(seed)
    cf, rules, skills = [], [], []
    episode = 0
    t0 = time.time()
    while len(cf) < n:
        obs, _ = env.reset(seed=seed + episode)
        policy.reset()
        episode += 1
        for _ in range(max_steps):
            action = policy(obs)
            if rng.random() < random_fraction:
                action = int(rng.integers(env.n_actions))
            obs, _, term, trunc, info = env.step(action)
            cf.append(info["local_dependencies"])
            rules.append(info.get("local_dependencies_rules", info["local_dependencies"]))
            skills.append(f"{env.skill_names[action]}{'' if info['skill']['success'] else ' (failed)'}")
            if len(cf) % 50 == 0:
                print(f"{len(cf)} transitions, {time.time() - t0:.0f} s", file=sys.stderr)
            if term or trunc or len(cf) >= n:
                break
    return np.array(cf), np.array(rules), skills, episode, time.time() - t0


def _part_seeds(meta: dict) -> list[int]:
    """The seed of every chunk of a merged counterfactual dataset, in order: from its `parts`
    ("seeds 0-19 (a)", ...) when it joins several merges, else its `seeds`."""
    parts = meta.get("parts")
    if parts:
        out: list[int] = []
        for part in parts:
            m = re.match(r"seeds (\d+)-(\d+)", part)
            if not m:
                raise SystemExit(f"cannot read the seeds of part {part!r} of the dataset's meta")
            out.extend(range(int(m[1]), int(m[2]) + 1))
        return out
    seeds = meta.get("seeds")
    if not seeds or any(s is None for s in seeds):
        raise SystemExit("the dataset's meta names no chunk seeds: not a collect_counterfactual.py dataset")
    return [int(s) for s in seeds]


def replay_dataset(path: str, random_fraction: float) -> tuple[np.ndarray, np.ndarray, list[str], int, float]:
    """(counterfactual labels, rule labels, skill names, episodes, seconds) of a chunked dataset."""
    from elden_kitchen.agent.collect import collect
    from elden_kitchen.agent.data import TransitionDataset
    from elden_kitchen.kitchen_skills import SKILL_NAMES

    data = TransitionDataset.load(path)
    if data.meta.get("env_kwargs", {}).get("labels") != "counterfactual":
        raise SystemExit(
            f"{path}: not a counterfactual-labelled dataset (meta env_kwargs {data.meta.get('env_kwargs')})"
        )
    seeds = _part_seeds(data.meta)
    n = len(data)
    if n % len(seeds):
        raise SystemExit(f"{path}: {n} transitions do not split into {len(seeds)} equal chunks")
    size = n // len(seeds)
    t0, rules = time.time(), []
    for k, seed in enumerate(seeds):
        d = collect(
            "elden_kitchen/Kitchen-v0", max_transitions=size, random_fraction=random_fraction, seed=seed,
            progress=False, env_kwargs={"labels": "rules"},
        )  # fmt: skip
        part = slice(k * size, (k + 1) * size)
        if not (np.array_equal(d.obs, data.obs[part]) and np.array_equal(d.action, data.action[part])):
            raise SystemExit(
                f"chunk {k} (seed {seed}) took other transitions than the dataset's: give the random "
                "fraction it was collected with (--random-fraction), or collect it again with this package"
            )
        rules.append(d.deps)
    skills = [SKILL_NAMES[int(a)] for a in data.action]
    episodes = len(np.unique(data.episode))
    return data.deps.astype(bool), np.concatenate(rules).astype(bool), skills, episodes, time.time() - t0


def table(cf: np.ndarray, rules: np.ndarray, skills: list[str]) -> tuple[str, dict]:
    n = len(cf)
    rows, stats = [], {}
    for c, child in enumerate(FACTORS):
        for p, parent in enumerate(PARENTS):
            if p == c:
                continue
            a, b = cf[:, c, p], rules[:, c, p]
            if not (a.any() or b.any()):
                continue
            both, cf_only, rule_only = int((a & b).sum()), int((a & ~b).sum()), int((~a & b).sum())
            agree = 1.0 - (cf_only + rule_only) / n
            where = collections.Counter(s for s, x, y in zip(skills, a, b) if x != y).most_common(3)
            stats[f"{child}<-{parent}"] = dict(
                cf=int(a.sum()),
                rules=int(b.sum()),
                both=both,
                cf_only=cf_only,
                rule_only=rule_only,
                agree=agree,
            )
            rows.append(
                f"| {child} <- {parent} | {a.mean():.3f} | {b.mean():.3f} | {both} | {rule_only} | {cf_only} "
                f"| {agree:.3f} | {', '.join(f'{s} {k}' for s, k in where)} |"
            )
    mask = ~np.eye(len(FACTORS), len(PARENTS), dtype=bool)
    pooled = float((cf == rules)[:, mask].mean())
    a, b = cf[:, mask], rules[:, mask]
    tp = int((a & b).sum())
    head = (
        f"Transitions: {n}. Pooled agreement over all {int(mask.sum())} (child, parent) pairs: {pooled:.3f}. "
        f"Positive rate: counterfactual {a.mean():.3f}, rules {b.mean():.3f}. Of the counterfactual positives "
        f"the rules mark {tp / max(int(a.sum()), 1):.3f} (recall); of the rule positives, "
        f"{tp / max(int(b.sum()), 1):.3f} are counterfactual (precision).\n\n"
        "| pair | cf rate | rule rate | both | rule only | cf only | agreement | disagreements from (skill count) |\n"
        "|---|---|---|---|---|---|---|---|\n"
    )
    return head + "\n".join(rows) + "\n", {"pooled_agreement": pooled, "pairs": stats}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--transitions", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--random-fraction", type=float, default=0.2)
    ap.add_argument("--max-steps", type=int, default=50, help="skills per episode")
    ap.add_argument("--out", type=str, default=None, help="markdown file to write (.json, .npz beside it)")
    ap.add_argument("--rules-from-replay", type=str, default=None, help="saved .npz: replay its episodes")
    ap.add_argument(
        "--dataset", type=str, default=None,
        help="a merged dataset of collect_counterfactual.py: replay its chunks with rule labels",
    )  # fmt: skip
    args = ap.parse_args()
    if args.dataset:
        cf, rules, skills, episodes, secs = replay_dataset(args.dataset, args.random_fraction)
    elif args.rules_from_replay:
        saved = np.load(args.rules_from_replay)
        _, rules, skills, episodes, secs = collect(
            len(saved["cf"]), args.seed, args.random_fraction, args.max_steps, labels="rules"
        )
        if list(skills) != list(saved["skills"]):
            raise SystemExit(
                "the replay took other skills: give the seed, fraction and max steps of the file"
            )
        cf = saved["cf"]
    else:
        cf, rules, skills, episodes, secs = collect(
            args.transitions, args.seed, args.random_fraction, args.max_steps
        )
    md, stats = table(cf, rules, skills)
    cmd = "MUJOCO_GL=egl .venv/bin/python benchmarks/label_agreement.py " + " ".join(sys.argv[1:])
    if args.dataset:
        where = (
            f"the {len(cf)} transitions of {args.dataset} ({episodes} episodes), replayed with rule labels"
        )
    else:
        where = (
            f"{episodes} episodes (seeds {args.seed}..{args.seed + episodes - 1}), scripted policy with "
            f"{args.random_fraction:.0%} random skills, at most {args.max_steps} skills per episode"
        )
    header = (
        "# Rule labels vs counterfactual labels, per (child, parent) pair (Kitchen-v0)\n\n"
        f"Command: `{cmd}`\n\n"
        f"{where}; {secs:.0f} s on one core of a shared machine.\n\n"
    )
    print(header + md)
    if args.out:
        Path(args.out).write_text(header + md)
        Path(args.out).with_suffix(".json").write_text(json.dumps(stats, indent=1))
        if not (args.rules_from_replay or args.dataset):
            np.savez_compressed(
                Path(args.out).with_suffix(".npz"), cf=cf, rules=rules, skills=np.array(skills)
            )


if __name__ == "__main__":
    main()
