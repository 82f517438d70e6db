"""KitchenSim: facts measured from the physics, cooking in simulated time, the melted-butter puddle, the
visible state, reset, snapshots and determinism. Objects are placed by direct state setting (no skills)."""

import copy
import math

import mujoco
import numpy as np
import pytest

from elden_kitchen.appearance import MEATBALL_CHARRED, MEATBALL_COOKED, burner_rgba, butter_rgba
from elden_kitchen.cooking import (
    CookingParams,
    Facts,
    MeatballStatus,
    heated_exposure,
    initial_state,
    transition,
)
from elden_kitchen.errors import ConfigError, InvalidNameError, PhysicsError
from elden_kitchen.layout import Layout, check_layout
from elden_kitchen.scene import build_scene
from elden_kitchen.sim import MODEL_FIELDS, KitchenSim
from elden_kitchen.task import normalized_stage

# A layout with known free counter space around every item (checked below).
LAYOUT = Layout(
    stove=(0.50, 0.22),
    switch=(0.42, -0.34),
    pot=(0.40, -0.08),
    pot_yaw=0.0,
    butter=(0.62, -0.12),
    meatball=(0.62, 0.0),
)
SWITCH_ON, SWITCH_OFF = 0.3, -0.3  # the hinge's limits [rad]


@pytest.fixture(scope="module")
def scene():
    return build_scene()


@pytest.fixture
def sim(scene):
    s = KitchenSim(scene)
    s.reset(layout=LAYOUT)
    return s


def burner_top(sim):
    return sim.data.site_xpos[sim.ids.burner_site].copy()  # the site sits on the burner's top face


def in_pot_height(sim, half_height):
    """World z of an object of that half height resting on the pot floor of a pot standing on the burner."""
    return burner_top(sim)[2] + sim.geometry.floor_z + half_height + 0.0005


def pot_on_burner(sim):
    b = burner_top(sim)
    sim.set_object_pose("pot", (b[0], b[1], b[2] - 0.0001))  # touching: 0.1 mm into the burner


def butter_in_pot(sim, dx=0.02, dy=0.0):
    b = burner_top(sim)
    sim.set_object_pose("butter", (b[0] + dx, b[1] + dy, in_pot_height(sim, 0.015)))


def meatball_in_pot(sim, dx=-0.03, dy=0.0):
    b = burner_top(sim)
    sim.set_object_pose("meatball", (b[0] + dx, b[1] + dy, in_pot_height(sim, 0.02)))


def set_switch(sim, angle):
    sim.data.qpos[sim.ids.switch_qpos] = angle
    sim.data.qvel[sim.ids.switch_dof] = 0.0
    sim.forward()


def step_until(sim, cond, limit_s, chunk=1):
    t0 = sim.time
    while not cond():
        sim.step(chunk)
        if sim.time - t0 > limit_s:
            raise AssertionError(f"condition not reached within {limit_s} s")
    return sim.time - t0


def time_to_exposure(target, params, heat0=0.0):
    """Seconds after switching on until the heated exposure reaches `target` [s at full heat]."""
    lo, hi = 0.0, 10 * target + 10 * params.heat_up_time
    for _ in range(100):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if heated_exposure(heat0, True, mid, params) < target else (lo, mid)
    return hi


def rel_pose(sim, name):
    """Position of an object's centre in the pot frame [m]."""
    p, _ = sim.object_pose(name)
    pp, qp = sim.object_pose("pot")
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, qp)
    return rot.reshape(3, 3).T @ (p - pp)


def melt(sim):
    pot_on_burner(sim)
    butter_in_pot(sim)
    sim.step(50)
    set_switch(sim, SWITCH_ON)
    return step_until(sim, lambda: sim.cooking_state.butter_melted, 10.0)


def test_layout_fixture_is_valid():
    assert check_layout(LAYOUT) == []


