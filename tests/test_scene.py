"""Physics facts of the composed scene: names, settling, the arm's actuators, finger-pad grasps."""

import mujoco
import numpy as np
import pytest

from elden_kitchen.errors import InvalidNameError
from elden_kitchen.layout import apply_layout, sample_layout
from elden_kitchen.scene import ARM_JOINTS, COUNTER_TOP_Z, build_scene, names, resolve
from elden_kitchen.skills.ik import ArmIK, IKParams, rotation_z_down


@pytest.fixture(scope="module")
def scene():
    return build_scene()


def test_every_element_is_named(scene):
    for kind in ("body", "joint", "geom", "site", "actuator", "camera", "tendon", "equality"):
        unnamed = [i for i, n in enumerate(names(scene.model, kind)) if not n]
        assert unnamed == [], f"unnamed {kind}s: {unnamed}"


def test_required_cameras_and_home_keyframe(scene):
    cams = names(scene.model, "camera")
    assert {"overview", "stove/stove_close"} <= set(cams)
    assert mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_KEY, "panda/home") >= 0


def test_wrong_name_lists_valid_names(scene):
    with pytest.raises(InvalidNameError, match=r"unknown site 'pot/lid'.*pot/handle_grip"):
        resolve(scene.model, "site", "pot/lid")


