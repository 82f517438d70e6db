import numpy as np
import pytest

from elden_kitchen.errors import ConfigError, InvalidNameError
from elden_kitchen.factors import Factor, FactorSpec, Variable


def _spec():
    return FactorSpec(
        (
            Factor("eef", (Variable("pos", 3, "m"),)),
            Factor("meatball", (Variable("pos", 3, "m"), Variable("status", 1, "class", "categorical", 3))),
        ),
        action_n=9,
    )


def test_slices_names_and_roundtrip():
    spec = _spec()
    assert spec.sizes == (3, 4) and spec.flat_size == 7
    assert spec.slice_of("meatball", "status") == slice(6, 7)
    assert spec.variable_names[-1] == "meatball.status"
    obs = {"eef": np.arange(3.0), "meatball": np.array([3.0, 4, 5, 2])}
    flat = spec.flatten(obs)
    assert flat.tolist() == list(range(6)) + [2.0]
    back = spec.unflatten(flat)
    assert all(np.array_equal(back[k], obs[k]) for k in obs)
    assert FactorSpec.from_json(spec.to_json()) == spec


def test_observation_space_bounds_follow_the_spec():
    space = _spec().observation_space()
    assert space["meatball"].high[-1] == 2 and np.isinf(space["eef"].high).all()


def test_factor_matrix_reduces_variable_level_labels():
    spec = _spec()
    m = np.zeros((7, 8), bool)
    m[6, 0] = True  # meatball.status <- eef.pos[0]
    m[0, 7] = True  # eef.pos[0] <- action
    f = spec.factor_matrix(m)
    assert f.shape == (2, 3)
    assert f.tolist() == [[False, False, True], [True, False, False]]


def test_errors_name_the_valid_choices():
    with pytest.raises(InvalidNameError, match="valid factors: eef, meatball"):
        _spec().index("pot")
    with pytest.raises(ConfigError, match="n_classes >= 2"):
        Variable("s", 1, "class", "categorical", 1)
    with pytest.raises(ConfigError, match="exactly one of action_n"):
        FactorSpec((Factor("a", (Variable("x"),)),))
