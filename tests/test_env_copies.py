"""Pickle and deepcopy round trips of every registered env: the copy then steps exactly as the original.

The kitchen envs' copies are the kitchen-speed issue's (their workers need them); they are covered by
its test, so here they are listed and skipped, which keeps this battery's id list complete.
"""

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest

import elden_kitchen  # noqa: F401
from elden_kitchen.registration import ENVS

KITCHEN = {"elden_kitchen/Kitchen-v0", "elden_kitchen/KitchenLowLevel-v0"}


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray | np.generic):
        return np.array_equal(a, b)
    return a == b


@pytest.mark.parametrize("env_id", sorted(ENVS))
@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_a_copy_mid_episode_steps_identically(env_id, how):
    if env_id in KITCHEN:
        pytest.skip("kitchen env copies: covered by tests/test_kitchen_copies.py")
    env = gym.make(env_id)
    env.reset(seed=3)
    env.action_space.seed(3)
    for _ in range(5):
        env.step(env.action_space.sample())
    twin = pickle.loads(pickle.dumps(env)) if how == "pickle" else copy.deepcopy(env)
    actions = [env.action_space.sample() for _ in range(40)]
    for a in actions:
        out, twin_out = env.step(a), twin.step(a)
        assert all(_same(x, y) for x, y in zip(out, twin_out))
        if out[2] or out[3]:
            out, twin_out = env.reset(), twin.reset()  # the copied RNG draws the same next layout
            assert _same(out[0], twin_out[0])
    # the copy is independent: stepping it does not move the original
    before = env.unwrapped.get_state()
    twin.step(actions[0])
    assert _same(before, env.unwrapped.get_state())
