"""Pair-by-pair agreement of the rule labels with the counterfactual labels on Kitchen-v0.

Runs the scripted policy with a fraction of uniformly random skills (as the detection datasets do),
with `labels="counterfactual"`, so every transition carries both matrices, and prints (and writes, with
`--out`) a table per (child, parent) pair: how often each kind is positive, both, only the rule, only
the counterfactual, and the agreement; plus which skills the disagreements came from. With `--out`,
the labels are saved beside it (`.npz`); `--rules-from-replay FILE.npz` re-runs the same episodes
(the same seeds and coin flips: labelling does not change a trajectory) with rule labels only and
compares them with that file's counterfactual labels: a rule change is measured in a minute.

    MUJOCO_GL=egl .venv/bin/python benchmarks/label_agreement.py --transitions 300 --out docs/results/label_agreement.md
"""

from __future__ import annotations

import argparse
import collections
import json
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
    args = ap.parse_args()
    if args.rules_from_replay:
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
    header = (
        "# Rule labels vs counterfactual labels, per (child, parent) pair (Kitchen-v0)\n\n"
        f"Command: `{cmd}`\n\n"
        f"{episodes} episodes (seeds {args.seed}..{args.seed + episodes - 1}), scripted policy with "
        f"{args.random_fraction:.0%} random skills, at most {args.max_steps} skills per episode; "
        f"{secs:.0f} s on one core of a shared machine.\n\n"
    )
    print(header + md)
    if args.out:
        Path(args.out).write_text(header + md)
        Path(args.out).with_suffix(".json").write_text(json.dumps(stats, indent=1))
        if not args.rules_from_replay:
            np.savez_compressed(
                Path(args.out).with_suffix(".npz"), cf=cf, rules=rules, skills=np.array(skills)
            )


if __name__ == "__main__":
    main()
