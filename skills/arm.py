"""What the skills need to know about an arm: names in a spec, ids resolved once against a model.

Nothing here is specific to one robot: any arm with position actuators on its joints, a position
actuator that opens a parallel gripper, a tool-centre site between the pads and a pad geom per finger.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from .errors import SkillConfigError

_OBJ = {
    "joint": mujoco.mjtObj.mjOBJ_JOINT,
    "actuator": mujoco.mjtObj.mjOBJ_ACTUATOR,
    "site": mujoco.mjtObj.mjOBJ_SITE,
    "geom": mujoco.mjtObj.mjOBJ_GEOM,
    "body": mujoco.mjtObj.mjOBJ_BODY,
}
_COUNT = {"joint": "njnt", "actuator": "nu", "site": "nsite", "geom": "ngeom", "body": "nbody"}


def name_to_id(model: mujoco.MjModel, kind: str, name: str) -> int:
    """Id of a named element; an unknown name raises SkillConfigError listing the valid ones."""
    i = mujoco.mj_name2id(model, _OBJ[kind], name)
    if i < 0:
        valid = sorted(
            mujoco.mj_id2name(model, _OBJ[kind], k) or "" for k in range(getattr(model, _COUNT[kind]))
        )
        raise SkillConfigError(f"unknown {kind} {name!r}; valid {kind}s: {', '.join(v for v in valid if v)}")
    return int(i)


@dataclass(frozen=True)
class ArmSpec:
    """Names of the arm's parts in a MuJoCo model.

    arm_joints: the arm's hinge joints, base to wrist
    arm_actuators: position actuators of those joints, same order (ctrl = joint angle [rad])
    gripper_actuator: position actuator of the gripper (ctrl = opening per finger [m], 0 = closed)
    tcp_site: tool centre between the pads; its z axis points out of the hand
    pad_geoms: one contact pad per finger (a grasp needs contact on both)
    hand_bodies: bodies of the hand and fingers (their contacts do not count as "the object touches
        something else")
    fingertip_offset: distance from the tcp to the pads' far ends along the tcp z axis [m]
    """

    arm_joints: tuple[str, ...]
    arm_actuators: tuple[str, ...]
    gripper_actuator: str
    tcp_site: str
    pad_geoms: tuple[str, str]
    hand_bodies: tuple[str, ...]
    fingertip_offset: float = 0.0

    def __post_init__(self) -> None:
        if len(self.arm_joints) != len(self.arm_actuators) or not self.arm_joints:
            raise SkillConfigError(
                f"ArmSpec needs one actuator per arm joint, got {len(self.arm_joints)} joints and "
                f"{len(self.arm_actuators)} actuators"
            )
        if len(self.pad_geoms) != 2:
            raise SkillConfigError(f"ArmSpec.pad_geoms must name two pads, got {self.pad_geoms}")
        if self.fingertip_offset < 0:
            raise SkillConfigError(f"ArmSpec.fingertip_offset must be >= 0 m, got {self.fingertip_offset}")


@dataclass(frozen=True)
class ArmIds:
    """An `ArmSpec` resolved against one model. qpos/dof addresses index data.qpos / data.qvel."""

    spec: ArmSpec
    joints: np.ndarray  # (n,)
    qpos: np.ndarray  # (n,)
    dofs: np.ndarray  # (n,)
    actuators: np.ndarray  # (n,)
    gripper: int
    tcp: int
    pads: tuple[int, int]
    hand_bodies: frozenset[int]
    joint_range: np.ndarray  # (n, 2) [rad]
    gripper_range: tuple[float, float]  # ctrl range of the gripper [m]

    @classmethod
    def resolve(cls, model: mujoco.MjModel, spec: ArmSpec) -> ArmIds:
        joints = np.array([name_to_id(model, "joint", j) for j in spec.arm_joints])
        for j, name in zip(joints, spec.arm_joints):
            if int(model.jnt_type[j]) != int(mujoco.mjtJoint.mjJNT_HINGE):
                raise SkillConfigError(f"arm joint {name!r} must be a hinge joint")
        gripper = name_to_id(model, "actuator", spec.gripper_actuator)
        lo, hi = (float(v) for v in model.actuator_ctrlrange[gripper])
        return cls(
            spec=spec,
            joints=joints,
            qpos=np.array([model.jnt_qposadr[j] for j in joints]),
            dofs=np.array([model.jnt_dofadr[j] for j in joints]),
            actuators=np.array([name_to_id(model, "actuator", a) for a in spec.arm_actuators]),
            gripper=gripper,
            tcp=name_to_id(model, "site", spec.tcp_site),
            pads=(name_to_id(model, "geom", spec.pad_geoms[0]), name_to_id(model, "geom", spec.pad_geoms[1])),
            hand_bodies=frozenset(name_to_id(model, "body", b) for b in spec.hand_bodies),
            joint_range=np.array(model.jnt_range[joints]),
            gripper_range=(lo, hi),
        )
