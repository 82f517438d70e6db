"""Bit-for-bit behaviour check for refactors: record seeded episodes, then compare against the record.

Each episode is a fixed (env id, kwargs, seed, policy, steps) case: the scripted oracle and uniformly
random actions on Kitchen-v0 (the full task and the `butter_in_pot` rung, rule and counterfactual
labels), and random actions on KitchenLowLevel-v0. Recorded per step: the observation, reward,
terminated/truncated, the whole `info` (arrays included) and, on Kitchen-v0, `policy_flags()`;
and the reset's observation and info. `compare` re-runs the cases and reports the first value that
differs, exactly (`np.array_equal` on arrays of the same dtype, `==` on everything else), not
within a tolerance.

Run:
    python benchmarks/golden.py record /tmp/golden.pkl   # on the code before the change
    python benchmarks/golden.py compare /tmp/golden.pkl  # after each step of the change
The record is a pickle of plain data (numpy arrays, dicts, floats); keep it out of the repository.
"""

from __future__ import annotations

import argparse
import os
import pickle
import sys
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import numpy as np

import elden_kitchen  # noqa: F401

KITCHEN = "elden_kitchen/Kitchen-v0"
LOW = "elden_kitchen/KitchenLowLevel-v0"

# (name, env id, kwargs, seed, policy, steps)
CASES: tuple[tuple[str, str, dict, int, str, int], ...] = (
    ("kitchen_scripted_s0", KITCHEN, {}, 0, "scripted", 45),
    ("kitchen_scripted_s7", KITCHEN, {}, 7, "scripted", 45),
    ("kitchen_random_s1", KITCHEN, {}, 1, "random", 100),
    ("kitchen_random_s8", KITCHEN, {}, 8, "random", 100),
    (
        "kitchen_random_s2_failure",
        KITCHEN,
        {"end_on_failure": True, "variable_level": True},
        2,
        "random",
        100,
    ),
    ("butter_in_pot_scripted_s3", KITCHEN, {"task": "butter_in_pot"}, 3, "scripted", 15),
    ("butter_melted_mixed_s4", KITCHEN, {"task": "butter_melted"}, 4, "mixed", 60),
    ("full_mixed_s9", KITCHEN, {}, 9, "mixed", 100),
    ("overcook_eager_s11", KITCHEN, {}, 11, "eager", 60),
    ("overcook_eager_s12_end", KITCHEN, {"end_on_failure": True}, 12, "eager", 60),
    ("kitchen_counterfactual_s5", KITCHEN, {"labels": "counterfactual"}, 5, "scripted", 6),
    ("lowlevel_random_s6", LOW, {}, 6, "random", 150),
)


def _plain(x: Any) -> Any:
    """A deep copy of `x` as plain data (arrays copied), for pickling and exact comparison."""
    if isinstance(x, np.ndarray):
        return x.copy()
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return type(x)(_plain(v) for v in x)
    return x


def run_case(env_id: str, kwargs: dict, seed: int, policy: str, steps: int) -> list[dict[str, Any]]:
    env = gym.make(env_id, **kwargs)
    base = env.unwrapped
    rng = np.random.default_rng(1000 + seed)
    env.action_space.seed(seed)
    obs, info = env.reset(seed=seed)
    out = [{"obs": _plain(obs), "info": _plain(info)}]
    oracle = base.make_scripted_policy() if hasattr(base, "make_scripted_policy") else None
    if oracle is not None:
        oracle.reset()
    # "eager": the oracle, but once the stove is on it fetches the meatball before the butter melts
    eager = [1, 6, 2, 7]  # move_to_meatball, grasp, move_to_pot, drop: the meatball early
    for _ in range(steps):
        if policy == "eager" and eager and obs["stove"][3] == 1.0 and obs["butter"][7] < 1.0:
            action: Any = eager.pop(0)
        elif policy in ("scripted", "eager") or (policy == "mixed" and rng.random() < 0.7):
            action = oracle(obs)
        elif env_id == KITCHEN:
            action = int(rng.integers(env.action_space.n))
        else:
            action = rng.uniform(-1, 1, 4).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        rec = {
            "action": _plain(action),
            "obs": _plain(obs),
            "reward": reward,
            "terminated": terminated,
            "truncated": truncated,
            "info": _plain(info),
        }
        if hasattr(base, "policy_flags"):
            rec["policy_flags"] = base.policy_flags()
        out.append(rec)
        if terminated or truncated:
            break
    env.close()
    return out


def _diff(a: Any, b: Any, where: str) -> str | None:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        if not (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)):
            return f"{where}: {type(a).__name__} vs {type(b).__name__}"
        if (
            a.dtype != b.dtype
            or a.shape != b.shape
            or not np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
        ):
            return f"{where}: arrays differ ({a.dtype}{a.shape} vs {b.dtype}{b.shape})\n  {a!r}\n  {b!r}"
        return None
    if isinstance(a, dict) and isinstance(b, dict):
        if list(a) != list(b):
            return f"{where}: keys {list(a)} vs {list(b)}"
        for k in a:
            d = _diff(a[k], b[k], f"{where}.{k}")
            if d:
                return d
        return None
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        if type(a) is not type(b) or len(a) != len(b):
            return f"{where}: {a!r} vs {b!r}"
        for i, (x, y) in enumerate(zip(a, b)):
            d = _diff(x, y, f"{where}[{i}]")
            if d:
                return d
        return None
    if type(a) is not type(b) or a != b:
        return f"{where}: {a!r} ({type(a).__name__}) vs {b!r} ({type(b).__name__})"
    return None


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("mode", choices=("record", "compare"))
    p.add_argument("path")
    p.add_argument("--only", default=None, help="run only the cases whose name contains this")
    args = p.parse_args()
    cases = [c for c in CASES if args.only is None or args.only in c[0]]
    if args.mode == "record":
        record = {c[0]: run_case(*c[1:]) for c in cases}
        with open(args.path, "wb") as f:
            pickle.dump(record, f)
        print(f"recorded {len(record)} episodes, {sum(len(v) for v in record.values())} steps -> {args.path}")
        return 0
    with open(args.path, "rb") as f:
        record = pickle.load(f)
    bad = 0
    for name, *case in cases:
        steps = run_case(*case)  # type: ignore[arg-type]
        d = _diff(record[name], steps, name)
        print(f"{name}: {'identical' if d is None else 'DIFFERS'} ({len(steps)} steps)")
        if d is not None:
            print("  " + d)
            bad += 1
    print("all identical" if not bad else f"{bad} episode(s) differ")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
