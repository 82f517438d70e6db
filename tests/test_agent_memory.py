"""agent.memory: freed activations stay in the process (glibc), so the next batch takes no page faults."""

import os
import platform
import subprocess
import sys

import pytest

from elden_kitchen.agent import memory

# Blocks alive at once, freed, 20 rounds; the median round's minor page faults. SMALL is the pattern
# of a dynamics update's activations (12 blocks of 1-3 MiB); glibc's adaptive thresholds sometimes
# spare it under the defaults, depending on what the interpreter allocated before. BIG's blocks lie
# above glibc's adaptive ceiling (32 MiB), so the defaults always give each its own mmap and fault
# every page in again.
SMALL = [(1 + k % 3) * 2**18 for k in range(12)]  # float32 elements: 24 MiB, 6144 pages
BIG = [40 * 2**18] * 3  # 120 MiB, 30720 pages
PROBE = """
import resource, sys
import torch
from elden_kitchen.agent.memory import keep_freed_memory
on = keep_freed_memory()
sizes = [int(v) for v in sys.argv[1:]]
def rounds(n):
    for _ in range(n):
        blocks = [torch.empty(size).fill_(1.0) for size in sizes]
        del blocks
rounds(2)
per_round = []
for _ in range(20):
    r0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    rounds(1)
    per_round.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - r0)
print(on, sorted(per_round)[10])  # the median round: a heap that grows once does not count
"""


def _probe(env_value: str | None, sizes: list[int]) -> tuple[bool, float]:
    env = dict(os.environ)
    env.pop(memory.ENV_VAR, None)
    if env_value is not None:
        env[memory.ENV_VAR] = env_value
    out = subprocess.run(
        [sys.executable, "-c", PROBE, *map(str, sizes)], env=env, capture_output=True, text=True, check=True
    )
    on, faults = out.stdout.split()
    return on == "True", float(faults)


@pytest.mark.skipif(
    platform.system() != "Linux" or platform.libc_ver()[0] != "glibc", reason="the settings are glibc's"
)
def test_freed_blocks_are_reused_without_page_faults():
    on, kept = _probe(None, BIG)
    off, default = _probe("0", BIG)
    assert on and not off
    assert default > 15000  # of 30720 pages per round
    assert kept < default / 20
    # the update-sized pattern: kept, it faults under 1/20 of its 6144 pages per round
    on, kept_small = _probe(None, SMALL)
    assert on and kept_small < 6144 / 20


def test_it_is_applied_once_and_reports_it(monkeypatch):
    monkeypatch.setattr(memory, "_applied", None)
    monkeypatch.setenv(memory.ENV_VAR, "0")
    assert memory.keep_freed_memory() is False
    monkeypatch.setenv(memory.ENV_VAR, "1")
    assert memory.keep_freed_memory() is False  # decided once per process
