"""Checkpoint files of exploration runs: one file, written atomically, holding everything a resume needs.

A checkpoint (`checkpoint.pt`, torch's zip format) holds the run's config and factor spec; the PPO
model as SB3's own zip (policy, its optimizer state, step counters) plus its mid-rollout state (the
last observation, episode starts, episode-statistics buffers) as arrays; the envs, pickled
mid-episode with their RNGs (DummyVecEnv's gymnasium envs, stdlib pickle); the intrinsic-reward
wrapper's, learner's (ensemble, optimizer, replay, RNGs) and callback's states; and the process RNGs
(python, numpy, torch). It is written to a temp file in the same folder, fsynced, then
`os.replace`d over the old one, so a kill at any moment leaves either the old checkpoint or the new
one, never half of one.

Loading one runs no code from the file (format version 2): the file is read with
`torch.load(weights_only=True)`, which rebuilds only tensors, numbers, strings and containers (plus
numpy arrays, allow-listed); the PPO zip with `ppo_file.load_ppo`, which unpickles none of SB3's
JSON entries; and the envs with `safe_pickle.loads`, only on resume, allowing only plain objects of
the env's own package. Version 1 files (written before this, by plain pickling) are refused with a
message naming their version: they cannot be read without running what they hold.
"""

from __future__ import annotations

import io
import os
import pickle
import pickletools
import random
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..atomic import atomic_open
from ..errors import AgentConfigError

FORMAT = "elden_kitchen.agent.explore.checkpoint"
VERSION = 2
# What a version-2 checkpoint may hold beyond torch's own allow-list: numpy arrays (of numeric dtypes).
_NUMPY_GLOBALS = (
    np._core.multiarray._reconstruct,  # type: ignore[attr-defined]
    np._core.multiarray.scalar,  # type: ignore[attr-defined]
    np.ndarray,
    np.dtype,
    *(c for c in vars(np.dtypes).values() if isinstance(c, type) and issubclass(c, np.dtype)),
)


def capture_rng() -> dict[str, Any]:
    """The process-wide RNG states SB3 and torch draw from (SB3 shuffles minibatches with numpy's
    legacy global RNG, hence the legacy calls)."""
    numpy_state = np.random.get_state()  # noqa: NPY002
    return {"python": random.getstate(), "numpy": tuple(numpy_state), "torch": torch.get_rng_state()}


def restore_rng(state: dict[str, Any]) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])  # noqa: NPY002
    torch.set_rng_state(state["torch"])


def save_checkpoint(path: str | os.PathLike[str], payload: dict[str, Any]) -> Path:
    path = Path(path)
    buf = io.BytesIO()  # serialized in memory first: a failing disk then reports its own error
    torch.save({"format": FORMAT, "version": VERSION, **payload}, buf)
    try:
        with atomic_open(path) as f:
            f.write(buf.getbuffer())
    except OSError as e:
        raise AgentConfigError(
            f"cannot write the checkpoint {path}: {e.strerror or e} ({len(buf.getbuffer()) / 1e6:.1f} MB); "
            "the previous checkpoint is intact: free space, then continue with --resume"
        ) from e
    return path


def _peek_version(path: Path) -> int | None:
    """The `version` entry of a checkpoint's top-level dict, read from the pickle's opcodes without
    unpickling anything (None if it cannot be found)."""
    try:
        with zipfile.ZipFile(path) as z:
            name = next(n for n in z.namelist() if n.endswith("data.pkl"))
            data = z.read(name)
        last: object = None
        for op, arg, _ in pickletools.genops(io.BytesIO(data)):
            if last == "version" and op.name.startswith(("BININT", "LONG")):
                return int(arg)  # type: ignore[arg-type]
            last = (
                arg if op.name.endswith("UNICODE") else (last if op.name in ("MEMOIZE", "BINPUT") else None)
            )
    except Exception:
        return None
    return None


def load_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a checkpoint file, or the `checkpoint.pt` of a run folder, without running code from it."""
    path = Path(path)
    if path.is_dir():
        path = path / "checkpoint.pt"
    if not path.is_file():
        raise AgentConfigError(f"no checkpoint at {str(path)!r}; pass a run folder or its checkpoint.pt")
    if not zipfile.is_zipfile(path):
        raise AgentConfigError(
            f"{path}: not a checkpoint (not a torch zip file); pass a run folder of `train`"
        )
    try:
        with torch.serialization.safe_globals(list(_NUMPY_GLOBALS)):
            payload = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        version = _peek_version(path)
        if version is not None and version < VERSION:
            raise AgentConfigError(
                f"{path}: checkpoint format version {version}, written by an older elden-kitchen that "
                f"pickled Python objects; this version ({VERSION}) loads no code from files, so it cannot "
                "read it: train again (without --resume, or into a new --out)"
            ) from None
        lines = [ln for ln in str(e).splitlines() if "Unsupported" in ln or "WeightsUnpickler error" in ln]
        first = lines[0].strip()[:200] if lines else type(e).__name__
        raise AgentConfigError(
            f"{path}: refused: it holds objects a checkpoint never holds ({first}); it was not written by "
            "`train` or has been altered, and loading it could run code"
        ) from None
    except Exception as e:
        raise AgentConfigError(f"{path}: not a readable checkpoint ({type(e).__name__}: {e})") from e
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise AgentConfigError(f"{path}: not an exploration checkpoint (written by `train`)")
    version = payload.get("version", 0)
    if version > VERSION:
        raise AgentConfigError(
            f"{path}: checkpoint format version {version} is newer than this code's {VERSION}; upgrade elden-kitchen"
        )
    if version < VERSION:
        raise AgentConfigError(
            f"{path}: checkpoint format version {version}, older than this code's {VERSION}: train again"
        )
    return payload
