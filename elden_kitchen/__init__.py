"""elden_kitchen: a physically real MuJoCo kitchen and the ELDEN exploration agent.

Importing the package registers its Gymnasium environments (Gymnasium 1.x has no plugin discovery):

    import gymnasium, elden_kitchen
    env = gymnasium.make("elden_kitchen/Kitchen-v0")
"""

from __future__ import annotations

import os

# Headless rendering: must be chosen before mujoco is first imported anywhere.
os.environ.setdefault("MUJOCO_GL", "egl")

from .errors import EldenKitchenError
from .registration import register_envs

__version__ = "0.1.0"
__all__ = ["EldenKitchenError", "__version__"]

register_envs()
