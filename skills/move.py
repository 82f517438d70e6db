"""MOVE_TO: lift, traverse and lower the tool, or the object it holds, to a target pose."""

from __future__ import annotations

import mujoco
import numpy as np

from .contact import lowest_point, others_touched, pads_touching
from .controller import ArmController
from .ik import rotation_z_down
from .path import Path, make_leg
from .result import SkillResult
from .target import Held, Pose


class MoveTo:
    """Move the tool to `target`, or, holding `held`, bring the held body's frame to `target.position`.

    The path rises until the lowest point of the hand (or of the held object) is
    `travel_clearance` above the surface, traverses at that height while turning to the target
    heading, and lowers straight down onto the target. An empty hand opens on the way; a holding hand
    stays closed, and the move fails if the object leaves the pads.

    A held object that touches anything but the hand and what rides on it while it is lowered (say a
    meatball lying on the burner the butter is brought to) stops the arm, which then lifts it `reflex_backoff` back up: the
    move ends "blocked: the butter touched meatball/ball", like a real arm's collision reflex, instead
    of driving the object on into what is below it (a position-controlled arm presses the soft
    contacts ~1 cm deep, and releasing that squeeze later threw the other object off the counter).
    """

    name = "move_to"

    def __init__(self, controller: ArmController):
        self.ctl = controller

    def tool_target(self, target: Pose, held: Held | None = None) -> Pose:
        """The tool pose that puts `held` (rigidly carried, as it sits in the hand now) at the target."""
        if held is None:
            return target
        pos, rot = self.ctl.tool_pose()
        offset_local = rot.T @ (self.ctl.data.xpos[held.body] - pos)
        return Pose(target.position - rotation_z_down(target.yaw) @ offset_local, target.yaw)

    def __call__(
        self,
        target: Pose,
        held: Held | None = None,
        turn: float | None = None,
        opening: float | None = None,
        name: str | None = None,
    ) -> SkillResult:
        """Run the move. `turn`: the tool's total turn about the vertical [rad], for a caller that must
        choose the way round (a wrist near its limit); default: the short way to `target.yaw`.
        `opening`: gripper command an empty hand arrives with [m] (default: fully open), e.g. the
        object's half width plus a margin, so open fingers do not land on what is beside it."""
        ctl, p = self.ctl, self.ctl.params
        name = name or self.name
        ctl.begin()
        goal = self.tool_target(target, held)
        start, _ = ctl.tool_pose()
        start_yaw = ctl.tool_yaw()
        end_yaw = goal.yaw if turn is None else start_yaw + float(turn)
        fingertips = start[2] - ctl.arm.spec.fingertip_offset
        low = (
            fingertips if held is None else min(fingertips, lowest_point(ctl.model, ctl.data, held.geoms.ids))
        )
        # Tool height that puts the lowest point at the travel clearance.
        travel_z = ctl.surface_z + p.travel_clearance + (start[2] - low)
        travel_z = max(travel_z, goal.position[2])
        above_goal = np.array([*goal.position[:2], travel_z])
        speed = p.move_speed if held is None else p.carry_speed
        yaw_speed = p.yaw_speed if held is None else p.carry_yaw_speed
        accel = p.move_accel if held is None else p.carry_accel
        legs = []
        if np.linalg.norm(goal.position[:2] - start[:2]) < 0.01 and abs(travel_z - goal.position[2]) < 0.03:
            legs.append(
                make_leg(
                    [start, goal.position],
                    [start_yaw, end_yaw],
                    speed,
                    yaw_speed,
                    unwrap=turn is None,
                    accel=accel,
                )
            )
        else:
            # A hand above the travel height heads straight for the point above the goal.
            via = [start] if start[2] >= travel_z else [start, np.array([*start[:2], travel_z])]
            yaws = [start_yaw] * len(via) + [end_yaw]
            legs.append(
                make_leg([*via, above_goal], yaws, speed, yaw_speed, unwrap=turn is None, accel=accel)
            )
            end_yaw = legs[-1].yaws[-1]
            if travel_z - goal.position[2] > 1e-4:
                legs.append(
                    make_leg(
                        [above_goal, goal.position],
                        [end_yaw, end_yaw],
                        p.lower_speed,
                        p.yaw_speed,
                        accel=accel,
                    )
                )
        path = Path(tuple(legs))
        gripper = ctl.gripper_ramp(closed=False, opening=opening) if held is None else None

        # The lowering leg, the last one when there are two, starts at the first one's end.
        # What it touches as the lowering begins travels with it (the butter in a carried pot).
        lowering_from = legs[0].duration if len(legs) > 1 else 0.0
        steps = 0
        riding: set[int] | None = None

        def still_holding(c: ArmController) -> str | None:
            nonlocal steps, riding
            steps += 1
            obj = held.name or "object"  # type: ignore[union-attr]
            pairs = c.contacts()
            left, right = pads_touching(pairs, c.pads, held.geoms)  # type: ignore[union-attr]
            if not (left or right):
                return f"dropped the {obj} on the way"
            if steps * c.dt >= lowering_from:
                touched = others_touched(pairs, held.geoms, c.hand_geoms)  # type: ignore[union-attr]
                if riding is None:
                    riding = set(touched)
                hit = [g for g in touched if g not in riding]
                if hit:
                    what = mujoco.mj_id2name(c.model, mujoco.mjtObj.mjOBJ_GEOM, hit[0]) or f"geom {hit[0]}"
                    return f"blocked: the {obj} touched {what}"
            return None

        monitor = still_holding if held is not None else None
        reason = ctl.follow(path, gripper, monitor, timeout=p.move_timeout)
        if reason.startswith("blocked: the"):
            # The reflex: relieve what the object presses on before anything else happens.
            pos = ctl.tool_pose()[0]
            yaw = ctl.tool_yaw()
            up = make_leg([pos, pos + [0.0, 0.0, p.reflex_backoff]], [yaw, yaw], p.slow_speed, p.yaw_speed)
            ctl.follow(Path((up,)), None, None, timeout=p.move_timeout, converge=False)
        elif reason == "reached" and held is not None:
            # What the hand holds sits a little differently after the trip: aim it once more.
            error = target.position - ctl.data.xpos[held.body]
            if np.linalg.norm(error) > p.position_tolerance:
                pos = ctl.tool_pose()[0]
                yaw = ctl.tool_yaw()
                fix = make_leg([pos, pos + error], [yaw, yaw], p.slow_speed, p.yaw_speed, accel=accel)
                steps, lowering_from, riding = 0, 0.0, None
                reason = ctl.follow(Path((fix,)), None, monitor, timeout=p.move_timeout)
        return ctl.result(name, reason == "reached", reason)
