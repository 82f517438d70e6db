"""What the policy sees (`policy_obs="features"`, the default): normalized factors, positions relative
to the hand, the env's held/touched flags, and the episode's time. The dynamics model keeps the
factored state; only the policy's input changes.

The original gave its policy all of these (science audit §1 row 12): raw world coordinates make "the
hand is at the butter" a 2 cm difference in a 3.5 m range, no flag says what the hand holds, and
without the time a time-out is indistinguishable from any other state.

Two pieces, both generic over factored envs:

- `PolicyExtras`, a Gymnasium wrapper around one env (outside its `TimeLimit`), adds two keys to the
  Dict observation: `time`, the steps taken over the episode's limit, in [0, 1]; and `flags`, the env's
  `unwrapped.policy_flags()` (float 0/1, names in `unwrapped.policy_flag_names`) when it has them.
  Being part of the observation, both come along in SB3's `terminal_observation`.
- `PolicyFeatures` encodes a (batched) observation for SB3's MultiInputPolicy:

  | key | what |
  |---|---|
  | each factor | continuous variables with finite declared bounds mapped to [-1, 1], others as they are; categorical ones one-hot |
  | `relative` | for each position-like variable (`pos`, `x`, `y`, `z`) of a factor that the anchor factor also has, (value - anchor's value) / scale: scale 0.1 x the declared span for continuous positions (so 2 cm in the kitchen's 3.5 m is 0.06), the class count for grid cells; clipped to [-5, 5] |
  | `time`, `flags` | as `PolicyExtras` adds them |

  The anchor is the first factor named `eef`, `hand` or `agent` (None: no `relative`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..data import spec_to_dict
from ..spec import FactorSpecLike, SpecView

ANCHORS = ("eef", "hand", "agent")
POSITION_NAMES = frozenset({"pos", "x", "y", "z"})
RELATIVE_SCALE = 0.1  # of a continuous position's declared span
EXTRA_KEYS = ("time", "flags")


class PolicyExtras(gym.Wrapper):
    """Adds `time` (and the env's `policy_flags()` as `flags`) to a Dict observation."""

    def __init__(self, env: gym.Env, horizon: int | None = None):
        """horizon: the steps `time` is a fraction of (default: the env's own time limit); a policy
        run on an env with another limit than in training needs its training horizon here."""
        super().__init__(env)
        spec = getattr(env, "spec", None)
        self.horizon = horizon or getattr(spec, "max_episode_steps", None) or 0
        # a flag, not the bound method: a wrapper that holds no callables pickles as plain data
        self._flags = callable(getattr(env.unwrapped, "policy_flags", None))
        base = env.observation_space
        if not isinstance(base, spaces.Dict):
            raise TypeError(f"PolicyExtras needs a Dict observation space, got {type(base).__name__}")
        extra: dict[str, spaces.Space] = {"time": spaces.Box(0.0, 1.0, (1,), np.float32)}
        if self._flags:
            n = len(env.unwrapped.policy_flag_names)  # type: ignore[attr-defined]
            extra["flags"] = spaces.Box(0.0, 1.0, (n,), np.float32)
        self.observation_space = spaces.Dict({**base.spaces, **extra})
        self._t = 0

    def _extend(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        out = dict(obs)
        frac = self._t / self.horizon if self.horizon else 0.0
        out["time"] = np.array([min(frac, 1.0)], np.float32)
        if self._flags:
            out["flags"] = np.asarray(self.env.unwrapped.policy_flags(), np.float32)  # type: ignore[attr-defined]
        return out

    def reset(self, **kwargs: Any) -> tuple[dict[str, np.ndarray], dict]:
        obs, info = self.env.reset(**kwargs)
        self._t = 0
        return self._extend(obs), info

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], Any, bool, bool, dict]:
        obs, r, term, trunc, info = self.env.step(action)
        self._t += 1
        return self._extend(obs), r, term, trunc, info


