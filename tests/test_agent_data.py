"""The transition file format and the generic collector."""

import json

import gymnasium as gym
import numpy as np
import pytest

from elden_kitchen.agent.collect import collect, flatten_obs
from elden_kitchen.agent.data import TransitionDataset
from elden_kitchen.agent.errors import AgentConfigError, DatasetError
from elden_kitchen.agent.synthetic import SyntheticConfig, SyntheticPushEnv, make_synthetic_dataset


@pytest.fixture(scope="module")
def data():
    return make_synthetic_dataset(1000, seed=3)


def test_save_load_round_trip_is_exact_and_atomic(data, tmp_path):
    path = data.save(tmp_path / "d")
    assert path.name == "d.npz" and [p.name for p in tmp_path.iterdir()] == ["d.npz"]
    back = TransitionDataset.load(path)
    for k in ("obs", "action", "next_obs", "deps", "episode"):
        assert np.array_equal(getattr(back, k), getattr(data, k)), k
    assert back.spec == data.spec and back.meta["format_version"] == 1
    assert back.meta["env_id"] == "synthetic" and back.meta["random_fraction"] == 0.2
    assert back.action.dtype == np.int64 and back.deps.dtype == np.bool_
    data.subset(np.arange(10)).save(path)  # overwrite in place
    assert len(TransitionDataset.load(path)) == 10


def test_load_rejects_broken_files_with_clear_messages(data, tmp_path):
    with pytest.raises(DatasetError, match="no dataset file"):
        TransitionDataset.load(tmp_path / "missing.npz")
    np.savez(tmp_path / "partial.npz", obs=data.obs)
    with pytest.raises(DatasetError, match="missing keys \\['action'"):
        TransitionDataset.load(tmp_path / "partial.npz")
    (tmp_path / "junk.npz").write_bytes(b"junk")
    with pytest.raises(DatasetError, match=r"not a readable \.npz"):
        TransitionDataset.load(tmp_path / "junk.npz")
    fields = dict(
        obs=data.obs,
        action=data.action,
        next_obs=data.next_obs,
        deps=data.deps[:, :, :4],
        episode=data.episode,
        spec=np.array(json.dumps(data.spec_dict)),
        meta=np.array("{}"),
    )
    np.savez(tmp_path / "bad.npz", **fields)
    with pytest.raises(DatasetError, match=r"bad\.npz: deps must be bool with shape \(T, N, N\+1\)"):
        TransitionDataset.load(tmp_path / "bad.npz")


def test_validation_catches_inconsistent_arrays(data):
    obs = data.obs.copy()
    obs[0, 6] = 5  # light.on has 2 classes
    with pytest.raises(DatasetError, match=r"light\.on must hold class indices in \[0, 2\)"):
        TransitionDataset.from_arrays(
            data.spec_dict, obs, data.action, data.next_obs, data.deps, data.episode
        )
    deps = data.deps.copy()
    deps[0, 1, 1] = True
    with pytest.raises(DatasetError, match="self edges for factor 'box'"):
        TransitionDataset.from_arrays(
            data.spec_dict, data.obs, data.action, data.next_obs, deps, data.episode
        )
    obs = data.obs.copy()
    obs[3, 0] = np.nan
    with pytest.raises(DatasetError, match="obs has non-finite values in 1 transitions"):
        TransitionDataset.from_arrays(
            data.spec_dict, obs, data.action, data.next_obs, data.deps, data.episode
        )
    with pytest.raises(DatasetError, match="discrete actions must lie in \\[0, 6\\)"):
        TransitionDataset.from_arrays(
            data.spec_dict, data.obs, data.action + 6, data.next_obs, data.deps, data.episode
        )


def test_split_is_by_episode_and_seeded(data):
    tr, va, te = data.split((0.8, 0.1, 0.1), seed=0)
    sets = [set(np.unique(p.episode)) for p in (tr, va, te)]
    assert all(sets[i].isdisjoint(sets[j]) for i in range(3) for j in range(i + 1, 3))
    assert len(tr) + len(va) + len(te) == len(data)
    assert (len(sets[0]), len(sets[1]), len(sets[2])) == (16, 2, 2)
    again = data.split((0.8, 0.1, 0.1), seed=0)
    assert np.array_equal(again[2].obs, te.obs)
    assert not np.array_equal(data.split((0.8, 0.1, 0.1), seed=1)[2].episode, te.episode)
    with pytest.raises(DatasetError, match="fractions must be > 0 and sum to 1"):
        data.split((0.5, 0.6))
    with pytest.raises(DatasetError, match="cannot split 1 episodes into 3 parts"):
        data.subset(data.episode == 0).split()


def test_concat_joins_splits_back_with_their_episodes_kept_apart(data):
    tr, va, te = data.split((0.8, 0.1, 0.1), seed=0)
    joined = TransitionDataset.concat([te, tr])
    assert len(joined) == len(te) + len(tr)
    assert joined.n_episodes == te.n_episodes + tr.n_episodes
    # episodes renumbered 0, 1, ... in order, each part's after the previous part's
    assert np.array_equal(np.unique(joined.episode), np.arange(joined.n_episodes))
    assert (np.diff(joined.episode) >= 0).all()
    assert set(joined.episode[: len(te)]) == set(range(te.n_episodes))
    # every transition kept with its own arrays, in order
    for name in ("obs", "action", "next_obs", "deps"):
        assert np.array_equal(getattr(joined, name), np.concatenate([getattr(te, name), getattr(tr, name)]))
    # an episode of a part stays one episode: the boundaries are where the parts had them
    for part, rows in ((te, slice(0, len(te))), (tr, slice(len(te), None))):
        starts = np.flatnonzero(np.diff(part.episode)) + 1
        assert np.array_equal(np.flatnonzero(np.diff(joined.episode[rows])) + 1, starts)
    assert joined.meta == te.meta
    assert TransitionDataset.concat([va], {"note": 1}).meta == {"note": 1}
    other = make_synthetic_dataset(50, seed=0, action="continuous")
    with pytest.raises(DatasetError, match="another factor spec"):
        TransitionDataset.concat([te, other])
    with pytest.raises(DatasetError, match="at least one"):
        TransitionDataset.concat([])


