"""The composition point: asset files -> one compiled MuJoCo model, plus ids resolved once by name.

Everything else in the package receives the `Scene` built here (the compiled `mujoco.MjModel` and a frozen
`SceneIds`), never the asset files. Composition uses dm_control's `mjcf`: the arena is the root; the arm,
stove and switch are attached at sites or frames; free objects (pot, butter, meatball) get their free joint
on the attachment frame, the dm_control way.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

from .entities import ENTITIES, Entity, check_entities
from .entities import FIXTURES as FIXTURES  # re-exported: the old import path
from .entities import FREE_OBJECTS as FREE_OBJECTS
from .errors import InvalidNameError

ARM_JOINTS = tuple(f"panda/joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("panda/finger_left", "panda/finger_right")
ARM_ACTUATORS = tuple(f"panda/actuator{i}" for i in range(1, 8))
GRIPPER_ACTUATOR = "panda/gripper"
CAMERAS = ("overview", "front", "stove/stove_close")

# Counter top height [m] (arena.xml) and the gripper's opening range [m] per finger.
COUNTER_TOP_Z = 0.9
FINGER_OPEN = 0.04

_OBJ = {
    "body": mujoco.mjtObj.mjOBJ_BODY,
    "joint": mujoco.mjtObj.mjOBJ_JOINT,
    "geom": mujoco.mjtObj.mjOBJ_GEOM,
    "site": mujoco.mjtObj.mjOBJ_SITE,
    "actuator": mujoco.mjtObj.mjOBJ_ACTUATOR,
    "camera": mujoco.mjtObj.mjOBJ_CAMERA,
    "tendon": mujoco.mjtObj.mjOBJ_TENDON,
    "equality": mujoco.mjtObj.mjOBJ_EQUALITY,
}
_COUNT = {
    "body": "nbody",
    "joint": "njnt",
    "geom": "ngeom",
    "site": "nsite",
    "actuator": "nu",
    "camera": "ncam",
    "tendon": "ntendon",
    "equality": "neq",
}


def names(model: mujoco.MjModel, kind: str) -> list[str]:
    """Every name of one element kind ("body", "joint", "geom", "site", "actuator", "camera", ...)."""
    return [mujoco.mj_id2name(model, _OBJ[kind], i) or "" for i in range(getattr(model, _COUNT[kind]))]


def resolve(model: mujoco.MjModel, kind: str, name: str) -> int:
    """Id of a named element; an unknown name raises InvalidNameError listing the valid ones."""
    if kind not in _OBJ:
        raise InvalidNameError("element kind", kind, _OBJ)
    i = mujoco.mj_name2id(model, _OBJ[kind], name)
    if i < 0:
        raise InvalidNameError(kind, name, names(model, kind))
    return int(i)


def asset_dir() -> Path:
    """The installed assets folder (works from a wheel and from any current directory)."""
    return Path(str(resources.files("elden_kitchen.assets")))


@dataclass(frozen=True)
class EntityIds:
    """One entity's ids (`entities.Entity`): its root body, its geoms (the body's subtree), and, for a
    free object, the start of its 7 free-joint qpos entries and 6 dofs (-1 for a fixture)."""

    name: str
    body: int
    geoms: tuple[int, ...]
    qpos: int = -1
    dof: int = -1


def _subtree_geoms(m: mujoco.MjModel, body: int) -> tuple[int, ...]:
    bodies = {body}
    for b in range(m.nbody):
        if b != body and int(m.body_parentid[b]) in bodies:
            bodies.add(b)
    return tuple(g for g in range(m.ngeom) if int(m.geom_bodyid[g]) in bodies)


def entity_ids(m: mujoco.MjModel, entities: tuple[Entity, ...] = ENTITIES) -> tuple[EntityIds, ...]:
    """The ids of every entity of the table, in its order."""
    out = []
    for e in entities:
        body = resolve(m, "body", e.body)
        qpos = dof = -1
        if e.free:
            j = resolve(m, "joint", f"{e.name}/free/")
            qpos, dof = int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j])
        out.append(EntityIds(e.name, body, _subtree_geoms(m, body), qpos, dof))
    return tuple(out)


@dataclass(frozen=True)
class SceneIds:
    """Ids resolved once by name. qpos/dof addresses are into data.qpos / data.qvel.

    `entities` has every entity's ids (`entity(name)`); the named fields are the ones the hot paths
    and the cooking's measurements read.
    """

    arm_joints: tuple[int, ...]
    arm_qpos: np.ndarray  # (7,)
    arm_dofs: np.ndarray  # (7,)
    finger_joints: tuple[int, int]
    finger_qpos: np.ndarray  # (2,)
    arm_actuators: np.ndarray  # (7,)
    gripper_actuator: int
    tcp_site: int
    hand_body: int
    finger_bodies: tuple[int, int]
    pad_geoms: tuple[int, int]
    arm_geoms: tuple[int, ...]  # every collision geom of the arm and hand
    counter_geoms: tuple[int, ...]
    floor_geom: int
    stove_body: int  # the attachment frame (moved per layout)
    burner_geom: int
    burner_site: int
    stove_geoms: tuple[int, ...]
    switch_body: int  # the attachment frame (moved per layout)
    switch_joint: int
    switch_qpos: int
    switch_dof: int
    rocker_geom: int
    switch_geoms: tuple[int, ...]
    press_on_site: int
    press_off_site: int
    pot_body: int  # free body (attachment frame with the free joint)
    pot_qpos: int  # start of the 7 free-joint qpos entries
    pot_dof: int
    pot_bottom_geom: int
    pot_wall_geoms: tuple[int, ...]
    pot_handle_geom: int
    pot_geoms: tuple[int, ...]
    handle_site: int
    pot_center_site: int
    butter_body: int
    butter_qpos: int
    butter_dof: int
    butter_geom: int
    meatball_body: int
    meatball_qpos: int
    meatball_dof: int
    meatball_geom: int
    cameras: tuple[int, ...]
    entities: tuple[EntityIds, ...] = ()

    def entity(self, name: str) -> EntityIds:
        """The ids of entity `name`; an unknown name lists the valid ones."""
        for e in self.entities:
            if e.name == name:
                return e
        raise InvalidNameError("entity", name, [e.name for e in self.entities])

    @classmethod
    def from_model(cls, m: mujoco.MjModel, entities: tuple[Entity, ...] = ENTITIES) -> SceneIds:
        def r(kind: str, name: str) -> int:
            return resolve(m, kind, name)

        def subtree_geoms(body: int) -> tuple[int, ...]:
            return _subtree_geoms(m, body)

        arm_joints = tuple(r("joint", j) for j in ARM_JOINTS)
        fingers = (r("joint", FINGER_JOINTS[0]), r("joint", FINGER_JOINTS[1]))
        free = {o: r("joint", f"{o}/free/") for o in FREE_OBJECTS}
        pot_geoms = subtree_geoms(r("body", "pot/"))
        walls = tuple(
            g for g in pot_geoms if (mujoco.mj_id2name(m, _OBJ["geom"], g) or "").startswith("pot/wall")
        )
        arm_geoms = tuple(
            g
            for g in subtree_geoms(r("body", "panda/link0"))
            if int(m.geom_contype[g]) or int(m.geom_conaffinity[g])
        )
        return cls(
            arm_joints=arm_joints,
            arm_qpos=np.array([m.jnt_qposadr[j] for j in arm_joints]),
            arm_dofs=np.array([m.jnt_dofadr[j] for j in arm_joints]),
            finger_joints=fingers,
            finger_qpos=np.array([m.jnt_qposadr[j] for j in fingers]),
            arm_actuators=np.array([r("actuator", a) for a in ARM_ACTUATORS]),
            gripper_actuator=r("actuator", GRIPPER_ACTUATOR),
            tcp_site=r("site", "panda/tcp"),
            hand_body=r("body", "panda/hand"),
            finger_bodies=(r("body", "panda/left_finger"), r("body", "panda/right_finger")),
            pad_geoms=(r("geom", "panda/left_pad"), r("geom", "panda/right_pad")),
            arm_geoms=arm_geoms,
            counter_geoms=(r("geom", "counter_top"), r("geom", "counter_cabinet")),
            floor_geom=r("geom", "floor"),
            stove_body=r("body", "stove/"),
            burner_geom=r("geom", "stove/burner"),
            burner_site=r("site", "stove/burner_center"),
            stove_geoms=subtree_geoms(r("body", "stove/")),
            switch_body=r("body", "switch/"),
            switch_joint=r("joint", "switch/hinge"),
            switch_qpos=int(m.jnt_qposadr[r("joint", "switch/hinge")]),
            switch_dof=int(m.jnt_dofadr[r("joint", "switch/hinge")]),
            rocker_geom=r("geom", "switch/rocker_plate"),
            switch_geoms=subtree_geoms(r("body", "switch/")),
            press_on_site=r("site", "switch/press_on"),
            press_off_site=r("site", "switch/press_off"),
            pot_body=r("body", "pot/"),
            pot_qpos=int(m.jnt_qposadr[free["pot"]]),
            pot_dof=int(m.jnt_dofadr[free["pot"]]),
            pot_bottom_geom=r("geom", "pot/bottom"),
            pot_wall_geoms=walls,
            pot_handle_geom=r("geom", "pot/handle"),
            pot_geoms=pot_geoms,
            handle_site=r("site", "pot/handle_grip"),
            pot_center_site=r("site", "pot/center"),
            butter_body=r("body", "butter/"),
            butter_qpos=int(m.jnt_qposadr[free["butter"]]),
            butter_dof=int(m.jnt_dofadr[free["butter"]]),
            butter_geom=r("geom", "butter/block"),
            meatball_body=r("body", "meatball/"),
            meatball_qpos=int(m.jnt_qposadr[free["meatball"]]),
            meatball_dof=int(m.jnt_dofadr[free["meatball"]]),
            meatball_geom=r("geom", "meatball/ball"),
            cameras=tuple(r("camera", c) for c in CAMERAS),
            entities=entity_ids(m, entities),
        )


@dataclass(frozen=True)
class Scene:
    """The compiled kitchen: `model` is shared read-only; make an `MjData` per simulation."""

    model: mujoco.MjModel
    ids: SceneIds
    xml: str
    entities: tuple[Entity, ...] = ENTITIES

    def make_data(self) -> mujoco.MjData:
        return mujoco.MjData(self.model)


def _compose(entities: tuple[Entity, ...]) -> tuple[str, dict[str, bytes]]:
    from dm_control import mjcf

    root = asset_dir()
    arena = mjcf.from_path(str(root / "kitchen" / "arena.xml"))
    arm = mjcf.from_path(str(root / "panda" / "panda.xml"))
    arena.find("site", "arm_mount").attach(arm)
    # Fixtures first, then the free objects, each in table order (the model's body order).
    for e in sorted(entities, key=lambda e: e.free):
        frame = arena.worldbody.attach(mjcf.from_path(str(root / e.asset)))  # an absolute asset wins
        if e.free:
            frame.add("freejoint", name="free")
        x, y, dz = e.spawn
        frame.pos = [x, y, COUNTER_TOP_Z + dz]  # moved per episode by the layout
    return arena.to_xml_string(), arena.get_assets()


@lru_cache(maxsize=4)
def _compiled_xml(entities: tuple[Entity, ...]) -> tuple[str, tuple[tuple[str, bytes], ...]]:
    xml, assets = _compose(entities)
    return xml, tuple(sorted(assets.items()))


def build_scene(entities: tuple[Entity, ...] = ENTITIES) -> Scene:
    """Compose and compile the kitchen with the objects of `entities` (default: the kitchen's table,
    `elden_kitchen.entities.ENTITIES`). Each call returns a fresh `MjModel` (safe to modify per env)."""
    xml, assets = _compiled_xml(check_entities(tuple(entities)))
    model = mujoco.MjModel.from_xml_string(xml, dict(assets))
    return Scene(model=model, ids=SceneIds.from_model(model, entities), xml=xml, entities=tuple(entities))


def arm_home_qpos(model: mujoco.MjModel) -> np.ndarray:
    """The arm's `home` keyframe (7 joints + 2 fingers) from the attached asset's keyframe."""
    key = resolve_key(model, "panda/home")
    ids = [resolve(model, "joint", j) for j in (*ARM_JOINTS, *FINGER_JOINTS)]
    return np.array([model.key_qpos[key][model.jnt_qposadr[j]] for j in ids])


def resolve_key(model: mujoco.MjModel, name: str) -> int:
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, name)
    if i < 0:
        valid = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_KEY, k) or "" for k in range(model.nkey)]
        raise InvalidNameError("keyframe", name, valid)
    return int(i)
