"""elden_kitchen: a physically real MuJoCo kitchen and the ELDEN exploration agent.

Importing the package registers its Gymnasium environments (Gymnasium 1.x has no plugin discovery):

    import gymnasium, elden_kitchen
    env = gymnasium.make("elden_kitchen/Kitchen-v0")

Inside the package one direction, each layer importing only those before it (held by
tests/test_architecture.py):

1. `errors`, `factors` (the factor spec type), `registration`
2. `entities`: the table of objects (asset, footprint, rest height, grip, factor variables)
3. `scene` (the one composition point) and `layout`
4. `facts` and `physics`: measuring the facts, the melted butter's model surgery (no cooking, no task)
5. `cooking`: the state machines, with what each rule reads (pure: no mujoco)
6. `task` (predicates, stages, reward; pure) and `appearance` (the cooking state's colours)
7. `sim`: `KitchenSim`, the simulated world composing physics, cooking and task
8. `observation`, `dependencies`, `counterfactual`: the factored state and its ground truth
9. `kitchen_skills` (which entity each skill targets) and `policy` (the scripted oracle)
10. `envs`: Kitchen-v0, KitchenLowLevel-v0 and the grid worlds
11. visualization: `recording`, `rrd`, `render`, `dependency_views`
12. `cli` and `commands`

`skills` and `agent` are generic layers below all of it and never import the product.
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
