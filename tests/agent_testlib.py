"""Shared helpers for the agent tests (tests/test_agent_*.py): small specs, configs and batches."""

from __future__ import annotations

import numpy as np

from elden_kitchen.agent.config import DynamicsConfig
from elden_kitchen.agent.spec import FactorView, SpecView, VariableView


def mixed_spec(action_n: int = 4, action_size: int = 0) -> SpecView:
    """Continuous and categorical variables, factors of different widths."""
    c = lambda name, size: VariableView(name, size, "continuous", 0)  # noqa: E731
    return SpecView(
        (
            FactorView("a", (c("p", 2),)),
            FactorView("b", (c("p", 1), VariableView("s", 1, "categorical", 3))),
            FactorView("c", (VariableView("k", 1, "categorical", 2),)),
        ),
        action_n=action_n,
        action_size=action_size,
    )


def tiny_config(**kw) -> DynamicsConfig:
    base = dict(
        ensemble_size=2,
        encoder_mlp=(16, 16),
        attn_heads=2,
        attn_dim=4,
        attn_out=16,
        post_attn_mlp=(16, 16),
        batch_size=16,
        n_batches=10,
    )
    base.update(kw)
    return DynamicsConfig(**base)


def random_batch(spec: SpecView, b: int, seed: int = 0):
    """Random raw (obs, action, next_obs) that respect the spec's variable kinds."""
    rng = np.random.default_rng(seed)
    obs, nxt = [], []
    for f in spec.factors:
        for v in f.variables:
            if v.kind == "continuous":
                x = rng.normal(size=(b, v.size))
                obs.append(x)
                nxt.append(x + rng.normal(0, 0.1, x.shape))
            else:
                obs.append(rng.integers(0, v.n_classes, (b, 1)).astype(float))
                nxt.append(rng.integers(0, v.n_classes, (b, 1)).astype(float))
    if spec.action_n:
        act = rng.integers(0, spec.action_n, b)
    else:
        act = rng.uniform(-1, 1, (b, spec.action_size)).astype(np.float32)
    return np.concatenate(obs, 1).astype(np.float32), act, np.concatenate(nxt, 1).astype(np.float32)
