"""Transition datasets: the file format the collector writes and every detection method reads.

One `.npz` file (numpy, no pickles) holding, for T transitions of a factored env with D flat state
slots, N factors and an action:

| key        | shape / type                 | meaning                                                     |
|------------|------------------------------|-------------------------------------------------------------|
| `obs`      | (T, D) float32               | state s_t, flattened in the spec's factor order              |
| `action`   | (T,) int64 or (T, A) float32 | a_t: a class index (discrete) or a vector (continuous)       |
| `next_obs` | (T, D) float32               | s_{t+1}; at an episode's end the true last observation       |
| `deps`     | (T, N, N+1) bool             | ground truth: child factor x (parent factors, action last)   |
| `episode`  | (T,) int64                   | episode index of each transition (non-decreasing)            |
| `spec`     | 0-d str                      | the factor spec as JSON (`SpecView.from_dict` reads it)      |
| `meta`     | 0-d str                      | JSON: env id, seed, random fraction, level, anything else    |

A categorical variable occupies one slot holding its class index. Self edges in `deps` are False.
Files are written atomically (a temp file in the same folder, then `os.replace`), so a reader
never sees half a dataset. `split` divides by episode, so no episode is in two splits.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import atomic_open
from .errors import DatasetError
from .spec import FactorSpecLike, SpecView

FORMAT_VERSION = 1
_KEYS = ("obs", "action", "next_obs", "deps", "episode", "spec", "meta")


def spec_to_dict(spec: FactorSpecLike | Mapping[str, Any]) -> dict[str, Any]:
    """The dict form of a spec: the spec's own `to_dict` when it has one (keeps units and bounds),
    else the fields `SpecView.from_dict` needs."""
    if isinstance(spec, Mapping):
        return dict(spec)
    to_dict = getattr(spec, "to_dict", None)
    if callable(to_dict):
        return dict(to_dict())
    view = SpecView.of(spec)
    return {
        "factors": [
            {
                "name": f.name,
                "variables": [
                    {"name": v.name, "size": v.size, "kind": v.kind, "n_classes": v.n_classes}
                    for v in f.variables
                ],
            }
            for f in view.factors
        ],
        "action_n": view.action_n,
        "action_size": view.action_size,
    }


@dataclass(frozen=True)
class TransitionDataset:
    """Transitions of one factored env (see the module docstring for the fields)."""

    obs: np.ndarray
    action: np.ndarray
    next_obs: np.ndarray
    deps: np.ndarray
    episode: np.ndarray
    spec_dict: dict[str, Any]
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        spec = self.spec
        t = len(self.obs)
        d, n = spec.flat_size, spec.n_factors
        arrays = {"obs": self.obs, "next_obs": self.next_obs}
        for name, a in arrays.items():
            if a.ndim != 2 or a.shape != (t, d):
                raise DatasetError(f"{name} must have shape (T, {d}) per the spec, got {a.shape}")
            if not np.isfinite(a).all():
                bad = int((~np.isfinite(a)).any(axis=1).sum())
                raise DatasetError(f"{name} has non-finite values in {bad} transitions")
        want_action = (t,) if spec.action_n else (t, spec.action_size)
        if self.action.shape != want_action:
            raise DatasetError(f"action must have shape {want_action} per the spec, got {self.action.shape}")
        if spec.action_n and t and (self.action.min() < 0 or self.action.max() >= spec.action_n):
            raise DatasetError(
                f"discrete actions must lie in [0, {spec.action_n}), got range "
                f"[{self.action.min()}, {self.action.max()}]"
            )
        if self.deps.shape != (t, n, n + 1) or self.deps.dtype != np.bool_:
            raise DatasetError(
                f"deps must be bool with shape (T, N, N+1) = ({t}, {n}, {n + 1}), "
                f"got {self.deps.dtype} {self.deps.shape}"
            )
        if self.episode.shape != (t,):
            raise DatasetError(f"episode must have shape ({t},), got {self.episode.shape}")
        if t > 1 and (np.diff(self.episode) < 0).any():
            raise DatasetError("episode indices must be non-decreasing (transitions in episode order)")
        for j, (f, s) in enumerate(zip(spec.factors, spec.slices)):
            start = s.start
            for v in f.variables:
                if v.kind == "categorical":
                    col = np.concatenate([self.obs[:, start], self.next_obs[:, start]])
                    if t and ((col != np.round(col)).any() or col.min() < 0 or col.max() >= v.n_classes):
                        raise DatasetError(
                            f"categorical variable {f.name}.{v.name} must hold class indices in "
                            f"[0, {v.n_classes}), got values in [{col.min()}, {col.max()}]"
                        )
                start += v.size
            if t and self.deps[:, j, j].any():
                raise DatasetError(f"deps has self edges for factor {f.name!r}; they must be False")

    # --- construction ---------------------------------------------------------------------
    @classmethod
    def from_arrays(
        cls,
        spec: FactorSpecLike | Mapping[str, Any],
        obs: Any,
        action: Any,
        next_obs: Any,
        deps: Any,
        episode: Any,
        meta: Mapping[str, Any] | None = None,
    ) -> TransitionDataset:
        view = SpecView.of(spec)
        act = np.asarray(action)
        act = act.astype(np.int64) if view.action_n else act.astype(np.float32).reshape(len(act), -1)
        return cls(
            np.asarray(obs, np.float32),
            act,
            np.asarray(next_obs, np.float32),
            np.asarray(deps, bool),
            np.asarray(episode, np.int64),
            spec_to_dict(spec),
            dict(meta or {}),
        )

    @classmethod
    def concat(
        cls, parts: Sequence[TransitionDataset], meta: Mapping[str, Any] | None = None
    ) -> TransitionDataset:
        """The transitions of `parts` one after another, episodes renumbered so that each part's
        episodes follow the previous part's (0, 1, ... in order); `meta` defaults to the first
        part's. DatasetError when the parts are of different factor specs."""
        if not parts:
            raise DatasetError("concat needs at least one dataset")
        first = parts[0]
        for k, d in enumerate(parts[1:], 1):
            if d.spec_dict != first.spec_dict:
                raise DatasetError(
                    f"dataset {k} has another factor spec than dataset 0 "
                    f"({d.meta.get('env_id', '?')} vs {first.meta.get('env_id', '?')}); "
                    "only transitions of one env can be joined"
                )
        offset, episodes = 0, []
        for d in parts:
            _, renumbered = np.unique(d.episode, return_inverse=True)
            episodes.append(renumbered.reshape(-1) + offset)
            offset += d.n_episodes
        return cls(
            np.concatenate([d.obs for d in parts]),
            np.concatenate([d.action for d in parts]),
            np.concatenate([d.next_obs for d in parts]),
            np.concatenate([d.deps for d in parts]),
            np.concatenate(episodes).astype(np.int64),
            first.spec_dict,
            dict(first.meta if meta is None else meta),
        )

    @property
    def spec(self) -> SpecView:
        return SpecView.from_dict(self.spec_dict)

    def __len__(self) -> int:
        return len(self.obs)

    @property
    def n_episodes(self) -> int:
        return len(np.unique(self.episode))

    def subset(self, index: np.ndarray) -> TransitionDataset:
        """The transitions at `index` (a bool mask or integer indices), in their original order."""
        idx = np.flatnonzero(index) if np.asarray(index).dtype == np.bool_ else np.sort(index)
        return TransitionDataset(
            self.obs[idx],
            self.action[idx],
            self.next_obs[idx],
            self.deps[idx],
            self.episode[idx],
            self.spec_dict,
            dict(self.meta),
        )

    def split(
        self, fractions: Sequence[float] = (0.8, 0.1, 0.1), seed: int = 0
    ) -> tuple[TransitionDataset, ...]:
        """Split by episode into len(fractions) parts (e.g. train/val/test), episodes shuffled with
        `seed`. Every part gets at least one episode."""
        fr = np.asarray(fractions, float)
        if fr.ndim != 1 or len(fr) < 1 or (fr <= 0).any() or abs(fr.sum() - 1) > 1e-6:
            raise DatasetError(f"split fractions must be > 0 and sum to 1, got {tuple(fractions)}")
        eps = np.unique(self.episode)
        if len(eps) < len(fr):
            raise DatasetError(
                f"cannot split {len(eps)} episodes into {len(fr)} parts; collect more episodes"
            )
        eps = np.random.default_rng(seed).permutation(eps)
        counts = np.maximum(1, np.floor(fr * len(eps)).astype(int))
        counts[0] = len(eps) - counts[1:].sum()
        if counts[0] < 1:
            raise DatasetError(f"split fractions {tuple(fractions)} leave no episode for the first part")
        bounds = np.concatenate([[0], np.cumsum(counts)])
        return tuple(
            self.subset(np.isin(self.episode, eps[bounds[k] : bounds[k + 1]])) for k in range(len(fr))
        )

    # --- files ----------------------------------------------------------------------------
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write atomically to `path` (".npz" appended if missing); returns the path written."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {"format_version": FORMAT_VERSION, **self.meta}
        with atomic_open(path) as f:
            np.savez_compressed(
                f,
                obs=self.obs,
                action=self.action,
                next_obs=self.next_obs,
                deps=self.deps,
                episode=self.episode,
                spec=np.array(json.dumps(self.spec_dict)),
                meta=np.array(json.dumps(meta)),
            )
        return path

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> TransitionDataset:
        """Read and validate a dataset file; errors name the file and what is wrong."""
        path = Path(path)
        if not path.is_file():
            raise DatasetError(f"no dataset file at {str(path)!r}")
        try:
            with np.load(path, allow_pickle=False) as z:
                missing = [k for k in _KEYS if k not in z.files]
                if missing:
                    raise DatasetError(
                        f"{path}: missing keys {missing}; a dataset holds {list(_KEYS)} "
                        "(see elden_kitchen.agent.data)"
                    )
                arrays = {k: z[k] for k in _KEYS}
        except DatasetError:
            raise
        except Exception as e:
            raise DatasetError(f"{path}: not a readable .npz dataset ({e})") from e
        try:
            spec = json.loads(str(arrays["spec"]))
            meta = json.loads(str(arrays["meta"]))
            SpecView.from_dict(spec)
        except (ValueError, KeyError, TypeError) as e:
            raise DatasetError(f"{path}: the spec or meta entry is not valid JSON of a spec ({e})") from e
        version = meta.get("format_version", FORMAT_VERSION)
        if version > FORMAT_VERSION:
            raise DatasetError(
                f"{path}: format version {version} is newer than this code's {FORMAT_VERSION}; upgrade"
            )
        try:
            return cls(
                arrays["obs"].astype(np.float32, copy=False),
                arrays["action"],
                arrays["next_obs"].astype(np.float32, copy=False),
                arrays["deps"],
                arrays["episode"].astype(np.int64, copy=False),
                spec,
                meta,
            )
        except DatasetError as e:
            raise DatasetError(f"{path}: {e}") from None


