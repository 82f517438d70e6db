"""Intrinsic rewards and the VecEnv wrapper: one finite value per env, exactly 0 for `none` and
during the warm-up, computed on the true last observation at episode ends."""

import numpy as np
import pytest
import torch

import elden_kitchen  # noqa: F401  (registers the envs)
from elden_kitchen.agent.explore.config import TrainConfig
from elden_kitchen.agent.explore.learner import CHANGE_FLOOR, INPUT_FLOOR, DynamicsLearner, dynamics_config
from elden_kitchen.agent.explore.rewards import DensityThreshold, RunningCentre, graph_reward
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
        assert r_int.shape == (cfg.n_envs,) and np.isfinite(r_int).all()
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


def _constant_bonus_rollout(bonus: float, centre: bool = True, steps: int = 40):
    """A Thawing rollout whose learner pays `bonus` on every transition, as the wrapper emits it."""
    cfg = tiny("elden", n_envs=4)
    raw = make_venv(cfg)
    learner = DynamicsLearner(raw.envs[0].unwrapped.factor_spec, cfg)
    learner.started = True  # pay from the first step; the model itself is never asked
    learner.reward = lambda obs, a, nxt: (np.full(len(obs), bonus), {})  # type: ignore[method-assign]
    venv = IntrinsicRewardVecEnv(raw, learner=learner, centre=centre)
    return rollout(venv, steps)


@pytest.mark.parametrize("bonus", [0.015, 0.06, 0.3])
def test_a_constant_intrinsic_reward_does_not_change_which_policy_is_optimal(bonus):
    """Success pays 1 and ends the episode; SB3 bootstraps time-outs, so never succeeding is worth
    the per-step reward forever, sum_k gamma^k r = r / (1 - gamma). With the rewards the wrapper
    emits, succeeding must stay worth more than never succeeding, whatever the (uninformative)
    bonus: it must not be a living bonus (science audit E3: PPO's success 0.29 -> 0.005 with 0.06)."""
    gamma = TrainConfig().gamma
    r_int = np.concatenate(
        [[i["r_int"] for i in infos] for _, _, _, infos, _, _ in _constant_bonus_rollout(bonus)]
    )
    stay = r_int.mean() / (1 - gamma)  # value of never succeeding, from the emitted rewards
    succeed = 1.0 + r_int.mean()  # the success step's reward, then nothing
    assert succeed > stay
    np.testing.assert_allclose(r_int, 0.0, atol=1e-12)  # a constant carries no information: centred to 0


def test_without_centring_the_same_bonus_makes_never_succeeding_the_better_choice():
    gamma = TrainConfig().gamma
    steps = _constant_bonus_rollout(0.06, centre=False)
    r_int = np.concatenate([[i["r_int"] for i in infos] for _, _, _, infos, _, _ in steps])
    assert r_int.mean() / (1 - gamma) > 1.0 + r_int.mean()  # the failure the centring removes


def test_running_centre_removes_the_mean_and_keeps_the_differences():
    c = RunningCentre(half_life=100)
    rng = np.random.default_rng(0)
    outs = [c(0.08 + 0.01 * rng.standard_normal(8)) for _ in range(200)]  # 1600 transitions
    late = np.concatenate(outs[100:])
    assert abs(late.mean()) < 2e-3  # the bonus's level is gone ...
    assert late.std() == pytest.approx(0.01, rel=0.2)  # ... its information stays
    # a rare, informative reward still stands out after centring
    out = c(np.r_[np.full(7, 0.08), 0.5])
    assert out[-1] > 0.3 and (out[:-1] < 0.01).all()
    d = RunningCentre(half_life=100)
    d.load_state_dict(c.state_dict())
    x = rng.random(8)
    np.testing.assert_array_equal(c(x), d(x))


def test_batching_does_not_change_the_running_centre():
    r = np.random.default_rng(1).random(800)
    one, many = RunningCentre(half_life=300), RunningCentre(half_life=300)
    one(r[:8])
    many(r[:8])
    one(r[8:])  # one rollout-sized batch ...
    for s in range(8, 800, 8):  # ... or 99 step-sized ones: the same weights per transition
        many(r[s : s + 8])
    assert one.mean == pytest.approx(many.mean, rel=0.05)


def test_density_threshold_follows_a_drifting_score_scale():
    """The score's scale drifts ~25x while the model trains (audit §1 row 4): the rule keeps the
    graph's density near its target; a threshold fixed at the start does not."""
    rng = np.random.default_rng(0)
    t = DensityThreshold(target=0.1, half_life=200)

    def batch(scale: float) -> torch.Tensor:
        return torch.as_tensor(scale * rng.lognormal(0.0, 1.5, size=(8, 5, 4, 5)))

    def density(scores: torch.Tensor, eps: float) -> float:
        off = ~torch.eye(4, 5, dtype=torch.bool)
        return float((scores[:, :, off] >= eps).double().mean())

    for _ in range(50):
        t.update(batch(0.2))
    first = t.epsilon
    assert density(batch(0.2), first) == pytest.approx(0.1, abs=0.03)
    for _ in range(300):  # 2400 transitions: 12 half-lives
        t.update(batch(5.0))
    late = batch(5.0)
    assert density(late, t.epsilon) == pytest.approx(0.1, abs=0.03)
    assert density(late, first) > 0.6  # the fixed threshold's graph would be dense
    assert t.epsilon / first == pytest.approx(25.0, rel=0.3)


