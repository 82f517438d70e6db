"""Env worker processes (`WorkerVecEnv`): the same transitions as in-process envs, snapshots that
continue mid-episode, errors that name the worker's traceback, and `train --workers`."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import elden_kitchen  # noqa: F401
from elden_kitchen.agent.collect import make_env
from elden_kitchen.agent.explore.config import TrainConfig
from elden_kitchen.agent.explore.env_worker import THREAD_VARS, one_thread
from elden_kitchen.agent.explore.train import make_venv
from elden_kitchen.agent.explore.vec_env import WorkerVecEnv
from elden_kitchen.commands.train import Config
from elden_kitchen.errors import ConfigError

THAWING = "elden_kitchen/Thawing-v0"  # 20-step episodes: the auto-reset path is taken
KITCHEN = "elden_kitchen/Kitchen-v0"


PRELOAD = ("elden_kitchen", "stable_baselines3.common.monitor")  # one import for all the workers


def _factory(env_id: str):
    def make():
        return Monitor(make_env(env_id))

    return make


def _run(venv, actions) -> list:
    out = []
    for a in actions:
        obs, rew, done, infos = venv.step(a)
        deps = [i["local_dependencies"] for i in infos]
        term = [i.get("terminal_observation") for i in infos]
        out.append((obs, rew, done, deps, term, [i.get("episode") for i in infos]))
    return out


def _same(a: list, b: list) -> bool:
    for (o1, r1, d1, dep1, t1, e1), (o2, r2, d2, dep2, t2, e2) in zip(a, b, strict=True):
        if not all(np.array_equal(o1[k], o2[k]) for k in o1):
            return False
        if not (np.array_equal(r1, r2) and np.array_equal(d1, d2)):
            return False
        if not all(np.array_equal(x, y) for x, y in zip(dep1, dep2, strict=True)):
            return False
        for x, y in zip(t1, t2, strict=True):
            if (x is None) != (y is None) or (
                x is not None and not all(np.array_equal(x[k], y[k]) for k in x)
            ):
                return False
        if [None if e is None else (e["r"], e["l"]) for e in e1] != [
            None if e is None else (e["r"], e["l"]) for e in e2
        ]:
            return False
    return True


@pytest.mark.parametrize("workers", [2, 3])
def test_workers_give_the_transitions_of_in_process_envs(workers):
    n = 5
    rng = np.random.default_rng(0)
    actions = [rng.integers(0, 4, size=n) for _ in range(45)]  # past two episode ends
    ref = DummyVecEnv([_factory(THAWING)] * n)
    ref.seed(7)
    ref.reset()
    venv = WorkerVecEnv([_factory(THAWING)] * n, workers=workers, preload=PRELOAD)
    try:
        assert venv.workers == workers and sum(len(g) for g in venv.groups) == n
        venv.seed(7)
        venv.reset()
        expected, got = _run(ref, actions), _run(venv, actions)
        assert any(d.any() for _, _, d, *_ in got)  # episodes ended and were reset
        assert _same(got, expected)
        assert venv.get_attr("spec", indices=[4])[0].id == THAWING
        assert venv.env_method("has_wrapper_attr", "factor_spec") == [True] * n
        assert venv.env_is_wrapped(Monitor) == [True] * n
    finally:
        venv.close()
        ref.close()


def test_a_snapshot_continues_every_episode_where_it_stopped():
    rng = np.random.default_rng(1)
    actions = [rng.integers(0, 9, size=3) for _ in range(6)]
    venv = WorkerVecEnv([_factory(KITCHEN)] * 3, workers=2, preload=PRELOAD)
    try:
        venv.seed(3)
        venv.reset()
        _run(venv, actions[:3])
        blob = venv.snapshot()
        expected = _run(venv, actions[3:])
    finally:
        venv.close()
    # Restored in worker processes and in this process: the same continuation either way.
    workers = WorkerVecEnv([_factory(KITCHEN)] * 3, workers=2, preload=PRELOAD)
    workers.restore(pickle.loads(blob))
    dummy = DummyVecEnv([_factory(KITCHEN)] * 3)
    dummy.envs = pickle.loads(blob)
    for restored in (workers, dummy):
        try:
            assert _same(_run(restored, actions[3:]), expected)
        finally:
            restored.close()


def test_a_worker_error_carries_the_workers_traceback():
    venv = WorkerVecEnv([_factory(THAWING)] * 2, workers=2, preload=PRELOAD)
    try:
        with pytest.raises(RuntimeError, match=r"env worker failed(.|\n)*no_such_attribute"):
            venv.get_attr("no_such_attribute", indices=[1])
        venv.reset()  # the worker serves on after an error
    finally:
        venv.close()


def test_bad_worker_counts_are_rejected_and_capped_at_the_env_count():
    with pytest.raises(Exception, match="workers must be a whole number >= 1"):
        WorkerVecEnv([_factory(THAWING)], workers=0)
    venv = WorkerVecEnv([_factory(THAWING)] * 2, workers=8, preload=PRELOAD)
    try:
        assert venv.workers == 2
    finally:
        venv.close()


def test_one_thread_caps_the_numeric_libraries(monkeypatch):
    for var in THREAD_VARS:
        monkeypatch.delenv(var, raising=False)
    one_thread()
    import os

    assert all(os.environ[var] == "1" for var in THREAD_VARS)


def test_train_uses_workers_for_the_kitchen_by_default(monkeypatch):
    monkeypatch.setattr("elden_kitchen.agent.explore.vec_env.default_workers", lambda: 2)
    assert Config(env=KITCHEN).workers == 2
    assert Config(env="elden_kitchen/KitchenLowLevel-v0").workers == 2
    assert Config(env=THAWING).workers == 1  # microsecond steps: a pipe round trip costs more
    assert Config(env=THAWING, workers=3).workers == 3
    with pytest.raises(ConfigError, match="workers must be an integer >= 1"):
        Config(env=THAWING, workers=-1)
    # The number of workers may change when a run is resumed: the transitions do not depend on it.
    assert TrainConfig(env=KITCHEN, workers=2).differences(TrainConfig(env=KITCHEN, workers=1)) == {}


def test_make_venv_builds_worker_processes_and_checks_the_factor_spec():
    venv = make_venv(TrainConfig(env=THAWING, n_envs=2, workers=2, batch_size=16), ("elden_kitchen",))
    try:
        assert isinstance(venv, WorkerVecEnv) and venv.num_envs == 2
    finally:
        venv.close()


def test_a_resumed_kitchen_run_with_workers_continues_its_episodes(tmp_path):
    from elden_kitchen.agent.explore.runlog import TIMING_COLUMNS, read_csv
    from elden_kitchen.agent.explore.train import train

    base = TrainConfig(
        env=KITCHEN, method="none", n_envs=2, workers=2, n_steps=8, batch_size=8, n_epochs=1,
        checkpoint_every=16, progress=False,
    )  # fmt: skip
    ref = train(base.replace(steps=32, out=str(tmp_path / "ref")), ("elden_kitchen",))
    part = base.replace(steps=16, out=str(tmp_path / "cut"))
    train(part, ("elden_kitchen",))
    # Resumed with another number of workers: the transitions do not depend on it.
    resumed = train(part.replace(steps=32, resume=True, workers=1), ("elden_kitchen",))
    assert resumed.resumed_from == 16 and ref.steps == resumed.steps == 32

    def rows(run: str) -> list[dict]:
        return [
            {
                k: None if isinstance(v, float) and math.isnan(v) else v
                for k, v in r.items()
                if k not in TIMING_COLUMNS
            }
            for r in read_csv(tmp_path / run / "progress.csv")
        ]

    # Mid-episode (Kitchen episodes last 100 skills): a seeded reset would have changed the rollouts.
    assert rows("cut") == rows("ref")
