"""TOGGLE: press the raised end of a rocker switch down until its hinge passes the other side."""

from __future__ import annotations

import numpy as np

from .controller import ArmController
from .path import Path, make_leg
from .result import SkillResult


def _rotate(v: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """`v` rotated by `angle` [rad] about the unit `axis` (Rodrigues)."""
    c, s = np.cos(angle), np.sin(angle)
    return v * c + np.cross(axis, v) * s + axis * (axis @ v) * (1 - c)


class Toggle:
    """Press the site `press_site` on a hinged rocker down with the closed fingertips until the hinge
    `hinge` passes `target_angle` in the direction `sign` (+1: rise above it, -1: fall below it).

    The fingertips follow the arc the press point sweeps as the rocker turns, to `overshoot` [rad]
    past the target, so the arm never leans on the hinge's limit. Applies only with the tool within
    `toggle_radius` (horizontally) of the press point. Retreats upward and reopens after the press;
    succeeds if the angle is still past the target then.
    """

    overshoot = 0.05
    squeeze = 0.002  # how far below the press point's surface the fingertips aim [m]

    name = "toggle"

    def __init__(self, controller: ArmController):
        self.ctl = controller

    def __call__(
        self, hinge: int, press_site: int, target_angle: float, sign: int, name: str | None = None
    ) -> SkillResult:
        ctl, p = self.ctl, self.ctl.params
        name = name or self.name
        ctl.begin()
        d, m = ctl.data, ctl.model
        hinge_qpos = int(m.jnt_qposadr[hinge])

        def passed() -> bool:
            return bool(sign * (d.qpos[hinge_qpos] - target_angle) >= 0)

        if passed():
            ctl.hold(p.dwell)
            return ctl.result(name, True, f"already past {target_angle:+.2f} rad")
        pos, _ = ctl.tool_pose()
        press = d.site_xpos[press_site].copy()
        off = float(np.linalg.norm(pos[:2] - press[:2]))
        if off > p.toggle_radius:
            return ctl.fail(
                name,
                f"precondition: the tool is {off * 100:.1f} cm beside the press point "
                f"(TOGGLE applies within {p.toggle_radius * 100:.1f} cm; MOVE_TO it first)",
            )
        yaw = ctl.tool_yaw()
        tip = ctl.arm.spec.fingertip_offset
        above = np.array([press[0], press[1], max(pos[2], press[2] + tip + 0.01)])
        ready = make_leg([pos, above], [yaw, yaw], p.slow_speed, p.yaw_speed)
        ctl.follow(Path((ready,)), ctl.gripper_ramp(closed=True), timeout=p.toggle_timeout, converge=False)

        def switched(c: ArmController) -> str | None:
            return "switched" if passed() else None

        anchor, axis = d.xanchor[hinge].copy(), d.xaxis[hinge].copy()
        angle = float(d.qpos[hinge_qpos])
        lo, hi = (float(v) for v in m.jnt_range[hinge]) if m.jnt_limited[hinge] else (-np.pi, np.pi)
        end = float(np.clip(target_angle + sign * self.overshoot, lo, hi))
        arm = d.site_xpos[press_site] - anchor
        lift = np.array([0.0, 0.0, tip - self.squeeze])
        arc = [anchor + _rotate(arm, axis, a - angle) + lift for a in np.linspace(angle, end, 6)]
        press_leg = make_leg([above, *arc], [yaw] * (len(arc) + 1), p.press_speed, p.yaw_speed)
        reason = ctl.follow(Path((press_leg,)), monitor=switched, timeout=p.toggle_timeout, converge=False)
        pos, _ = ctl.tool_pose()
        up = make_leg([pos, pos + [0.0, 0.0, p.retreat_height]], [yaw, yaw], p.lower_speed, p.yaw_speed)
        ctl.follow(Path((up,)), ctl.gripper_ramp(closed=False), timeout=p.toggle_timeout, converge=False)
        angle = float(d.qpos[hinge_qpos])
        if passed():
            return ctl.result(name, True, f"switched (hinge at {angle:+.2f} rad)")
        return ctl.result(
            name,
            False,
            f"pressed ({reason}) but the hinge is at {angle:+.2f} rad, not past {target_angle:+.2f}",
        )
