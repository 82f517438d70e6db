"""The Kitchen task ladder: nested goals on one scene; the scripted policy solves every rung."""

import gymnasium as gym
import numpy as np
import pytest

import elden_kitchen  # noqa: F401  (registers the envs)
from elden_kitchen.errors import ConfigError
from elden_kitchen.task import TASKS, Predicates, task_rung, task_success

ENV = "elden_kitchen/Kitchen-v0"


def preds(**true) -> Predicates:
    names = [
        "butter_in_pot", "pot_on_stove", "stove_on", "butter_melted", "meatball_in_pot",
        "meatball_cooked", "stove_off_after_cooking", "success", "failed",
    ]  # fmt: skip
    return Predicates(**{n: bool(true.get(n, False)) for n in names})


def test_an_unknown_task_names_every_valid_one():
    with pytest.raises(
        ConfigError, match="unknown task 'soup'; valid tasks, lowest rung first: butter_in_pot, "
    ):
        gym.make(ENV, task="soup")
    with pytest.raises(ConfigError, match=", ".join(TASKS)):
        task_rung("Full")


@pytest.mark.parametrize(
    ("state", "reached"),
    [
        ({}, 0),
        ({"butter_in_pot": True}, 1),
        ({"pot_on_stove": True}, 0),  # the pot on the stove without the butter is no rung
        ({"butter_in_pot": True, "pot_on_stove": True}, 2),
        ({"butter_in_pot": True, "stove_on": True}, 1),  # the stove on with the pot elsewhere
        ({"butter_in_pot": True, "pot_on_stove": True, "stove_on": True}, 3),
        ({"butter_melted": True}, 4),  # melted butter counts as in the pot, heated on the stove
        ({"butter_melted": True, "meatball_in_pot": True}, 5),
        ({"butter_melted": True, "meatball_cooked": True}, 4),  # cooked, then taken out of the pot
        ({"butter_melted": True, "meatball_in_pot": True, "meatball_cooked": True}, 6),
        (
            {
                "butter_melted": True,
                "meatball_in_pot": True,
                "meatball_cooked": True,
                "stove_off_after_cooking": True,
                "success": True,
            },
            7,
        ),
    ],
)
def test_rungs_are_nested_prefixes_of_the_stage_chain(state, reached):
    p = preds(**state)
    for k, task in enumerate(TASKS, start=1):
        assert task_success(p, task) == (k <= reached), task


def run_scripted(task: str, seed: int):
    env = gym.make(ENV, task=task)
    obs, _ = env.reset(seed=seed)
    policy = env.unwrapped.make_scripted_policy()
    policy.reset()
    steps, total, infos = 0, 0.0, []
    while True:
        obs, r, term, trunc, info = env.step(policy(obs))
        steps, total = steps + 1, total + r
        infos.append(info)
        if term or trunc:
            break
    env.close()
    return steps, total, term, infos


@pytest.mark.parametrize(
    "task",
    [t if i < 3 else pytest.param(t, marks=pytest.mark.slow) for i, t in enumerate(TASKS)],
)
def test_the_scripted_policy_solves_every_rung(task):
    steps, total, term, infos = run_scripted(task, seed=1)
    assert term and infos[-1]["success"] and total == 1.0
    assert not any(i["success"] for i in infos[:-1])  # paid once, on the step that reaches the goal
    assert steps <= 100


def test_a_lower_rung_is_the_same_episode_cut_short():
    """Same scene, actions, factors and ground truth: the butter_in_pot episode is the full task's
    episode up to the step its goal holds."""
    low, full = gym.make(ENV, task="butter_in_pot"), gym.make(ENV)
    assert low.observation_space == full.observation_space and low.action_space == full.action_space
    assert low.unwrapped.factor_spec.to_dict() == full.unwrapped.factor_spec.to_dict()
    (ol, _), (of, _) = low.reset(seed=2), full.reset(seed=2)
    policy = full.unwrapped.make_scripted_policy()
    policy.reset()
    for _ in range(30):
        a = policy(of)
        ol, rl, tl, _, il = low.step(a)
        of, rf, tf, _, inf = full.step(a)
        for k in ol:
            np.testing.assert_array_equal(ol[k], of[k])
        np.testing.assert_array_equal(il["local_dependencies"], inf["local_dependencies"])
        assert il["normalized_stage"] == inf["normalized_stage"]
        if tl:
            assert rl == 1.0 and il["stages"]["butter_in_pot"] and rf == 0.0 and not tf
            break
    else:
        pytest.fail("the butter never reached the pot in 30 scripted skills")
    low.close()
    full.close()
