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

from typing import TYPE_CHECKING

import numpy as np

from .factors import Factor, FactorSpec, Variable
from .scene import FINGER_OPEN

if TYPE_CHECKING:
    from .sim import KitchenSim

FACTORS = ("eef", "gripper", "butter", "meatball", "pot", "stove", "switch")
SWITCH_RANGE = (-0.3, 0.3)  # assets/kitchen/switch.xml hinge range [rad]


POS_RANGE = (-1.5, 2.0)  # [m] every position axis is clipped to this: the room around the counter
# (x, y within the counter's +-0.7 m plus margin, z from the floor at 0 to above the arm's reach)


def _pos() -> Variable:
    return Variable("pos", 3, "m", low=POS_RANGE[0], high=POS_RANGE[1])


def _quat() -> Variable:
    return Variable("quat", 4, "1", low=-1.0, high=1.0)


def kitchen_factor_spec(n_actions: int = 0, action_size: int = 0) -> FactorSpec:
    """The factor spec of the kitchen's state; give `n_actions` (skills) or `action_size` (low level)."""
    factors = (
        Factor("eef", (_pos(), _quat())),
        Factor("gripper", (Variable("opening", 1, "m", low=0.0, high=2 * FINGER_OPEN),)),
        Factor("butter", (_pos(), _quat(), Variable("melt", 1, "1", low=0.0, high=1.0))),
        Factor(
            "meatball",
            (
                _pos(),
                Variable("cook", 1, "1", low=0.0, high=1.0),
                Variable("status", 1, "class", "categorical", 3),
            ),
        ),
        Factor("pot", (_pos(), _quat())),
        Factor(
            "stove",
            (
                _pos(),
                Variable("on", 1, "class", "categorical", 2),
                Variable("heat", 1, "1", low=0.0, high=1.0),
            ),
        ),
        Factor("switch", (_pos(), Variable("angle", 1, "rad", low=SWITCH_RANGE[0], high=SWITCH_RANGE[1]))),
    )
    assert tuple(f.name for f in factors) == FACTORS
    return FactorSpec(factors, action_n=n_actions, action_size=action_size)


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
    d, ids, st = sim.data, sim.ids, sim.state
    tcp_quat = np.empty(4)
    import mujoco

    mujoco.mju_mat2Quat(tcp_quat, d.site_xmat[ids.tcp_site])

    def quat(name: str, q: np.ndarray) -> np.ndarray:
        return _continuous(q, None if prev is None else prev[name][3:7])

    butter_p, butter_q = d.xpos[ids.butter_body], quat("butter", d.xquat[ids.butter_body])
    pot_p, pot_q = d.xpos[ids.pot_body], quat("pot", d.xquat[ids.pot_body])
    angle = float(np.clip(d.qpos[ids.switch_qpos], *SWITCH_RANGE))
    out = {
        "eef": np.concatenate([d.site_xpos[ids.tcp_site], quat("eef", tcp_quat)]),
        "gripper": np.array([float(np.clip(d.qpos[ids.finger_qpos].sum(), 0.0, 2 * FINGER_OPEN))]),
        "butter": np.concatenate([butter_p, butter_q, [st.butter_melt]]),
        "meatball": np.concatenate(
            [d.xpos[ids.meatball_body], [st.meatball_cook, float(st.meatball_status)]]
        ),
        "pot": np.concatenate([pot_p, pot_q]),
        "stove": np.concatenate([d.xpos[ids.stove_body], [float(st.stove_on), st.heat]]),
        "switch": np.concatenate([d.xpos[ids.switch_body], [angle]]),
    }
    return {k: np.asarray(v, dtype=np.float32) for k, v in out.items()}
