"""The skills' parameters: one frozen, validated dataclass (heights are relative to a given surface)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from .errors import SkillConfigError
from .ik import IKParams


@dataclass(frozen=True)
class SkillParams:
    """Rates, speeds, heights, tolerances and timeouts of the skills.

    control_dt: control period: one IK step and one joint-target update [s]; a whole multiple of the
        physics timestep
    move_speed: peak tool speed of an empty hand's traverse [m/s]
    carry_speed: peak speed while holding an object [m/s]
    move_accel: peak tool acceleration of an empty hand's move [m/s^2]
    carry_accel: peak acceleration while holding an object [m/s^2] (what the grip must withstand)
    lower_speed: peak speed of the final vertical approach of a move [m/s]
    slow_speed: peak speed of short precise motions: grasp approach, lowering to release [m/s]
    press_speed: peak fingertip speed while pressing a switch [m/s] (slow enough that the hinge
        turns only a little per control step, so the press stops close to its target angle)
    yaw_speed: peak rate of the tool's turn about the vertical [rad/s]
    carry_yaw_speed: peak turn rate while holding an object [rad/s]
    travel_clearance: height of the lowest point of the hand, or of the held object, above the
        surface during a traverse [m]
    position_tolerance: distance of the tool (or the held object) to its target that ends a move [m]
    yaw_tolerance: heading error that ends a move [rad]
    settle_time: time allowed after the path's end to come within tolerance [s]
    blocked_error: tool distance from its commanded pose that counts as blocked [m]
    blocked_time: time the tool must stay that far off to end the skill as blocked [s]
    dwell: time a deliberate wait holds still [s]: DROP with an empty, open hand, TOGGLE on a switch
        already past its target (a satisfied skill: a way to wait)
    fail_time: time a failed precondition (or an IK failure) holds still [s], rounded up to whole
        control steps: the default is one control step, the original's single zero-motion step, so a
        skill that cannot apply costs little simulated time
    gripper_close_time: ramp time of the gripper command from open to closed [s] (a step slams the
        fingers into the object)
    gripper_open_time: ramp time from closed to open [s]
    grasp_radius: distance of the tool to the grasp point within which GRASP applies [m]
    grasp_lift: height GRASP lifts the object to check that it comes along [m]
    grasp_lift_ratio: fraction of the hand's lift the object must follow for a grasp to succeed
    release_clearance: height above the surface below at which DROP releases a lowered object [m]
    retreat_height: height DROP and TOGGLE retreat upward at the end [m]
    reflex_backoff: how far MOVE_TO lifts a held object back up after it touched something on the
        way down (the collision reflex), so that nothing stays squeezed under it [m]
    toggle_radius: horizontal distance of the tool to the press point within which TOGGLE applies [m]
    move_timeout, grasp_timeout, drop_timeout, toggle_timeout: simulated-time limits [s]
    ik: the IK problem's weights and limits
    """

    control_dt: float = field(default=0.08, metadata={"help": "control period [s]"})
    move_speed: float = 1.0
    carry_speed: float = 0.6
    move_accel: float = 8.0
    carry_accel: float = 1.5
    lower_speed: float = 0.5
    slow_speed: float = 0.2
    press_speed: float = 0.1
    yaw_speed: float = 3.0
    carry_yaw_speed: float = 2.0
    travel_clearance: float = 0.15
    position_tolerance: float = 0.005
    yaw_tolerance: float = 0.05
    settle_time: float = 0.8
    blocked_error: float = 0.03
    blocked_time: float = 0.24
    dwell: float = 0.24
    fail_time: float = 0.08
    gripper_close_time: float = 0.3
    gripper_open_time: float = 0.2
    grasp_radius: float = 0.025
    grasp_lift: float = 0.05
    grasp_lift_ratio: float = 0.7
    release_clearance: float = 0.005
    retreat_height: float = 0.06
    reflex_backoff: float = 0.01
    toggle_radius: float = 0.03
    move_timeout: float = 8.0
    grasp_timeout: float = 4.0
    drop_timeout: float = 5.0
    toggle_timeout: float = 5.0
    ik: IKParams = field(default_factory=IKParams)

    def __post_init__(self) -> None:
        may_be_zero = {"release_clearance"}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "ik":
                continue
            lowest_ok = value >= 0 if f.name in may_be_zero else value > 0
            if not (isinstance(value, (int, float)) and math.isfinite(value) and lowest_ok):
                bound = ">= 0" if f.name in may_be_zero else "> 0"
                raise SkillConfigError(f"SkillParams.{f.name} must be a finite number {bound}, got {value!r}")
        if not self.grasp_lift_ratio <= 1:
            raise SkillConfigError(
                f"SkillParams.grasp_lift_ratio must lie in (0, 1], got {self.grasp_lift_ratio}"
            )
        if self.ik.collision_detection_distance < self.move_speed * self.control_dt:
            raise SkillConfigError(
                f"ik.collision_detection_distance ({self.ik.collision_detection_distance} m) must exceed the "
                f"per-step motion move_speed * control_dt = {self.move_speed * self.control_dt:.3f} m, or the "
                "collision limit can be stepped through; raise it or lower move_speed/control_dt"
            )

    def physics_steps_per_control(self, timestep: float) -> int:
        """Physics steps per control step for a model with this `timestep` [s]."""
        n = round(self.control_dt / timestep)
        if n < 1 or abs(n * timestep - self.control_dt) > 1e-9:
            raise SkillConfigError(
                f"control_dt {self.control_dt} s is not a whole multiple of the physics timestep {timestep} s; "
                f"use e.g. {max(1, n) * timestep:g}"
            )
        return n
