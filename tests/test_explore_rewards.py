"""Intrinsic rewards and the VecEnv wrapper: one finite value per env, exactly 0 for `none` and
during the warm-up, computed on the true last observation at episode ends."""

import numpy as np
import pytest
import torch

import elden_kitchen  # noqa: F401  (registers the envs)
from elden_kitchen.agent.explore.config import TrainConfig
from elden_kitchen.agent.explore.learner import CHANGE_FLOOR, INPUT_FLOOR, DynamicsLearner
from elden_kitchen.agent.explore.train import make_venv
from elden_kitchen.agent.explore.vec_env import IntrinsicRewardVecEnv, PolicyObservation
from elden_kitchen.agent.spec import SpecView

THAWING = "elden_kitchen/Thawing-v0"


def tiny(method: str, **kw) -> TrainConfig:
    base = dict(env=THAWING, method=method, n_envs=3, n_steps=8, batch_size=8, warmup_steps=24,
                pretrain_updates=3, dyn_width=8, ensemble=3, steps=96, progress=False)  # fmt: skip
    base.update(kw)
    return TrainConfig(**base)


def rollout(venv: IntrinsicRewardVecEnv, steps: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    venv.seed(seed)
    venv.reset()
    out = []
    for _ in range(steps):
        a = rng.integers(0, venv.action_space.n, venv.num_envs)
        venv.step_async(a)
        obs, rew, dones, infos = venv.step_wait()
        out.append((obs, rew, dones, infos, venv.last_transition, venv._last_flat.copy()))
        if venv.learner is not None:
            venv.learner.add(*venv.last_transition)
    return out


@pytest.mark.parametrize("method", ["elden", "curiosity", "disagreement", "cai"])
def test_intrinsic_reward_is_finite_one_per_env_and_zero_during_warmup(method):
    torch.set_num_threads(1)
    cfg = tiny(method)
    raw = make_venv(cfg)
    learner = DynamicsLearner(raw.envs[0].unwrapped.factor_spec, cfg)
    venv = IntrinsicRewardVecEnv(raw, learner=learner, coef=2.0)
    steps = rollout(venv, 12)  # 36 transitions: the model starts at 24
    started_at = None
    for t, (_, rew, _, infos, _, _) in enumerate(steps):
        r_int = np.array([i["r_int"] for i in infos])
        r_ext = np.array([i["r_ext"] for i in infos])
        assert r_int.shape == (cfg.n_envs,) and np.isfinite(r_int).all() and (r_int >= 0).all()
        np.testing.assert_allclose(rew, r_ext + r_int, rtol=1e-6)
        if (t + 1) * cfg.n_envs <= cfg.warmup_steps:
            assert (r_int == 0).all()
        elif started_at is None:
            started_at = t
    assert learner.started and learner.updates == cfg.pretrain_updates
    raw_r, stats = learner.reward(*venv.last_transition)
    assert raw_r.shape == (cfg.n_envs,) and np.isfinite(raw_r).all()
    if method == "elden":
        e = cfg.ensemble  # the unbiased variance of e binary votes is at most k(e-k)/(e(e-1))
        assert (raw_r <= max(k * (e - k) for k in range(e + 1)) / (e * (e - 1)) + 1e-9).all()
        assert 0.0 <= stats["graph_density"] <= 1.0
    if method == "curiosity":
        assert (raw_r < 1).all()


def test_method_none_adds_exactly_zero():
    cfg = tiny("none")
    venv = IntrinsicRewardVecEnv(make_venv(cfg), learner=None)
    for _, rew, _, infos, _, _ in rollout(venv, 30):
        assert all(i["r_int"] == 0.0 for i in infos)
        np.testing.assert_array_equal(rew, np.array([i["r_ext"] for i in infos], np.float32))


def test_done_transitions_use_the_true_last_observation():
    cfg = tiny("none")
    venv = IntrinsicRewardVecEnv(make_venv(cfg), learner=None, onehot=False)
    dones_seen = 0
    for obs, _, dones, infos, (_, _, s_next), last_flat in rollout(venv, 45):  # Thawing truncates at 20 steps
        for i in np.flatnonzero(dones):
            dones_seen += 1
            term = venv.encoder.flat({k: v[None] for k, v in infos[i]["terminal_observation"].items()})[0]
            reset = venv.encoder.flat({k: v[i : i + 1] for k, v in obs.items()})[0]
            np.testing.assert_array_equal(s_next[i], term)
            assert not np.array_equal(term, reset)  # the returned obs is already the next episode's
            np.testing.assert_array_equal(last_flat[i], reset)  # ... and starts the next transition
            assert infos[i]["exploration_episode"]["length"] == 20
    assert dones_seen >= cfg.n_envs
    assert len(venv.pop_completed()) == dones_seen


def test_policy_observation_one_hot_encodes_categorical_variables():
    spec = SpecView.from_dict({
        "factors": [{"name": "a", "variables": [{"name": "x", "size": 2, "kind": "continuous"},
                                                {"name": "c", "size": 1, "kind": "categorical", "n_classes": 3}]}],
        "action_n": 2,
    })  # fmt: skip
    enc = PolicyObservation(spec, onehot=True)
    assert enc.space["a"].shape == (5,)
    out = enc({"a": np.array([[0.5, -1.0, 2.0], [1.5, 2.0, 0.0]], np.float32)})["a"]
    np.testing.assert_array_equal(out, [[0.5, -1.0, 0, 0, 1], [1.5, 2.0, 1, 0, 0]])


def test_scales_of_bounded_variables_are_floored_by_their_range():
    spec = {
        "factors": [
            {"name": "a", "variables": [{"name": "melt", "size": 1, "kind": "continuous", "low": 0.0, "high": 2.0}]},
            {"name": "b", "variables": [{"name": "pos", "size": 1, "kind": "continuous", "low": -5.0, "high": 5.0}]},
            {"name": "c", "variables": [{"name": "free", "size": 1, "kind": "continuous", "low": None, "high": None}]},
        ],
        "action_n": 2,
    }  # fmt: skip
    cfg = tiny("curiosity", warmup_steps=40)
    learner = DynamicsLearner(spec, cfg)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(40, 3))
    obs[:, 0] = 0.0  # melt sits at 0 in the warm-up
    step = np.stack([np.zeros(40), rng.normal(scale=1.0, size=40), rng.normal(scale=0.1, size=40)], 1)
    learner.add(obs, rng.integers(0, 2, 40), obs + step)  # melt never changes
    assert learner.started
    d_std = learner.model.d_std.numpy()
    assert d_std[0] == pytest.approx(CHANGE_FLOOR * 2.0)  # from its range, not the 1e-6 of no change
    assert d_std[1] == pytest.approx(step[:, 1].std(), rel=1e-4)  # the data's scale is above the floor
    assert d_std[2] == pytest.approx(step[:, 2].std(), rel=1e-4)  # unbounded: the data's scale
    in_std = learner.model.in_std.numpy()
    assert in_std[0] == pytest.approx(INPUT_FLOOR * 2.0)
    assert in_std[2] == pytest.approx(obs[:, 2].std(), rel=1e-4)
