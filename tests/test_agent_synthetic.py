"""The synthetic known-answer system: its labels are what its dynamics do."""

import numpy as np
import pytest

from elden_kitchen.agent.synthetic import SyntheticConfig, make_synthetic_dataset


@pytest.fixture(scope="module", params=["discrete", "continuous"])
def data(request):
    return make_synthetic_dataset(3000, seed=0, action=request.param)


def test_box_moves_exactly_when_labelled_pushed(data):
    moved = np.abs(data.next_obs[:, 2:4] - data.obs[:, 2:4]).max(1) > 0
    assert np.array_equal(moved, data.deps[:, 1, 0])
    assert np.array_equal(data.deps[:, 1, 0], data.deps[:, 1, 4])
    assert 0.05 < moved.mean() < 0.5  # both classes well represented
    # Pushed boxes end just past contact, so every push moves the box by at least the margin.
    c = SyntheticConfig()
    gap = np.linalg.norm(data.next_obs[moved, 2:4] - data.next_obs[moved, 0:2], axis=1)
    assert np.allclose(gap, c.radius + c.push_margin, atol=1e-5)
    step = np.linalg.norm(data.next_obs[moved, 2:4] - data.obs[moved, 2:4], axis=1)
    assert step.min() >= c.push_margin - 1e-5


def test_light_flips_only_near_the_switch_and_the_action_decides_there(data):
    flipped = data.next_obs[:, 6] != data.obs[:, 6]
    near = np.linalg.norm(data.obs[:, 0:2] - data.obs[:, 4:6], axis=1) < SyntheticConfig().switch_radius
    assert np.array_equal(data.deps[:, 2, 4], near)
    assert not flipped[~near].any() and flipped[near].any() and not flipped[near].all()
    if data.spec.action_n:
        assert (data.action[flipped] == 5).all()


def test_agent_always_depends_on_the_action_and_the_drifter_on_nothing(data):
    assert data.deps[:, 0, 4].all()
    assert not data.deps[:, 3].any()
    assert not data.deps[:, 0, :4].any() and not data.deps[:, 2, :4].any()
    # The drifter really is independent of everything but itself: AR(1) with coefficient 0.9.
    x, y = data.obs[:, 7], data.next_obs[:, 7]
    assert np.polyfit(x, y, 1)[0] == pytest.approx(0.9, abs=0.05)
    assert abs(np.corrcoef(y - 0.9 * x, data.obs[:, 0])[0, 1]) < 0.1
