"""Kitchen-v0 and KitchenLowLevel-v0: spec conformance, determinism, vectorization, errors, physics errors."""

import itertools
import warnings

import gymnasium as gym
import numpy as np
import pytest

import elden_kitchen  # noqa: F401  (registers the envs)
from elden_kitchen.errors import ConfigError, InvalidActionError

KITCHEN = "elden_kitchen/Kitchen-v0"
LOW = "elden_kitchen/KitchenLowLevel-v0"
# Warnings the checkers may raise that are by design (none so far); anything else fails the test.
ALLOWED_WARNINGS: tuple[str, ...] = ()


def _assert_no_unexpected(caught):
    bad = [str(w.message) for w in caught if not any(a in str(w.message) for a in ALLOWED_WARNINGS)]
    assert bad == []


@pytest.mark.parametrize("env_id", [KITCHEN, LOW])
def test_gymnasium_and_sb3_checkers_pass_without_warnings(env_id):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped, warn=True)
    _assert_no_unexpected(caught)
    env.close()


def _rollout(env_id, seed, n, action_seed=0):
    env = gym.make(env_id)
    env.action_space.seed(action_seed)
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, info)]
    for _ in range(n):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        out.append((obs, r, info))
        if term or trunc:
            obs, info = env.reset()
            out.append((obs, 0.0, info))
    env.close()
    return out


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    return a == b


def test_same_seed_same_trajectory_bit_for_bit():
    a, b = _rollout(KITCHEN, 3, 50), _rollout(KITCHEN, 3, 50)
    assert len(a) == len(b)
    for (oa, ra, ia), (ob, rb, ib) in zip(a, b):
        assert _same(oa, ob) and ra == rb and _same(ia, ib)


def test_reset_seed_restores_state_and_seeds_differ():
    env = gym.make(KITCHEN)
    o1, _ = env.reset(seed=11)
    env.step(0)
    o2, _ = env.reset(seed=11)
    o3, _ = env.reset(seed=12)
    assert _same(o1, o2)
    assert not _same(o1, o3)


def test_observations_in_space_finite_and_not_shared():
    env = gym.make(KITCHEN)
    env.action_space.seed(1)
    obs, _ = env.reset(seed=1)
    seen = [obs]
    for _ in range(12):
        obs, *_ = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
        assert all(np.isfinite(v).all() for v in obs.values())
        seen.append(obs)
    for prev, cur in itertools.pairwise(seen):  # quaternion signs stay continuous (no q -> -q jumps)
        for name in ("eef", "butter", "pot"):
            assert float(np.dot(prev[name][3:7], cur[name][3:7])) >= 0.0, name
    arrays = [v for o in seen for v in o.values()]
    assert not any(np.shares_memory(x, y) for i, x in enumerate(arrays) for y in arrays[i + 1 :])
    u = env.unwrapped
    assert not any(
        np.shares_memory(v, u.sim.data.qpos) or np.shares_memory(v, u.sim.data.xpos) for v in obs.values()
    )


def test_info_carries_skill_stages_and_dependencies():
    env = gym.make(KITCHEN, variable_level=True)
    obs, info = env.reset(seed=0)
    assert info["local_dependencies"].shape == (7, 8) and not info["local_dependencies"].any()
    obs, r, term, trunc, info = env.step(0)  # move_to_butter
    assert info["skill"]["name"] == "move_to_butter" and info["skill"]["success"]
    assert set(info["stages"]) == {
        "butter_in_pot",
        "pot_on_stove",
        "stove_on",
        "butter_melted",
        "meatball_in_pot",
        "meatball_cooked",
        "stove_off_after_cooking",
    }
    assert 0.0 <= info["normalized_stage"] <= 1.0
    deps = info["local_dependencies"]
    names = env.unwrapped.factor_spec.names
    eef, butter = names.index("eef"), names.index("butter")
    assert deps[eef, -1] and deps[eef, butter]  # the action and the target drive the end effector
    assert not deps.diagonal().any()
    D = env.unwrapped.factor_spec.flat_size
    assert info["local_dependencies_variables"].shape == (D, D + 1)
    assert r == sum(info["reward_terms"].values())


