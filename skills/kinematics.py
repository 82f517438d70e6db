"""A small kinematic model for IK: the arm's joints only, everything else welded or removed.

The simulation model carries free objects and fixture joints the IK must never move; freezing them in
the QP still costs a full-size Jacobian and solve per control step. This model keeps the arm's hinge
joints, welds every other joint in place, and drops free-floating bodies (they move, so they are no
fixed obstacles) and everything that refers to removed joints (actuators, tendons, equalities, keys).
Fixtures keep their geoms, so collision avoidance against the counter or a stove works unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import mujoco
import numpy as np

from .errors import SkillConfigError


def kinematic_model(
    xml: str,
    arm_joints: Sequence[str],
    weld_at: Mapping[str, float] | None = None,
    assets: dict[str, bytes] | None = None,
) -> mujoco.MjModel:
    """Compile `xml` with only `arm_joints` movable (see the module docstring).

    weld_at: slide joints welded at this position instead of 0 [m] (e.g. fingers half open, so the
        collision limits see them where a grasp approach has them)
    """
    spec = mujoco.MjSpec.from_string(xml, assets=assets or {})
    names = {j.name for j in spec.joints}
    missing = [j for j in [*arm_joints, *(weld_at or {})] if j not in names]
    if missing:
        raise SkillConfigError(f"joints {missing} are not in the model; its joints: {sorted(names)}")
    free = [j.parent for j in spec.joints if j.type == mujoco.mjtJoint.mjJNT_FREE]
    for body in free:
        spec.delete(body)
    for j in list(spec.joints):
        if j.name in arm_joints:
            continue
        if weld_at and j.name in weld_at:
            if j.type != mujoco.mjtJoint.mjJNT_SLIDE:
                raise SkillConfigError(f"weld_at supports slide joints only; {j.name!r} is not one")
            axis = np.asarray(j.axis, dtype=float)
            j.parent.pos = np.asarray(j.parent.pos) + weld_at[j.name] * axis / np.linalg.norm(axis)
        spec.delete(j)
    for group in (spec.actuators, spec.tendons, spec.equalities, spec.keys, spec.sensors, spec.excludes):
        for element in list(group):
            spec.delete(element)
    return spec.compile()


class BodyPoseMirror:
    """Copies the poses of same-named bodies from one model to another (fixtures moved per episode)."""

    def __init__(self, source: mujoco.MjModel, target: mujoco.MjModel):
        src, dst = [], []
        for b in range(1, target.nbody):
            name = target.body(b).name
            i = mujoco.mj_name2id(source, mujoco.mjtObj.mjOBJ_BODY, name) if name else -1
            if i >= 0:
                src.append(i)
                dst.append(b)
        self._src, self._dst = np.array(src, dtype=int), np.array(dst, dtype=int)
        self.source, self.target = source, target

    def __call__(self) -> None:
        self.target.body_pos[self._dst] = self.source.body_pos[self._src]
        self.target.body_quat[self._dst] = self.source.body_quat[self._src]
