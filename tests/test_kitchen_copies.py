"""Kitchen envs pickle and deep-copy mid-episode, and a copy steps exactly as the original does.

`KitchenSim`, the arm controller and its IK keep live NumPy views into their `MjData`; a copy must bind
its own views to its own data (a detached view would read a stale state and step differently), and
must share nothing with the original. An env pickles as plain data (config, RNGs, the simulation's
snapshot), so training checkpoints load it through their restricted unpickler.
"""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest

import elden_kitchen  # noqa: F401

_LOW = np.array([0.3, -0.2, -0.5, 1.0], np.float32)
ENVS = {
    "elden_kitchen/Kitchen-v0": ([0, 6], [2, 7, 3, 6, 4]),  # butter grasped, then carried and more
    "elden_kitchen/KitchenLowLevel-v0": ([_LOW] * 3, [_LOW, -_LOW, _LOW * 0.5, -_LOW] * 2),
}
COPIES = {"pickle": lambda env: pickle.loads(pickle.dumps(env)), "deepcopy": copy.deepcopy}


def _steps(env, actions) -> list:
    out = []
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, r, term, trunc, info["local_dependencies"], info["sim_time"]))
    return out


def _equal(a: list, b: list) -> bool:
    for (o1, *rest1, d1, t1), (o2, *rest2, d2, t2) in zip(a, b, strict=True):
        if not (all(np.array_equal(o1[k], o2[k]) for k in o1) and rest1 == rest2):
            return False
        if not (np.array_equal(d1, d2) and t1 == t2):
            return False
    return True


@pytest.mark.parametrize("how", list(COPIES))
@pytest.mark.parametrize("env_id", list(ENVS))
def test_a_copy_mid_episode_steps_exactly_as_the_original(env_id, how):
    before, after = ENVS[env_id]
    env = gym.make(env_id)
    env.reset(seed=1)
    _steps(env, before)
    clone = COPIES[how](env)
    assert clone.unwrapped.sim.data is not env.unwrapped.sim.data
    # A fresh env driven the same way is the reference for both (the original must not be disturbed).
    ref = gym.make(env_id)
    ref.reset(seed=1)
    _steps(ref, before)
    expected = _steps(ref, after)
    assert _equal(_steps(clone, after), expected), f"the {how} stepped differently"
    assert _equal(_steps(env, after), expected), f"the original stepped differently after its {how}"


@pytest.mark.parametrize("env_id", list(ENVS))
def test_a_copy_shares_no_memory_with_the_original(env_id):
    env = gym.make(env_id)
    env.reset(seed=2)
    clone = copy.deepcopy(env)
    a, b = env.unwrapped, clone.unwrapped
    ctl_a, ctl_b = a.skills.controller, b.skills.controller
    pairs = [
        (a.sim._views.qpos, b.sim.data.qpos),
        (a.sim._ctrl, b.sim.data.ctrl),
        (ctl_a._ctrl, ctl_b.data.ctrl),
        (ctl_a._tcp_xpos, ctl_b.data.site_xpos),
        (ctl_a.ik._qpos, ctl_b.ik.cfg.data.qpos),
    ]
    for mine, theirs in pairs:
        assert not np.shares_memory(mine, theirs)
    # Each copy's views are into its own data.
    assert np.shares_memory(b.sim._views.qpos, b.sim.data.qpos)
    assert np.shares_memory(ctl_b._ctrl, b.sim.data.ctrl)
    assert np.shares_memory(ctl_b.ik._qpos, ctl_b.ik.cfg.data.qpos)
    assert np.shares_memory(ctl_b.ik._jac_pos, ctl_b.ik._jac)


def test_a_rendering_env_pickles_and_renders_again():
    env = gym.make("elden_kitchen/Kitchen-v0", render_mode="rgb_array", render_size=(32, 40))
    env.reset(seed=0)
    frame = env.render()
    clone = pickle.loads(pickle.dumps(env))
    assert np.array_equal(clone.render(), frame)
    env.close()
    clone.close()


@pytest.mark.parametrize("env_id", list(ENVS))
def test_a_pickled_env_loads_through_the_checkpoints_restricted_unpickler(env_id):
    from elden_kitchen.agent.safe_pickle import loads

    before, after = ENVS[env_id]
    env = gym.make(env_id)
    env.reset(seed=4)
    _steps(env, before)
    clone = loads(pickle.dumps(env, protocol=pickle.HIGHEST_PROTOCOL), trusted=("elden_kitchen",))
    assert _equal(_steps(clone, after), _steps(env, after))
