"""`labels="none"`: the kitchen envs without ground truth, for training runs that never read it.

The dependency tracker is the only thing that stops running: observations, rewards, episode ends and
every info entry but the labels are those of the default rule labels, bit for bit."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest

import elden_kitchen  # noqa: F401
from elden_kitchen.errors import ConfigError

KITCHEN, LOW = "elden_kitchen/Kitchen-v0", "elden_kitchen/KitchenLowLevel-v0"


def _episode(env_id: str, labels: str, steps: int, seed: int) -> list[tuple]:
    env = gym.make(env_id, labels=labels)
    env.action_space.seed(seed)
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, False, False, info)]
    for _ in range(steps):
        a = int(rng.integers(9)) if env_id == KITCHEN else env.action_space.sample()
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, r, term, trunc, info))
        if term or trunc:
            obs, info = env.reset()
            out.append((obs, 0.0, False, False, info))
    env.close()
    return out


@pytest.mark.parametrize("env_id, steps", [(KITCHEN, 12), (LOW, 40)])
def test_without_labels_the_trajectory_and_info_are_the_rule_labelled_ones(env_id, steps):
    ruled, bare = _episode(env_id, "rules", steps, 4), _episode(env_id, "none", steps, 4)
    assert len(ruled) == len(bare)
    edges = 0
    for (o1, r1, te1, tr1, i1), (o2, r2, te2, tr2, i2) in zip(ruled, bare):
        assert o1.keys() == o2.keys() and all(np.array_equal(o1[k], o2[k]) for k in o1)
        assert (r1, te1, tr1) == (r2, te2, tr2)
        assert "local_dependencies" in i1 and "local_dependencies" not in i2
        edges += int(np.asarray(i1["local_dependencies"]).sum())
        rest = {k: v for k, v in i1.items() if k != "local_dependencies"}
        assert rest.keys() == i2.keys()
        for k, v in rest.items():
            assert str(v) == str(i2[k]), k  # nested dicts / lists / floats, compared exactly
    assert edges > 0  # the rule-labelled run did label something: the comparison is not vacuous


def test_without_labels_the_tracker_is_not_registered_and_a_copy_stays_without():
    env = gym.make(KITCHEN, labels="none").unwrapped
    assert env._tracker is None
    assert all(getattr(cb, "__self__", None) is None or cb.__self__ is env for cb in env.sim.step_callbacks)
    env.reset(seed=1)
    env.step(0)
    copy = pickle.loads(pickle.dumps(env))
    assert copy.config.labels == "none" and copy._tracker is None
    _, _, _, _, info = copy.step(1)
    assert "local_dependencies" not in info


def test_variable_level_needs_labels_and_says_so():
    with pytest.raises(
        ConfigError, match=r"variable_level=True refines the dependency labels.*labels=.rules."
    ):
        gym.make(KITCHEN, labels="none", variable_level=True)


def test_a_detection_dataset_refuses_an_env_without_labels_in_one_line():
    from elden_kitchen.agent.collect import collect
    from elden_kitchen.agent.errors import DatasetError

    with pytest.raises(DatasetError, match=r"no info\['local_dependencies'\].*labels='none'.*collect with"):
        collect(KITCHEN, max_transitions=2, progress=False, env_kwargs={"labels": "none"})
