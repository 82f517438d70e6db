"""Prioritized replay: one sum-tree per (member, factor) samples proportionally to priority^alpha;
new data enters at the maximum; a rare event in one factor is replayed for that factor."""

import numpy as np
import pytest
import torch

from elden_kitchen.agent.errors import AgentConfigError
from elden_kitchen.agent.explore.replay import PrioritizedReplay, SumTrees


def test_sum_tree_sums_and_later_duplicates_win():
    t = SumTrees(1, 5)
    t.update(np.arange(5), [1.0, 2.0, 0.0, 3.0, 4.0])
    assert t.totals[0] == pytest.approx(10.0)
    t.update(np.array([[3, 3]]), np.array([[0.5, 1.0]]))  # the later duplicate wins
    assert t.totals[0] == pytest.approx(8.0)


def test_sum_tree_never_samples_a_zero_priority_slot():
    t = SumTrees(1, 7)
    t.update(np.arange(7), [0.0, 1.0, 0.0, 0.0, 2.0, 0.0, 0.0])
    draws = t.sample(20_000, np.random.default_rng(0))[0]
    assert set(np.unique(draws)) == {1, 4}
    assert np.mean(draws == 4) == pytest.approx(2 / 3, abs=0.01)


def test_replay_samples_proportionally_to_relative_loss_to_the_alpha():
    alpha = 0.5
    rb = PrioritizedReplay(
        obs_dim=2, action_shape=(), action_dtype=np.int64, capacity=4, n_members=2, alpha=alpha
    )
    rb.add(np.zeros((4, 2)), np.zeros(4, np.int64), np.zeros((4, 2)))
    loss = np.array([0.1, 0.2, 0.4, 3.3])  # raw NLLs: not squashed, so the largest still stands out
    rb.update(np.tile(np.arange(4), (2, 1, 1)), np.tile(loss, (2, 1, 1)))
    rel = loss / loss.mean()  # relative to the tree's running mean loss (first batch: its mean)
    np.testing.assert_allclose(rb.leaves(0, 0), rel**alpha)
    counts = np.zeros(4)
    for _ in range(2_000):
        idx = rb.sample(16)  # (members, factors, batch)
        assert idx.shape == (2, 1, 16)
        counts += np.bincount(idx[0, 0], minlength=4)
    want = rel**alpha / (rel**alpha).sum()
    np.testing.assert_allclose(counts / counts.sum(), want, atol=0.01)
    np.testing.assert_allclose(rb.probabilities(0, 0), want)


def test_a_rare_event_in_one_factor_is_singled_out_for_that_factors_network():
    """One transition of 1000 surprises factor 1 only (a thaw, a status change). Its tree draws it
    far above uniform; the other factors' trees are not distorted. The summed, squashed priority
    of one tree per member (1 - e^-sum NLL, before) gave it ~1/1000, as every other transition."""
    n = 1000
    rb = PrioritizedReplay(2, (), np.int64, capacity=n, n_members=3, n_factors=4, alpha=0.5)
    rng = np.random.default_rng(0)
    rb.add(rng.random((n, 2)), rng.integers(0, 3, n), rng.random((n, 2)))
    loss = rng.uniform(3.0, 6.0, size=(3, 4, n))  # typical per-factor NLLs of a young model
    loss[:, 1, 417] = 300.0  # the rare event, in factor 1 only
    rb.update(np.broadcast_to(np.arange(n), (3, 4, n)).copy(), loss)
    uniform = 1.0 / n
    for e in range(3):
        assert rb.probabilities(e, 1)[417] > 5 * uniform
        for j in (0, 2, 3):
            assert rb.probabilities(e, j)[417] < 2 * uniform
    draws = np.concatenate([rb.sample(32)[:, 1].ravel() for _ in range(200)])
    assert np.mean(draws == 417) > 5 * uniform
    before = (-np.expm1(-loss.sum(1))) ** 0.5  # the old priority: one tree per member, summed NLL
    assert before[0, 417] / before[0].sum() < 1.01 * uniform


def test_new_transitions_enter_at_the_maximum_priority_and_old_ones_are_overwritten():
    rb = PrioritizedReplay(1, (), np.int64, capacity=3, n_members=1, alpha=1.0, min_priority=0.05)
    rb.add(np.array([[0.0], [1.0]]), np.array([0, 1]), np.array([[0.0], [1.0]]))
    np.testing.assert_allclose(rb.leaves(0, 0)[[0, 1]], [1.0, 1.0])
    rb.update(np.array([[[0, 1]]]), np.array([[[0.0, 0.5]]]))  # loss 0 -> floor 0.05; mean 0.25
    np.testing.assert_allclose(rb.leaves(0, 0)[[0, 1]], [0.05, 2.0])
    rb.add(np.array([[2.0], [3.0]]), np.array([0, 1]), np.array([[2.0], [3.0]]))  # wraps onto slot 0
    assert len(rb) == 3 and rb.added == 4
    assert rb.obs[:, 0].tolist() == [3.0, 1.0, 2.0]
    np.testing.assert_allclose(rb.leaves(0, 0)[[0, 2]], [2.0, 2.0])  # the largest priority so far


def test_replay_state_round_trip_continues_identically():
    def make():
        return PrioritizedReplay(3, (), np.int64, capacity=50, n_members=2, alpha=0.5, seed=3, n_factors=3)

    rng = np.random.default_rng(0)
    a = make()
    a.add(rng.random((40, 3)), rng.integers(0, 4, 40), rng.random((40, 3)))
    a.update(a.sample(8), rng.random((2, 3, 8)))
    b = make()
    b.load_state_dict(a.state_dict())
    for _ in range(3):
        ia, ib = a.sample(8), b.sample(8)
        np.testing.assert_array_equal(ia, ib)
        loss = rng.random((2, 3, 8))
        a.update(ia, loss)
        b.update(ib, loss)
    np.testing.assert_array_equal(a.trees.tree, b.trees.tree)