class PolicyFeatures:
    """Factor-keyed observations (plus `time`/`flags`) -> the policy's Dict of float32 Box."""

    def __init__(self, spec: FactorSpecLike | Mapping[str, Any], extras: Mapping[str, int] | None = None):
        """spec: the factor spec or its dict form (declared bounds are read from it); extras:
        {key: width} of the non-factor keys to pass through (`PolicyExtras`' `time`, `flags`)."""
        self.spec = SpecView.of(spec)
        self._declared = {
            (f["name"], v["name"]): (v.get("low"), v.get("high"))
            for f in spec_to_dict(spec)["factors"]
            for v in f["variables"]
        }
        self.extras = dict(extras or {})
        self._plan: dict[str, list[tuple[str, int, int, Any, Any]]] = {}
        plan: list[tuple[str, int, int, Any, Any]]
        widths: dict[str, int] = {}
        for f in self.spec.factors:
            plan, slot, col = [], 0, 0
            for v in f.variables:
                if v.kind == "continuous":
                    lo, hi = self._bounds(f.name, v.name, v.size)
                    finite = np.isfinite(lo) & np.isfinite(hi) & (hi > lo)
                    mid = np.where(finite, (lo + hi) / 2, 0.0).astype(np.float32)
                    half = np.where(finite, (hi - lo) / 2, 1.0).astype(np.float32)
                    plan.append(("cont", slot, col, mid, half))
                    col += v.size
                else:
                    plan.append(("cat", slot, col, v.n_classes, None))
                    col += v.n_classes
                slot += v.size
            self._plan[f.name] = plan
            widths[f.name] = col
        self._relative = self._relative_plan()
        if self._relative:
            widths["relative"] = sum(size for _, _, size, _ in self._relative)
        widths.update(self.extras)
        self._widths = widths
        self.space = spaces.Dict(
            {k: spaces.Box(-np.inf, np.inf, (w,), np.float32) for k, w in widths.items()}
        )

    def _relative_plan(self) -> list[tuple[int, int, int, np.ndarray]]:
        """(flat slot of the variable, flat slot of the anchor's, size, scale) per relative position."""
        names = [f.name for f in self.spec.factors]
        anchor = next((a for a in ANCHORS if a in names), None)
        if anchor is None:
            return []
        starts, slot = {}, 0
        for f in self.spec.factors:
            for v in f.variables:
                starts[(f.name, v.name)] = (slot, v)
                slot += v.size
        plan = []
        for f in self.spec.factors:
            if f.name == anchor:
                continue
            for v in f.variables:
                a = starts.get((anchor, v.name))
                if v.name not in POSITION_NAMES or a is None:
                    continue
                av = a[1]
                if av.kind != v.kind or av.size != v.size:
                    continue
                if v.kind == "continuous":
                    lo, hi = self._bounds(f.name, v.name, v.size)
                    span = np.where(np.isfinite(hi - lo) & (hi > lo), hi - lo, 1.0)
                    scale = RELATIVE_SCALE * span
                else:
                    scale = np.full(v.size, float(v.n_classes))
                plan.append((starts[(f.name, v.name)][0], a[0], v.size, scale.astype(np.float32)))
        return plan

    def _bounds(self, factor: str, variable: str, size: int) -> tuple[np.ndarray, np.ndarray]:
        """Declared (low, high) of a variable, (size,) each; -inf/inf where none is declared."""
        lo, hi = self._declared.get((factor, variable), (None, None))
        lo_a = np.broadcast_to(np.asarray(-np.inf if lo is None else lo, np.float64), (size,))
        hi_a = np.broadcast_to(np.asarray(np.inf if hi is None else hi, np.float64), (size,))
        return lo_a.astype(np.float64), hi_a.astype(np.float64)

    def __call__(self, obs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """A batch {key: (n, size)} -> {key: (n, width)}."""
        out = {}
        for name, plan in self._plan.items():
            a = np.asarray(obs[name], np.float32)
            a = a.reshape(len(a), -1)
            enc = np.zeros((len(a), self._widths[name]), np.float32)
            for kind, slot, col, p, q in plan:
                if kind == "cont":
                    k = len(p)
                    enc[:, col : col + k] = np.clip((a[:, slot : slot + k] - p) / q, -5.0, 5.0)
                else:
                    cls = np.clip(np.rint(a[:, slot]).astype(np.int64), 0, p - 1)
                    enc[np.arange(len(a)), col + cls] = 1.0
            out[name] = enc
        if self._relative:
            flat = self.flat(obs)
            out["relative"] = np.concatenate(
                [
                    np.clip((flat[:, s : s + k] - flat[:, a : a + k]) / sc, -5.0, 5.0)
                    for s, a, k, sc in self._relative
                ],
                axis=1,
            ).astype(np.float32)
        for key in self.extras:
            v = np.asarray(obs[key], np.float32)
            out[key] = v.reshape(len(v), -1)
        return out

    def single(self, obs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """One observation {key: (size,)} -> {key: (width,)}."""
        batch = self({k: np.asarray(obs[k])[None] for k in (*self.spec.names, *self.extras)})
        return {k: v[0] for k, v in batch.items()}

    def flat(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """A batch {factor: (n, size)} -> (n, D) float32 in the spec's factor order (extras left out)."""
        return np.concatenate(
            [np.asarray(obs[name], np.float32).reshape(len(obs[name]), -1) for name in self.spec.names],
            axis=1,
        )


def extras_of(space: spaces.Space) -> dict[str, int]:
    """{key: width} of the `PolicyExtras` keys present in a Dict observation space."""
    if not isinstance(space, spaces.Dict):
        return {}
    return {k: int(np.prod(space[k].shape or ())) for k in EXTRA_KEYS if k in space.spaces}