def test_bad_input_is_a_clear_error():
    env = gym.make(KITCHEN)
    env.reset(seed=0)
    with pytest.raises(InvalidActionError, match=r"outside \[0, 8\].*0 move_to_butter"):
        env.unwrapped.step(9)
    with pytest.raises(InvalidActionError, match="one integer skill index"):
        env.unwrapped.step(np.array([0.5, 1.0]))
    with pytest.raises(ConfigError, match=r"unknown argument.*valid arguments: cooking"):
        gym.make(KITCHEN, melt_speed=3)
    low = gym.make(LOW)
    low.reset(seed=0)
    with pytest.raises(InvalidActionError, match="finite"):
        low.unwrapped.step(np.array([np.nan, 0, 0, 0], np.float32))


def test_physics_error_ends_the_episode_and_reset_recovers():
    env = gym.make(KITCHEN)
    env.reset(seed=0)
    u = env.unwrapped
    u.sim.data.qvel[:] = 1e12  # an exploding state
    obs, r, term, trunc, info = env.step(0)
    assert term and "physics_error" in info and r == 0.0
    assert all(np.isfinite(v).all() for v in obs.values())
    with pytest.raises(ConfigError, match="reset"):
        u.step(0)
    obs, _ = env.reset(seed=0)
    obs, r, term, trunc, info = env.step(0)
    assert "physics_error" not in info and info["skill"]["success"]


def test_low_level_env_moves_the_tool_with_the_action():
    env = gym.make(LOW)
    obs, _ = env.reset(seed=0)
    z0 = obs["eef"][2]
    for _ in range(25):  # 1 s up at full speed
        obs, *_ = env.step(np.array([0, 0, 1, 1], np.float32))
    assert obs["eef"][2] - z0 > 0.15
    for _ in range(15):
        obs, *_ = env.step(np.array([0, 0, 0, -1], np.float32))
    assert obs["gripper"][0] < 0.01  # closed


def test_vector_envs_and_sb3_vec_envs():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    # Subprocesses do not import elden_kitchen: the "module:id" form imports it for them.
    importable = f"elden_kitchen:{KITCHEN}"
    for mode in ("sync", "async"):
        venv = gym.make_vec(importable, num_envs=2, vectorization_mode=mode)
        obs, _ = venv.reset(seed=0)
        obs, r, term, trunc, info = venv.step(np.array([0, 1]))
        assert obs["eef"].shape == (2, 7) and r.shape == (2,)
        venv.close()
    for cls in (DummyVecEnv, SubprocVecEnv):
        venv = make_vec_env(importable, n_envs=2, seed=0, vec_env_cls=cls)
        venv.reset()
        obs, r, done, infos = venv.step(np.array([0, 5]))
        assert obs["pot"].shape == (2, 7) and infos[0]["local_dependencies"].shape == (7, 8)
        venv.close()


def test_render_rgb_array():
    env = gym.make(KITCHEN, render_mode="rgb_array", render_size=(48, 64))
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (48, 64, 3) and frame.std() > 5
    env.close()


def _scripted_success(seeds):
    env = gym.make(KITCHEN)
    policy = env.unwrapped.make_scripted_policy()
    results = []
    for s in seeds:
        obs, _ = env.reset(seed=s)
        policy.reset()
        skills = 0
        while True:
            obs, r, term, trunc, info = env.step(policy(obs))
            skills += 1
            if term or trunc:
                break
        results.append((info["success"], skills))
    return results


def test_scripted_policy_through_gym_make():
    results = _scripted_success(range(10))
    assert sum(ok for ok, _ in results) >= 9, results


@pytest.mark.slow
def test_scripted_policy_through_gym_make_100_layouts():
    results = _scripted_success(range(100))
    assert sum(ok for ok, _ in results) >= 95, results


def _fuzz(episodes, seed=0):
    env = gym.make(KITCHEN)
    env.action_space.seed(seed)
    u = env.unwrapped
    from elden_kitchen.scene import COUNTER_TOP_Z

    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        for _ in range(100):
            obs, r, term, trunc, info = env.step(env.action_space.sample())
            assert "physics_error" not in info, info.get("physics_error")
            assert all(np.isfinite(v).all() for v in obs.values())
            held = u.skills.held()
            for name in ("butter", "meatball", "pot"):
                z = obs[name][2]
                assert name == held or z > COUNTER_TOP_Z - 0.01, (
                    f"episode {ep}: the {name} fell off the counter"
                )
            if term or trunc:
                break


def test_random_actions_fuzz():
    _fuzz(3)


@pytest.mark.slow
def test_random_actions_fuzz_300_episodes():
    _fuzz(300, seed=1000)
