"""Gymnasium registration of every env this package provides (lazy entry points: no heavy imports)."""

from __future__ import annotations

# id -> (entry point, max_episode_steps or None, kwargs)
ENVS: dict[str, tuple[str, int | None, dict]] = {}


def register_envs() -> None:
    import gymnasium as gym

    for env_id, (entry_point, max_steps, kwargs) in ENVS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry_point, max_episode_steps=max_steps, kwargs=kwargs)
