"""Keep the memory a dynamics update frees for the next update, instead of returning it to the OS.

Every dynamics update allocates and frees the same few-MB activations (a kitchen model's attention
products are (E N, T, T, B, heads, dk) tensors of ~2 MB). With glibc's default settings the freed
blocks go back to the kernel: the top of the heap is trimmed when more than M_TRIM_THRESHOLD lies free
there, blocks above M_MMAP_THRESHOLD get an mmap of their own, and a thread's heap shrinks as soon as
its top is free. So the next update touches fresh pages and takes one minor page fault per 4 KiB:
~3600-4000 faults per update of the kitchen detection model (`DynamicsConfig.kitchen_cpu`), ~1000-1500
per Thawing exploration update, each 2-4 us in the kernel on the virtual machines measured here
(`benchmarks/dyn_throughput.py`, rows "glibc defaults").

`keep_freed_memory()` raises the three thresholds (trim 1 GiB, mmap 256 MiB, top pad 64 MiB; all three
are needed: setting one of them disables glibc's adaptive thresholds and is worse than none, and
without the top pad an update in a background thread still faults) so that freed blocks stay in the
process and are reused. It changes no result, only where memory comes from: the process keeps its peak
heap (tens to a few hundred MB for the models here) until it exits. It is a no-op on other C
libraries (macOS, musl) and when the environment variable `ELDEN_KITCHEN_KEEP_FREED_MEMORY` is `0`.
"""

from __future__ import annotations

import ctypes
import os
import platform

ENV_VAR = "ELDEN_KITCHEN_KEEP_FREED_MEMORY"

# glibc's mallopt parameters (malloc.h) and the values set.
M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD = -1, -2, -3
SETTINGS: tuple[tuple[int, int], ...] = (
    (M_TRIM_THRESHOLD, 1 << 30),
    (M_MMAP_THRESHOLD, 256 << 20),
    (M_TOP_PAD, 64 << 20),
)

_applied: bool | None = None


def keep_freed_memory() -> bool:
    """Set glibc's malloc to keep freed memory (see the module docstring), once per process.
    True when the settings are in force (now or from an earlier call)."""
    global _applied
    if _applied is not None:
        return _applied
    _applied = False
    if os.environ.get(ENV_VAR, "1").strip() == "0" or platform.system() != "Linux":
        return False
    if platform.libc_ver()[0] != "glibc":
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    _applied = all(mallopt(param, value) == 1 for param, value in SETTINGS)
    return _applied