# ---------------------------------------------------------------------------------------------- cooking
def test_butter_melts_within_its_documented_time(sim):
    params = sim.cooking
    # CookingParams documents 2.56 s after switching on (melt_time plus the heat-up lag).
    documented = time_to_exposure(params.melt_time, params)
    assert documented == pytest.approx(2.56, abs=0.01)
    pot_on_burner(sim)
    butter_in_pot(sim)
    sim.step(50)
    assert sim.facts.pot_on_burner and sim.facts.butter_in_pot and not sim.cooking_state.switch_on
    set_switch(sim, SWITCH_ON)
    assert sim.predicates.stove_on
    t_on = sim.time
    sim.step(round(0.9 * documented / sim.model.opt.timestep))
    assert not sim.cooking_state.butter_melted and 0.85 < sim.cooking_state.butter_melt < 0.9
    step_until(sim, lambda: sim.cooking_state.butter_melted, 10.0)
    t_melt = sim.time - t_on
    assert t_melt == pytest.approx(documented, rel=0.10)
    assert t_melt == pytest.approx(documented, abs=2 * sim.model.opt.timestep)  # exact, in fact
    assert sim.butter_welded and sim.predicates.butter_melted


def test_meatball_added_after_the_melt_cooks(sim):
    melt(sim)
    meatball_in_pot(sim)
    assert sim.facts.meatball_in_pot and sim.cooking_state.meatball_status == MeatballStatus.RAW
    heat = sim.cooking_state.heat
    documented = time_to_exposure(sim.cooking.cook_time, sim.cooking, heat0=heat)
    t = step_until(sim, lambda: sim.cooking_state.meatball_cooked, 12.0)
    assert t == pytest.approx(documented, rel=0.10)
    assert sim.cooking_state.meatball_status == MeatballStatus.COOKED
    assert not sim.predicates.failed


def test_meatball_in_the_heated_pot_before_the_melt_is_overcooked(sim):
    pot_on_burner(sim)
    butter_in_pot(sim, dx=0.03)
    meatball_in_pot(sim, dx=-0.03)
    sim.step(50)
    set_switch(sim, SWITCH_ON)
    # The pot counts as heated once the burner reaches min_heat, ln(1 / (1 - 0.25)) = 0.29 s after
    # switching on: the meatball is overcooked then.
    t = step_until(sim, lambda: sim.cooking_state.meatball_overcooked, 1.0)
    assert t == pytest.approx(math.log(1 / (1 - sim.cooking.min_heat)), abs=0.01)
    assert sim.predicates.failed and not sim.cooking_state.butter_melted
    sim.step(round(7.0 / sim.model.opt.timestep))
    assert sim.cooking_state.butter_melted and sim.cooking_state.meatball_overcooked  # never recovers
    assert sim.cooking_state.meatball_cook == 0.0


def test_switching_off_stops_cooking_and_then_succeeds(sim):
    melt(sim)
    meatball_in_pot(sim)
    sim.step(round(0.3 * sim.cooking.cook_time / sim.model.opt.timestep))
    cook = sim.cooking_state.meatball_cook
    assert 0.2 < cook < 0.5
    set_switch(sim, SWITCH_OFF)
    assert not sim.predicates.stove_on
    sim.step(round(3.0 / sim.model.opt.timestep))
    assert sim.cooking_state.meatball_cook == cook  # not a bit more, although the burner still glows
    assert sim.cooking_state.heat > 0.2
    set_switch(sim, SWITCH_ON)
    step_until(sim, lambda: sim.cooking_state.meatball_cooked, 10.0)
    assert not sim.predicates.success  # the stove is still on
    set_switch(sim, SWITCH_OFF)
    assert sim.predicates.success and normalized_stage(sim.predicates) == 1.0


def test_melted_butter_stays_in_the_pot_and_follows_it(sim, scene):
    melt(sim)
    m, ids = sim.model, sim.ids
    assert scene.model.geom_contype[ids.butter_geom] == 1  # the sim edits its own copy of the model
    at_melt = rel_pose(sim, "butter")
    assert m.geom_contype[ids.butter_geom] == 0 and m.geom_conaffinity[ids.butter_geom] == 0
    sim.step(round(5.0 / sim.model.opt.timestep))
    later = rel_pose(sim, "butter")
    assert np.linalg.norm(later - at_melt) < 1e-3
    g = sim.geometry
    assert math.hypot(*later[:2]) < g.inner_radius and g.floor_z <= later[2] <= g.rim_z
    # The puddle geom itself lies on the floor inside the walls.
    pp, _ = sim.object_pose("pot")
    rot = sim.data.xmat[ids.pot_body].reshape(3, 3)
    puddle = rot.T @ (sim.data.geom_xpos[ids.butter_geom] - pp)
    assert math.hypot(*puddle[:2]) + m.geom_size[ids.butter_geom][0] < g.inner_radius
    assert g.floor_z < puddle[2] < g.floor_z + 0.005
    assert sim.facts.butter_in_pot and sim.predicates.butter_in_pot

    # Lift the pot 2 cm with an external force: the puddle goes with it.
    z0 = sim.object_pose("pot")[0][2]
    weight = float(m.body_subtreemass[ids.pot_body] + m.body_subtreemass[ids.butter_body]) * 9.81
    sim.data.xfrc_applied[ids.pot_body, 2] = 1.3 * weight
    step_until(sim, lambda: sim.object_pose("pot")[0][2] > z0 + 0.02, 1.0)
    assert not sim.facts.pot_on_burner
    assert np.linalg.norm(rel_pose(sim, "butter") - at_melt) < 1e-3


