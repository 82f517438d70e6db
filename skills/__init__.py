"""elden_kitchen.skills: generic mink-IK manipulation skills for any arm model.

This layer never imports `elden_kitchen`: it takes a MuJoCo model, joint/site/geom names and targets.

- `ArmSpec` names an arm's parts; `ArmController` drives it (one mink IK step per control step,
  position targets to the actuators, one call of a `StepFn` `step_fn(n, ctrl)` per control step, which
  ramps the commands over the step: `KitchenSim.step`, or `mujoco_stepper` on plain MuJoCo);
  `ArmController.track` is one such control step toward a pose, for callers that plan their own motion;
- `MoveTo`, `Grasp`, `Drop`, `Toggle` are skills on a controller, each returning a `SkillResult`;
- `SkillParams` holds their speeds, heights, tolerances and timeouts; `IKParams` the IK's weights/limits;
- `kinematic_model` compiles the small arm-only model the IK runs on.
"""

from .arm import ArmIds, ArmSpec
from .controller import ArmController, GripperRamp, StepFn, mujoco_stepper
from .drop import Drop
from .errors import IKError, SkillConfigError, SkillsError
from .grasp import Grasp
from .ik import ArmIK, IKParams, rotation_z_down, yaw_of
from .kinematics import BodyPoseMirror, kinematic_model
from .move import MoveTo
from .params import SkillParams
from .path import Leg, Path, make_leg
from .result import SkillResult
from .target import Held, Pose
from .toggle import Toggle

__all__ = [
    "ArmController",
    "ArmIK",
    "ArmIds",
    "ArmSpec",
    "BodyPoseMirror",
    "Drop",
    "Grasp",
    "GripperRamp",
    "Held",
    "IKError",
    "IKParams",
    "Leg",
    "MoveTo",
    "Path",
    "Pose",
    "SkillConfigError",
    "SkillParams",
    "SkillResult",
    "SkillsError",
    "StepFn",
    "Toggle",
    "kinematic_model",
    "make_leg",
    "mujoco_stepper",
    "rotation_z_down",
    "yaw_of",
]
