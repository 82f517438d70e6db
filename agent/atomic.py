"""Atomic file writes: a temp file in the target's folder, fsynced, then `os.replace`d over it.

A reader (or a run killed mid-write) sees either the old file or the new one, never a torn one;
a failed write leaves no temp file behind. Every file the agent writes goes through here.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any


@contextmanager
def atomic_open(path: str | os.PathLike[str], suffix: str = ".tmp") -> Iterator[IO[bytes]]:
    """A binary file to write `path`'s new content to; it replaces `path` when the block exits
    cleanly and is removed when it raises. The folder is created if missing."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    try:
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
