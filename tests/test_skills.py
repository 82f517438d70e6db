"""The mink-IK skills and their kitchen binding: physical facts over random layouts, and the pieces.

One module-scoped run drives a fixed skill sequence over 20 seeded layouts (every MOVE_TO target, both
carries, three grasps with a 2 s hold each, both toggles), watching joint limits and arm penetration
after every physics step; the tests below assert on what it recorded.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from elden_kitchen.errors import InvalidActionError
from elden_kitchen.kitchen_skills import (
    DROP,
    GRASP,
    MOVE_TO_BUTTER,
    MOVE_TO_MEATBALL,
    MOVE_TO_POT,
    MOVE_TO_POT_HANDLE,
    MOVE_TO_STOVE,
    MOVE_TO_SWITCH,
    SKILL_NAMES,
    TOGGLE,
    KitchenSkills,
)
from elden_kitchen.scene import ARM_JOINTS, build_scene
from elden_kitchen.sim import KitchenSim
from elden_kitchen.skills.arm import ArmIds, ArmSpec
from elden_kitchen.skills.contact import lowest_point
from elden_kitchen.skills.errors import SkillConfigError
from elden_kitchen.skills.ik import ArmIK, IKParams, rotation_z_down
from elden_kitchen.skills.kinematics import kinematic_model
from elden_kitchen.skills.params import SkillParams
from elden_kitchen.skills.path import make_leg

LAYOUTS = range(20)
SEQUENCE = (
    MOVE_TO_BUTTER, GRASP, "hold", MOVE_TO_POT, DROP,
    MOVE_TO_POT_HANDLE, GRASP, "hold", MOVE_TO_STOVE, DROP,
    MOVE_TO_SWITCH, TOGGLE,
    MOVE_TO_MEATBALL, GRASP, "hold", MOVE_TO_POT, DROP,
    MOVE_TO_STOVE, MOVE_TO_POT, MOVE_TO_SWITCH, TOGGLE,
)  # fmt: skip


@dataclass
class Record:
    moves: list = field(default_factory=list)  # (seed, skill, success, reason, error m, yaw error rad)
    grasps: list = field(default_factory=list)  # (seed, object, success, reason, slip m over 2 s)
    carried: list = field(default_factory=list)  # (seed, butter in pot after carry, after drop, pot on stove)
    toggles: list = field(default_factory=list)  # (seed, success, switch on after)
    joint_excess: float = 0.0  # worst excursion of an arm joint past its range [rad]
    penetration: float = 0.0  # deepest arm contact with the counter or stove [m]
    skills: list = field(default_factory=list)


def _run_layout(sim: KitchenSim, ks: KitchenSkills, seed: int, rec: Record) -> None:
    m, d, ids = sim.model, sim.data, sim.ids
    sim.reset(seed)
    arm = np.array(ids.arm_qpos)
    lo, hi = m.jnt_range[list(ids.arm_joints)].T
    arm_geoms = np.zeros(m.ngeom, bool)
    arm_geoms[list(ids.arm_geoms)] = True
    fixed = np.zeros(m.ngeom, bool)
    fixed[list(ids.counter_geoms) + list(ids.stove_geoms)] = True
    step = sim.step

    def watched(n: int, ctrl: np.ndarray | None = None) -> None:
        # The same ramp as KitchenSim.step's, one physics step at a time, so every state is checked.
        start = d.ctrl.copy()
        for i in range(1, n + 1):
            step(1, None if ctrl is None else (ctrl if i == n else (ctrl - start) * (i / n) + start))
            check()

    def check() -> None:
        q = d.qpos[arm]
        rec.joint_excess = max(rec.joint_excess, float(np.max(np.maximum(lo - q, q - hi))))
        if d.ncon:
            g = d.contact.geom[: d.ncon]
            hit = (arm_geoms[g[:, 0]] & fixed[g[:, 1]]) | (arm_geoms[g[:, 1]] & fixed[g[:, 0]])
            if hit.any():
                rec.penetration = max(rec.penetration, float(-d.contact.dist[: d.ncon][hit].min()))

    ks.controller.step_fn = watched
    for action in SEQUENCE:
        if action == "hold":
            held = ks.held()
            if held is None:
                rec.grasps.append((seed, "?", False, ks.last_result.reason, np.inf))
                continue
            body = ks.objects[held].body
            pos, rot = ks.controller.tool_pose()
            rel0 = rot.T @ (d.xpos[body] - pos)
            ks.controller.begin()
            ks.controller.hold(2.0)
            pos, rot = ks.controller.tool_pose()
            slip = float(np.linalg.norm(rot.T @ (d.xpos[body] - pos) - rel0))
            rec.grasps.append((seed, held, ks.last_result.success, ks.last_result.reason, slip))
            continue
        carrying = ks.held()
        result = ks.run(action)
        rec.skills.append((seed, SKILL_NAMES[action], result))
        if action < GRASP:
            target = ks.last_target
            if target is None:
                rec.moves.append((seed, SKILL_NAMES[action], False, result.reason, np.inf, np.inf))
                continue
            if target.held is None:
                pos = d.site_xpos[ids.tcp_site]
                yaw = np.arctan2(d.site_xmat[ids.tcp_site][3], d.site_xmat[ids.tcp_site][0])
                yaw_err = abs((yaw - target.pose.yaw + np.pi) % (2 * np.pi) - np.pi)
            else:
                pos, yaw_err = d.xpos[ks.objects[target.held].body], 0.0
            err = float(np.linalg.norm(pos - target.pose.position))
            rec.moves.append((seed, SKILL_NAMES[action], result.success, result.reason, err, yaw_err))
            if action == MOVE_TO_STOVE and carrying == "pot":
                rec.carried.append([seed, sim.facts.butter_in_pot])
        elif action == DROP and rec.carried and rec.carried[-1][0] == seed and len(rec.carried[-1]) == 2:
            rec.carried[-1] += [sim.facts.butter_in_pot, sim.predicates.pot_on_stove]
        elif action == TOGGLE:
            rec.toggles.append((seed, result.success, sim.cooking_state.switch_on))


@pytest.fixture(scope="module")
def record() -> Record:
    sim = KitchenSim()
    ks = KitchenSkills(sim)
    rec = Record()
    for seed in LAYOUTS:
        _run_layout(sim, ks, seed, rec)
    return rec


def test_every_move_to_ends_within_1_cm_of_its_target(record):
    bad = [r for r in record.moves if not (r[2] and r[4] < 0.01 and r[5] < 0.05)]
    assert len(record.moves) == len(LAYOUTS) * 10
    assert bad == [], f"moves that missed (seed, skill, success, reason, error m, yaw error rad): {bad}"


def test_grasped_objects_lift_and_hold_2_s_with_under_5_mm_slip(record):
    assert {g[1] for g in record.grasps} == {"butter", "pot", "meatball"}
    bad = [g for g in record.grasps if not (g[2] and g[4] < 5e-3)]
    assert len(record.grasps) == 3 * len(LAYOUTS)
    assert bad == [], f"(seed, object, grasp success, reason, slip m): {bad}"


def test_pot_carried_by_its_handle_keeps_the_butter_inside(record):
    assert len(record.carried) == len(LAYOUTS)
    bad = [c for c in record.carried if c[1:] != [True, True, True]]
    assert bad == [], f"(seed, butter in pot after the carry, after the drop, pot on burner): {bad}"


def test_toggle_flips_the_switch_both_ways(record):
    assert [(t[1], t[2]) for t in record.toggles] == [(True, True), (True, False)] * len(LAYOUTS)


def test_no_arm_joint_leaves_its_limits(record):
    assert record.joint_excess <= 1e-3, f"an arm joint went {record.joint_excess:.4f} rad past its range"


def test_no_arm_geom_penetrates_counter_or_stove_beyond_2_mm(record):
    assert record.penetration <= 2e-3, (
        f"arm penetrated the counter/stove by {record.penetration * 1e3:.2f} mm"
    )


def test_every_skill_in_the_sequence_succeeds_and_reports_its_cost(record):
    failed = [(s, n, r.reason) for s, n, r in record.skills if not r.success]
    assert failed == []
    for _, _, r in record.skills:
        assert r.control_steps > 0 and r.physics_steps >= r.control_steps
        assert r.sim_time == pytest.approx(r.physics_steps * 0.004)


# -- preconditions and failures ----------------------------------------------------------------
@pytest.fixture()
def kitchen():
    sim = KitchenSim()
    sim.reset(3)
    return sim, KitchenSkills(sim)


def test_grasp_far_from_any_object_fails_fast_with_a_reason(kitchen):
    sim, ks = kitchen
    q0 = sim.data.qpos.copy()
    r = ks.run(GRASP)
    assert not r.success
    assert "precondition" in r.reason and "cm from" in r.reason and "MOVE_TO" in r.reason
    # Fails fast: one zero-motion control step (`fail_time`), not the dwell of a deliberate wait.
    assert r.sim_time == pytest.approx(ks.controller.dt) == pytest.approx(ks.controller.params.fail_time)
    assert r.control_steps == 1
    assert np.abs(sim.data.qpos[sim.ids.arm_qpos] - q0[sim.ids.arm_qpos]).max() < 1e-3


def test_toggle_away_from_the_switch_and_moves_with_a_full_hand_fail_with_reasons(kitchen):
    sim, ks = kitchen
    r = ks.run(TOGGLE)
    assert not r.success and "precondition" in r.reason and "press point" in r.reason
    assert not sim.cooking_state.switch_on
    assert ks.run(MOVE_TO_BUTTER).success and ks.run(GRASP).success
    for skill in (MOVE_TO_MEATBALL, MOVE_TO_POT_HANDLE, MOVE_TO_SWITCH, TOGGLE):
        r = ks.run(skill)
        assert not r.success and "holds the butter" in r.reason, r
    r = ks.run(GRASP)
    assert not r.success and "already holds the butter" in r.reason


def test_drop_with_an_empty_hand_only_waits(kitchen):
    sim, ks = kitchen
    q0 = sim.data.qpos[sim.ids.arm_qpos].copy()
    t0 = sim.time
    r = ks.run(DROP)
    assert r.success and "nothing held" in r.reason
    assert sim.time - t0 == pytest.approx(ks.controller.params.dwell, abs=ks.controller.dt)
    assert np.abs(sim.data.qpos[sim.ids.arm_qpos] - q0).max() < 1e-3


def test_ik_failure_is_a_failed_skill_not_an_exception(kitchen, monkeypatch):
    sim, ks = kitchen
    from elden_kitchen.skills.errors import IKError

    def fail(*args, **kwargs):
        raise IKError("no IK solution (test)")

    monkeypatch.setattr(ks.controller.ik, "step", fail)
    monkeypatch.setattr(ks.controller.ik, "step_down", fail)
    t0 = sim.time
    r = ks.run(MOVE_TO_BUTTER)
    assert not r.success and r.reason.startswith("ik failed")
    assert sim.time > t0


def test_run_rejects_an_invalid_index(kitchen):
    sim, ks = kitchen
    for bad in (-1, 9, 2.0, True):
        with pytest.raises(InvalidActionError, match=r"\[0, 9\)"):
            ks.run(bad)


def test_skill_names_are_the_seeds_nine_in_order():
    assert SKILL_NAMES == (
        "move_to_butter",
        "move_to_meatball",
        "move_to_pot",
        "move_to_pot_handle",
        "move_to_stove",
        "move_to_switch",
        "grasp",
        "drop",
        "toggle",
    )


# -- the generic pieces ------------------------------------------------------------------------
def test_fast_ik_step_equals_mink_solve_ik_with_frozen_dofs():
    scene = build_scene()
    m = scene.model
    near = ["panda/left_pad", "panda/right_pad", "panda/hand_palm", "panda/link7_flange"]
    pairs = [(near, ["counter_top", "stove/base"])]
    rng = np.random.default_rng(0)
    for model in (m, kinematic_model(scene.xml, ARM_JOINTS)):
        ik = ArmIK(model, ARM_JOINTS, "panda/tcp", IKParams(), collision_pairs=pairs)
        home = np.array([0, -0.785, 0, -2.356, 0, 1.571, 0.785])
        ik.sync(home)
        ik.set_posture(home)
        p0, _ = ik.site_pose()
        for _ in range(20):
            q = home + rng.normal(0, 0.3, 7)
            target = p0 + [0, 0, -0.45] + rng.normal(0, 0.05, 3)  # near the counter: collision rows active
            rot = rotation_z_down(rng.uniform(-np.pi, np.pi))
            ik.sync(q)
            fast = ik.step(target, rot, 0.06)
            ik.sync(q)
            ref = ik.step_reference(target, rot, 0.06)
            np.testing.assert_allclose(fast, ref, atol=1e-9)


def test_kinematic_model_keeps_only_the_arm_and_fixed_obstacles():
    scene = build_scene()
    km = kinematic_model(scene.xml, ARM_JOINTS)
    assert km.nq == km.nv == 7
    assert [km.joint(i).name for i in range(km.njnt)] == list(ARM_JOINTS)
    names = {km.geom(i).name for i in range(km.ngeom)}
    assert {"counter_top", "stove/burner", "switch/housing"} <= names
    assert not any(n.startswith(("pot/", "butter/", "meatball/")) for n in names)
    with pytest.raises(SkillConfigError, match="not in the model"):
        kinematic_model(scene.xml, ["panda/joint1", "nope"])


def test_arm_spec_lists_valid_names_on_a_typo():
    m = build_scene().model
    spec = ArmSpec(ARM_JOINTS, tuple(f"panda/actuator{i}" for i in range(1, 8)), "panda/grip", "panda/tcp",
                   ("panda/left_pad", "panda/right_pad"), ("panda/hand",))  # fmt: skip
    with pytest.raises(
        SkillConfigError, match=r"unknown actuator 'panda/grip'; valid actuators: .*panda/gripper"
    ):
        ArmIds.resolve(m, spec)


def test_skill_params_validate_with_the_value_and_the_fix():
    with pytest.raises(SkillConfigError, match=r"move_speed must be a finite number > 0, got -1"):
        SkillParams(move_speed=-1)
    with pytest.raises(
        SkillConfigError, match=r"not a whole multiple of the physics timestep 0.004 s; use e.g. 0.048"
    ):
        SkillParams(control_dt=0.05).physics_steps_per_control(0.004)
    with pytest.raises(SkillConfigError, match="collision_detection_distance"):
        SkillParams(move_speed=2.0)


def test_minimum_jerk_leg_respects_speed_and_acceleration_and_ends_still():
    leg = make_leg(
        [np.zeros(3), np.array([0.3, 0, 0]), np.array([0.3, 0.2, 0])], [0, 0, 1.0], 0.5, 2.0, accel=2.0
    )
    t = np.linspace(0, leg.duration, 2001)
    p = np.array([leg.sample(x)[0] for x in t])
    v = np.diff(p, axis=0) / np.diff(t)[:, None]
    a = np.diff(v, axis=0) / np.diff(t)[1:, None]
    np.testing.assert_allclose(p[0], 0)
    np.testing.assert_allclose(p[-1], [0.3, 0.2, 0], atol=1e-12)
    assert leg.sample(leg.duration)[1] == pytest.approx(1.0)
    # Overlapping segments add their velocities: at most sqrt(2) x each one's peak at a right angle.
    assert np.linalg.norm(v, axis=1).max() <= 0.5 * np.sqrt(2) + 1e-3
    assert np.linalg.norm(a, axis=1).max() <= 2.0 * np.sqrt(2) + 0.05
    assert np.linalg.norm(v[:5], axis=1).max() < 1e-2 and np.linalg.norm(v[-5:], axis=1).max() < 1e-2


# -- one control step at a time: ArmController.track ----------------------------------------------
def test_track_runs_one_control_step_per_call_and_reaches_a_pose(kitchen):
    sim, ks = kitchen
    ctl = ks.controller
    calls = []
    step = ctl.step_fn

    def counted(n: int, ctrl: np.ndarray | None = None) -> None:
        calls.append(n)
        step(n, ctrl)

    ctl.step_fn = counted
    ctl.begin()
    start = ctl.tool_pose()[0]
    goal = start + np.array([0.06, -0.04, -0.05])
    yaw = ctl.tool_yaw() + 0.4
    lo, hi = ctl.arm.gripper_range
    t0 = sim.time
    for k in range(1, 26):  # 2 s at 12.5 Hz
        assert ctl.track(goal, yaw, 0.5 * (lo + hi))
        assert sim.time - t0 == pytest.approx(k * ctl.dt)
    assert calls == [ctl.n_physics] * 25  # one physics call per control step
    pos = ctl.tool_pose()[0]
    assert np.linalg.norm(pos - goal) < 3e-3
    assert abs((ctl.tool_yaw() - yaw + np.pi) % (2 * np.pi) - np.pi) < 0.02
    assert ctl.gripper_opening() == pytest.approx(0.5 * (lo + hi), abs=1e-3)
    assert ctl.control_steps == 25 and ctl.physics_steps == 25 * ctl.n_physics
    # A gripper command outside the range is clipped, not rejected.
    ctl.track(goal, yaw, 1.0)
    assert sim.data.ctrl[ctl.arm.gripper] == hi


def test_track_holds_the_arm_on_an_ik_failure_and_rejects_bad_targets(kitchen, monkeypatch):
    sim, ks = kitchen
    ctl = ks.controller
    from elden_kitchen.skills.errors import IKError

    ctl.begin()
    for _ in range(5):  # settle on the reference
        ctl.track(ctl.reference_position(), ctl.tool_yaw(), ctl.gripper_command())

    def fail(*args, **kwargs):
        raise IKError("no IK solution (test)")

    monkeypatch.setattr(ctl.ik, "step_down", fail)
    q0, t0 = sim.data.qpos[sim.ids.arm_qpos].copy(), sim.time
    assert ctl.track(ctl.tool_pose()[0] + [0.3, 0.0, 0.0], 0.0, 0.0) is False
    assert sim.time - t0 == pytest.approx(ctl.dt)
    assert np.abs(sim.data.qpos[sim.ids.arm_qpos] - q0).max() < 2e-3
    for bad in ([0.1, 0.2], [0.1, np.nan, 0.3]):
        with pytest.raises(SkillConfigError, match=r"finite tool position \(3,\)"):
            ctl.track(np.array(bad), 0.0, 0.0)


def test_controller_on_plain_mujoco_ramps_like_kitchen_sim():
    # Without a step_fn the controller steps MuJoCo itself (mujoco_stepper), with the same command ramp.
    import mujoco

    from elden_kitchen.kitchen_skills import PANDA
    from elden_kitchen.layout import apply_layout, sample_layout
    from elden_kitchen.skills.controller import ArmController, mujoco_stepper

    scene = build_scene()
    m = scene.model
    datas = []
    for _ in range(2):
        d = scene.make_data()
        apply_layout(m, d, scene.ids, sample_layout(0))
        datas.append(d)
    a, b = datas
    ctl = ArmController(m, a, PANDA)
    ctl.begin()
    goal = ctl.tool_pose()[0] + [0.0, 0.05, 0.0]
    start = a.ctrl.copy()
    assert ctl.track(goal, ctl.tool_yaw(), 0.02)
    target = a.ctrl.copy()
    n = ctl.n_physics
    for i in range(1, n + 1):  # the ramp by hand, on a copy of the start state
        b.ctrl[:] = target if i == n else (target - start) * (i / n) + start
        mujoco.mj_step(m, b)
    np.testing.assert_array_equal(a.qpos, b.qpos)
    np.testing.assert_array_equal(a.qvel, b.qvel)
    stepper = mujoco_stepper(m, b)
    stepper(3)  # without ctrl the commands stay
    np.testing.assert_array_equal(b.ctrl, target)


def test_a_held_object_lowered_onto_another_stops_there_like_a_collision_reflex(kitchen):
    """Butter brought to a burner the meatball lies on: the move stops on touching it ("blocked"),
    the meatball is not driven into the burner, and the butter can still be set down on it."""
    sim, ks = kitchen
    for skill in (MOVE_TO_MEATBALL, GRASP, MOVE_TO_STOVE, DROP):
        assert ks.run(skill).success, SKILL_NAMES[skill]
    d, ids = sim.data, sim.ids
    burner = d.site_xpos[ids.burner_site].copy()
    ball = d.xpos[ids.meatball_body].copy()
    radius = float(sim.model.geom_size[ids.meatball_geom][0])
    assert np.linalg.norm(ball[:2] - burner[:2]) < sim.geometry.burner_radius
    assert ball[2] == pytest.approx(burner[2] + radius, abs=1.5e-3)  # resting on the burner
    for skill in (MOVE_TO_BUTTER, GRASP):
        assert ks.run(skill).success, SKILL_NAMES[skill]
    r = ks.run(MOVE_TO_STOVE)
    assert not r.success and r.reason == "blocked: the butter touched meatball/ball", r
    # Without the reflex the arm reached its goal 2 cm above the burner through the meatball,
    # pressing it ~9 mm into the burner; the reflex lifts the butter back off it.
    assert d.xpos[ids.meatball_body][2] == pytest.approx(burner[2] + radius, abs=1.5e-3)
    gap = lowest_point(sim.model, d, ks.objects["butter"].geoms.ids) - (ball[2] + radius)
    assert 0.0 < gap < 0.03  # hovering just above the meatball, not pressing on it
    assert ks.held() == "butter"
    r = ks.run(DROP)
    assert r.success, r
    assert np.linalg.norm(d.xpos[ids.meatball_body][:2] - burner[:2]) < sim.geometry.burner_radius


def test_a_ball_carried_back_and_forth_stays_centred_between_the_pads():
    """The meatball is gripped with the fingers' slide axis along the arm's radius, so the swing of a
    carry presses it into a pad instead of pulling it along them: after 6 carries between pot and
    stove it is within 3 mm of the tool centre (gripped across the radius it crept 8 mm on this
    layout, and out of the grip after 10 carries)."""
    sim = KitchenSim(build_scene())
    sim.reset(7)
    ks = KitchenSkills(sim)
    assert ks.run(MOVE_TO_MEATBALL).success and ks.run(GRASP).success
    tool, rot = ks.controller.tool_pose()
    radial = sim.data.xpos[sim.ids.meatball_body][:2] - sim.data.xpos[sim.model.body("panda/link0").id][:2]
    slide = sim.data.xaxis[sim.ids.finger_joints[0]][:2]
    assert abs(slide @ radial) / (np.linalg.norm(slide) * np.linalg.norm(radial)) > 0.95
    for i in range(6):
        assert ks.run(MOVE_TO_POT if i % 2 == 0 else MOVE_TO_STOVE).success
        assert ks.held() == "meatball"
    tool, rot = ks.controller.tool_pose()
    offset = rot.T @ (sim.data.xpos[sim.ids.meatball_body] - tool)
    assert np.abs(offset[:2]).max() < 3e-3, offset
