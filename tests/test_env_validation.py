"""Env-level hostile input: every bad action or argument is the package's own error, one rule for
reset options, and objects that leave the counter or the room end the episode with a reason."""

import gymnasium as gym
import numpy as np
import pytest

import elden_kitchen  # noqa: F401  (registers the envs)
from elden_kitchen.cooking import CookingParams
from elden_kitchen.errors import ConfigError, InvalidActionError
from elden_kitchen.registration import ENVS

KITCHEN = "elden_kitchen/Kitchen-v0"
LOW = "elden_kitchen/KitchenLowLevel-v0"


@pytest.fixture(scope="module")
def kitchen():
    env = gym.make(KITCHEN)
    env.reset(seed=0)
    return env.unwrapped


@pytest.fixture(scope="module")
def low():
    env = gym.make(LOW)
    env.reset(seed=0)
    return env.unwrapped


@pytest.mark.parametrize("action", [np.nan, np.inf, -np.inf, np.array([np.nan]), "abcd", [[1, 2], [3]], None])
def test_kitchen_rejects_non_finite_and_non_numeric_actions(kitchen, action):
    with pytest.raises(InvalidActionError, match="one integer skill index"):
        kitchen.step(action)


@pytest.mark.parametrize(
    "action",
    [np.zeros((2, 2)), np.zeros(5), np.zeros((1, 4)), "abcd", ["a", "b", "c", "d"], [[1, 2], [3]], None, {}],
    ids=["2x2", "5", "1x4", "str", "strs", "ragged", "none", "dict"],
)
def test_low_level_rejects_wrong_shapes_and_non_numbers(low, action):
    qpos = low.data.qpos.copy()
    with pytest.raises(InvalidActionError, match=r"shape \(4,\)"):
        low.step(action)
    assert np.array_equal(low.data.qpos, qpos)  # nothing ran


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"cooking": {"bogus": 1}}, "cooking: unknown field.*bogus"),
        ({"cooking": 5}, "cooking must be a CookingParams"),
        ({"layout": 5}, "layout must be a LayoutParams"),
        ({"end_on_failure": "no"}, "end_on_failure must be True or False"),
        ({"variable_level": 1}, "variable_level must be True or False"),
        ({"render_size": (100.5, 100)}, "whole pixels"),
        ({"render_size": (True, 100)}, "whole pixels"),
        ({"render_size": 100}, "whole pixels"),
        ({"render_camera": 3}, "render_camera must be one of"),
        ({"labels": 5}, "labels must be 'rules'"),
    ],
)
def test_kitchen_arguments_are_checked_with_the_packages_error(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        gym.make(KITCHEN, **kwargs)


def test_low_level_max_speed_is_checked():
    for bad in ("fast", True, float("nan"), 2.0):
        with pytest.raises(ConfigError, match="max_speed"):
            gym.make(LOW, max_speed=bad)


def test_cooking_as_a_dict_builds_the_params():
    env = gym.make(KITCHEN, cooking={"melt_time": 3.0})
    assert env.unwrapped.config.cooking == CookingParams(melt_time=3.0)


@pytest.mark.parametrize("env_id", sorted(ENVS))
def test_one_rule_for_reset_options(env_id):
    env = gym.make(env_id)
    env.reset(seed=0, options=None)
    env.reset(seed=0, options={})
    with pytest.raises(ConfigError, match="reset takes no options"):
        env.reset(seed=0, options={"layout": 1})


def _place(env, name: str, xyz) -> None:
    adr = getattr(env.sim.ids, f"{name}_qpos")
    env.data.qpos[adr : adr + 3] = xyz
    env.data.qvel[:] = 0.0
    env.sim.forward()


def test_an_object_off_the_counter_ends_the_episode_as_a_failure():
    env = gym.make(LOW)
    env.reset(seed=1)
    u = env.unwrapped
    _place(u, "meatball", (1.2, 0.0, 0.3))  # beyond the counter's edge, below its top: on the way down
    obs, r, term, trunc, info = env.step(np.zeros(4, np.float32))
    assert term and not trunc and r == 0.0
    assert info["objects_off_counter"] == ["meatball"] and info["failure"] and "physics_error" not in info


def test_an_object_sent_out_of_the_room_is_a_physics_error():
    env = gym.make(LOW)
    env.reset(seed=1)
    u = env.unwrapped
    dof = u.model.jnt_dofadr[u.model.body_jntadr[u.sim.ids.butter_body]]
    u.data.qvel[dof + 2] = 300.0  # [m/s] up: what a deep interpenetration does, 12 m in one step
    obs, r, term, trunc, info = env.step(np.zeros(4, np.float32))
    assert term and "butter left the room" in info["physics_error"]
    assert all(np.isfinite(v).all() for v in obs.values())


def test_a_normal_step_reports_no_object_off_the_counter():
    env = gym.make(KITCHEN)
    _, info = env.reset(seed=0)
    assert info["objects_off_counter"] == []
    *_, info = env.step(0)
    assert info["objects_off_counter"] == [] and not info["failure"]