def test_collector_is_seeded_and_keeps_episode_boundaries(data):
    again = make_synthetic_dataset(1000, seed=3)
    assert np.array_equal(again.obs, data.obs) and np.array_equal(again.action, data.action)
    other = make_synthetic_dataset(1000, seed=4)
    assert not np.array_equal(other.obs, data.obs)
    same_ep = data.episode[1:] == data.episode[:-1]
    assert np.array_equal(data.next_obs[:-1][same_ep], data.obs[1:][same_ep])  # a chain within episodes
    assert data.n_episodes == 20 and np.bincount(data.episode).tolist() == [50] * 20
    # The last transition of an episode ends in that episode's true last state, not the next reset.
    last = np.flatnonzero(~same_ep)
    assert not np.allclose(data.next_obs[last], data.obs[last + 1])
    assert 0.1 < data.meta["random_actions"] / len(data) < 0.3


class _NoSpec(gym.Env):
    observation_space = gym.spaces.Box(-1, 1, (1,))
    action_space = gym.spaces.Discrete(2)


class _BadLabels(SyntheticPushEnv):
    def step(self, action):
        obs, r, term, trunc, info = super().step(action)
        info["local_dependencies"] = np.zeros((4, 4), bool)
        return obs, r, term, trunc, info


def test_collector_errors_say_what_is_missing():
    with pytest.raises(AgentConfigError, match="lacks factor_spec or make_scripted_policy"):
        collect(_NoSpec(), max_transitions=5, progress=False)
    with pytest.raises(DatasetError, match="must have shape \\(4, 5\\)"):
        collect(_BadLabels(), max_transitions=5, progress=False)
    with pytest.raises(AgentConfigError, match="random_fraction must lie in \\[0, 1\\]"):
        collect("synthetic", random_fraction=2.0, progress=False)
    with pytest.raises(AgentConfigError, match="cannot make env 'nope-v0'"):
        collect("nope-v0", progress=False)
    spec = SyntheticPushEnv().factor_spec
    with pytest.raises(DatasetError, match="lacks factor 'drifter'"):
        flatten_obs(spec, {"agent": [0, 0], "box": [0, 0], "light": [0, 0, 0]})


def test_continuous_actions_are_stored_as_vectors():
    d = collect(lambda: SyntheticPushEnv(SyntheticConfig(action="continuous")), 60, progress=False)
    assert d.action.shape == (60, 3) and d.action.dtype == np.float32
    assert d.spec.action_size == 3 and d.spec.action_n == 0


def test_atomic_writes_keep_the_old_file_when_a_write_fails(tmp_path):
    from elden_kitchen.agent.atomic import atomic_open, atomic_write_text

    path = tmp_path / "sub" / "f.txt"
    atomic_write_text(path, "old")
    with pytest.raises(RuntimeError, match="mid-write"), atomic_open(path) as f:
        f.write(b"new, half written")
        raise RuntimeError("mid-write")
    assert path.read_text() == "old"
    assert sorted(p.name for p in path.parent.iterdir()) == ["f.txt"]  # no temp file left behind
    atomic_write_text(path, "new")
    assert path.read_text() == "new"


def test_collect_counterfactual_merge_orders_chunks_and_names_the_factual_file(data, tmp_path):
    """benchmarks/collect_counterfactual.py's merge: chunks in numeric order (chunk10 after chunk2),
    episodes renumbered, and a merged re-runs file names its factual file, not the first chunk."""
    import importlib.util
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "collect_counterfactual.py"
    spec = importlib.util.spec_from_file_location("collect_counterfactual", script)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)

    out = tmp_path / "cf.npz"
    ks = [0, 2, 10]
    parts = [data.subset(np.flatnonzero(data.episode == e)) for e in np.unique(data.episode)[: len(ks)]]
    for k, part in zip(ks, parts):
        part.meta["seed"] = 100 + k
        part.save(tmp_path / f"cf.chunk{k}.npz")
        rerun = part.subset(np.arange(min(3, len(part))))
        rerun.meta.update(seed=100 + k, labels="none", reruns_of=str(tmp_path / f"cf.chunk{k}.npz"))
        rerun.save(tmp_path / f"cf.reruns.chunk{k}.npz")
    merged = mod.merge(out)
    assert len(merged) == sum(len(p) for p in parts)  # the re-runs' chunks are not factual chunks
    assert np.array_equal(merged.obs, np.concatenate([p.obs for p in parts]))
    assert merged.meta["seeds"] == [100, 102, 110] and merged.n_episodes == len(ks)
    reruns = mod.merge(tmp_path / "cf.reruns.npz", reruns_of=out)
    assert len(reruns) == sum(min(3, len(p)) for p in parts)
    back = TransitionDataset.load(tmp_path / "cf.reruns.npz")
    assert back.meta["reruns_of"] == "cf.npz" and back.meta["labels"] == "none"
