"""The env battery, written once and run over every registered id (dm_control's suite battery):
the Gymnasium and SB3 checkers pass without warnings; same seed, same trajectory bit for bit; seeds
randomize the start; `reset(seed)` restores it; observations are in the space, finite, float32, not
constant and share no memory; the reward is the sum of its logged terms; the dependency labels have
the spec's shape and no self edges.

Env-specific behaviour stays in the env's own tests (test_kitchen_env.py, test_gridworlds.py).
"""

import warnings

import gymnasium as gym
import numpy as np
import pytest

import elden_kitchen  # noqa: F401  (registers the envs)
from elden_kitchen.registration import ENVS

IDS = sorted(ENVS)
KITCHEN = {"elden_kitchen/Kitchen-v0", "elden_kitchen/KitchenLowLevel-v0"}
STEPS = 25


def _rollout(env_id: str, seed: int, n: int = STEPS, action_seed: int = 0):
    env = gym.make(env_id)
    env.action_space.seed(action_seed)
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, False, False, info)]
    for _ in range(n):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        out.append((obs, r, term, trunc, info))
        if term or trunc:
            obs, info = env.reset()
            out.append((obs, 0.0, False, False, info))
    return env, out


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray | np.generic):
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    return type(a) is type(b) and a == b


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_and_sb3_checkers_pass_without_warnings(env_id):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(env_id, render_mode="rgb_array").unwrapped, skip_render_check=env_id in KITCHEN)
        sb3_check_env(gym.make(env_id).unwrapped, warn=True)


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_trajectory_bit_for_bit(env_id):
    _, a = _rollout(env_id, 3)
    _, b = _rollout(env_id, 3)
    assert len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))


@pytest.mark.parametrize("env_id", IDS)
def test_seeds_randomize_the_start_and_reset_seed_restores_it(env_id):
    env = gym.make(env_id)
    starts = [env.reset(seed=s)[0] for s in range(8)]
    flat = {np.concatenate([v.ravel() for v in o.values()]).tobytes() for o in starts}
    assert len(flat) == 8, "every seed starts elsewhere"
    first, _ = env.reset(seed=11)
    env.action_space.seed(0)
    env.step(env.action_space.sample())
    again, _ = env.reset(seed=11)
    assert _same(first, again)


@pytest.mark.parametrize("env_id", IDS)
def test_observations_in_space_finite_not_constant_and_not_shared(env_id):
    env, steps = _rollout(env_id, 1)
    u = env.unwrapped
    seen = [s[0] for s in steps]
    for obs in seen:
        assert u.observation_space.contains(obs)
        assert all(v.dtype == np.float32 and np.isfinite(v).all() for v in obs.values())
    assert any(not np.array_equal(seen[0][k], o[k]) for o in seen[1:] for k in seen[0]), (
        "constant observations"
    )
    arrays = [v for o in seen for v in o.values()]
    assert not any(np.shares_memory(x, y) for i, x in enumerate(arrays) for y in arrays[i + 1 :])


@pytest.mark.parametrize("env_id", IDS)
def test_the_reward_is_its_logged_terms_and_labels_fit_the_spec(env_id):
    env, steps = _rollout(env_id, 2)
    n = env.unwrapped.factor_spec.n_factors
    for _, r, _, _, info in steps[1:]:
        if "reward_terms" in info:
            assert r == pytest.approx(sum(info["reward_terms"].values()), abs=0.0)
        deps = info["local_dependencies"]
        assert deps.shape == (n, n + 1) and deps.dtype == bool
        assert not deps[np.arange(n), np.arange(n)].any()
