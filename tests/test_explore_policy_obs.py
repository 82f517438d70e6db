"""The policy's observation: normalized factors, hand-relative positions, held/touched flags, time."""

import gymnasium as gym
import numpy as np
import pytest

import elden_kitchen  # noqa: F401  (registers the envs)
from elden_kitchen.agent.explore.config import TrainConfig
from elden_kitchen.agent.explore.policy_obs import PolicyExtras, PolicyFeatures, extras_of
from elden_kitchen.agent.explore.train import make_venv
from elden_kitchen.agent.explore.vec_env import IntrinsicRewardVecEnv
from elden_kitchen.kitchen_skills import GRASP, MOVE_TO_BUTTER


def features_env(env_id: str):
    env = PolicyExtras(gym.make(env_id))
    return env, PolicyFeatures(env.unwrapped.factor_spec, extras_of(env.observation_space))


def test_kitchen_policy_sees_the_butter_at_the_hand_then_held():
    env, enc = features_env("elden_kitchen/Kitchen-v0")
    names = env.unwrapped.policy_flag_names
    obs, _ = env.reset(seed=3)
    first = enc.single(obs)
    assert first["time"][0] == 0.0 and not first["flags"].any()
    assert set(enc.space) == {*env.unwrapped.factor_spec.names, "relative", "time", "flags"}
    for k, v in first.items():  # normalized: nothing in metres over a 3.5 m range
        assert enc.space[k].shape == v.shape and np.abs(v).max() <= 5.0, k
    obs, *_ = env.step(MOVE_TO_BUTTER)
    moved = enc.single(obs)
    butter = moved["relative"][0:3]  # butter.pos - eef.pos comes first (factor order)
    assert np.abs(butter).max() < 0.5 < np.abs(first["relative"][0:3]).max()
    assert moved["time"][0] == pytest.approx(1 / 100)
    obs, *_ = env.step(GRASP)
    held = enc.single(obs)
    flags = dict(zip(names, held["flags"]))
    assert flags["holds_butter"] == 1.0 and flags["touches_butter"] == 1.0
    assert flags["holds_pot"] == 0.0 and flags["holds_meatball"] == 0.0
    env.close()


def test_grid_policy_flags_say_what_the_agent_holds_and_faces():
    env, enc = features_env("elden_kitchen/Thawing-v0")
    base = env.unwrapped
    policy = base.make_scripted_policy()
    obs, _ = env.reset(seed=0)
    policy.reset()
    seen_holding = False
    for _ in range(20):
        obs, _, term, trunc, _ = env.step(policy(obs))
        f = dict(zip(base.policy_flag_names, enc.single(obs)["flags"]))
        s = base.get_state()
        holds = bool((s["fish"][:2] == s["agent"][:2]).all())
        assert f["holds_fish"] == float(holds)
        seen_holding |= holds
        if term or trunc:
            break
    assert seen_holding


def test_time_reaches_one_at_the_time_limit_in_the_terminal_observation():
    cfg = TrainConfig(env="elden_kitchen/Thawing-v0", method="none", n_envs=2, n_steps=8, batch_size=8)
    raw = make_venv(cfg)
    venv = IntrinsicRewardVecEnv(raw, learner=None, encoder=PolicyFeatures(
        raw.envs[0].unwrapped.factor_spec, extras_of(raw.observation_space)))  # fmt: skip
    venv.seed(0)
    obs = venv.reset()
    assert (obs["time"] == 0).all()
    for t in range(20):
        obs, _, dones, infos = venv.step(np.zeros(2, np.int64))  # move_to_fridge: never succeeds
        if t < 19:
            np.testing.assert_allclose(obs["time"][:, 0], (t + 1) / 20)
    assert dones.all()
    for i in infos:
        assert i["terminal_observation"]["time"][0] == 1.0  # SB3 bootstraps the time-out from it
    assert (obs["time"] == 0).all()  # the next episode starts at 0


def test_train_default_policy_observation_is_the_features():
    cfg = TrainConfig(env="elden_kitchen/Thawing-v0", method="none", n_envs=2, n_steps=8, batch_size=8)
    assert cfg.policy_obs == "features"
    raw = make_venv(cfg)
    assert {"time", "flags"} <= set(raw.observation_space.spaces)
