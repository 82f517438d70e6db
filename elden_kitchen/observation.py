"""The kitchen's factored state: the factor spec and the read-only measurement of it from a simulation.

Factors (ELDEN's N = 7), each a few named variables; positions are world coordinates [m], quaternions
MuJoCo's w-x-y-z order, their sign kept continuous along an episode (w >= 0 at reset).

| factor   | variables                                                                 | size |
|----------|---------------------------------------------------------------------------|------|
| eef      | pos (3) [m], quat (4)                                                     | 7    |
| gripper  | opening (1) [m]: distance between the finger pads' travel, 0 to 0.08      | 1    |
| butter   | pos (3) [m], quat (4), melt (1) in [0, 1]                                 | 8    |
| meatball | pos (3) [m], cook (1) in [0, 1], status (categorical: raw/cooked/overcooked) | 5 |
| pot      | pos (3) [m], quat (4)                                                     | 7    |
| stove    | pos (3) [m], on (categorical: off/on), heat (1) in [0, 1]                 | 5    |
| switch   | pos (3) [m], angle (1) [rad] in the hinge range                           | 4    |
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from .entities import ENTITIES, Entity, factor_entities, factor_names, pos_variable, quat_variable
from .entities import POS_RANGE as POS_RANGE  # re-exported: the old import path
from .entities import SWITCH_RANGE as SWITCH_RANGE
from .errors import ConfigError
from .factors import Factor, FactorSpec, Variable
from .scene import FINGER_OPEN

if TYPE_CHECKING:
    from .sim import KitchenSim

FACTORS = factor_names()
"""The kitchen's factors in observation order (`entities.FACTORS`)."""


def _clip(x: float, lo: float, hi: float) -> float:
    """`np.clip` of one float, the same value (signed zeros and NaN included) without NumPy's call cost."""
    return min(max(x, lo), hi)


# How each non-pose variable of an entity's factor is measured ("pos" and "quat" come from its body).
READINGS: dict[tuple[str, str], Callable[[KitchenSim], float]] = {
    ("butter", "melt"): lambda sim: sim.cooking_state.butter_melt,
    ("meatball", "cook"): lambda sim: sim.cooking_state.meatball_cook,
    ("meatball", "status"): lambda sim: float(sim.cooking_state.meatball_status),
    ("stove", "on"): lambda sim: float(sim.cooking_state.stove_on),
    ("stove", "heat"): lambda sim: sim.cooking_state.heat,
    ("switch", "angle"): lambda sim: _clip(float(sim.data.qpos[sim.ids.switch_qpos]), *SWITCH_RANGE),
}


def kitchen_factor_spec(
    n_actions: int = 0, action_size: int = 0, entities: tuple[Entity, ...] = ENTITIES
) -> FactorSpec:
    """The factor spec of the kitchen's state; give `n_actions` (skills) or `action_size` (low level).

    The arm's factors, then one factor per row of `entities` (default the kitchen's), in factor order."""
    factors = (
        Factor("eef", (pos_variable(), quat_variable())),
        Factor("gripper", (Variable("opening", 1, "m", low=0.0, high=2 * FINGER_OPEN),)),
        *(Factor(e.name, e.variables) for e in factor_entities(entities)),
    )
    return FactorSpec(factors, action_n=n_actions, action_size=action_size)


# A factor's plan: (name, body id, segments after "pos"): None for the quaternion, else a run of
# consecutive readings (one array per run: fewer small arrays to concatenate).
Segment = tuple[Callable[["KitchenSim"], float], ...] | None
Plan = tuple[tuple[str, int, tuple[Segment, ...]], ...]
# The plan of each scene's entity table, by the id of its `SceneIds.entities` (kept alive beside it, so
# the id is not reused): one dict lookup per call, not a hash of the table.
_PLANS: dict[int, tuple[object, Plan]] = {}


def _plan(sim: KitchenSim) -> Plan:
    """Each entity's factor in factor order: its body and how its variables are read, checked once."""
    ids = sim.ids.entities
    hit = _PLANS.get(id(ids))
    if hit is not None and hit[0] is ids:
        return hit[1]
    out = []
    for e in factor_entities(sim.scene.entities):
        rest = [v.name for v in e.variables[1:]]
        missing = [v for v in rest if v != "quat" and (e.name, v) not in READINGS]
        if missing:
            raise ConfigError(
                f"entity {e.name!r}: no reading for variable(s) {missing}; add them to READINGS"
            )
        segments: list[Segment] = []
        for v in rest:
            if v == "quat":
                segments.append(None)
            elif segments and segments[-1] is not None:
                segments[-1] = (*segments[-1], READINGS[e.name, v])
            else:
                segments.append((READINGS[e.name, v],))
        out.append((e.name, sim.ids.entity(e.name).body, tuple(segments)))
    plan = tuple(out)
    _PLANS[id(ids)] = (ids, plan)
    return plan


def _continuous(q: np.ndarray, prev: np.ndarray | None) -> np.ndarray:
    """q or -q (the same rotation): the one nearest `prev`, so observations do not jump between steps;
    without a previous one, w >= 0."""
    if prev is None:
        return -q if q[0] < 0 else q
    return -q if float(np.dot(q, prev)) < 0 else q


def observe(sim: KitchenSim, prev: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """The current factored state as a dict of fresh float32 arrays (no memory shared with the sim).

    prev: the previous observation of the episode; quaternion signs are chosen continuous with it.
    """
    d, ids = sim.data, sim.ids
    tcp_quat = np.empty(4)
    import mujoco

    mujoco.mju_mat2Quat(tcp_quat, d.site_xmat[ids.tcp_site])

    def quat(name: str, q: np.ndarray) -> np.ndarray:
        return _continuous(q, None if prev is None else prev[name][3:7])

    out = {
        "eef": np.concatenate([d.site_xpos[ids.tcp_site], quat("eef", tcp_quat)]),
        "gripper": np.array([_clip(float(d.qpos[ids.finger_qpos].sum()), 0.0, 2 * FINGER_OPEN)]),
    }
    for name, body, segments in _plan(sim):
        parts = [d.xpos[body]]
        for seg in segments:
            parts.append(quat(name, d.xquat[body]) if seg is None else [read(sim) for read in seg])
        out[name] = np.concatenate(parts)
    return {k: np.asarray(v, dtype=np.float32) for k, v in out.items()}
