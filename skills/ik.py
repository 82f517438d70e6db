"""Differential inverse kinematics on mink for any arm in any MuJoCo model.

`ArmIK` holds one `mink.Configuration` of an IK model (the simulation's model, or the smaller one from
`kinematics.kinematic_model`), a frame task on the tool site, a posture task toward a nominal pose, and
mink's configuration, velocity and (optionally) collision-avoidance limits. Every dof that is not an
arm joint is held exactly still. It never touches the simulation's `MjData`.

`step` builds the same QP as `mink.solve_ik` with a `DofFreezingTask` on the non-arm dofs, but solves it
over the arm's dofs only, with the configuration and velocity limits (both boxes on a hinge arm) as
simple bounds, straight with daqp: it is the per-control-step hot path, and `mink.solve_ik`'s generic
assembly costs more than the physics it drives. `step_reference` solves through `mink.solve_ik`;
tests check that the two agree.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import daqp
import mink
import mujoco
import numpy as np

from .errors import IKError, SkillConfigError

__all__ = ["ArmIK", "IKError", "IKParams", "rotation_z_down", "yaw_of"]


@dataclass(frozen=True)
class IKParams:
    """Weights and limits of the IK problem.

    position_cost: frame task position weight [1/m]
    orientation_cost: frame task orientation weight [1/rad]
    posture_cost: posture regulariser weight (kept <= 1e-2: larger ones bias the solution off target)
    lm_damping: Levenberg-Marquardt damping of the frame task
    damping: QP damping on every dof
    max_joint_speed: velocity limit of every arm joint [rad/s]
    limit_gain: configuration-limit gain in (0, 1] (fraction of the distance to a limit one step may use)
    collision_min_distance: distance kept between collision-pair geoms [m]
    collision_detection_distance: distance below which a pair constrains the step [m]; keep it above the
        per-step motion (speed x control period)
    collision_gain: fraction of the remaining gap one step may close, in (0, 1]
    """

    position_cost: float = 1.0
    orientation_cost: float = 0.5
    posture_cost: float = 1e-3
    lm_damping: float = 0.1
    damping: float = 1e-3
    max_joint_speed: float = 2.0
    limit_gain: float = 0.95
    collision_min_distance: float = 0.002
    collision_detection_distance: float = 0.06
    collision_gain: float = 0.85

    def __post_init__(self) -> None:
        for name in ("position_cost", "orientation_cost", "posture_cost", "lm_damping", "damping"):
            if not getattr(self, name) >= 0:
                raise SkillConfigError(f"IKParams.{name} must be >= 0, got {getattr(self, name)}")
        if not self.max_joint_speed > 0:
            raise SkillConfigError(f"IKParams.max_joint_speed must be > 0 rad/s, got {self.max_joint_speed}")
        for name in ("limit_gain", "collision_gain"):
            if not 0 < getattr(self, name) <= 1:
                raise SkillConfigError(f"IKParams.{name} must lie in (0, 1], got {getattr(self, name)}")
        if not 0 <= self.collision_min_distance < self.collision_detection_distance:
            raise SkillConfigError(
                "need 0 <= collision_min_distance < collision_detection_distance [m], got "
                f"{self.collision_min_distance} and {self.collision_detection_distance}"
            )


def rotation_z_down(yaw: float) -> np.ndarray:
    """(3, 3) rotation of a tool frame pointing down (z to -z world) with its x axis at `yaw` [rad]."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])


def yaw_of(rotation: np.ndarray) -> float:
    """Heading [rad] of a rotation's x axis in the world xy plane."""
    r = np.asarray(rotation).reshape(3, 3)
    return float(np.arctan2(r[1, 0], r[0, 0]))