def test_melted_butter_no_longer_blocks_the_meatball(sim):
    melt(sim)
    p = rel_pose(sim, "butter")
    b = burner_top(sim)
    # Drop the meatball right where the butter was: it lands on the pot floor.
    sim.set_object_pose("meatball", (b[0] + p[0], b[1] + p[1], in_pot_height(sim, 0.02) + 0.01))
    sim.step(round(1.0 / sim.model.opt.timestep))
    assert rel_pose(sim, "meatball")[2] == pytest.approx(sim.geometry.floor_z + 0.02, abs=1e-3)
    assert sim.facts.meatball_in_pot


def test_cold_path_shortcut_is_the_transition():
    # KitchenSim skips `transition` while the stove is cold and off and the switch not past on.
    params = CookingParams()
    for code in range(32):
        bits = [bool(code >> i & 1) for i in range(5)]
        if bits[0]:
            continue
        facts = Facts(*bits)
        assert transition(initial_state(), facts, 0.004, params) == initial_state()


# ---------------------------------------------------------------------------------------------- facts
def _place(sim, case):
    b = burner_top(sim)
    g = sim.geometry
    pot_xy = (b[0], b[1])
    if case == "pot beside the burner":
        sim.set_object_pose("pot", (b[0] - 0.2, b[1], 0.9003))
        return "pot_on_burner", False
    if case == "pot on the burner":
        pot_on_burner(sim)
        return "pot_on_burner", True
    if case == "pot hovering above the burner":
        sim.set_object_pose("pot", (b[0], b[1], b[2] + 0.01))
        return "pot_on_burner", False
    if case == "pot on the burner, centre off the disc":
        sim.set_object_pose("pot", (b[0] + 0.10, b[1], b[2] - 0.0001))  # bottom still overlaps the burner
        assert _touching(sim, sim.ids.pot_bottom_geom, sim.ids.burner_geom)
        return "pot_on_burner", False
    if case == "pot tilted on the burner":
        th = 0.4
        sim.set_object_pose(
            "pot",
            (b[0], b[1], b[2] + 0.08 * math.sin(th) - 0.0005),
            (math.cos(th / 2), math.sin(th / 2), 0, 0),
        )
        assert _touching(sim, sim.ids.pot_bottom_geom, sim.ids.burner_geom)
        return "pot_on_burner", False
    pot_on_burner(sim)
    if case == "butter beside the pot":
        sim.set_object_pose("butter", (b[0] - 0.12, b[1] - 0.12, 0.9155))
        return "butter_in_pot", False
    if case == "butter against the pot's outer wall":
        sim.set_object_pose("butter", (b[0] + 0.0985, b[1], b[2] + 0.0155))
        return "butter_in_pot", False
    if case == "butter resting in the pot":
        butter_in_pot(sim)
        return "butter_in_pot", True
    if case == "butter in the pot, not touching the bottom":
        sim.set_object_pose("butter", (pot_xy[0], pot_xy[1], b[2] + g.floor_z + 0.03))
        return "butter_in_pot", True
    if case == "butter above the rim":
        sim.set_object_pose("butter", (pot_xy[0], pot_xy[1], b[2] + g.rim_z + 0.02))
        return "butter_in_pot", False
    if case == "meatball in the pot":
        meatball_in_pot(sim)
        return "meatball_in_pot", True
    if case == "meatball beside the pot":
        sim.set_object_pose("meatball", (b[0] + 0.12, b[1] - 0.12, 0.9205))
        return "meatball_in_pot", False
    raise KeyError(case)


