"""Shared helpers for the agent tests (tests/test_agent_*.py): small specs, configs and batches."""

from __future__ import annotations

from elden_kitchen.agent.config import DynamicsConfig
from elden_kitchen.agent.spec import FactorView, SpecView, VariableView
from elden_kitchen.agent.synthetic import random_transitions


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
    return random_transitions(spec, b, seed=seed, noise=0.1)
