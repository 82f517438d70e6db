"""Atomic file writes: a temp file in the target's folder, fsynced, then `os.replace`d over it.

A reader (or a run killed mid-write) sees either the old file or the new one, never a torn one;
a failed write leaves no temp file behind. The file gets the mode a plain `open` would give it
(0666 less the umask; `mkstemp` alone makes it 0600). Every file the agent writes goes through here.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any


def _umask() -> int:
    """The process umask (read by setting it, the only portable way, and setting it back at once)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextmanager
def atomic_open(path: str | os.PathLike[str], suffix: str = ".tmp") -> Iterator[IO[bytes]]:
    """A binary file to write `path`'s new content to; it replaces `path` when the block exits
    cleanly and is removed when it raises. The folder is created if missing."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    with atomic_open(path) as f:
        f.write(data)
    return Path(path)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    return atomic_write_bytes(path, text.encode())


def save_figure(fig: Any, path: str | os.PathLike[str], **savefig_kw: Any) -> Path:
    """`fig.savefig` as PNG, atomically; the figure is closed either way."""
    import matplotlib.pyplot as plt

    try:
        with atomic_open(path, suffix=".png") as f:
            fig.savefig(f, format="png", **savefig_kw)
    finally:
        plt.close(fig)
    return Path(path)


def strict_json(value: Any, **dumps_kw: Any) -> str:
    """`json.dumps` that writes RFC 8259 JSON: non-finite floats (NaN, ±inf, which Python would write
    as bare `NaN`/`Infinity`, not JSON) become null; numpy scalars and arrays become numbers and lists;
    anything else not JSON becomes its str."""
    return json.dumps(_finite(value), allow_nan=False, **dumps_kw)


def _finite(v: Any) -> Any:
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_finite(x) for x in v]
    if isinstance(v, str | int | bool) or v is None:
        return v
    if hasattr(v, "tolist"):  # numpy scalars and arrays
        return _finite(v.tolist())
    if isinstance(v, os.PathLike):
        return os.fspath(v)
    return str(v)
