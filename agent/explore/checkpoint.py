"""Checkpoint files of exploration runs: one file, written atomically, holding everything a resume needs.

A checkpoint (`checkpoint.pt`, torch's pickle format) holds the run's config and factor spec; the PPO
model as SB3's own zip (policy, its optimizer state, step counters, the last observation), so
`PPO.load` reads it directly; the envs themselves, pickled mid-episode with their RNGs (DummyVecEnv's
gymnasium envs); the intrinsic-reward wrapper's, learner's (ensemble, optimizer, replay, RNGs) and
callback's states; and the process RNGs (python, numpy, torch). It is written to a temp file in the
same folder, fsynced, then `os.replace`d over the old one, so a kill at any moment leaves either the
old checkpoint or the new one, never half of one. Only load checkpoints you trust: like SB3's zips
they unpickle objects.
"""

from __future__ import annotations

import os
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..atomic import atomic_open
from ..errors import AgentConfigError

FORMAT = "elden_kitchen.agent.explore.checkpoint"
VERSION = 1


def capture_rng() -> dict[str, Any]:
    """The process-wide RNG states SB3 and torch draw from (SB3 shuffles minibatches with numpy's
    legacy global RNG, hence the legacy calls)."""
    numpy_state = np.random.get_state()  # noqa: NPY002
    return {"python": random.getstate(), "numpy": numpy_state, "torch": torch.get_rng_state()}


def restore_rng(state: dict[str, Any]) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])  # noqa: NPY002
    torch.set_rng_state(state["torch"])


def save_checkpoint(path: str | os.PathLike[str], payload: dict[str, Any]) -> Path:
    path = Path(path)
    with atomic_open(path) as f:
        torch.save({"format": FORMAT, "version": VERSION, **payload}, f)
    return path


def load_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a checkpoint file, or the `checkpoint.pt` of a run folder."""
    path = Path(path)
    if path.is_dir():
        path = path / "checkpoint.pt"
    if not path.is_file():
        raise AgentConfigError(f"no checkpoint at {str(path)!r}; pass a run folder or its checkpoint.pt")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:
        raise AgentConfigError(f"{path}: not a readable checkpoint ({e})") from e
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise AgentConfigError(f"{path}: not an exploration checkpoint (written by `train`)")
    if payload.get("version", 0) > VERSION:
        raise AgentConfigError(
            f"{path}: checkpoint version {payload['version']} is newer than this code's {VERSION}"
        )
    return payload