def test_replay_rejects_bad_parameters_with_the_value():
    with pytest.raises(AgentConfigError, match=r"alpha must lie in \[0, 1\], got 2"):
        PrioritizedReplay(1, (), np.int64, capacity=4, n_members=1, alpha=2.0)
    with pytest.raises(AgentConfigError, match="empty"):
        PrioritizedReplay(1, (), np.int64, capacity=4, n_members=1).sample(2)
    rb = PrioritizedReplay(1, (), np.int64, capacity=4, n_members=2, n_factors=3)
    rb.add(np.zeros((4, 1)), np.zeros(4, np.int64), np.zeros((4, 1)))
    with pytest.raises(AgentConfigError, match=r"shaped \(members 2, factors 3, batch\)"):
        rb.update(np.zeros((2, 4), np.int64), np.zeros((2, 4)))


def test_sum_trees_update_and_sample_each_tree_on_its_own():
    t = SumTrees(3, 6)
    t.update(np.arange(6), np.array([[1.0], [2.0], [0.0]]) * np.ones(6))  # tree 2 all zero: fill below
    t.update(np.array([[0, 1], [2, 3], [4, 5]]), np.array([[5.0, 0.0], [2.0, 2.0], [1.0, 3.0]]))
    np.testing.assert_allclose(t.totals, [5.0 + 0.0 + 4.0, 12.0, 4.0])
    draws = t.sample(30_000, np.random.default_rng(0))
    assert draws.shape == (3, 30_000)
    assert set(np.unique(draws[2])) == {4, 5}  # zero-priority slots are never drawn
    assert np.mean(draws[2] == 5) == pytest.approx(0.75, abs=0.01)
    assert np.mean(draws[0] == 0) == pytest.approx(5 / 9, abs=0.01) and not (draws[0] == 1).any()


def _rare_event_learner(per_priority: str, n: int = 600, rare: int = 417):
    """An online learner on an all-categorical world (so it trains with mixup) where factor "b"
    follows a rule except at one transition, and factors "a", "c" follow theirs everywhere."""
    from elden_kitchen.agent.explore.config import TrainConfig
    from elden_kitchen.agent.explore.learner import DynamicsLearner

    def cat(name, k):
        return {"name": name, "variables": [{"name": "v", "size": 1, "kind": "categorical", "n_classes": k}]}

    spec = {"factors": [cat("a", 4), cat("b", 3), cat("c", 2)], "action_n": 3}
    cfg = TrainConfig(
        env="none", method="elden", ensemble=2, dyn_width=16, dyn_batch=32, warmup_steps=n,
        pretrain_updates=0, mixup_alpha=0.1, per_priority=per_priority, seed=0, dyn_lr=3e-3,
    )  # fmt: skip
    learner = DynamicsLearner(spec, cfg)
    assert learner.model.config.mixup_alpha == 0.1  # all categorical: mixup is on
    rng = np.random.default_rng(0)
    obs = np.stack([rng.integers(0, 4, n), rng.integers(0, 3, n), rng.integers(0, 2, n)], 1).astype(
        np.float32
    )
    act = rng.integers(0, 3, n)
    nxt = obs.copy()
    nxt[:, 0] = (obs[:, 0] + act) % 4  # a moves by the action
    nxt[:, 2] = 1 - obs[:, 2]  # c flips
    nxt[rare, 1] = (obs[rare, 1] + 1) % 3  # b never changes, except here
    learner.add(obs, act, nxt)
    return learner


@pytest.mark.parametrize("per_priority", ["step", "after"])
def test_priorities_single_out_a_rare_transition_under_mixup(per_priority):
    """Priorities from the update's own forward on mixup'd batches (`per_priority="step"`, each
    sample's own targets at its anchored mixed input: no second forward) single out the one
    transition that breaks factor b's rule for b's trees, as the second forward's do ("after")."""
    torch.set_num_threads(1)
    learner = _rare_event_learner(per_priority)
    learner.update(120)
    n, rare = 600, 417
    for e in range(2):
        p_b = learner.replay.probabilities(e, 1)
        assert p_b[rare] > 5 / n  # b's network sees it far more often than uniform draws would
        assert (p_b > p_b[rare]).sum() <= 3  # among the few hardest for b of 600
        for j in (0, 2):  # the transition is ordinary for the other factors
            assert learner.replay.probabilities(e, j)[rare] < 3 / n


def test_priorities_from_the_update_forward_agree_with_a_second_forward():
    """The losses behind both priority schemes rank one batch's samples alike (per member and
    factor, Spearman's rho), and the training step's own losses need no second forward."""
    torch.set_num_threads(1)
    learner = _rare_event_learner("step")
    learner.update(60)
    m, method = learner.model, learner.method
    idx = learner.replay.sample(32)
    x, targets = learner.batch(idx)
    method.train()
    learner.trainer.step(x, targets)
    own = method.sample_nll.transpose(1, 2).numpy()  # (E, N, B): before the step, at mixed inputs
    with torch.no_grad():
        fresh = m.nll(m(x).raw, targets).transpose(1, 2).numpy()  # after the step, unmixed
    method.eval()

    def ranks(a):
        return np.argsort(np.argsort(a, -1), -1)

    ra, rb = ranks(own), ranks(fresh)
    rho = 1 - 6 * ((ra - rb) ** 2).sum(-1) / (32 * (32**2 - 1))
    assert np.median(rho) > 0.6, rho
