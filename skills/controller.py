"""The closed-loop Cartesian controller every skill runs on.

Each control step: the target pose at the end of the step is read off a `Path`, one differential IK
step moves the IK reference toward it, the reference joint angles go to the arm's position actuators
(with velocity feed-forward, so the servos do not lag), the gripper command follows its ramp, and
the physics advances one control period through ONE call of the caller's `step_fn(n, ctrl)`, which
ramps the commands linearly to their new values over the period's physics steps (a step in a
position command is a step in force, kp x step). After the step the measured tool pose is checked:
reached, blocked (the tool stays far from its commanded pose), a skill's own stop condition, or out
of time. The IK reference starts each skill from the measured joint angles.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import mujoco
import numpy as np

from .arm import ArmIds, ArmSpec
from .contact import GeomSet, contact_pairs
from .errors import IKError, SkillConfigError
from .ik import ArmIK, yaw_of
from .kinematics import BodyPoseMirror
from .params import SkillParams
from .path import Path, make_leg, wrap_angle
from .result import SkillResult


class StepFn(Protocol):
    """Advances the simulation by `n` physics steps (e.g. `KitchenSim.step`, or `mujoco_stepper`).

    With `ctrl` (the full command vector, (nu,)), `data.ctrl` moves linearly from its current value to
    `ctrl` over the `n` steps, a slice before each physics step, reaching it at the last; without, the
    commands stay as they are. The callee must not keep a reference to `ctrl`.
    """

    def __call__(self, n: int, ctrl: np.ndarray | None = None) -> None: ...


def mujoco_stepper(model: mujoco.MjModel, data: mujoco.MjData) -> StepFn:
    """A `StepFn` on plain MuJoCo: `mj_step`, with the linear command ramp of the protocol."""

    def step(n: int, ctrl: np.ndarray | None = None) -> None:
        if ctrl is None:
            if n > 0:
                mujoco.mj_step(model, data, nstep=n)
            return
        target = np.array(ctrl, dtype=float)
        if target.shape != (model.nu,):
            raise SkillConfigError(
                f"ctrl must hold the model's {model.nu} commands, got shape {target.shape}"
            )
        start = data.ctrl.copy()
        delta = target - start
        for i in range(1, n):
            np.multiply(delta, i / n, out=data.ctrl)
            data.ctrl += start
            mujoco.mj_step(model, data)
        data.ctrl[:] = target
        if n > 0:
            mujoco.mj_step(model, data)

    return step


@dataclass(frozen=True)
class GripperRamp:
    """Gripper command ramped linearly from `start` to `end` [m] over `duration` [s] from `t0` [s]."""

    start: float
    end: float
    duration: float
    t0: float = 0.0

    def __call__(self, t: float) -> float:
        if self.duration <= 0:
            return self.end
        f = min(max((t - self.t0) / self.duration, 0.0), 1.0)
        return self.start + f * (self.end - self.start)


Monitor = Callable[["ArmController"], "str | None"]
"""Called after every control step; a returned string ends the motion with that reason."""


class ArmController:
    """Drives one arm in one simulation through mink IK.

    model, data: the simulation; the controller writes only `data.ctrl` of the arm and gripper
    arm: names of the arm's parts
    step_fn: advances the simulation by n physics steps, ramping the commands (`StepFn`); default
        `mujoco_stepper(model, data)`. It is called once per control step.
    ik_model: the model IK runs on (default: `model`); e.g. `kinematics.kinematic_model(...)`, whose
        fixture bodies are mirrored from `model` at every skill start
    collision_pairs: (geoms A, geoms B) name groups in `ik_model` kept apart by the IK
    posture: nominal arm pose (n,) [rad] the IK is pulled toward (default: the pose at construction)
    surface_z: height of the work surface [m]; skills' heights are relative to it
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        arm: ArmSpec,
        step_fn: StepFn | None = None,
        params: SkillParams | None = None,
        *,
        ik_model: mujoco.MjModel | None = None,
        collision_pairs: Sequence[tuple[Sequence[int | str], Sequence[int | str]]] = (),
        posture: np.ndarray | None = None,
        surface_z: float = 0.0,
    ):
        self.model, self.data = model, data
        self.step_fn: StepFn = step_fn if step_fn is not None else mujoco_stepper(model, data)
        self.params = p = params or SkillParams()
        self.arm = ArmIds.resolve(model, arm)
        self.n_physics = p.physics_steps_per_control(model.opt.timestep)
        self.dt = self.n_physics * float(model.opt.timestep)
        ik_model = model if ik_model is None else ik_model
        self.ik = ArmIK(ik_model, arm.arm_joints, arm.tcp_site, p.ik, collision_pairs)
        self._mirror = BodyPoseMirror(model, ik_model) if ik_model is not model else None
        self._ik_site = mujoco.mj_name2id(ik_model, mujoco.mjtObj.mjOBJ_SITE, arm.tcp_site)
        q = data.qpos[self.arm.qpos]
        self.posture = np.array(q if posture is None else posture, dtype=float)
        if self.posture.shape != q.shape:
            raise SkillConfigError(f"posture must have shape {q.shape}, got {self.posture.shape}")
        self.surface_z = float(surface_z)
        # Velocity feed-forward: a position servo following a moving target lags it by
        # (kv + damping) / kp times its speed.
        kp = model.actuator_gainprm[self.arm.actuators, 0]
        kv = -model.actuator_biasprm[self.arm.actuators, 2] + model.dof_damping[self.arm.dofs]
        self._lead = np.where(kp > 0, kv / np.where(kp > 0, kp, 1.0), 0.0)
        self._lead_rate = self._lead / self.dt  # lead per unit of reference change over a step
        self._ctrl_lo = model.actuator_ctrlrange[self.arm.actuators, 0]
        self._ctrl_hi = model.actuator_ctrlrange[self.arm.actuators, 1]
        act = self.arm.actuators
        contiguous = bool(np.all(np.diff(act) == 1))
        self._act: slice | np.ndarray = slice(int(act[0]), int(act[-1]) + 1) if contiguous else act
        self._bind_views()
        self.pads = (GeomSet(model, [self.arm.pads[0]]), GeomSet(model, [self.arm.pads[1]]))
        self.hand_geoms = GeomSet(
            model, [g for g in range(model.ngeom) if int(model.geom_bodyid[g]) in self.arm.hand_bodies]
        )
        self.physics_steps = 0
        self.control_steps = 0
        self.ik_calls = 0

    _LIVE = ("_ctrl", "_tcp_xpos", "_ref_xpos")

    def _bind_views(self) -> None:
        self._ctrl = self.data.ctrl  # views, valid for the data's lifetime
        self._tcp_xpos = self.data.site_xpos[self.arm.tcp]
        self._ref_xpos = self.ik.cfg.data.site_xpos[self._ik_site]

    def __getstate__(self) -> dict:
        # A pickled or deep-copied controller gets views into its own (copied) data, not detached arrays.
        return {k: v for k, v in self.__dict__.items() if k not in self._LIVE}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind_views()

    # -- measurements -------------------------------------------------------------------------
    def tool_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Measured (position (3,), rotation (3, 3)) of the tool site."""
        d, s = self.data, self.arm.tcp
        return d.site_xpos[s].copy(), d.site_xmat[s].reshape(3, 3).copy()

    def tool_yaw(self) -> float:
        return yaw_of(self.data.site_xmat[self.arm.tcp])

    def reference_position(self) -> np.ndarray:
        """Tool position of the IK reference [m]."""
        return self.ik.cfg.data.site_xpos[self._ik_site].copy()

    def gripper_command(self) -> float:
        return float(self.data.ctrl[self.arm.gripper])

    def gripper_ramp(self, closed: bool, t0: float = 0.0, opening: float | None = None) -> GripperRamp:
        """A ramp of the gripper command to fully closed, or open (to `opening` [m] if given, clipped
        to the command range), its duration scaled by the way left."""
        lo, hi = self.arm.gripper_range
        g0 = self.gripper_command()
        g1 = lo if closed else (hi if opening is None else float(np.clip(opening, lo, hi)))
        full = self.params.gripper_close_time if g1 < g0 else self.params.gripper_open_time
        return GripperRamp(g0, g1, full * abs(g1 - g0) / max(hi - lo, 1e-9), t0)

    def gripper_is_open(self) -> bool:
        lo, hi = self.arm.gripper_range
        return self.gripper_command() >= hi - 0.02 * (hi - lo)

    def stand_still(self, duration: float) -> Path:
        """A path that keeps the tool where it is for `duration` [s]."""
        pos, yaw = self.tool_pose()[0], self.tool_yaw()
        return Path((make_leg([pos, pos], [yaw, yaw], 1.0, 1.0, duration),))

    def gripper_opening(self) -> float:
        """Measured gripper opening (the gripper actuator's length) [m]."""
        return float(self.data.actuator_length[self.arm.gripper])

    def contacts(self) -> np.ndarray:
        return contact_pairs(self.data)

    @property
    def sim_time_used(self) -> float:
        return self.physics_steps * float(self.model.opt.timestep)

    # -- execution ----------------------------------------------------------------------------
    def begin(self) -> None:
        """Start a skill: reset the step counters, mirror the fixtures, start IK from the measured arm."""
        self.physics_steps = 0
        self.control_steps = 0
        if self._mirror is not None:
            self._mirror()
        self.ik.sync(self.data.qpos[self.arm.qpos])
        self.ik.set_posture(self.posture)

    def result(self, name: str, success: bool, reason: str) -> SkillResult:
        return SkillResult(name, success, reason, self.sim_time_used, self.control_steps, self.physics_steps)

    def _command(self, arm_ctrl: np.ndarray, gripper: float | None) -> None:
        """One control step: the arm (and gripper) commands ramp to their new values over it."""
        target = self._ctrl.copy()
        target[self._act] = arm_ctrl
        if gripper is not None:
            target[self.arm.gripper] = gripper
        self.step_fn(self.n_physics, ctrl=target)
        self.physics_steps += self.n_physics
        self.control_steps += 1

    def _arm_command(self, q: np.ndarray, q_prev: np.ndarray | None) -> np.ndarray:
        """Arm commands for reference `q` reached from `q_prev` over a step (None: at rest), in range."""
        c = q + self._lead_rate * (q - q_prev) if q_prev is not None else q.copy()
        np.maximum(c, self._ctrl_lo, out=c)
        return np.minimum(c, self._ctrl_hi, out=c)

    def hold(self, duration: float) -> None:
        """Keep every command as it is for `duration` [s] (rounded up to whole control steps)."""
        for _ in range(max(1, int(np.ceil(duration / self.dt - 1e-9)))):
            self.step_fn(self.n_physics)
            self.physics_steps += self.n_physics
            self.control_steps += 1

    def track(self, position: np.ndarray, yaw: float, gripper: float) -> bool:
        """One control step toward a top-down tool pose, for a caller that plans its own motion.

        One IK step moves the reference toward `position` (3,) [m] with the tool's x axis at `yaw`
        [rad]; the arm commands (with velocity feed-forward) and the gripper command `gripper` [m]
        (clipped to its range) ramp to their new values over the step; the physics runs one control
        period (`dt` [s]) through `step_fn`. Call `begin()` once before the first call (e.g. at an
        episode's reset). Returns False if the IK found no solution: the arm then holds its reference
        for the step (time still passes).
        """
        pos = np.asarray(position, dtype=float)
        if pos.shape != (3,) or not np.isfinite(pos).all() or not np.isfinite(yaw):
            raise SkillConfigError(
                f"track needs a finite tool position (3,) [m] and yaw [rad], got {position!r}, {yaw!r}"
            )
        lo, hi = self.arm.gripper_range
        grip = float(np.clip(gripper, lo, hi))
        q_prev = self.ik.arm_q()
        try:
            q = self.ik.step_down(pos, float(yaw), self.dt)
        except IKError:
            self._command(self._arm_command(q_prev, None), grip)
            return False
        self.ik_calls += 1
        self._command(self._arm_command(q, q_prev), grip)
        return True

    def _hold_arm(self) -> None:
        # Drop the velocity lead, so a held arm does not creep past its last target.
        self._ctrl[self._act] = self._arm_command(self.ik.arm_q(), None)

    def fail(self, name: str, reason: str) -> SkillResult:
        """End a skill as failed after `params.fail_time` of holding still (one control step by default:
        a failed skill still advances time, but little)."""
        self.hold(self.params.fail_time)
        return self.result(name, False, reason)

    def follow(
        self,
        path: Path,
        gripper: GripperRamp | None = None,
        monitor: Monitor | None = None,
        timeout: float = 10.0,
        tolerance: float | None = None,
        converge: bool = True,
    ) -> str:
        """Track `path` with the tool; returns why it stopped.

        "reached": the path ended and the tool came within `tolerance` [m] (default
        `params.position_tolerance`) and `params.yaw_tolerance` of its end (at once if not `converge`);
        "blocked": the tool stayed `params.blocked_error` from its commanded pose for
        `params.blocked_time`; "not converged": the settle time ran out after the path's end;
        "timeout"; "ik failed: ..."; or the monitor's reason.
        """
        p, d, arm = self.params, self.data, self.arm
        tol = p.position_tolerance if tolerance is None else tolerance
        end_pos, end_yaw = path.end
        blocked_steps = max(1, round(p.blocked_time / self.dt))
        tool, ref, dist = self._tcp_xpos, self._ref_xpos, mujoco.mju_dist3
        far = 0
        k = 0
        q_prev = self.ik.arm_q()
        q = q_prev
        last_pos: np.ndarray | None = None
        last_yaw = 0.0
        while True:
            t = (k + 1) * self.dt
            pos, yaw = path.sample(t)
            # A target the IK reference already sits on (a pause, a gripper ramp) needs no new solve.
            still = (
                last_pos is not None
                and yaw == last_yaw
                and bool((pos == last_pos).all())
                and self.ik.error()[0] < 1e-4
            )
            if not still:
                try:
                    q = self.ik.step_down(pos, yaw if t < path.duration else end_yaw, self.dt)
                except IKError as e:
                    # Hold where the arm is: a failed skill still takes time (`fail_time`).
                    self._hold_arm()
                    self.hold(p.fail_time)
                    return f"ik failed: {e}"
                self.ik_calls += 1
                last_pos, last_yaw = pos, yaw
            moving = t < path.duration + self.dt
            self._command(
                self._arm_command(q, q_prev if moving else None), None if gripper is None else gripper(t)
            )
            q_prev = q
            k += 1
            if monitor is not None:
                reason = monitor(self)
                if reason is not None:
                    self._hold_arm()
                    return reason
            if dist(tool, ref) > p.blocked_error:
                far += 1
                if far >= blocked_steps:
                    self._hold_arm()
                    return "blocked"
            else:
                far = 0
            if t >= path.duration and (gripper is None or t >= gripper.t0 + gripper.duration):
                if not converge:
                    return "reached"
                err = dist(tool, end_pos)
                yaw_err = abs(wrap_angle(yaw_of(d.site_xmat[arm.tcp]) - end_yaw))
                if err <= tol and yaw_err <= p.yaw_tolerance:
                    return "reached"
                if t >= path.duration + p.settle_time:
                    return f"not converged ({err * 1e3:.1f} mm, {yaw_err:.3f} rad off)"
            if t >= timeout:
                self._hold_arm()
                return "timeout"
