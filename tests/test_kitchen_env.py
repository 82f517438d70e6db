"""Kitchen-v0 and KitchenLowLevel-v0: observations, info, vectorization, errors, physics errors (the
checks every env shares are tests/test_env_battery.py's)."""

import itertools

import gymnasium as gym
import numpy as np
import pytest

import elden_kitchen  # noqa: F401  (registers the envs)
from elden_kitchen.errors import ConfigError, InvalidActionError

KITCHEN = "elden_kitchen/Kitchen-v0"
LOW = "elden_kitchen/KitchenLowLevel-v0"


def test_quaternions_stay_continuous_and_observations_share_no_memory_with_the_sim():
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
