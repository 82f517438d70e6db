"""Differential inverse kinematics on mink for any arm in any MuJoCo model.

`ArmIK` wraps one `mink.Configuration` of the full model with every non-arm dof frozen exactly (so the QP
cannot "move" free objects), a frame task on a site, a posture regulariser and configuration/velocity
limits. It is the piece every skill uses; it never touches the simulation's `MjData`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mink
import mujoco
import numpy as np


class IKError(RuntimeError):
    """The IK problem had no solution (infeasible QP or a non-finite result)."""


@dataclass(frozen=True)
class IKParams:
    """Weights and limits of the IK problem.

    position_cost, orientation_cost: frame task weights (per metre / per radian)
    posture_cost: posture regulariser weight (kept <= 1e-3: larger ones bias the solution off target)
    lm_damping: Levenberg-Marquardt damping of the frame task
    damping: QP damping
    max_joint_speed: velocity limit for every arm joint [rad/s]
    """

    position_cost: float = 1.0
    orientation_cost: float = 0.5
    posture_cost: float = 1e-3
    lm_damping: float = 0.1
    damping: float = 1e-3
    max_joint_speed: float = 2.0

    def __post_init__(self) -> None:
        for name in ("position_cost", "orientation_cost", "posture_cost", "lm_damping", "damping"):
            if getattr(self, name) < 0:
                raise ValueError(f"IKParams.{name} must be >= 0, got {getattr(self, name)}")
        if self.max_joint_speed <= 0:
            raise ValueError(f"IKParams.max_joint_speed must be > 0 rad/s, got {self.max_joint_speed}")


def rotation_z_down(yaw: float) -> np.ndarray:
    """(3, 3) rotation of a tool frame pointing down (z to -z world) with its x axis at `yaw` [rad]."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])


class ArmIK:
    """IK for the joints `arm_joints` of `model`, driving the site `site`.

    The configuration is private: call `sync(qpos)` with the simulation's qpos before solving.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        arm_joints: Sequence[str],
        site: str,
        params: IKParams | None = None,
        collision_pairs: Sequence[tuple[Sequence[int], Sequence[int]]] = (),
    ):
        self.model = model
        self.params = p = params or IKParams()
        self.site = site
        joint_ids = [model.joint(j).id for j in arm_joints]
        self.qpos_adr = np.array([model.jnt_qposadr[j] for j in joint_ids])
        self.dof_adr = np.array([model.jnt_dofadr[j] for j in joint_ids])
        self.cfg = mink.Configuration(model)
        hinge_slide = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        limited = [
            j
            for j in range(model.njnt)
            if int(model.jnt_limited[j]) and int(model.jnt_type[j]) in hinge_slide
        ]
        self._limited_qpos = np.array([model.jnt_qposadr[j] for j in limited], dtype=int)
        self._lo = model.jnt_range[limited, 0] + 1e-6
        self._hi = model.jnt_range[limited, 1] - 1e-6
        self.frame = mink.FrameTask(
            site,
            "site",
            position_cost=p.position_cost,
            orientation_cost=p.orientation_cost,
            lm_damping=p.lm_damping,
        )
        self.posture = mink.PostureTask(model, cost=p.posture_cost)
        frozen = [i for i in range(model.nv) if i not in set(self.dof_adr.tolist())]
        self.constraints = [mink.DofFreezingTask(model, dof_indices=frozen)] if frozen else []
        self.limits: list = [
            mink.ConfigurationLimit(model),
            mink.VelocityLimit(model, {j: p.max_joint_speed for j in arm_joints}),
        ]
        if collision_pairs:
            self.limits.append(
                mink.CollisionAvoidanceLimit(
                    model,
                    geom_pairs=[(list(a), list(b)) for a, b in collision_pairs],
                    minimum_distance_from_collisions=0.005,
                    collision_detection_distance=0.05,
                )
            )

    def sync(self, qpos: np.ndarray) -> None:
        """Set the IK configuration to the simulation's qpos (clipped inside the joint limits)."""
        q = np.array(qpos, dtype=float)
        # Contacts can push any limited joint a hair past its limit; the QP is infeasible from there.
        q[self._limited_qpos] = np.clip(q[self._limited_qpos], self._lo, self._hi)
        self.cfg.update(q)

    def set_posture(self, qpos: np.ndarray) -> None:
        self.posture.set_target(np.asarray(qpos, dtype=float))

    def site_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(position (3,), rotation (3, 3)) of the site in the IK configuration."""
        T = self.cfg.get_transform_frame_to_world(self.site, "site")
        return T.translation(), T.rotation().as_matrix()

    def step(self, position: np.ndarray, rotation: np.ndarray, dt: float) -> np.ndarray:
        """One differential IK step toward the target; integrates the configuration; returns arm q (n,)."""
        target = mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(rotation), np.asarray(position))
        self.frame.set_target(target)
        try:
            v = mink.solve_ik(
                self.cfg,
                [self.frame, self.posture],
                dt,
                solver="daqp",
                damping=self.params.damping,
                limits=self.limits,
                constraints=self.constraints,
            )
        except mink.NoSolutionFound as e:
            raise IKError(f"no IK solution toward {np.round(position, 3).tolist()}: {e}") from e
        if not np.all(np.isfinite(v)):
            raise IKError("IK returned a non-finite velocity")
        self.cfg.integrate_inplace(v, dt)
        return self.cfg.q[self.qpos_adr].copy()

    def error(self) -> tuple[float, float]:
        """(position error [m], orientation error [rad]) of the current configuration to the last target."""
        e = self.frame.compute_error(self.cfg)
        return float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))

    def solve(
        self,
        position: np.ndarray,
        rotation: np.ndarray,
        dt: float = 0.02,
        max_iters: int = 300,
        tol: float = 1e-3,
    ) -> tuple[np.ndarray, bool]:
        """Iterate to convergence (pure kinematics): (arm q, converged within tol [m] and 10*tol [rad])."""
        q = self.cfg.q[self.qpos_adr].copy()
        for _ in range(max_iters):
            q = self.step(position, rotation, dt)
            pe, re = self.error()
            if pe < tol and re < 10 * tol:
                return q, True
        return q, False
