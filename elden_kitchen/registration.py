"""Gymnasium registration of every env this package provides (lazy entry points: no heavy imports)."""

from __future__ import annotations

# id -> (entry point, max_episode_steps or None, kwargs)
ENVS: dict[str, tuple[str, int | None, dict]] = {}

# The kitchen: 100 skills per episode (the seed's horizon); the low level at 25 Hz for 80 s.
ENVS["elden_kitchen/Kitchen-v0"] = ("elden_kitchen.envs.kitchen:KitchenEnv", 100, {})
ENVS["elden_kitchen/KitchenLowLevel-v0"] = ("elden_kitchen.envs.kitchen:KitchenLowLevelEnv", 2000, {})

# The seed's grid worlds (episode lengths from ELDEN Table 2; Minecraft's is ours, see its docstring).
ENVS["elden_kitchen/Thawing-v0"] = ("elden_kitchen.envs.gridworlds.thawing:ThawingEnv", 20, {})
ENVS["elden_kitchen/CarWash-v0"] = ("elden_kitchen.envs.gridworlds.carwash:CarWashEnv", 100, {})
ENVS["elden_kitchen/Minecraft2D-v0"] = ("elden_kitchen.envs.gridworlds.minecraft:Minecraft2DEnv", 100, {})


def register_envs() -> None:
    import gymnasium as gym

    for env_id, (entry_point, max_steps, kwargs) in ENVS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry_point, max_episode_steps=max_steps, kwargs=kwargs)
