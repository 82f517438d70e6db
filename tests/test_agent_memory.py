"""agent.memory: freed activations stay in the process (glibc), so the next batch takes no page faults."""

import platform
import subprocess
import sys

import pytest

from elden_kitchen.agent import memory

# 12 blocks of 1-3 MiB alive at once, freed, 20 times: the pattern of a dynamics update's activations.
PROBE = """
import resource
import torch
from elden_kitchen.agent.memory import keep_freed_memory
on = keep_freed_memory()
def rounds(n):
    for _ in range(n):
        blocks = [torch.empty((1 + k % 3) * 2**18).fill_(1.0) for k in range(12)]
        del blocks
rounds(2)
r0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
rounds(20)
print(on, (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - r0) / 20)
"""


def _probe(env_value: str | None) -> tuple[bool, float]:
    import os

    env = dict(os.environ)
    env.pop(memory.ENV_VAR, None)
    if env_value is not None:
        env[memory.ENV_VAR] = env_value
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True)
    on, faults = out.stdout.split()
    return on == "True", float(faults)


@pytest.mark.skipif(
    platform.system() != "Linux" or platform.libc_ver()[0] != "glibc", reason="the settings are glibc's"
)
def test_freed_blocks_are_reused_without_page_faults():
    on, kept = _probe(None)
    off, default = _probe("0")
    assert on and not off
    # 24 MiB per round is 6144 pages: glibc's defaults fault most of them in again every round
    assert default > 3000
    assert kept < default / 20


def test_it_is_applied_once_and_reports_it(monkeypatch):
    monkeypatch.setattr(memory, "_applied", None)
    monkeypatch.setenv(memory.ENV_VAR, "0")
    assert memory.keep_freed_memory() is False
    monkeypatch.setenv(memory.ENV_VAR, "1")
    assert memory.keep_freed_memory() is False  # decided once per process
