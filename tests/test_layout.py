"""Layouts: seeded, distinct, collision-free and reachable (mink IK to a pre-grasp and a grasp pose)."""

import dataclasses

import mujoco
import numpy as np
import pytest

from elden_kitchen.errors import ConfigError
from elden_kitchen.layout import Layout, LayoutParams, apply_layout, check_layout, sample_layout
from elden_kitchen.scene import ARM_JOINTS, build_scene
from elden_kitchen.skills.ik import ArmIK, IKParams, rotation_z_down


def _as_array(layout: Layout) -> np.ndarray:
    return np.array([v for _, xy in layout.positions for v in xy] + [yaw for _, yaw in layout.yaws])


def test_same_seed_same_layout_bit_for_bit():
    a, b = sample_layout(7), sample_layout(7)
    assert _as_array(a).tobytes() == _as_array(b).tobytes()


def test_fifty_seeds_give_fifty_distinct_valid_layouts():
    layouts = [sample_layout(s) for s in range(50)]
    assert len({_as_array(x).tobytes() for x in layouts}) == 50
    assert all(check_layout(x) == [] for x in layouts)


def test_check_layout_reports_overlap_and_reach():
    ok = sample_layout(0)
    bad = dataclasses.replace(ok, butter=ok.pot)
    assert any("overlaps" in p for p in check_layout(bad))
    far = dataclasses.replace(ok, meatball=(1.5, 0.0))
    assert "meatball out of reach" in check_layout(far)


def test_layout_params_validation_says_how_to_fix():
    with pytest.raises(ConfigError, match="low < high"):
        LayoutParams(x_range=(0.6, 0.3))
    with pytest.raises(ConfigError, match="widen"):
        sample_layout(0, LayoutParams(x_range=(0.4, 0.41), y_range=(0.0, 0.01), max_tries=5))


def test_applied_layout_is_collision_free():
    scene = build_scene()
    d = scene.make_data()
    for seed in range(50):
        apply_layout(scene.model, d, scene.ids, sample_layout(seed))
        assert d.ncon == 0 or d.contact.dist[: d.ncon].min() > -1e-3, f"seed {seed} starts penetrating"


def test_every_grasp_point_is_reachable_with_mink():
    scene = build_scene()
    m, ids = scene.model, scene.ids
    d = scene.make_data()
    ik = ArmIK(m, ARM_JOINTS, "panda/tcp", IKParams(posture_cost=1e-2))
    failures = []
    for seed in range(50):
        layout = sample_layout(seed)
        apply_layout(m, d, ids, layout)
        targets = {
            "butter": (d.xpos[ids.butter_body], layout.butter_yaw),
            "meatball": (d.xpos[ids.meatball_body], 0.0),
            "pot_handle": (d.site_xpos[ids.handle_site], layout.pot_yaw),
            "switch": (d.site_xpos[ids.press_on_site] + [0, 0, 0.01], 0.0),
            "burner": (d.site_xpos[ids.burner_site] + [0, 0, 0.1], 0.0),
        }
        for name, (p, yaw) in targets.items():
            for dz in (0.12, 0.0):  # pre-grasp above, then the grasp pose itself
                ik.sync(d.qpos)
                ik.set_posture(d.qpos)
                _, ok = ik.solve(
                    np.asarray(p) + [0, 0, dz],
                    rotation_z_down((yaw + np.pi / 2) % np.pi - np.pi / 2),
                    tol=2e-3,
                )
                if not ok:
                    failures.append((seed, name, dz))
    assert failures == []


def test_apply_layout_resets_arm_switch_and_objects():
    scene = build_scene()
    m, ids = scene.model, scene.ids
    d = scene.make_data()
    layout = sample_layout(3)
    apply_layout(m, d, ids, layout)
    mujoco.mj_step(m, d, nstep=200)
    d.qpos[ids.switch_qpos] = 0.3
    apply_layout(m, d, ids, layout)
    assert d.qpos[ids.switch_qpos] == m.jnt_range[ids.switch_joint][0]
    np.testing.assert_allclose(d.xpos[ids.pot_body][:2], layout.pot)
    np.testing.assert_allclose(m.body_pos[ids.stove_body][:2], layout.stove)


def test_a_layout_pickled_before_the_entity_table_still_loads():
    import pickle

    new = sample_layout(3)
    old = object.__new__(Layout)  # the state of the five-field Layout of earlier versions
    old_state = {n: new.xy(n) for n in ("stove", "switch", "pot", "butter", "meatball")}
    old_state.update(pot_yaw=new.pot_yaw, butter_yaw=new.butter_yaw, seed=3)
    old.__dict__.update(old_state)
    loaded = pickle.loads(pickle.dumps(old))
    assert loaded == new and loaded.seed == 3 and loaded.pot_yaw == new.pot_yaw
    assert pickle.loads(pickle.dumps(new)) == new