def _touching(sim, g1, g2):
    pairs = {tuple(sorted(p)) for p in sim.data.contact.geom.tolist()}
    return tuple(sorted((g1, g2))) in pairs


CASES = [
    "pot beside the burner",
    "pot on the burner",
    "pot hovering above the burner",
    "pot on the burner, centre off the disc",
    "pot tilted on the burner",
    "butter beside the pot",
    "butter against the pot's outer wall",
    "butter resting in the pot",
    "butter in the pot, not touching the bottom",
    "butter above the rim",
    "meatball in the pot",
    "meatball beside the pot",
]


@pytest.mark.parametrize("case", CASES)
def test_facts_table(sim, case):
    fact, expected = _place(sim, case)
    assert getattr(sim.facts, fact) is expected
    assert sim.measure_facts() == sim.facts


@pytest.mark.parametrize(
    ("angle", "past_on", "past_off"),
    [(SWITCH_ON, True, False), (0.0, False, False), (SWITCH_OFF, False, True)],
)
def test_switch_facts_from_the_hinge_angle(sim, angle, past_on, past_off):
    set_switch(sim, angle)
    assert (sim.facts.switch_past_on, sim.facts.switch_past_off) == (past_on, past_off)


@pytest.mark.parametrize("chunk", [1, 3])
def test_facts_are_never_a_step_late(sim, chunk):
    # The pot drops onto the burner and the switch is flipped by its own motion; after every step call
    # (whatever its length against fact_substeps) the facts equal those of a fresh kinematics + collision
    # pass at the current state, and the latch follows the angle in the same call.
    b = burner_top(sim)
    sim.set_object_pose("pot", (b[0], b[1], b[2] + 0.004))
    sim.data.qpos[sim.ids.switch_qpos] = 0.0
    sim.data.qfrc_applied[sim.ids.switch_dof] = 0.04  # [N m], twice the hinge's friction: it turns on
    sim.forward()
    seen_on = seen_switch = False
    for _ in range(150 // chunk):
        sim.step(chunk)
        fresh = copy.copy(sim.data)
        mujoco.mj_forward(sim.model, fresh)
        assert sim.measure_facts(fresh) == sim.facts
        angle = sim.data.qpos[sim.ids.switch_qpos]
        if angle >= sim.cooking.switch_on_angle:
            assert sim.cooking_state.switch_on and sim.predicates.stove_on
            seen_switch = True
        seen_on |= sim.facts.pot_on_burner
    assert seen_on and seen_switch


# ---------------------------------------------------------------------------------------------- visible state
def test_colours_follow_the_cooking_state(sim):
    m, ids = sim.model, sim.ids
    mat = m.geom_matid[ids.burner_geom]
    assert m.mat_emission[mat] == 0.0
    np.testing.assert_allclose(m.geom_rgba[ids.butter_geom], butter_rgba(0.0))
    melt(sim)
    assert m.mat_emission[mat] > 0.8
    np.testing.assert_allclose(m.geom_rgba[ids.burner_geom], burner_rgba(sim.cooking_state.heat), atol=3e-3)
    np.testing.assert_allclose(m.geom_rgba[ids.butter_geom], butter_rgba(1.0))
    meatball_in_pot(sim)
    step_until(sim, lambda: sim.cooking_state.meatball_cooked, 10.0, chunk=25)
    np.testing.assert_allclose(m.geom_rgba[ids.meatball_geom], MEATBALL_COOKED)


def test_overcooked_meatball_is_charred(sim):
    pot_on_burner(sim)
    meatball_in_pot(sim)
    set_switch(sim, SWITCH_ON)
    sim.step(round(0.5 / sim.model.opt.timestep))
    np.testing.assert_allclose(sim.model.geom_rgba[sim.ids.meatball_geom], MEATBALL_CHARRED)


def test_rendered_burner_glows_when_on(sim):
    pot_on_burner(sim)
    sim.step(10)

    def burner_pixels():
        r = mujoco.Renderer(sim.model, 120, 160)
        try:
            r.update_scene(sim.data, camera="stove/stove_close")
            rgb = r.render().astype(float)
            r.enable_segmentation_rendering()
            r.update_scene(sim.data, camera="stove/stove_close")
            seg = r.render()
        finally:
            r.close()
        mask = (seg[..., 0] == sim.ids.burner_geom) & (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM))
        assert mask.sum() > 50
        return rgb[mask].mean(axis=0)

    cold = burner_pixels()
    set_switch(sim, SWITCH_ON)
    sim.step(round(3.0 / sim.model.opt.timestep))
    hot = burner_pixels()
    assert cold.max() < 90  # dark grey
    assert hot[0] > 200 and hot[0] > 2 * hot[2]  # bright orange-red


