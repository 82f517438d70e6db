"""Prioritized replay: the sum-tree samples proportionally to priority^alpha; new data enters at max."""

import numpy as np
import pytest

from elden_kitchen.agent.errors import AgentConfigError
from elden_kitchen.agent.explore.replay import PrioritizedReplay, SumTree


def test_sum_tree_sums_and_finds_by_cumulative_mass():
    t = SumTree(5)
    t.update([0, 1, 2, 3, 4], [1.0, 2.0, 0.0, 3.0, 4.0])
    assert t.total == pytest.approx(10.0)
    # intervals: [0,1) -> 0, [1,3) -> 1, slot 2 empty, [3,6) -> 3, [6,10) -> 4
    assert t.find(np.array([0.0, 0.99, 1.0, 2.99, 3.0, 5.99, 6.0, 9.99])).tolist() == [0, 0, 1, 1, 3, 3, 4, 4]
    t.update([3, 3], [0.5, 1.0])  # the later duplicate wins
    assert t.total == pytest.approx(8.0)


def test_sum_tree_never_samples_a_zero_priority_slot():
    t = SumTree(7)
    t.update(np.arange(7), [0.0, 1.0, 0.0, 0.0, 2.0, 0.0, 0.0])
    draws = t.sample(20_000, np.random.default_rng(0))
    assert set(np.unique(draws)) == {1, 4}
    assert np.mean(draws == 4) == pytest.approx(2 / 3, abs=0.01)


def test_replay_samples_proportionally_to_priority_to_the_alpha():
    alpha = 0.5
    rb = PrioritizedReplay(
        obs_dim=2, action_shape=(), action_dtype=np.int64, capacity=4, n_members=2, alpha=alpha
    )
    rb.add(np.zeros((4, 2)), np.zeros(4, np.int64), np.zeros((4, 2)))
    raw = np.array([0.1, 0.2, 0.4, 0.8])  # 1 - exp(-loss)
    loss = -np.log1p(-raw)
    rb.update(np.tile(np.arange(4), (2, 1)), np.tile(loss, (2, 1)))
    np.testing.assert_allclose(rb.trees[0].get(np.arange(4)), raw**alpha)
    counts = np.zeros(4)
    for _ in range(2_000):
        idx = rb.sample(16)  # (members, batch)
        assert idx.shape == (2, 16)
        counts += np.bincount(idx[0], minlength=4)
    want = raw**alpha / (raw**alpha).sum()
    np.testing.assert_allclose(counts / counts.sum(), want, atol=0.01)


def test_new_transitions_enter_at_the_maximum_priority_and_old_ones_are_overwritten():
    rb = PrioritizedReplay(1, (), np.int64, capacity=3, n_members=1, alpha=1.0, min_priority=0.05)
    rb.add(np.array([[0.0], [1.0]]), np.array([0, 1]), np.array([[0.0], [1.0]]))
    np.testing.assert_allclose(rb.trees[0].get([0, 1]), [1.0, 1.0])
    rb.update(np.array([[0, 1]]), np.array([[0.0, 0.5]]))  # loss 0 -> floor 0.05
    np.testing.assert_allclose(rb.trees[0].get([0, 1]), [0.05, -np.expm1(-0.5)])
    rb.add(np.array([[2.0], [3.0]]), np.array([0, 1]), np.array([[2.0], [3.0]]))  # wraps onto slot 0
    assert len(rb) == 3 and rb.added == 4
    assert rb.obs[:, 0].tolist() == [3.0, 1.0, 2.0]
    np.testing.assert_allclose(rb.trees[0].get([0, 2]), [1.0, 1.0])


def test_replay_state_round_trip_continues_identically():
    def make():
        return PrioritizedReplay(3, (), np.int64, capacity=50, n_members=2, alpha=0.5, seed=3)

    rng = np.random.default_rng(0)
    a = make()
    a.add(rng.random((40, 3)), rng.integers(0, 4, 40), rng.random((40, 3)))
    a.update(a.sample(8), rng.random((2, 8)))
    b = make()
    b.load_state_dict(a.state_dict())
    for _ in range(3):
        ia, ib = a.sample(8), b.sample(8)
        np.testing.assert_array_equal(ia, ib)
        loss = rng.random((2, 8))
        a.update(ia, loss)
        b.update(ib, loss)
    np.testing.assert_array_equal(a.trees[1].tree, b.trees[1].tree)


def test_replay_rejects_bad_parameters_with_the_value():
    with pytest.raises(AgentConfigError, match=r"alpha must lie in \[0, 1\], got 2"):
        PrioritizedReplay(1, (), np.int64, capacity=4, n_members=1, alpha=2.0)
    with pytest.raises(AgentConfigError, match="empty"):
        PrioritizedReplay(1, (), np.int64, capacity=4, n_members=1).sample(2)
