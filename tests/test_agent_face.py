"""`elden_kitchen.agent` is a curated face: every name it lists resolves, and importing it (or the
envs, whose factor spec reads `agent.spec`) does not import torch."""

import subprocess
import sys

import pytest

import elden_kitchen.agent as agent


def test_importing_the_agent_and_the_envs_imports_no_torch():
    code = (
        "import sys, gymnasium, elden_kitchen, elden_kitchen.agent; "
        "gymnasium.make('elden_kitchen/Thawing-v0'); "
        "assert 'torch' not in sys.modules, 'torch was imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("name", agent.__all__)
def test_every_listed_name_resolves(name):
    assert getattr(agent, name) is not None


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'Eldn'"):
        agent.Eldn  # noqa: B018