def test_the_state_parents_reward_ignores_the_action_column():
    """reward_parents="state": members that disagree only on which children the action moves earn
    nothing, and the density threshold keeps its share among the state parents alone; "all" (the
    original) pays for that disagreement."""
    gen = torch.Generator().manual_seed(0)
    b, e, n = 64, 5, 4
    scores = torch.rand(b, e, n, n + 1, generator=gen) * 0.1
    scores[:, :, :, :n] = scores[:, :1, :, :n]  # every member gives the same state-parent scores
    scores[:, :, 1, 0] = 5.0  # one true edge, all members agree
    scores[:, :, :, n] = torch.rand(b, e, n, generator=gen) * 10  # the action column: noisy, large
    gate = torch.ones(b, n, dtype=torch.bool)
    r_all, _ = graph_reward(scores, gate, DensityThreshold(0.1))
    r_state, stats = graph_reward(scores, gate, DensityThreshold(0.1), parents="state")
    assert r_all.mean() > 0.05
    assert np.all(r_state == 0.0)
    assert stats["graph_density"] == pytest.approx(0.1, abs=0.02)  # among the 12 state-parent entries
    with pytest.raises(ValueError, match="parents"):
        graph_reward(scores, gate, 0.5, parents="actions")
    with pytest.raises(Exception, match="reward_parents"):
        TrainConfig(env="x", method="elden", reward_parents="none")  # type: ignore[arg-type]


def test_elden_graph_keeps_its_target_density_without_ground_truth():
    """The online graph on Thawing at the default rule stays near target_density (the fixed 0.05
    gave 0.38-0.86 against a true density of 0.045). The rule never sees `local_dependencies`."""
    torch.set_num_threads(1)
    cfg = tiny("elden", n_envs=8, warmup_steps=160, pretrain_updates=60, dyn_width=16)
    raw = make_venv(cfg)
    learner = DynamicsLearner(raw.envs[0].unwrapped.factor_spec, cfg)
    venv = IntrinsicRewardVecEnv(raw, learner=learner)
    for _ in rollout(venv, 60):
        if learner.started:
            learner.update(1)
    stats = venv.pop_step_stats()
    assert stats["graph_density"] == pytest.approx(cfg.target_density, rel=0.5)
    assert learner.epsilon == stats["epsilon"] or learner.epsilon > 0


def test_exploration_graph_scores_categorical_outputs_on_probabilities():
    """log p of classes the model rules out gave spurious scores of ~5 against 0.03-0.16 for true
    edges (audit §2.2); the exploration graph differentiates p."""
    spec = SpecView.of(make_venv(tiny("elden")).envs[0].unwrapped.factor_spec)
    assert dynamics_config(spec, tiny("elden"), 10).categorical_output == "prob"
    assert (
        dynamics_config(spec, tiny("elden", categorical_output="log_prob"), 10).categorical_output
        == "log_prob"
    )


def test_each_factor_network_trains_on_its_own_prioritized_batch():
    """Channel j of member e gets tree (e, j)'s batch as its input, and factor j's targets from it."""
    torch.set_num_threads(1)
    cfg = tiny("elden", warmup_steps=30, pretrain_updates=0)
    raw = make_venv(cfg)
    learner = DynamicsLearner(raw.envs[0].unwrapped.factor_spec, cfg)
    venv = IntrinsicRewardVecEnv(raw, learner=learner)
    rollout(venv, 12)
    m, rb = learner.model, learner.replay
    e, n, b = cfg.ensemble, learner.spec.n_factors, 5
    idx = np.random.default_rng(0).integers(0, len(rb), (e, n, b))
    x, tg = learner.batch(idx)
    assert x.shape[:3] == (e, b, n)
    lay = m.layout
    for ei in range(e):
        for j in range(n):
            sel = idx[ei, j]
            own_x = m.encode(rb.obs[sel], rb.action[sel])
            torch.testing.assert_close(x[ei, :, j], own_x)
            own = m.targets(rb.obs[sel], rb.next_obs[sel])
            sl = slice(j * lay.o_max, (j + 1) * lay.o_max)
            torch.testing.assert_close(tg.cont[ei, :, sl], own.cont[:, sl])
            for g in np.flatnonzero(lay.out_cat_factor == j):
                torch.testing.assert_close(tg.cat[ei, :, g], own.cat[:, g])
    learner.update(2)  # the trainer takes per-channel batches (penalty and mixup included)
    assert learner.updates == 2 and learner.skipped == 0


def test_the_reward_gate_reads_the_score_forward_and_equals_a_forward_of_its_own():
    """ELDEN's reward takes its uncertainty gate from the outputs of the forward its graph score
    differentiates (no second forward): the same predictions, so the same gate and reward."""
    from elden_kitchen.agent.explore.rewards import elden_reward, uncertain_factors
    from elden_kitchen.agent.graph import scores_and_outputs
    from elden_kitchen.agent.synthetic import random_transitions

    torch.set_num_threads(1)
    cfg = tiny("elden", warmup_steps=64, pretrain_updates=20)
    raw_venv = make_venv(cfg)
    spec = SpecView.of(raw_venv.envs[0].unwrapped.factor_spec)
    learner = DynamicsLearner(spec, cfg)
    obs, act, nxt = random_transitions(spec, 64, noise=0.05, seed=0)
    learner.add(obs, act, nxt)
    m = learner.model
    scores, raw = scores_and_outputs(m, obs, act)
    assert raw is not None and raw.shape == (cfg.ensemble, 64, spec.n_factors, m.layout.o_max)
    torch.testing.assert_close(m.prediction_from_raw(obs, raw), m.predict(obs, act), rtol=0, atol=0)
    gate = uncertain_factors(m, spec, obs, act)
    assert torch.equal(uncertain_factors(m, spec, obs, act, raw), gate)
    assert 0 < gate.float().mean() < 1 or bool(gate.all())  # a real gate, computed either way
    r, _ = elden_reward(m, obs, act, 0.05)
    assert np.isfinite(r).all() and r.shape == (64,)
