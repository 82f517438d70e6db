"""The kitchen's entities: one row per object, the one place that says what exists in the scene.

Each `Entity` row names its asset, whether it is a free body or a fixture, where it stands on the
counter (footprint, rest height), how the hand grips it, and its factor's variables. The composition
point (`scene.build_scene`), the ids (`SceneIds.entities`), the layout (`layout.sample_layout`,
`apply_layout`), the observation (`observation.observe`, `kitchen_factor_spec`), the ground truth
(`dependencies.DependencyTracker`) and the skill bindings (`kitchen_skills.KitchenSkills`) loop over
the table; hot paths resolve their ids once.

Naming: a row's `name` is its factor's name and the namespace dm_control gives its asset on attaching
(body `name/`, geoms `name/<geom>`, a free object's joint `name/free/`).

Adding a passive object (something the arm can push or carry, with no cooking role) is one row here
plus its asset file; `tests/test_entities.py` does it with a toy box. An object with a cooking role
also needs its rule in `cooking.py` and its measurement in the physics facts.

Row order is the composition order, hence the model's body order, which fixes the order of contacts
and so the simulated trajectories: append new rows at the end (existing episodes then stay bit for
bit). The observation's factor order is `factor_order` (the arm's factors first).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from .errors import ConfigError, InvalidNameError
from .factors import Variable

POS_RANGE = (-1.5, 2.0)
"""[m] every position axis is clipped to this: the room around the counter (x, y within the counter's
+-0.7 m plus margin, z from the floor at 0 to above the arm's reach)."""
SWITCH_RANGE = (-0.3, 0.3)
"""The switch hinge's range [rad] (assets/kitchen/switch.xml)."""


def pos_variable() -> Variable:
    """A body position in the world [m], (3,)."""
    return Variable("pos", 3, "m", low=POS_RANGE[0], high=POS_RANGE[1])


def quat_variable() -> Variable:
    """A body orientation, quaternion w-x-y-z, (4,)."""
    return Variable("quat", 4, "1", low=-1.0, high=1.0)


@dataclass(frozen=True)
class Entity:
    """One object of the scene.

    name: the factor's name and the asset's namespace in the model
    asset: the MJCF file, relative to the assets folder (`scene.asset_dir()`) or absolute
    kind: "free" (a body with a free joint, placed on the counter at reset) or "fixture" (moved by the
        layout through `model.body_pos`, never during an episode)
    spawn: where the asset is attached before any layout: (x, y, height above the counter top) [m]
    footprint: discs (x, y, radius) [m] in the entity's own frame that the layout keeps apart
    rest_z: height of the body frame above the counter top when resting [m]
    variables: the factor's variables, in flat order; "pos" and "quat" are read from the body, the
        others by `observation.observe` from the cooking state or a joint
    yaw: how the layout draws its heading: "none" (0), "inline" (a draw right after its position),
        "after" (a draw after every position: the butter's, added after the first release, so that
        earlier seeds kept their layouts)
    yaw_range: the heading is drawn uniform in [-yaw_range, yaw_range] [rad]
    grip: the geom the fingers close across, or None when the hand cannot hold it
    grip_axis: which entry of that geom's `size` is its half width across the fingers
    grip_period: the grasp heading's symmetry [rad] (a cube's quarter turn); None: any heading
    mass_body: the body whose weight a push must overcome for the ground truth ("" the entity's
        whole subtree; None a fixture that nothing pushes)
    factor_order: the factor's position among the entities' factors in the observation
    """

    name: str
    asset: str
    kind: Literal["free", "fixture"]
    spawn: tuple[float, float, float]
    footprint: tuple[tuple[float, float, float], ...]
    rest_z: float
    variables: tuple[Variable, ...]
    factor_order: int
    yaw: Literal["none", "inline", "after"] = "none"
    yaw_range: float = math.pi
    grip: str | None = None
    grip_axis: int = 0
    grip_period: float | None = None
    mass_body: str | None = ""

    def __post_init__(self) -> None:
        if self.kind not in ("free", "fixture"):
            raise ConfigError(f"entity {self.name!r}: kind must be 'free' or 'fixture', got {self.kind!r}")
        if self.yaw not in ("none", "inline", "after"):
            raise ConfigError(
                f"entity {self.name!r}: yaw must be 'none', 'inline' or 'after', got {self.yaw!r}"
            )
        if not self.footprint or any(r <= 0 for _, _, r in self.footprint):
            raise ConfigError(f"entity {self.name!r}: footprint needs discs (x, y, radius > 0) [m]")
        if not self.variables or self.variables[0].name != "pos":
            raise ConfigError(f"entity {self.name!r}: its factor's first variable must be 'pos'")

    @property
    def free(self) -> bool:
        return self.kind == "free"

    @property
    def body(self) -> str:
        """The entity's root body in the composed model (the attachment frame)."""
        return f"{self.name}/"


ENTITIES: tuple[Entity, ...] = (
    Entity(
        "stove",
        "kitchen/stove.xml",
        "fixture",
        spawn=(0.5, 0.0, 0.0),
        footprint=((0.0, 0.0, 0.17),),  # 0.24 m square base: its half-diagonal
        rest_z=0.0,
        variables=(
            pos_variable(),
            Variable("on", 1, "class", "categorical", 2),
            Variable("heat", 1, "1", low=0.0, high=1.0),
        ),
        factor_order=3,
        mass_body=None,
    ),
    Entity(
        "switch",
        "kitchen/switch.xml",
        "fixture",
        spawn=(0.5, 0.0, 0.0),
        footprint=((0.0, 0.0, 0.06),),
        rest_z=0.0,
        variables=(pos_variable(), Variable("angle", 1, "rad", low=SWITCH_RANGE[0], high=SWITCH_RANGE[1])),
        factor_order=4,
        mass_body="switch/rocker",
    ),
    Entity(
        "pot",
        "kitchen/pot.xml",
        "free",
        spawn=(0.4, -0.3, 0.05),
        footprint=((0.0, 0.0, 0.083), (0.11, 0.0, 0.02), (0.15, 0.0, 0.02)),  # body, then the handle
        rest_z=0.0,
        variables=(pos_variable(), quat_variable()),
        factor_order=2,
        yaw="inline",
        grip="handle",
        grip_axis=1,
        grip_period=math.pi,
    ),
    Entity(
        "butter",
        "kitchen/butter.xml",
        "free",
        spawn=(0.4, 0.0, 0.05),
        footprint=((0.0, 0.0, 0.022),),
        rest_z=0.015,
        variables=(pos_variable(), quat_variable(), Variable("melt", 1, "1", low=0.0, high=1.0)),
        factor_order=0,
        yaw="after",
        yaw_range=math.pi / 4,
        grip="block",
        grip_period=math.pi / 2,
    ),
    Entity(
        "meatball",
        "kitchen/meatball.xml",
        "free",
        spawn=(0.4, 0.3, 0.05),
        footprint=((0.0, 0.0, 0.02),),
        rest_z=0.02,
        variables=(
            pos_variable(),
            Variable("cook", 1, "1", low=0.0, high=1.0),
            Variable("status", 1, "class", "categorical", 3),
        ),
        factor_order=1,
        grip="ball",  # any heading holds it (no grip_period): GRASP does not turn the wrist for it
    ),
)
"""The kitchen's objects, in composition order (see the module docstring)."""

ARM_FACTORS = ("eef", "gripper")
"""The arm's factors, first in every observation: the tool's pose and the gripper's opening."""


def check_entities(entities: tuple[Entity, ...]) -> tuple[Entity, ...]:
    """`entities` if the table is consistent (unique names, factor orders 0..n-1), else ConfigError."""
    names = [e.name for e in entities]
    if len(set(names)) != len(names) or set(names) & set(ARM_FACTORS):
        raise ConfigError(f"entity names must be unique and not {ARM_FACTORS}, got {names}")
    if sorted(e.factor_order for e in entities) != list(range(len(entities))):
        raise ConfigError(
            f"entity factor_order values must be 0..{len(entities) - 1}, each once, got "
            f"{[(e.name, e.factor_order) for e in entities]}"
        )
    return entities


def factor_entities(entities: tuple[Entity, ...] = ENTITIES) -> tuple[Entity, ...]:
    """The entities in the observation's factor order."""
    return tuple(sorted(check_entities(entities), key=lambda e: e.factor_order))


def factor_names(entities: tuple[Entity, ...] = ENTITIES) -> tuple[str, ...]:
    """Every factor of the scene, in observation order: the arm's, then the entities'."""
    return ARM_FACTORS + tuple(e.name for e in factor_entities(entities))


def entity(name: str, entities: tuple[Entity, ...] = ENTITIES) -> Entity:
    """The row called `name`; an unknown name lists the valid ones."""
    for e in entities:
        if e.name == name:
            return e
    raise InvalidNameError("entity", name, [e.name for e in entities])


FACTORS = factor_names()
"""The kitchen's factors in observation order: eef, gripper, butter, meatball, pot, stove, switch."""
FREE_OBJECTS = tuple(e.name for e in ENTITIES if e.free)
"""The free objects, in composition order: pot, butter, meatball."""
FIXTURES = tuple(e.name for e in ENTITIES if not e.free)
"""The fixtures, in composition order: stove, switch."""
GRASPABLE = tuple(e.name for e in factor_entities() if e.grip is not None)
"""Objects the hand can hold (the pot by its handle), in factor order: butter, meatball, pot."""

__all__ = [
    "ARM_FACTORS",
    "ENTITIES",
    "FACTORS",
    "FIXTURES",
    "FREE_OBJECTS",
    "GRASPABLE",
    "POS_RANGE",
    "SWITCH_RANGE",
    "Entity",
    "check_entities",
    "entity",
    "factor_entities",
    "factor_names",
    "pos_variable",
    "quat_variable",
]
