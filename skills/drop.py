"""DROP: lower what the hand holds until it lands, open the gripper, retreat upward."""

from __future__ import annotations

from .contact import lowest_point, pads_touching, touching_other
from .controller import ArmController
from .path import Path, make_leg
from .result import SkillResult
from .target import Held


class Drop:
    """Set `held` down gently: lower it until it touches something other than the hand, or until its
    lowest point is `release_clearance` above `landing_z` (default: the controller's surface), then
    open and retreat `retreat_height`. With nothing held it opens the gripper, or, already open,
    only dwells (a satisfied skill: a way to wait).
    """

    name = "drop"

    def __init__(self, controller: ArmController):
        self.ctl = controller

    def __call__(
        self, held: Held | None, landing_z: float | None = None, name: str | None = None
    ) -> SkillResult:
        ctl, p = self.ctl, self.ctl.params
        name = name or self.name
        ctl.begin()
        if held is None:
            if ctl.gripper_is_open():
                ctl.hold(p.dwell)
                return ctl.result(name, True, "nothing held; the gripper is open")
            ramp = ctl.gripper_ramp(closed=False)
            ctl.follow(ctl.stand_still(ramp.duration), ramp, converge=False)
            return ctl.result(name, True, "nothing held; opened the gripper")
        surface = ctl.surface_z if landing_z is None else float(landing_z)
        pos, _ = ctl.tool_pose()
        yaw = ctl.tool_yaw()
        drop_by = lowest_point(ctl.model, ctl.data, held.geoms.ids) - (surface + p.release_clearance)
        if drop_by > 1e-3:
            low = pos - [0.0, 0.0, drop_by]

            def landed(c: ArmController) -> str | None:
                return "landed" if touching_other(c.contacts(), held.geoms, c.hand_geoms) else None

            leg = make_leg(
                [pos, low], [yaw, yaw], p.slow_speed if drop_by < 0.05 else p.lower_speed, p.yaw_speed
            )
            reason = ctl.follow(Path((leg,)), monitor=landed, timeout=p.drop_timeout)
            if reason not in ("reached", "landed", "blocked"):
                return ctl.result(name, False, f"lowering: {reason}")
        ramp = ctl.gripper_ramp(closed=False)
        ctl.follow(ctl.stand_still(ramp.duration), ramp, converge=False)
        pos, _ = ctl.tool_pose()
        up = make_leg([pos, pos + [0.0, 0.0, p.retreat_height]], [yaw, yaw], p.lower_speed, p.yaw_speed)
        reason = ctl.follow(Path((up,)), timeout=p.drop_timeout)
        left, right = pads_touching(ctl.contacts(), ctl.pads, held.geoms)
        if left or right:
            return ctl.result(
                name, False, f"the {held.name or 'object'} still touches the pads after opening"
            )
        return ctl.result(name, True, f"released the {held.name or 'object'}")
