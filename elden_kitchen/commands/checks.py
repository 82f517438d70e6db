"""Checks the subcommands make on their arguments before any work, so a bad one costs nothing.

Each raises `ConfigError` (one `error:` line, exit code 2) saying what is wrong and how to fix it.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable
from pathlib import Path

from ..errors import ConfigError

# numpy's legacy seeding (SB3, np.random.seed) takes [0, 2**32); Ray and others want 31 bits. Runs and
# episodes add small offsets to the seed (env i: seed + i; episode k: seed + k), so the top is kept free.
SEED_MAX = 2**31 - 1


def check_seed(seed: int, flag: str = "--seed", span: int = 1) -> None:
    """`seed` .. `seed + span - 1` (the episodes' seeds) must lie in [0, SEED_MAX]."""
    top = SEED_MAX - max(span, 1) + 1
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= top:
        more = f" (its {span} episodes use seeds {flag[2:]} .. {flag[2:]} + {span - 1})" if span > 1 else ""
        raise ConfigError(f"{flag} must be a whole number in [0, {top}]{more}, got {seed}")


def check_unique(values: Iterable[object], flag: str) -> None:
    seen: set[object] = set()
    twice = [v for v in values if v in seen or seen.add(v)]  # type: ignore[func-returns-value]
    if twice:
        raise ConfigError(
            f"{flag} lists {', '.join(map(str, dict.fromkeys(twice)))} more than once; give each once"
        )


def check_finite(value: float, flag: str, low: float, high: float, unit: str = "") -> None:
    if not (math.isfinite(value) and low <= value <= high):
        raise ConfigError(f"{flag} must be a number in [{low:g}, {high:g}]{unit}, got {value}")


def _writable_dir(d: Path, flag: str, path: str) -> None:
    if not os.access(d, os.W_OK | os.X_OK):
        raise ConfigError(f"{flag} {path!r}: the folder {str(d)!r} is not writable; choose another place")


def check_output_file(path: str, flag: str = "--out") -> None:
    """`path` can be written as a file now: not a folder, in an existing writable folder, not read-only."""
    if not path:
        raise ConfigError(f"{flag} is empty; give a file name")
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{flag} {path!r} is a folder; give a file name inside it, e.g. {str(p / 'out')!r}")
    parent = p.parent
    if not parent.is_dir():
        what = "is a file, not a folder" if parent.exists() else "does not exist"
        raise ConfigError(
            f"{flag} {path!r}: the folder {str(parent)!r} {what}; create it first or choose another"
        )
    _writable_dir(parent, flag, path)
    if p.exists() and not os.access(p, os.W_OK):
        raise ConfigError(f"{flag} {path!r} exists and is read-only; choose another file name")


def check_output_folder(path: str | os.PathLike[str], flag: str = "--out") -> None:
    """`path` is, or can be created as, a writable folder (its missing parents are created too)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ConfigError(f"{flag} {str(p)!r} is a file, not a folder; give a folder (created if missing)")
    a = p
    while not a.exists() and a != a.parent:
        a = a.parent
    if not a.is_dir():
        raise ConfigError(f"{flag} {str(p)!r}: {str(a)!r} is a file, so the folder cannot be created")
    _writable_dir(a, flag, str(p))
