"""The seed's grid worlds (ELDEN appendix C and G), pure NumPy: Thawing-v0, CarWash-v0, Minecraft2D-v0.

Same conventions as the kitchen: `env.unwrapped.factor_spec`, a Dict observation of categorical class
indices per factor, skills as discrete actions, exact `info["local_dependencies"]`, stages in `info`,
and `env.unwrapped.make_scripted_policy()`.
"""

from .base import GridConfig, GridScriptedPolicy, GridWorldEnv
from .carwash import CarWashConfig, CarWashEnv, CarWashScriptedPolicy
from .minecraft import Minecraft2DConfig, Minecraft2DEnv, Minecraft2DScriptedPolicy
from .thawing import ThawingConfig, ThawingEnv, ThawingScriptedPolicy

__all__ = [
    "CarWashConfig",
    "CarWashEnv",
    "CarWashScriptedPolicy",
    "GridConfig",
    "GridScriptedPolicy",
    "GridWorldEnv",
    "Minecraft2DConfig",
    "Minecraft2DEnv",
    "Minecraft2DScriptedPolicy",
    "ThawingConfig",
    "ThawingEnv",
    "ThawingScriptedPolicy",
]