# ---------------------------------------------------------------------------------------------- reset, snapshots, determinism
def test_reset_restores_everything(scene):
    sim = KitchenSim(scene)
    sim.reset(layout=LAYOUT)
    fresh = sim.get_state()
    m, ids = sim.model, sim.ids
    pristine = {k: getattr(scene.model, k).copy() for k in ("geom_size", "geom_pos", "geom_type", "eq_data")}
    melt(sim)
    meatball_in_pot(sim)
    sim.step(100)
    assert sim.butter_welded and not np.array_equal(m.geom_size, pristine["geom_size"])
    sim.reset(layout=LAYOUT)
    assert sim.get_state() == fresh  # physics, weld activity, every edited model field, cooking state
    for k, v in pristine.items():
        np.testing.assert_array_equal(getattr(m, k), v)
    assert not sim.butter_welded
    assert m.geom_contype[ids.butter_geom] == 1 and m.geom_conaffinity[ids.butter_geom] == 1
    np.testing.assert_allclose(m.geom_rgba[ids.burner_geom], burner_rgba(0.0))
    assert sim.cooking_state == initial_state() and sim.time == 0.0


def _run(sim, n, chunk=5):
    qpos, states = [], []
    for _ in range(n // chunk):
        sim.step(chunk)
        qpos.append(sim.data.qpos.copy())
        states.append(sim.cooking_state)
    return np.array(qpos), states


def test_get_state_set_state_round_trip_bit_for_bit(scene):
    sim = KitchenSim(scene)
    sim.reset(layout=LAYOUT)
    pot_on_burner(sim)
    butter_in_pot(sim)
    sim.step(50)
    set_switch(sim, SWITCH_ON)
    sim.step(round(2.4 / sim.model.opt.timestep))  # just before the melt (2.56 s after switching on)
    snap = sim.get_state()
    assert not sim.cooking_state.butter_melted
    q1, s1 = _run(sim, 200)
    assert sim.butter_welded  # the continuation crosses the melt
    after1 = sim.get_state()

    sim.set_state(snap)
    assert sim.get_state() == snap and not sim.butter_welded
    q2, s2 = _run(sim, 200)
    assert np.array_equal(q1, q2) and s1 == s2
    assert sim.get_state() == after1

    other = KitchenSim(scene)  # a different episode: the snapshot carries the layout too
    other.reset(seed=5)
    other.set_state(snap)
    q3, s3 = _run(other, 200)
    assert np.array_equal(q1, q3) and s1 == s3


def test_snapshot_is_read_only(sim):
    snap = sim.get_state()
    with pytest.raises(ValueError, match="read-only"):
        snap.physics[0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        snap.model_fields["geom_size"][0, 0] = 1.0
    assert set(snap.model_fields) == set(MODEL_FIELDS)


def test_same_seed_same_trajectory(scene):
    def episode(seed):
        sim = KitchenSim(scene)
        sim.reset(seed=seed)
        home = sim.data.ctrl[sim.ids.arm_actuators].copy()
        out = []
        for k in range(60):
            sim.data.ctrl[sim.ids.arm_actuators] = home + 0.3 * np.sin(0.05 * k + np.arange(7))
            sim.step(10)
            out.append(sim.data.qpos.copy())
        return sim.layout, np.array(out)

    la, a = episode(11)
    lb, b = episode(11)
    lc, c = episode(12)
    assert la == lb and np.array_equal(a, b)
    assert la != lc and not np.array_equal(a, c)


def test_reset_without_seed_continues_the_seeded_draws(scene):
    a, b = KitchenSim(scene), KitchenSim(scene)
    for s in (a, b):
        s.reset(seed=3)
        s.reset()
    assert a.layout == b.layout and a.layout != KitchenSim(scene).layout


@pytest.mark.parametrize(("fact_substeps", "chunks"), [(1, (1, 7)), (5, (5, 35))])
def test_chunking_of_step_calls_does_not_change_the_trajectory(scene, fact_substeps, chunks):
    # Facts every step: any chunking; every k steps: chunks of whole multiples of k (as the skills use).
    runs = []
    for chunk in chunks:
        sim = KitchenSim(scene, fact_substeps=fact_substeps)
        sim.reset(layout=LAYOUT)
        pot_on_burner(sim)
        butter_in_pot(sim)
        set_switch(sim, SWITCH_ON)
        for _ in range(700 // chunk):
            sim.step(chunk)
        runs.append(sim.get_state())
    assert runs[0] == runs[1]


def test_ctrl_ramp_is_linear_per_physics_step_and_ends_on_the_target(scene):
    sims = []
    for _ in range(2):
        sim = KitchenSim(scene)
        sim.reset(layout=LAYOUT)
        sims.append(sim)
    ramped, manual = sims
    start = ramped.data.ctrl.copy()
    target = start.copy()
    target[:7] += [0.2, -0.1, 0.15, 0.1, -0.2, 0.3, 0.25]
    target[7] = 0.01
    calls = []
    ramped.step_callbacks.append(lambda: calls.append(ramped.time))
    ramped.step(20, ctrl=target)
    for i in range(1, 21):  # the same commands, one physics step at a time; the last is the target
        manual.step(1, ctrl=target if i == 20 else (target - start) * (i / 20) + start)
    assert ramped.get_state() == manual.get_state()
    np.testing.assert_array_equal(ramped.data.ctrl, target)
    assert calls == [pytest.approx(20 * ramped.model.opt.timestep)]  # callbacks once per call
    ramped.step(0, ctrl=start)  # no steps: the commands are set at once
    np.testing.assert_array_equal(ramped.data.ctrl, start)
    held = ramped.data.ctrl.copy()
    ramped.step(5)  # without ctrl the commands stay
    np.testing.assert_array_equal(ramped.data.ctrl, held)


def test_ctrl_ramp_rejects_bad_targets_with_the_fix(sim):
    nu = sim.model.nu
    with pytest.raises(ConfigError, match=rf"ctrl must be {nu} finite actuator commands.*got shape \(3,\)"):
        sim.step(5, ctrl=[0.0, 0.0, 0.0])
    bad = sim.data.ctrl.copy()
    bad[2] = np.nan
    with pytest.raises(ConfigError, match=r"copy of data\.ctrl"):
        sim.step(5, ctrl=bad)


def test_fact_substeps_measure_at_a_sub_rate(scene):
    times = []
    for k in (1, 5):
        sim = KitchenSim(scene, fact_substeps=k)
        sim.reset(layout=LAYOUT)
        times.append(melt(sim))
    assert times[1] == pytest.approx(times[0], abs=5 * sim.model.opt.timestep)


# ---------------------------------------------------------------------------------------------- errors
def test_errors_name_the_fix(sim, scene):
    with pytest.raises(InvalidNameError, match=r"unknown object 'spoon'.*butter, meatball, pot"):
        sim.object_pose("spoon")
    with pytest.raises(ConfigError, match="whole number of physics steps >= 0, got -1"):
        sim.step(-1)
    with pytest.raises(ConfigError, match=r"fact_substeps must be a whole number.*got 0"):
        KitchenSim(scene, fact_substeps=0)
    with pytest.raises(ConfigError, match=r"call reset\(\) before step\(\)"):
        KitchenSim(scene).step()
    with pytest.raises(ConfigError, match="pos must be 3 finite numbers"):
        sim.set_object_pose("pot", (0.0, float("nan"), 1.0))


def test_diverging_physics_raises(sim):
    sim.data.qvel[sim.ids.pot_dof] = float("nan")
    with pytest.raises(PhysicsError, match=r"diverged at t = .*bad q(pos|vel).*Call reset\(\)"):
        sim.step(1)
    sim.reset(layout=LAYOUT)
    sim.step(1)  # usable again


def test_object_pose_is_a_copy_in_wxyz(sim):
    pos, quat = sim.object_pose("pot")
    assert pos.shape == (3,) and quat.shape == (4,)
    assert quat[0] == pytest.approx(1.0, abs=1e-3)  # LAYOUT's pot yaw is 0
    pos[:] = 0.0
    assert sim.object_pose("pot")[0][0] == pytest.approx(LAYOUT.pot[0], abs=1e-3)
