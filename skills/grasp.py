"""GRASP: close the gripper on an object at the tool and lift it, succeeding only if it comes along."""

from __future__ import annotations

import numpy as np

from .contact import pads_touching
from .controller import ArmController
from .path import Path, make_leg
from .result import SkillResult
from .target import Held, Pose


class Grasp:
    """Grasp `obj` at `grasp`: applies only with the tool within `grasp_radius` of the grasp point.

    Centres the tool on the grasp pose (the object may have shifted since the move), ramps the
    gripper closed, checks that both pads touch the object, lifts it `grasp_lift` and checks that it
    rose with the hand. A failed grasp opens the gripper again.
    """

    name = "grasp"

    def __init__(self, controller: ArmController):
        self.ctl = controller

    def _open(self) -> None:
        ramp = self.ctl.gripper_ramp(closed=False)
        self.ctl.follow(self.ctl.stand_still(ramp.duration), ramp, converge=False)

    def __call__(
        self,
        obj: Held,
        grasp: Pose,
        period: float | None = None,
        opening: float | None = None,
        name: str | None = None,
    ) -> SkillResult:
        """Run the grasp. `period`: the object's symmetry about the vertical [rad]: the tool turns to the
        nearest heading equivalent to `grasp.yaw` (None: any heading, the tool does not turn).
        `opening`: the gripper command during the approach [m] (default: as wide as it already is)."""
        ctl, p = self.ctl, self.ctl.params
        name = name or self.name
        ctl.begin()
        pos, _ = ctl.tool_pose()
        dist = float(np.linalg.norm(pos - grasp.position))
        if dist > p.grasp_radius:
            return ctl.fail(
                name,
                f"precondition: the tool is {dist * 100:.1f} cm from the {obj.name or 'object'}'s grasp point "
                f"(GRASP applies within {p.grasp_radius * 100:.1f} cm; MOVE_TO it first)",
            )
        yaw = ctl.tool_yaw()
        if period is None:
            goal_yaw = yaw
        else:
            goal_yaw = yaw + float((grasp.yaw - yaw + period / 2) % period - period / 2)
        approach = make_leg([pos, grasp.position], [yaw, goal_yaw], p.slow_speed, p.yaw_speed)
        wide = max(ctl.gripper_command(), opening if opening is not None else ctl.gripper_command())
        reason = ctl.follow(
            Path((approach,)), ctl.gripper_ramp(closed=False, opening=wide), timeout=p.grasp_timeout
        )
        if reason != "reached":
            return ctl.result(name, False, f"approach: {reason}")
        close = ctl.gripper_ramp(closed=True)
        hold = make_leg(
            [grasp.position, grasp.position], [goal_yaw] * 2, 1.0, 1.0, close.duration + 2 * ctl.dt
        )
        ctl.follow(Path((hold,)), close, converge=False, timeout=p.grasp_timeout)
        left, right = pads_touching(ctl.contacts(), ctl.pads, obj.geoms)
        if not (left and right):
            what = (
                "neither pad touches"
                if not (left or right)
                else f"only the {'left' if left else 'right'} pad touches"
            )
            self._open()
            return ctl.result(name, False, f"closed but {what} the {obj.name or 'object'}")
        z_obj = float(ctl.data.xpos[obj.body, 2])
        z_tool = float(ctl.tool_pose()[0][2])
        top = grasp.position + [0.0, 0.0, p.grasp_lift]
        reason = ctl.follow(
            Path((make_leg([grasp.position, top], [goal_yaw] * 2, p.slow_speed, p.yaw_speed),))
        )
        rise_obj = float(ctl.data.xpos[obj.body, 2]) - z_obj
        rise_tool = float(ctl.tool_pose()[0][2]) - z_tool
        left, right = pads_touching(ctl.contacts(), ctl.pads, obj.geoms)
        if left and right and rise_tool > 0.5 * p.grasp_lift and rise_obj >= p.grasp_lift_ratio * rise_tool:
            return ctl.result(name, True, f"holding the {obj.name or 'object'}")
        self._open()
        if rise_tool <= 0.5 * p.grasp_lift:
            return ctl.result(name, False, f"lift: {reason}")
        return ctl.result(
            name,
            False,
            f"the {obj.name or 'object'} did not lift with the hand ({rise_obj * 100:.1f} of {rise_tool * 100:.1f} cm)",
        )