def test_arm_has_panda_limits_and_gravity_compensation(scene):
    m = scene.model
    lo, hi = m.jnt_range[list(scene.ids.arm_joints)].T
    # Franka Emika Panda datasheet joint limits [rad].
    np.testing.assert_allclose(lo, [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
    np.testing.assert_allclose(hi, [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
    arm_bodies = {int(m.jnt_bodyid[j]) for j in scene.ids.arm_joints}
    assert all(m.body_gravcomp[b] == 1 for b in arm_bodies)
    assert 15 < m.body_subtreemass[resolve(m, "body", "panda/link0")] < 20  # Panda: ~18 kg


def _settle_facts(scene, seed):
    m, ids = scene.model, scene.ids
    d = scene.make_data()
    apply_layout(m, d, ids, sample_layout(seed))
    bodies = [ids.pot_body, ids.butter_body, ids.meatball_body]
    dt = m.opt.timestep
    mujoco.mj_step(m, d, nstep=round(0.5 / dt))
    at_half = d.xpos[bodies].copy()
    worst_pen = 0.0
    for _ in range(round(2.5 / dt)):
        mujoco.mj_step(m, d)
        if d.ncon:
            worst_pen = min(worst_pen, float(d.contact.dist[: d.ncon].min()))
    moved = np.linalg.norm(d.xpos[bodies] - at_half, axis=1)
    return moved, worst_pen, d.xpos[bodies, 2]


@pytest.mark.parametrize("seed", range(20))
def test_layout_settles_without_penetration(scene, seed):
    moved, pen, z = _settle_facts(scene, seed)
    assert moved.max() < 2e-3, f"objects still moving after 0.5 s: {moved}"
    assert pen > -1e-3, f"penetration {pen * 1e3:.2f} mm"
    assert (z > COUNTER_TOP_Z - 1e-3).all(), "an object fell off the counter"


def test_arm_holds_home_under_gravity(scene):
    m, ids = scene.model, scene.ids
    d = scene.make_data()
    apply_layout(m, d, ids, sample_layout(0))
    tcp0 = d.site_xpos[ids.tcp_site].copy()
    mujoco.mj_step(m, d, nstep=round(3.0 / m.opt.timestep))
    assert np.linalg.norm(d.site_xpos[ids.tcp_site] - tcp0) < 1e-3


def test_arm_reaches_and_holds_joint_targets():
    scene = build_scene()
    m, ids = scene.model, scene.ids
    m.opt.disableflags |= int(
        mujoco.mjtDisableBit.mjDSBL_CONTACT
    )  # actuators only: targets may cross the counter
    d = scene.make_data()
    apply_layout(m, d, ids, sample_layout(0))
    lo, hi = m.jnt_range[list(ids.arm_joints)].T
    rng = np.random.default_rng(0)
    for _ in range(10):
        q = lo + (hi - lo) * rng.uniform(0.1, 0.9, size=7)
        d.ctrl[ids.arm_actuators] = q
        mujoco.mj_step(m, d, nstep=round(2.0 / m.opt.timestep))
        err = np.abs(d.qpos[ids.arm_qpos] - q)
        mujoco.mj_step(m, d, nstep=round(0.5 / m.opt.timestep))
        held = np.abs(d.qpos[ids.arm_qpos] - q)
        assert err.max() < 0.01 and held.max() < 0.01, f"joint tracking error {err.max():.4f} rad"


class _JointTargetDriver:
    """Test rig (no skills): IK solved to convergence at waypoints 5 mm apart along a straight line,
    each solution started from the previous one, sent as joint targets at the control rate."""

    def __init__(self, scene, d):
        self.m, self.d, self.ids = scene.model, d, scene.ids
        self.ik = ArmIK(self.m, ARM_JOINTS, "panda/tcp", IKParams(posture_cost=1e-2))
        self.ik.sync(d.qpos)
        self.ik.set_posture(d.qpos)
        self.substeps = 5

    def move(self, p_to, R, duration, grip_to):
        m, d, ids = self.m, self.d, self.ids
        p_from = self.ik.site_pose()[0]
        g_from = float(d.ctrl[ids.gripper_actuator])
        n = max(1, round(duration / (self.substeps * m.opt.timestep)))
        k = max(1, int(np.ceil(np.linalg.norm(p_to - p_from) / 5e-3)))
        q0 = d.ctrl[ids.arm_actuators].copy()
        waypoints = np.array(
            [q0] + [self.ik.solve(p_from + (p_to - p_from) * (j / k), R)[0] for j in range(1, k + 1)]
        )
        for i in range(n):
            s = min(1.0, (i + 1) / (0.8 * n))
            s = k * s * s * (3 - 2 * s)  # smooth, in waypoint units
            j = min(int(s), k - 1)
            d.ctrl[ids.arm_actuators] = waypoints[j] + (waypoints[j + 1] - waypoints[j]) * (s - j)
            d.ctrl[ids.gripper_actuator] = g_from + (grip_to - g_from) * s
            mujoco.mj_step(m, d, nstep=self.substeps)


def _grasp_lift_hold(scene, obj, seed):
    m, ids = scene.model, scene.ids
    d = scene.make_data()
    layout = sample_layout(seed)
    apply_layout(m, d, ids, layout)
    mujoco.mj_step(m, d, nstep=50)
    if obj == "pot":
        body, p, yaw = ids.pot_body, d.site_xpos[ids.handle_site].copy(), layout.pot_yaw
        yaw = (yaw + np.pi / 2) % np.pi - np.pi / 2
    else:
        body = getattr(ids, f"{obj}_body")
        p = d.xpos[body].copy()
        yaw = (layout.butter_yaw + np.pi / 4) % (np.pi / 2) - np.pi / 4 if obj == "butter" else 0.0
    R = rotation_z_down(yaw)
    rig = _JointTargetDriver(scene, d)
    rig.move(p + [0, 0, 0.12], R, 1.2, 0.04)
    rig.move(p, R, 1.0, 0.04)
    rig.move(p, R, 0.5, 0.0)  # close, ramped
    z_rest = d.xpos[body, 2]
    rig.move(p + [0, 0, 0.10], R, 1.0, 0.0)
    rel0 = d.xpos[body] - d.site_xpos[ids.tcp_site]
    lifted = d.xpos[body, 2] - z_rest
    mujoco.mj_step(m, d, nstep=round(2.0 / m.opt.timestep))  # hold 2 s
    slip = np.linalg.norm(d.xpos[body] - d.site_xpos[ids.tcp_site] - rel0)
    pads = {int(g) for g in ids.pad_geoms}
    obj_geoms = set(ids.pot_geoms) if obj == "pot" else {getattr(ids, f"{obj}_geom")}
    touching = {
        int(c.geom1) if int(c.geom1) in pads else int(c.geom2)
        for c in d.contact[: d.ncon]
        if {int(c.geom1), int(c.geom2)} & pads and {int(c.geom1), int(c.geom2)} & obj_geoms
    }
    return lifted, slip, touching == pads


@pytest.mark.parametrize("obj", ["butter", "meatball", "pot"])
@pytest.mark.parametrize("seed", range(3))
def test_finger_pads_lift_and_hold(scene, obj, seed):
    lifted, slip, both_pads = _grasp_lift_hold(scene, obj, seed)
    assert both_pads, "the object is not held between both finger pads"
    assert lifted > 0.095, f"{obj} lifted only {lifted * 100:.1f} cm"
    assert slip < 5e-3, f"{obj} slipped {slip * 1e3:.2f} mm in 2 s"


@pytest.mark.slow
@pytest.mark.parametrize("obj", ["butter", "meatball", "pot"])
@pytest.mark.parametrize("seed", range(3, 20))
def test_finger_pads_lift_and_hold_many_layouts(scene, obj, seed):
    test_finger_pads_lift_and_hold(scene, obj, seed)