class ArmIK:
    """IK for the joints `arm_joints` of `model`, driving the site `site`.

    collision_pairs: (geoms A, geoms B) groups, by name or id in `model`; each A-B pair is kept
        `IKParams.collision_min_distance` apart.
    The configuration is private: call `sync(arm_q)` with the simulation's arm joint angles first.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        arm_joints: Sequence[str],
        site: str,
        params: IKParams | None = None,
        collision_pairs: Sequence[tuple[Sequence[int | str], Sequence[int | str]]] = (),
    ):
        self.model = model
        self.params = p = params or IKParams()
        self.site = site
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site) < 0:
            raise SkillConfigError(f"IK model has no site {site!r}")
        joint_ids = []
        for j in arm_joints:
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)
            if jid < 0:
                raise SkillConfigError(f"IK model has no joint {j!r}")
            if int(model.jnt_type[jid]) != int(mujoco.mjtJoint.mjJNT_HINGE):
                raise SkillConfigError(f"arm joint {j!r} must be a hinge joint")
            joint_ids.append(jid)
        self.qpos_adr = np.array([model.jnt_qposadr[j] for j in joint_ids])
        self.dof_adr = np.array([model.jnt_dofadr[j] for j in joint_ids])
        self.cfg = mink.Configuration(model)
        self.frame = mink.FrameTask(
            site,
            "site",
            position_cost=p.position_cost,
            orientation_cost=p.orientation_cost,
            lm_damping=p.lm_damping,
        )
        self.posture = mink.PostureTask(model, cost=p.posture_cost)
        self.posture.set_target(self.cfg.q)
        frozen = [i for i in range(model.nv) if i not in set(self.dof_adr.tolist())]
        self.constraints = [mink.DofFreezingTask(model, dof_indices=frozen)] if frozen else []
        self.config_limit = mink.ConfigurationLimit(model, gain=p.limit_gain)
        self.velocity_limit = mink.VelocityLimit(model, {j: p.max_joint_speed for j in arm_joints})
        self.collision_limit = (
            mink.CollisionAvoidanceLimit(
                model,
                geom_pairs=[(list(a), list(b)) for a, b in collision_pairs],
                gain=p.collision_gain,
                minimum_distance_from_collisions=p.collision_min_distance,
                collision_detection_distance=p.collision_detection_distance,
            )
            if collision_pairs
            else None
        )
        self.limits: list = [self.config_limit, self.velocity_limit]
        if self.collision_limit is not None:
            self.limits.append(self.collision_limit)
        # Box bounds of the reduced QP, from the mink limits' own data.
        limited_dofs = {int(i) for i in self.config_limit.indices}
        self._lo = np.array([self.config_limit.lower[q] for q in self.qpos_adr])
        self._hi = np.array([self.config_limit.upper[q] for q in self.qpos_adr])
        self._has_limit = np.array([int(d) in limited_dofs for d in self.dof_adr])
        vmax = dict(zip((int(i) for i in self.velocity_limit.indices), self.velocity_limit.limit))
        self._vmax = np.array([vmax[int(d)] for d in self.dof_adr])
        hinge_slide = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        limited = [
            j
            for j in range(model.njnt)
            if int(model.jnt_limited[j]) and int(model.jnt_type[j]) in hinge_slide
        ]
        self._limited_qpos = np.array([model.jnt_qposadr[j] for j in limited], dtype=int)
        self._limited_lo = model.jnt_range[limited, 0] + 1e-6
        self._limited_hi = model.jnt_range[limited, 1] - 1e-6
        self._q = self.cfg.q.copy()
        self._n = len(self.dof_adr)
        self._all_arm = model.nv == self._n and bool(np.all(self.dof_adr == np.arange(model.nv)))
        # Finite stand-ins for "no limit": daqp takes bounds as +-1e30.
        self._hi = np.where(self._has_limit, self._hi, 1e30)
        self._lo = np.where(self._has_limit, self._lo, -1e30)
        self._bounds = np.empty(2 * self._n)
        self._no_rows, self._no_h = np.zeros((0, self._n)), np.zeros(0)
        self._v = np.zeros(model.nv)
        n_rows = self._n + (self.collision_limit.max_num_contacts if self.collision_limit is not None else 0)
        self._sense = np.zeros(n_rows, dtype=np.int32)
        self._init_collision_gate()

    def _init_collision_gate(self) -> None:
        # mink culls pairs by bounding spheres; a counter top's is metres wide, so every arm geom would
        # reach mink's narrow phase every step. A cheaper, still conservative gate runs first: a static
        # geom (welded to the world) is bounded by its world box, a moving one by its sphere; mink's
        # limit is evaluated only when some pair's bounds come within the detection distance.
        if self.collision_limit is None:
            return
        m = self.model
        pairs = np.array(self.collision_limit.geom_id_pairs, dtype=int).reshape(-1, 2)
        static = m.body_weldid[m.geom_bodyid[pairs]] == 0  # (p, 2)
        swap = static[:, 0] & ~static[:, 1]
        pairs[swap] = pairs[swap][:, ::-1]
        self._gate_a, self._gate_b = pairs[:, 0], pairs[:, 1]  # b static whenever either is
        self._gate_static_b = m.body_weldid[m.geom_bodyid[self._gate_b]] == 0
        self._gate_r = m.geom_rbound[self._gate_a] + np.where(
            self._gate_static_b, 0.0, m.geom_rbound[self._gate_b]
        )
        self._gate_center = np.zeros((len(pairs), 3))
        self._gate_half = np.zeros((len(pairs), 3))

    def _update_static_bounds(self) -> None:
        if self.collision_limit is None:
            return
        d, m = self.cfg.data, self.model
        b = self._gate_b[self._gate_static_b]
        R = d.geom_xmat[b].reshape(-1, 3, 3)
        self._gate_center[self._gate_static_b] = d.geom_xpos[b] + np.einsum(
            "sij,sj->si", R, m.geom_aabb[b, :3]
        )
        self._gate_half[self._gate_static_b] = np.einsum("sij,sj->si", np.abs(R), m.geom_aabb[b, 3:])

    def _collision_possible(self) -> bool:
        d = self.cfg.data
        moving = ~self._gate_static_b
        if moving.any():
            self._gate_center[moving] = d.geom_xpos[self._gate_b[moving]]
        outside = np.maximum(np.abs(d.geom_xpos[self._gate_a] - self._gate_center) - self._gate_half, 0.0)
        gap = np.sqrt((outside * outside).sum(axis=1)) - self._gate_r
        return bool((gap <= self.collision_limit.collision_detection_distance).any())  # type: ignore[union-attr]

    def _arm_part(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape == (self.model.nq,):
            return q[self.qpos_adr]
        if q.shape == self.qpos_adr.shape:
            return q
        raise SkillConfigError(
            f"expected the arm's {len(self.qpos_adr)} joint angles or the IK model's full qpos "
            f"({self.model.nq}), got shape {q.shape}"
        )

    def sync(self, q: np.ndarray) -> None:
        """Set the IK arm joints from `q`: the arm's angles (n,) [rad] or, when the IK model is the
        simulation's model, its full qpos. Clipped inside the limits; other dofs keep theirs."""
        q = np.asarray(q, dtype=float)
        if q.shape == (self.model.nq,):
            self._q[:] = q
        else:
            self._q[self.qpos_adr] = self._arm_part(q)
        # Contacts can push a joint a hair past its limit; the QP is infeasible from there.
        self._q[self._limited_qpos] = np.clip(self._q[self._limited_qpos], self._limited_lo, self._limited_hi)
        self.cfg.update(self._q)
        self._update_static_bounds()

    def set_posture(self, q: np.ndarray) -> None:
        """Posture target (the nominal pose the arm is pulled toward): arm angles (n,) or full qpos."""
        target = self.cfg.q.copy()
        target[self.qpos_adr] = self._arm_part(q)
        self.posture.set_target(target)

    def arm_q(self) -> np.ndarray:
        """Arm joint angles (n,) of the IK configuration [rad]."""
        return self.cfg.q[self.qpos_adr].copy()

    def site_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(position (3,), rotation (3, 3)) of the site in the IK configuration."""
        T = self.cfg.get_transform_frame_to_world(self.site, "site")
        return T.translation(), T.rotation().as_matrix()

    def _set_target(self, position: np.ndarray, rotation: np.ndarray) -> None:
        wxyz = np.empty(4)
        mujoco.mju_mat2Quat(wxyz, np.ascontiguousarray(rotation, dtype=float).ravel())
        self.frame.set_target(mink.SE3(np.concatenate([wxyz, np.asarray(position, dtype=float)])))

    def step(self, position: np.ndarray, rotation: np.ndarray, dt: float) -> np.ndarray:
        """One differential IK step toward the target pose; integrates the configuration.

        position (3,) [m], rotation (3, 3), dt: the control period [s]. Returns the arm q (n,) [rad].
        Raises IKError when the QP has no solution.
        """
        self._set_target(position, rotation)
        cfg = self.cfg
        w_frame, e_frame, mu_frame = self.frame.compute_qp_residual(cfg)
        w_post, e_post, mu_post = self.posture.compute_qp_residual(cfg)
        if not self._all_arm:
            arm = self.dof_adr
            w_frame, w_post = w_frame[:, arm], w_post[:, arm]
        H = w_frame.T @ w_frame + w_post.T @ w_post  # (n, n)
        H.flat[:: self._n + 1] += self.params.damping + mu_frame + mu_post
        c = -(e_frame @ w_frame + e_post @ w_post)
        q = cfg.data.qpos[self.qpos_adr]
        gain, reach = self.config_limit.gain, self._vmax * dt
        bounds = self._bounds
        np.minimum(gain * (self._hi - q), reach, out=bounds[: self._n])
        np.maximum(gain * (self._lo - q), -reach, out=bounds[self._n :])
        G, h = self._no_rows, self._no_h
        if self.collision_limit is not None and self._collision_possible():
            col = self.collision_limit.compute_qp_inequalities(cfg, dt)
            if col.G is not None and col.h is not None:
                active = np.flatnonzero(np.isfinite(col.h))
                G = col.G[active] if self._all_arm else col.G[np.ix_(active, self.dof_adr)]
                h = col.h[active]
        G = np.ascontiguousarray(G)
        m = len(h)
        upper = np.concatenate([bounds[: self._n], h]) if m else bounds[: self._n]
        lower = np.concatenate([bounds[self._n :], np.full(m, -1e30)]) if m else bounds[self._n :]
        x, _, flag, _ = daqp.solve(H, c, G, upper, lower, self._sense[: self._n + m])
        if flag <= 0 or not np.all(np.isfinite(x)):
            raise IKError(f"no IK solution toward {np.round(position, 3).tolist()} (daqp exit flag {flag})")
        v = self._v
        v[self.dof_adr] = x / dt
        cfg.integrate_inplace(v, dt)
        return cfg.data.qpos[self.qpos_adr].copy()

    def step_reference(self, position: np.ndarray, rotation: np.ndarray, dt: float) -> np.ndarray:
        """`step` through `mink.solve_ik` (full-size QP, frozen dofs as equality constraints)."""
        self._set_target(position, rotation)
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
        """(position error [m], orientation error [rad]) of the configuration to the last target."""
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
        q = self.arm_q()
        for _ in range(max_iters):
            q = self.step(position, rotation, dt)
            pe, re = self.error()
            if pe < tol and re < 10 * tol:
                return q, True
        return q, False
