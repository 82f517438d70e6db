"""Exploration: stock stable-baselines3 PPO with ELDEN's intrinsic reward and its baselines.

    from elden_kitchen.agent.explore import TrainConfig
    from elden_kitchen.agent.explore.train import train
    result = train(TrainConfig(env="elden_kitchen/Thawing-v0", method="elden", steps=40_000))

Modules, one concept each: `config` (TrainConfig, the defaults and where they differ from the
seed's Table 4), `replay` (sum-tree prioritized replay), `rewards` (the intrinsic rewards),
`learner` (the online dynamics model), `vec_env` (the reward wrapper and the policy's observation),
`callback` (online training and metrics), `runlog` (CSV and plots), `checkpoint`, `train`,
`evaluate`, `sweep` (Ray). Importing this package imports torch and stable-baselines3; `config`
alone does not.
"""

from .config import METHODS, TrainConfig

__all__ = ["METHODS", "TrainConfig"]
