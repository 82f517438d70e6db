"""Differential inverse kinematics on mink for any arm in any MuJoCo model.

`ArmIK` holds one `mink.Configuration` of an IK model (the simulation's model, or the smaller one from
`kinematics.kinematic_model`), a frame task on the tool site, a posture task toward a nominal pose, and
mink's configuration, velocity and (optionally) collision-avoidance limits. Every dof that is not an
arm joint is held exactly still. It never touches the simulation's `MjData`.

`step` builds the same QP as `mink.solve_ik` with a `DofFreezingTask` on the non-arm dofs, but solves it
over the arm's dofs only, with the configuration and velocity limits (both boxes on a hinge arm) as
simple bounds, straight with daqp: it is the per-control-step hot path, and `mink.solve_ik`'s generic
assembly costs more than the physics it drives. On an arm-only IK model (`kinematics.kinematic_model`)
it also assembles the frame and posture residuals itself, with the same operations as mink's tasks
(mink's compiled SE(3) helpers, the posture task's identity Jacobian in closed form).
`step_reference` solves through `mink.solve_ik`; tests check that the two agree.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import daqp
import mink
import mujoco
import numpy as np

from .errors import IKError, SkillConfigError

_se3: Any
try:  # mink's compiled SE(3) helpers, which its FrameTask uses; without them, the task's own methods
    from mink.lie import _lie_ops_c as _se3
except ImportError:  # pragma: no cover - mink built without its extension
    _se3 = None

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
    collision_detection_distance: float = 0.1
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
        self._no_candidates = np.zeros(0, dtype=int)
        self._init_collision_gate()
        # The fast residuals (arm-only model): the same numbers as mink's FrameTask and PostureTask.
        self._site_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
        self._target = np.zeros(7)  # wxyz_xyz
        self._target_set = False
        self._frame_stale = False  # the mink FrameTask's target lags `_target`
        self._jac = np.zeros((6, model.nv))
        self._frame_cost = np.asarray(self.frame.cost, dtype=float)
        self._neg_cost_col = -self._frame_cost[:, None]
        self._error_scale = -self.frame.gain * self._frame_cost
        self._post_cost = np.asarray(self.posture.cost, dtype=float)
        self._fast = (
            _se3 is not None
            and self._all_arm
            and self.posture.lm_damping == 0.0
            and self._post_cost.shape == (model.nv,)
        )
        self._post_c = self.posture.gain * self._post_cost**2  # posture part of c, per unit of q - q*
        self._post_diag = self._post_cost**2
        self._bind_views()
        self._reach_dt = -1.0
        self._reach = self._neg_reach = np.zeros(self._n)

    _LIVE = ("_jac_pos", "_jac_rot", "_site_xmat", "_site_xpos", "_qpos", "_fromto_1", "_fromto_2")

    def _bind_views(self) -> None:
        self._jac_pos, self._jac_rot = self._jac[:3], self._jac[3:]
        if self.collision_limit is not None:
            self._fromto_1, self._fromto_2 = self._fromto[:3], self._fromto[3:]
        d = self.cfg.data
        self._site_xmat = d.site_xmat[self._site_id]  # views, valid for the data's lifetime
        self._site_xpos = d.site_xpos[self._site_id]
        self._qpos = d.qpos

    def __getstate__(self) -> dict:
        # pickle and copy.deepcopy detach views from their base: the copy rebuilds its own.
        return {k: v for k, v in self.__dict__.items() if k not in self._LIVE}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind_views()

    def _init_collision_gate(self) -> None:
        # mink culls pairs by bounding spheres; a counter top's is metres wide, so every arm geom would
        # reach mink's narrow phase every step. A cheaper, still conservative gate runs first: a static
        # geom (welded to the world) is bounded by its world box, a moving one by its sphere; only the
        # pairs whose bounds come within the detection distance reach the narrow phase, which computes
        # their rows as mink's limit does (a pair beyond that distance has no row in mink either).
        if self.collision_limit is None:
            return
        m, lim = self.model, self.collision_limit
        pairs = np.array(lim.geom_id_pairs, dtype=int).reshape(-1, 2)
        self._pairs = [(int(a), int(b)) for a, b in pairs]
        self._pair_bodies = [(int(m.geom_bodyid[a]), int(m.geom_bodyid[b])) for a, b in self._pairs]
        self._pair_static = [int(m.body_weldid[b2]) == 0 for _, b2 in self._pair_bodies]
        self._fromto = np.zeros(6)
        self._collision_consts = (
            float(lim.collision_detection_distance),
            float(lim.minimum_distance_from_collisions),
            float(lim.gain),
            float(lim.bound_relaxation),
        )
        self._normal = np.zeros(3)
        self._jac1 = np.zeros((3, m.nv))
        self._jac2 = np.zeros((3, m.nv))
        static = m.body_weldid[m.geom_bodyid[pairs]] == 0  # (p, 2)
        swap = static[:, 0] & ~static[:, 1]
        pairs[swap] = pairs[swap][:, ::-1]
        self._gate_a, self._gate_b = pairs[:, 0], pairs[:, 1]  # b static whenever either is
        self._gate_static_b = m.body_weldid[m.geom_bodyid[self._gate_b]] == 0
        self._gate_r = m.geom_rbound[self._gate_a] + np.where(
            self._gate_static_b, 0.0, m.geom_rbound[self._gate_b]
        )
        self._gate_moving = np.flatnonzero(~self._gate_static_b)
        # A first test for when every obstacle is static: the lowest point of the moving geoms' spheres
        # against the top of the highest obstacle box (an arm far above them needs no pair tests).
        self._gate_low_geoms = np.unique(self._gate_a)
        self._gate_low_r = m.geom_rbound[self._gate_low_geoms]
        self._gate_top = np.inf
        reach = lim.collision_detection_distance + self._gate_r
        self._gate_reach2 = reach * reach  # (p,): squared distance to a box that keeps a pair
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
        if not len(self._gate_moving):
            top = self._gate_center[:, 2] + self._gate_half[:, 2]
            self._gate_top = float(top.max()) + self.collision_limit.collision_detection_distance

    def _collision_candidates(self) -> np.ndarray:
        """Indices (ascending) of the collision pairs whose bounds are within the detection distance."""
        d = self.cfg.data
        moving = self._gate_moving
        if len(moving):
            self._gate_center[moving] = d.geom_xpos[self._gate_b[moving]]
        elif float((d.geom_xpos[self._gate_low_geoms, 2] - self._gate_low_r).min()) > self._gate_top:
            return self._no_candidates
        outside = np.abs(d.geom_xpos[self._gate_a] - self._gate_center)
        outside -= self._gate_half
        np.maximum(outside, 0.0, out=outside)
        return np.flatnonzero(np.einsum("ij,ij->i", outside, outside) <= self._gate_reach2)

    def _collision_rows(self, candidates: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """mink `CollisionAvoidanceLimit.compute_qp_inequalities`'s active rows for the candidate
        pairs: (G (k, nv), h (k,)), in pair order."""
        m, d = self.model, self.cfg.data
        distmax, min_dist, gain, relax = self._collision_consts
        fromto, normal, jac1, jac2 = self._fromto, self._normal, self._jac1, self._jac2
        p1, p2 = self._fromto_1, self._fromto_2  # views: the witness points on geoms 1 and 2
        rows, h = [], []
        for idx in candidates.tolist():
            g1, g2 = self._pairs[idx]
            dist = mujoco.mj_geomDistance(m, d, g1, g2, distmax, fromto)
            if abs(dist - distmax) < 1e-12:
                continue
            np.subtract(p2, p1, out=normal)
            mujoco.mju_normalize3(normal)
            b1, b2 = self._pair_bodies[idx]
            mujoco.mj_jac(m, d, jac1, None, p1, b1)
            # mink's row is -(normal @ (J2 - J1)), negated once more when dist >= 0 (negation is exact).
            if self._pair_static[idx]:  # geom 2 is welded to the world: its Jacobian is zero
                row = normal @ jac1
                if dist < 0:
                    row = -row
            else:
                mujoco.mj_jac(m, d, jac2, None, p2, b2)
                jac2 -= jac1
                row = normal @ jac2
                if dist >= 0:
                    row = -row
            h.append(gain * (dist - min_dist) / dt + relax if dist > min_dist else relax)
            rows.append(row)
        if not rows:
            return self._no_rows, self._no_h
        return np.array(rows), np.array(h)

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
        t = self._target
        mujoco.mju_mat2Quat(t[:4], np.ascontiguousarray(rotation, dtype=float).ravel())
        t[4:] = position
        self._target_set = True
        self._frame_stale = True

    def _sync_frame_task(self) -> None:
        if self._frame_stale:
            self.frame.set_target(mink.SE3(self._target.copy()))
            self._frame_stale = False

    def _frame_pose(self) -> np.ndarray:
        d = self.cfg.data
        return _se3.xmat_xpos_to_wxyz_xyz(d.site_xmat[self._site_id], d.site_xpos[self._site_id])

    def _frame_residual(self) -> tuple[np.ndarray, np.ndarray, float]:
        """mink `FrameTask.compute_qp_residual`, step by step: (weighted Jacobian, weighted error, mu)."""
        xmat, target = self._site_xmat, self._target
        frame = _se3.xmat_xpos_to_wxyz_xyz(xmat, self._site_xpos)
        mujoco.mj_jacSite(self.model, self.cfg.data, self._jac_pos, self._jac_rot, self._site_id)
        body_jac = _se3.se3_rotation_adjoint_from_xmat(xmat) @ self._jac
        error = _se3.se3_rminus(target, frame)
        # cost * -(jlog @ J): the sign folded into the cost (an exact negation either way).
        weighted_jac = self._neg_cost_col * (
            _se3.se3_jlog(_se3.se3_inverse_multiply(target, frame)) @ body_jac
        )
        weighted_error = self._error_scale * error
        return weighted_jac, weighted_error, self.frame.lm_damping * float(weighted_error @ weighted_error)

    def step(self, position: np.ndarray, rotation: np.ndarray, dt: float) -> np.ndarray:
        """One differential IK step toward the target pose; integrates the configuration.

        position (3,) [m], rotation (3, 3), dt: the control period [s]. Returns the arm q (n,) [rad].
        Raises IKError when the QP has no solution.
        """
        self._set_target(position, rotation)
        return self._solve_step(position, dt)

    def step_down(self, position: np.ndarray, yaw: float, dt: float) -> np.ndarray:
        """`step` toward the tool pointing down with its x axis at `yaw` [rad] (`rotation_z_down`)."""
        # rotation_z_down(yaw) is a half turn about the horizontal axis at yaw / 2.
        t = self._target
        t[0], t[1], t[2], t[3] = 0.0, math.cos(0.5 * yaw), math.sin(0.5 * yaw), 0.0
        t[4:] = position
        self._target_set = True
        self._frame_stale = True
        return self._solve_step(position, dt)

    def _solve_step(self, position: np.ndarray, dt: float) -> np.ndarray:
        cfg = self.cfg
        if self._fast:
            w_frame, e_frame, mu_frame = self._frame_residual()
            # The posture task's Jacobian is the identity: its Gram matrix is diagonal.
            H = w_frame.T @ w_frame  # (n, n)
            H.reshape(-1)[:: self._n + 1] += self._post_diag + (self.params.damping + mu_frame)
            c = self._post_c * (self._qpos - self.posture.target_q)
            c -= e_frame @ w_frame
            q = self._qpos
        else:
            self._sync_frame_task()
            w_frame, e_frame, mu_frame = self.frame.compute_qp_residual(cfg)
            w_post, e_post, mu_post = self.posture.compute_qp_residual(cfg)
            if not self._all_arm:
                arm = self.dof_adr
                w_frame, w_post = w_frame[:, arm], w_post[:, arm]
            H = w_frame.T @ w_frame + w_post.T @ w_post  # (n, n)
            H.flat[:: self._n + 1] += self.params.damping + mu_frame + mu_post
            c = -(e_frame @ w_frame + e_post @ w_post)
            q = self._qpos[self.qpos_adr]
        if dt != self._reach_dt:
            self._reach_dt, self._reach, self._neg_reach = dt, self._vmax * dt, -self._vmax * dt
        gain, n = self.config_limit.gain, self._n
        bounds = self._bounds
        np.minimum(gain * (self._hi - q), self._reach, out=bounds[:n])
        np.maximum(gain * (self._lo - q), self._neg_reach, out=bounds[n:])
        G, h = self._no_rows, self._no_h
        if self.collision_limit is not None:
            candidates = self._collision_candidates()
            if len(candidates):
                G, h = self._collision_rows(candidates, dt)
                if len(h) and not self._all_arm:
                    G = G[:, self.dof_adr]
        m = len(h)
        if m:
            G = np.ascontiguousarray(G)
            upper = np.concatenate([bounds[:n], h])
            lower = np.concatenate([bounds[n:], np.full(m, -1e30)])
        else:
            upper, lower = bounds[:n], bounds[n:]
        x, _, flag, _ = daqp.solve(H, c, G, upper, lower, self._sense[: n + m])
        if flag <= 0 or not math.isfinite(float(x.sum())):
            raise IKError(f"no IK solution toward {np.round(position, 3).tolist()} (daqp exit flag {flag})")
        v, model, d = self._v, self.model, cfg.data
        if self._all_arm:
            np.divide(x, dt, out=v)
        else:
            v[self.dof_adr] = x / dt
        # Configuration.integrate_inplace: integrate, then kinematics and the com-based quantities the
        # Jacobians need.
        mujoco.mj_integratePos(model, self._qpos, v, dt)
        mujoco.mj_kinematics(model, d)
        mujoco.mj_comPos(model, d)
        if model.neq:
            mujoco.mj_makeConstraint(model, d)
        return self._qpos[self.qpos_adr]

    def step_reference(self, position: np.ndarray, rotation: np.ndarray, dt: float) -> np.ndarray:
        """`step` through `mink.solve_ik` (full-size QP, frozen dofs as equality constraints)."""
        self._set_target(position, rotation)
        self._sync_frame_task()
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
        if not self._target_set:
            raise SkillConfigError("no IK target yet: call step() first")
        if _se3 is not None:
            e = _se3.se3_rminus(self._target, self._frame_pose())
        else:
            self._sync_frame_task()
            e = self.frame.compute_error(self.cfg)
        return math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]), math.sqrt(
            e[3] * e[3] + e[4] * e[4] + e[5] * e[5]
        )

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