def rerun_starts(factual: TransitionDataset, reruns: TransitionDataset, tol: float = 1e-9) -> np.ndarray:
    """For each re-run, the index of its factual start in `factual`, or -1: a transition of the same
    episode whose start differs from the re-run's in exactly one factor under the same action, or
    in none under another action. Where several qualify (a factor intervened to the value of a
    neighbouring step's), the one closest in the state is taken."""
    slices = factual.spec.slices
    out = np.full(len(reruns), -1, np.int64)
    for ep in np.unique(reruns.episode):
        fi, ri = np.flatnonzero(factual.episode == ep), np.flatnonzero(reruns.episode == ep)
        if not len(fi):
            continue
        d = np.abs(reruns.obs[ri][:, None, :] - factual.obs[fi][None, :, :])  # (R, F, D)
        changed = np.stack([d[..., s].max(-1) > tol for s in slices], -1).sum(-1)  # factors changed
        same_action = reruns.action[ri][:, None] == factual.action[fi][None, :]
        ok = ((changed == 1) & same_action) | ((changed == 0) & ~same_action)
        dist = np.where(ok, d.sum(-1), np.inf)
        best = dist.argmin(1)
        found = np.isfinite(dist[np.arange(len(ri)), best])
        out[ri[found]] = fi[best[found]]
    return out
