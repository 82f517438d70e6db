"""The rerun recording layer: record small MuJoCo scenes, read the .rrd back, assert on its content."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest

pytest.importorskip("rerun")

from elden_kitchen import cli
from elden_kitchen.errors import ConfigError, InvalidNameError, MissingDependencyError
from elden_kitchen.viz.dependency_views import (
    DependencyLogger,
    TrainingGraphLogger,
    confidence_colors,
    edges_of,
    training_blueprint,
)
from elden_kitchen.viz.recording import (
    RecorderConfig,
    SceneRecorder,
    default_blueprint,
    open_recording,
    record_episodes,
)
from elden_kitchen.viz.rrd import Rrd, format_summary, summarize_rrd

# Every geom type, a material colour, a name with '/', an unnamed geom, a mocap body, and geoms
# that must not be drawn (collision group 3, alpha 0).
XML = """
<mujoco model="shapes">
  <option timestep="0.002"/>
  <visual><global offwidth="160" offheight="120"/></visual>
  <asset>
    <mesh name="tetra" vertex="0 0 0  .06 0 0  0 .06 0  0 0 .06"/>
    <material name="blue" rgba="0.1 0.2 0.9 1"/>
  </asset>
  <worldbody>
    <light pos="0 0 3"/>
    <camera name="cam" pos="0 -1.2 0.8" xyaxes="1 0 0 0 .55 .83"/>
    <geom name="floor" type="plane" size="1 1 .1" rgba=".8 .8 .8 1"/>
    <geom name="collision_only" type="box" size=".1 .1 .1" pos="2 2 2" group="3"/>
    <geom name="invisible" type="sphere" size=".1" pos="2 0 2" rgba="1 1 1 0" contype="0" conaffinity="0"/>
    <body name="obj/box" pos="0 0 .3" euler="0.3 0.1 0.5"><freejoint/>
      <geom name="box" type="box" size=".04 .05 .06" material="blue"/></body>
    <body name="ball" pos=".2 0 .35"><freejoint/>
      <geom name="ball" type="sphere" size=".04" rgba="0 .8 0 1"/></body>
    <body name="capsule" pos="-.2 0 .4" euler="0.4 0.2 0"><freejoint/>
      <geom name="capsule" type="capsule" size=".03 .05" rgba=".9 .1 .1 1"/>
      <geom type="sphere" size=".01" pos="0 0 .09" contype="0" conaffinity="0"/></body>
    <body name="cylinder" pos="0 .2 .45" euler="0 .7 0"><freejoint/>
      <geom name="cylinder" type="cylinder" size=".04 .03"/></body>
    <body name="ellipsoid" pos="0 -.2 .5"><freejoint/>
      <geom name="ellipsoid" type="ellipsoid" size=".05 .03 .02"/></body>
    <body name="mesh" pos=".25 .25 .3"><freejoint/>
      <geom name="tetra" type="mesh" mesh="tetra"/></body>
    <body name="fixture" pos=".4 -.4 .05"><geom name="fixture" type="box" size=".05 .05 .05"/></body>
    <body name="target" mocap="true" pos=".5 .5 .5">
      <geom name="target" type="sphere" size=".02" contype="0" conaffinity="0"/></body>
  </worldbody>
</mujoco>
"""
N_SUB = 5  # physics steps per control step
CTRL_PER_SKILL = 8
EPISODE_SKILLS = (3, 2)
FACTORS = ["box", "ball", "capsule"]


def make_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(XML)


def quat_xyzw_to_mat(q: np.ndarray) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, np.float64)[[3, 0, 1, 2]])
    return m.reshape(3, 3)


def run_episode(model, data, rec, ep, skills, truth, rng, deps=None, fail_at=None):
    """One episode of falling shapes: `skills` skills of CTRL_PER_SKILL control steps each."""
    mujoco.mj_resetData(model, data)
    model.geom_rgba[model.geom("ball").id] = [0, 0.8, 0, 1]
    mujoco.mj_forward(model, data)
    with rec.episode(data, label=f"test episode {ep}"):
        truth["geom_xpos"].append(data.geom_xpos.copy())
        truth["geom_xmat"].append(data.geom_xmat.copy())
        for k in range(skills):
            rec.next_skill(f"ep {ep} skill {k}")
            truth["texts"].append(f"ep {ep} skill {k}")
            for c in range(CTRL_PER_SKILL):
                if fail_at == (k, c):
                    raise RuntimeError("simulated crash")
                data.mocap_pos[0, 2] = 0.5 + 0.01 * c
                mujoco.mj_step(model, data, nstep=N_SUB)
                rec.step(data)
                truth["geom_xpos"].append(data.geom_xpos.copy())
                truth["geom_xmat"].append(data.geom_xmat.copy())
                height = float(data.xpos[model.body("ball").id, 2])
                rec.log_scalars({"height": height})
                truth["height"].append(height)
            if k == 1:  # the ball "cooks": its colour changes, as the kitchen's food does
                model.geom_rgba[model.geom("ball").id] = [0.5, 0.3, 0.1, 1]
            rec.log_scalars({"reward": float(k)})
            truth["reward"].append(float(k))
            phase = "odd" if k % 2 else "even"
            rec.log_state("phase", phase)
            rec.log_state("phase", phase)  # repeated: not logged again
            truth["phase"].append(phase)
            if deps is not None:
                scores = rng.random((3, 4)).astype(np.float32)
                gt = rng.random((3, 4)) > 0.5
                logged = deps.log(scores, ground_truth=gt)
                truth["deps"].append((rec.time["skill_step"], scores, gt, logged))


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """Two episodes of falling shapes with series, states, texts and dependency graphs."""
    path = tmp_path_factory.mktemp("rec") / "shapes.rrd"
    model = make_model()
    data = mujoco.MjData(model)
    stream = open_recording(path, recording_id="shapes", blueprint=default_blueprint(dependencies=True))
    rec = SceneRecorder(model, stream)
    deps = DependencyLogger(rec, FACTORS, threshold=0.5)
    keys = ("geom_xpos", "geom_xmat", "texts", "height", "reward", "phase", "deps")
    truth: dict = {k: [] for k in keys}
    rng = np.random.default_rng(0)
    for ep, skills in enumerate(EPISODE_SKILLS):
        run_episode(model, data, rec, ep, skills, truth, rng, deps)
    stream.disconnect()
    return path, model, rec, truth, Rrd(path)


def n_states() -> int:
    return sum(1 + s * CTRL_PER_SKILL for s in EPISODE_SKILLS)


def test_every_visible_geom_is_one_entity_with_its_primitive(recorded):
    _, model, rec, _, rrd = recorded
    names = {model.geom(g).name or f"geom_{g}" for g in rec.geom_entities}
    assert names == {
        "floor", "box", "ball", "capsule", "cylinder", "ellipsoid", "tetra", "target", "fixture",
        f"geom_{model.geom('capsule').id + 1}",
    }  # fmt: skip
    assert rec.skipped_geoms == []
    entities = set(rrd.entities())
    for entity in rec.geom_entities.values():
        assert "/" + entity in entities
    assert "/world/obj\\/box/box" in entities  # a '/' in a MuJoCo name stays one path part
    kinds = {
        "floor": "Boxes3D", "box": "Boxes3D", "ball": "Ellipsoids3D", "capsule": "Capsules3D",
        "cylinder": "Cylinders3D", "ellipsoid": "Ellipsoids3D", "tetra": "Mesh3D",
    }  # fmt: skip
    for name, kind in kinds.items():
        entity = rec.geom_entities[model.geom(name).id]
        assert any(c.startswith(kind + ":") for c in rrd.latest(entity)), (name, kind)
        if kind != "Mesh3D":
            assert rrd.latest(entity)[kind + ":fill_mode"] == [3]  # solid, not rerun's wireframe
    box = rrd.latest(rec.geom_entities[model.geom("box").id])
    np.testing.assert_allclose(box["Boxes3D:half_sizes"], [[0.04, 0.05, 0.06]], rtol=1e-6)
    caps = rrd.latest(rec.geom_entities[model.geom("capsule").id])
    assert caps["Capsules3D:lengths"] == pytest.approx([0.1])
    np.testing.assert_allclose(caps["Capsules3D:translations"], [[0, 0, -0.05]], atol=1e-7)
    ell = rrd.latest(rec.geom_entities[model.geom("ellipsoid").id])
    np.testing.assert_allclose(ell["Ellipsoids3D:half_sizes"], [[0.05, 0.03, 0.02]], rtol=1e-6)
    mesh = rrd.latest(rec.geom_entities[model.geom("tetra").id])
    assert len(mesh["Mesh3D:vertex_positions"]) == model.mesh_vertnum[0]
    assert len(mesh["Mesh3D:triangle_indices"]) == model.mesh_facenum[0]


def test_transform_rows_are_the_recorded_states_and_geoms_sit_where_mujoco_put_them(recorded):
    _, model, rec, truth, rrd = recorded
    assert len(truth["geom_xpos"]) == n_states()
    for b in rec.moving_bodies:
        rows = rrd.rows(rec.body_entities[int(b)], "Transform3D:translation")
        assert len(rows) == n_states()  # the reset state of each episode + one per control step
        assert np.all(np.diff(rows.times) > 0)
    fixture = rrd.rows(rec.body_entities[model.body("fixture").id], "Transform3D:translation")
    assert fixture.times.tolist() == [0]  # a body welded to the world: logged once (it never moved)
    np.testing.assert_allclose(fixture.values[0], [[0.4, -0.4, 0.05]], atol=1e-7)
    for g, entity in rec.geom_entities.items():
        body = rec.body_entities[int(model.geom_bodyid[g])]
        local = rrd.latest(entity)
        lp = np.array(local["Transform3D:translation"][0])
        lr = quat_xyzw_to_mat(local["Transform3D:quaternion"][0])
        if int(model.body_weldid[model.geom_bodyid[g]]) == 0:
            continue
        pos = rrd.rows(body, "Transform3D:translation").first()
        quat = rrd.rows(body, "Transform3D:quaternion").first()
        for t in (0, 5, 17, n_states() - 1):  # sampled states, both episodes
            r_body = quat_xyzw_to_mat(quat[t])
            world = pos[t] + r_body @ lp
            np.testing.assert_allclose(world, truth["geom_xpos"][t][g], atol=1e-3)
            np.testing.assert_allclose(r_body @ lr, truth["geom_xmat"][t][g].reshape(3, 3), atol=1e-3)


def test_series_states_and_texts_read_back(recorded):
    _, _, _, truth, rrd = recorded
    height = rrd.rows("metrics/height", "Scalars:scalars")
    assert len(height) == len(truth["height"])
    assert height.first()[-1] == pytest.approx(truth["height"][-1])
    np.testing.assert_allclose(height.first(), truth["height"])
    reward = rrd.rows("metrics/reward", "Scalars:scalars", timeline="skill_step")
    assert reward.first().tolist() == truth["reward"]
    texts = rrd.rows("log/skill", "TextLog:text")
    assert [v[0] for v in texts.values] == truth["texts"]
    # A state is logged on change only, at each episode's first value, and once more one step
    # after the episode's last state (so its final value has a width in the viewer).
    expected = []
    for ep, skills in enumerate(EPISODE_SKILLS):
        phases = truth["phase"][sum(EPISODE_SKILLS[:ep]) :][:skills]
        expected += [p for i, p in enumerate(phases) if i == 0 or p != phases[i - 1]] + [phases[-1]]
    phase = rrd.rows("state/phase", "StateChange:state")
    assert [v[0] for v in phase.values] == expected
    ends = np.cumsum([1 + s * CTRL_PER_SKILL for s in EPISODE_SKILLS])  # one past each last state
    assert phase.times[-1] == ends[-1] == rrd.timelines()["control_step"]["max"]
    episodes = rrd.rows("log/episode", "TextLog:text")
    assert [v[0] for v in episodes.values] == [
        "episode 0 begins: test episode 0",
        "episode 1 begins: test episode 1",
    ]


def test_timelines_run_on_across_episodes(recorded):
    _, model, rec, _, rrd = recorded
    body = rec.body_entities[model.body("ball").id]
    ctrl = rrd.rows(body, "Transform3D:translation", "control_step").times
    skill = rrd.rows(body, "Transform3D:translation", "skill_step").times
    sim = rrd.rows(body, "Transform3D:translation", "sim_time").times
    assert ctrl.tolist() == list(range(n_states()))
    assert np.all(np.diff(sim) > 0)
    dt = model.opt.timestep * N_SUB
    first = 1 + EPISODE_SKILLS[0] * CTRL_PER_SKILL
    np.testing.assert_allclose(np.diff(sim[:first]), dt, rtol=1e-6)
    assert sim[first] == pytest.approx(sim[first - 1] + model.opt.timestep)
    assert skill[0] == 0 and skill[first - 1] == EPISODE_SKILLS[0]
    assert skill[first] == EPISODE_SKILLS[0] + 1  # episode 1 starts on a fresh skill step
    summary = summarize_rrd(recorded[0])
    assert set(summary["timelines"]) == {"control_step", "skill_step", "sim_time"}
    assert summary["steps"] == {  # steps taken: the reset states are none
        "control_steps": n_states() - len(EPISODE_SKILLS),
        "skill_steps": sum(EPISODE_SKILLS),
        "episodes": 2,
    }
    assert summary["complete"] and summary["blueprint"] and not summary["truncated"]
    assert summary["recordings"] == ["shapes"]


def test_colour_changes_are_logged_at_the_step_they_happen(recorded):
    _, model, rec, _, rrd = recorded
    colors = rrd.rows(rec.geom_entities[model.geom("ball").id], "Ellipsoids3D:colors")
    rgba = [((c[0] >> 24) & 255, (c[0] >> 16) & 255, (c[0] >> 8) & 255, c[0] & 255) for c in colors.values]
    brown, green = (128, 77, 26, 255), (0, 204, 0, 255)
    # start, cooked in episode 0, reset; episode 1 ends before a state shows its change
    assert rgba == [green, brown, green]
    after_skill_1 = 1 + 2 * CTRL_PER_SKILL  # the first state recorded after the change
    assert colors.times[1] == after_skill_1
    box = rrd.rows(rec.geom_entities[model.geom("box").id], "Boxes3D:colors")
    assert box.values[0][0] == (26 << 24) | (51 << 16) | (229 << 8) | 255  # the material's blue


def test_run_time_model_edits_show_at_the_state_they_happen(tmp_path):
    """A geom reshaped into another type (the kitchen's butter melting into a puddle) and a
    world-welded fixture moved between episodes (a layout) are logged where they happen."""
    path = tmp_path / "edits.rrd"
    model = make_model()
    data = mujoco.MjData(model)
    stream = open_recording(path)
    rec = SceneRecorder(model, stream)
    caps, fixture = model.geom("capsule").id, model.body("fixture").id
    for ep in range(2):
        mujoco.mj_resetData(model, data)
        model.body_pos[fixture] = [0.4, -0.4 + 0.1 * ep, 0.05]
        mujoco.mj_forward(model, data)
        with rec.episode(data):
            for k in range(4):
                if ep == 0 and k == 2:
                    model.geom_type[caps] = mujoco.mjtGeom.mjGEOM_ELLIPSOID
                    model.geom_size[caps] = [0.03, 0.02, 0.004]
                    model.geom_pos[caps] = [0, 0, -0.02]
                mujoco.mj_step(model, data, nstep=N_SUB)
                rec.step(data)
    stream.disconnect()
    rrd = Rrd(path)
    entity = rec.geom_entities[caps]
    before, after = rrd.latest(entity, at=2), rrd.latest(entity, at=3)
    assert "Capsules3D:lengths" in before and "Ellipsoids3D:half_sizes" not in before
    assert "Capsules3D:lengths" not in after  # cleared when the type changed
    np.testing.assert_allclose(after["Ellipsoids3D:half_sizes"], [[0.03, 0.02, 0.004]], rtol=1e-6)
    np.testing.assert_allclose(after["Transform3D:translation"], [[0, 0, -0.02]], atol=1e-7)
    assert "Ellipsoids3D:colors" in after  # redrawn in its current colour
    moved = rrd.rows(rec.body_entities[fixture], "Transform3D:translation")
    assert moved.times.tolist() == [0, 5]  # each layout, at its episode's reset state
    np.testing.assert_allclose(moved.first()[:, 1], [-0.4, -0.3], atol=1e-6)


def test_dependency_graphs_equal_the_thresholded_scores_and_the_ground_truth(recorded):
    _, _, _, truth, rrd = recorded
    parents = [*FACTORS, "action"]
    predicted = rrd.rows("deps/predicted", "GraphEdges:edges", "skill_step")
    gt = rrd.rows("deps/ground_truth", "GraphEdges:edges", "skill_step")
    matrix = rrd.rows("deps/matrix", "Tensor:data", "skill_step")
    assert len(predicted) == len(gt) == len(matrix) == len(truth["deps"]) == sum(EPISODE_SKILLS)
    for k, (step, scores, ground, logged) in enumerate(truth["deps"]):
        assert predicted.times[k] == step
        want = {
            (parents[j], FACTORS[i]) for i in range(3) for j in range(4) if scores[i, j] >= 0.5 and i != j
        }
        got = {(e["first"], e["second"]) for e in predicted.values[k]}
        assert got == want == set(logged["predicted"])
        want_gt = {(parents[j], FACTORS[i]) for i in range(3) for j in range(4) if ground[i, j] and i != j}
        assert {(e["first"], e["second"]) for e in gt.values[k]} == want_gt
        t = matrix.values[k][0]
        assert t["shape"] == [3, 4] and t["names"] == ["child", "parent"]
        np.testing.assert_allclose(np.reshape(t["buffer"], (3, 4)), scores)
    nodes = rrd.static("deps/predicted")["GraphNodes:node_ids"]
    assert nodes == parents
    fp = rrd.rows("deps/errors/false_positives", "Scalars:scalars", "skill_step").first()
    assert fp.tolist() == [len(set(d[3]["predicted"]) - set(d[3]["ground_truth"])) for d in truth["deps"]]
    arrows = rrd.rows("deps/confidence/edges", "Arrows2D:colors", "skill_step")
    assert len(arrows.values[0]) == 3 * 4 - 3  # every candidate edge but the self edges


def test_edges_and_colours_helpers():
    g = np.array([[True, True, False], [False, True, True]])
    assert edges_of(g, ["a", "b", "act"], ["a", "b"]) == [("b", "a"), ("act", "b")]
    c = confidence_colors(np.array([0.0, 0.5, 1.0]), 0.5, (0.0, 1.0))
    assert c[0, 3] < c[1, 3] == 255 and tuple(c[2]) == (220, 20, 20, 255)


def test_dependency_logger_rejects_bad_shapes_and_names(tmp_path):
    stream = open_recording(tmp_path / "d.rrd")
    deps = DependencyLogger(stream, FACTORS)
    with pytest.raises(ConfigError, match=r"shape \(4, 4\); expected \(n, n \+ 1\) = \(3, 4\)"):
        deps.log(np.zeros((4, 4)))
    with pytest.raises(ConfigError, match="must be distinct"):
        DependencyLogger(stream, ["a", "action"])
    with pytest.raises(ConfigError, match="contain the threshold"):
        DependencyLogger(stream, FACTORS, threshold=2.0, value_range=(0.0, 1.0))


def test_training_graph_statistics_and_mean_over_training(tmp_path):
    path = tmp_path / "train.rrd"
    stream = open_recording(path, recording_id="train", blueprint=training_blueprint())
    log = TrainingGraphLogger(stream, ["a", "b"])
    truth = np.zeros((2, 2, 3), bool)
    truth[:, 0, 1] = True  # b -> a
    g1 = truth.copy()
    g1[0, 1, 2] = True  # one false positive: action -> b
    s1 = log.log(100, g1, ground_truth=truth)
    assert s1["edges_per_sample"] == pytest.approx(1.5)
    assert s1["density"] == pytest.approx(3 / 8)  # 3 of 2 samples x 4 non-self entries
    assert s1["precision"] == pytest.approx(2 / 3) and s1["recall"] == pytest.approx(1.0)
    assert s1["f1"] == pytest.approx(0.8) and s1["accuracy"] == pytest.approx(7 / 8)
    log.log(200, np.zeros((2, 3)))  # an averaged graph counts as one sample
    mean = log.mean_over_training
    assert mean is not None and mean[0, 1] == pytest.approx(2 / 3) and mean[1, 2] == pytest.approx(1 / 3)
    stream.disconnect()
    rrd = Rrd(path)
    prec = rrd.rows("train/graph/precision", "Scalars:scalars", "env_steps")
    assert prec.times.tolist() == [100] and prec.first()[0] == pytest.approx(2 / 3)
    t = rrd.rows("train/graph/mean_over_training", "Tensor:data", "env_steps").values[-1][0]
    np.testing.assert_allclose(np.reshape(t["buffer"], (2, 3)), mean, rtol=1e-6)


def test_exception_mid_second_episode_keeps_the_first_and_marks_the_second(tmp_path):
    path = tmp_path / "crash.rrd"
    model = make_model()
    data = mujoco.MjData(model)
    stream = open_recording(path)
    rec = SceneRecorder(model, stream)
    truth: dict = {k: [] for k in ("geom_xpos", "geom_xmat", "texts", "height", "reward", "phase")}
    rng = np.random.default_rng(0)
    run_episode(model, data, rec, 0, 3, truth, rng)
    with pytest.raises(RuntimeError, match="simulated crash"):
        run_episode(model, data, rec, 1, 3, truth, rng, fail_at=(1, 3))
    stream.disconnect()
    rrd = Rrd(path)
    rows = rrd.rows(rec.body_entities[model.body("ball").id], "Transform3D:translation")
    assert len(rows) == (1 + 3 * CTRL_PER_SKILL) + (1 + CTRL_PER_SKILL + 3)
    texts = [v[0] for v in rrd.rows("log/episode", "TextLog:text").values]
    assert texts[-1] == "episode 1 interrupted: RuntimeError: simulated crash"


KILL_SCRIPT = """
import os, signal, sys
import mujoco
sys.path.insert(0, {tests!r})
from test_recording import make_model
from elden_kitchen.viz.recording import SceneRecorder, open_recording
model = make_model(); data = mujoco.MjData(model)
stream = open_recording({path!r})
rec = SceneRecorder(model, stream)
for ep in range(2):
    mujoco.mj_resetData(model, data); mujoco.mj_forward(model, data)
    rec.begin_episode(data)
    for k in range(20):
        mujoco.mj_step(model, data, nstep=5); rec.step(data); rec.log_scalars({{"h": float(k)}})
        if ep == 1 and k == 10:
            os.kill(os.getpid(), signal.SIGKILL)
    rec.end_episode()
"""


def test_killed_process_leaves_a_readable_file_of_finished_episodes(tmp_path):
    path = tmp_path / "killed.rrd"
    script = KILL_SCRIPT.format(tests=str(Path(__file__).parent), path=str(path))
    proc = subprocess.run([sys.executable, "-c", script], env={**os.environ, "MUJOCO_GL": "egl"})
    assert proc.returncode == -9
    rrd = Rrd(path)
    assert not rrd.complete
    rows = rrd.rows("world/ball", "Transform3D:translation")
    assert rows.times.tolist() == list(range(21))  # episode 0, whole; nothing of episode 1's poses
    assert len(rrd.rows("metrics/h", "Scalars:scalars")) == 20
    assert "/world/ball/ball" in rrd.entities()
    texts = [v[0] for v in rrd.rows("log/episode", "TextLog:text").values]
    assert texts == ["episode 0 begins"]  # nothing at all of the unfinished episode


def test_file_cut_inside_a_message_reads_up_to_it(tmp_path):
    path = tmp_path / "full.rrd"
    model = make_model()
    data = mujoco.MjData(model)
    stream = open_recording(path)
    rec = SceneRecorder(model, stream)
    truth: dict = {k: [] for k in ("geom_xpos", "geom_xmat", "texts", "height", "reward", "phase")}
    rng = np.random.default_rng(0)
    run_episode(model, data, rec, 0, 2, truth, rng)
    size0 = path.stat().st_size
    run_episode(model, data, rec, 1, 2, truth, rng)
    stream.disconnect()
    cut = tmp_path / "cut.rrd"
    blob = path.read_bytes()
    cut.write_bytes(blob[: size0 + (len(blob) - size0) // 2])
    rrd = Rrd(cut)
    assert rrd.truncated and not rrd.complete
    rows = rrd.rows("world/ball", "Transform3D:translation")
    assert rows.times[: 1 + 2 * CTRL_PER_SKILL].tolist() == list(range(1 + 2 * CTRL_PER_SKILL))
    assert "truncated: the last, incomplete message was dropped" in format_summary(rrd.summary())


def test_camera_frames_are_recorded_at_the_configured_rate(tmp_path):
    path = tmp_path / "cam.rrd"
    model = make_model()
    data = mujoco.MjData(model)
    stream = open_recording(path, blueprint=default_blueprint(cameras=["cam"]))
    cfg = RecorderConfig(cameras=("cam",), camera_period=0.02, camera_size=(60, 80))
    rec = SceneRecorder(model, stream, cfg)
    mujoco.mj_forward(model, data)
    with rec.episode(data):
        for _ in range(20):  # 20 control steps of 10 ms: frames at 0, 20, ... 200 ms
            mujoco.mj_step(model, data, nstep=N_SUB)
            rec.step(data)
    rec.close()
    stream.disconnect()
    rrd = Rrd(path)
    frames = rrd.rows("camera/cam", "EncodedImage:blob")
    assert frames.times.tolist() == list(range(0, 21, 2))
    from io import BytesIO

    from PIL import Image

    img = Image.open(BytesIO(bytes(frames.values[3][0])))
    assert img.format == "JPEG" and img.size == (80, 60)
    assert np.asarray(img).std() > 1  # not a blank frame


def test_recorder_config_and_names_are_validated():
    model = make_model()
    with pytest.raises(ConfigError, match=r"camera_period must be > 0 \[s\], got 0"):
        RecorderConfig(camera_period=0)
    with pytest.raises(ConfigError, match="geom_groups"):
        RecorderConfig(geom_groups=(7,))
    with pytest.raises(InvalidNameError, match="unknown camera 'top'; valid cameras: cam"):
        SceneRecorder(model, None, RecorderConfig(cameras=("top",)))
    with pytest.raises(ConfigError, match="exceeds the model's offscreen buffer"):
        SceneRecorder(model, None, RecorderConfig(cameras=("cam",), camera_size=(480, 640)))
    with pytest.raises(ConfigError, match=r"must end in \.rrd"):
        open_recording("episodes.txt")


class PushEnv(gym.Env):
    """A toy skill env over the shapes model: action 1 pushes the ball, 0 waits; 3 skills."""

    action_space = gym.spaces.Discrete(2)
    observation_space = gym.spaces.Box(-np.inf, np.inf, (3,), np.float64)

    def __init__(self):
        self.model = make_model()
        self.data = mujoco.MjData(self.model)
        self.control_callbacks: list = []
        self.ball = self.model.body("ball").id

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        mujoco.mj_resetData(self.model, self.data)
        mujoco.mj_forward(self.model, self.data)
        self.skills, self.pushed = 0, False
        return self.data.xpos[self.ball].copy(), {}

    def step(self, action):
        for _ in range(4 if action else 2):
            self.data.xfrc_applied[self.ball, 0] = 2.0 if action else 0.0
            mujoco.mj_step(self.model, self.data, nstep=N_SUB)
            for cb in self.control_callbacks:
                cb()
        self.pushed |= bool(action)
        self.skills += 1
        info = {"stages": {"pushed": self.pushed}, "normalized_stage": float(self.pushed)}
        info["skill_result"] = "pushed" if action else "waited"
        deps = np.zeros((2, 3), bool)  # factors ball, box; parents ball, box, action
        deps[0, 2] = bool(action)
        info["local_dependencies"] = deps
        info["success"] = self.skills == 3 and self.pushed
        return self.data.xpos[self.ball].copy(), float(action), self.skills == 3, False, info


class Alternate:
    def reset(self):
        self.k = 0

    def __call__(self, obs):
        self.k += 1
        return self.k % 2


def test_record_episodes_records_every_control_step_of_an_env(tmp_path):
    path = tmp_path / "env.rrd"
    env = PushEnv()
    stream = open_recording(path)
    rec = SceneRecorder(env.model, stream)
    deps = DependencyLogger(rec, ["ball", "box"])
    seen = []
    out = record_episodes(
        env,
        Alternate(),
        rec,
        episodes=2,
        seed=3,
        action_label=lambda a: ["WAIT", "PUSH"][a],
        on_control_step=lambda r: r.log_scalars({"ball_x": float(env.data.xpos[env.ball, 0])}),
        on_skill_step=lambda r, a, o, rew, info: seen.append(a),
        dependencies=deps,
        scorer=lambda obs, a, nxt: np.array([[0, 0.2, 0.9 * a], [0.7, 0, 0]]),
    )
    stream.disconnect()
    assert env.control_callbacks == []  # the hook is removed again
    assert [(e.seed, e.skill_steps, e.control_steps, e.total_reward) for e in out] == [
        (3, 3, 10, 2.0),
        (4, 3, 10, 2.0),
    ]
    assert seen == [1, 0, 1, 1, 0, 1]
    rrd = Rrd(path)
    assert len(rrd.rows("world/ball", "Transform3D:translation")) == 2 * (1 + 10)
    texts = rrd.rows("log/skill", "TextLog:text", "skill_step")
    # One line per skill, at its skill step: skill k of the first episode at skill_step k.
    assert [v[0] for v in texts.values] == [
        "skill 1: PUSH → pushed", "skill 2: WAIT → waited", "skill 3: PUSH → pushed",
    ] * 2  # fmt: skip
    assert texts.times.tolist() == [1, 2, 3, 5, 6, 7]  # episode 1's reset state is skill_step 4
    gt = rrd.rows("deps/ground_truth", "GraphEdges:edges", "skill_step")
    pushed = [{"first": "action", "second": "ball"}]
    assert gt.values == [pushed, [], pushed] * 2  # info["local_dependencies"], one graph per skill
    pred = rrd.rows("deps/predicted", "GraphEdges:edges", "skill_step")
    wait = [{"first": "ball", "second": "box"}]  # scores >= 0.5: ball -> box always, action -> ball on a push
    assert pred.values == [pushed + wait, wait, pushed + wait] * 2
    stage = rrd.rows("state/stage/1_pushed", "StateChange:state")
    assert [v[0] for v in stage.values] == ["done", "done"] * 2  # each episode's first, and held at its end
    assert rrd.static("state/stage/1_pushed")["StateConfiguration:values"] == ["pending", "done"]
    assert len(rrd.rows("metrics/ball_x", "Scalars:scalars")) == 20
    assert rrd.rows("metrics/reward", "Scalars:scalars", "skill_step").first().tolist() == [1, 0, 1] * 2


def test_replay_headless_prints_the_summary_and_how_to_open_it(recorded, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    path = str(recorded[0])
    assert cli.main(["replay", path]) == 0
    out = capsys.readouterr().out
    steps = n_states() - len(EPISODE_SKILLS)  # the reset states are no steps
    assert f"episodes 2, skills {sum(EPISODE_SKILLS)}, control steps {steps}" in out
    assert "/world/ball/ball" in out and "Ellipsoids3D" in out
    assert f"To watch it, on a machine with a display: rerun {path}" in out
    assert cli.main(["replay", path, "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["steps"]["control_steps"] == steps


def test_replay_opens_the_viewer_where_a_display_exists(recorded, monkeypatch, capsys):
    from elden_kitchen.commands import replay

    calls = []
    monkeypatch.setattr(replay.subprocess, "call", lambda cmd: calls.append(cmd) or 0)
    monkeypatch.setenv("DISPLAY", ":0")
    assert cli.main(["replay", str(recorded[0])]) == 0
    assert calls == [[sys.executable, "-m", "rerun", str(recorded[0])]]
    assert cli.main(["replay", str(recorded[0]), "--viewer", "never"]) == 0
    out = capsys.readouterr().out
    assert len(calls) == 1 and f"To watch it: rerun {recorded[0]}" in out


def test_replay_of_a_missing_file_fails_with_a_message(capsys):
    assert cli.main(["replay", "nowhere.rrd"]) == 2
    assert "no recording at 'nowhere.rrd'" in capsys.readouterr().err


def test_without_rerun_the_commands_fail_with_the_install_hint(monkeypatch, capsys, tmp_path):
    for mod in [m for m in sys.modules if m == "rerun" or m.startswith("rerun.")]:
        monkeypatch.delitem(sys.modules, mod)
    monkeypatch.setitem(sys.modules, "rerun", None)  # `import rerun` now raises ImportError
    (tmp_path / "x.rrd").write_bytes(b"")
    assert cli.main(["replay", "x.rrd"]) == 2
    err = capsys.readouterr().err
    assert 'pip install "elden-kitchen[viz]"' in err and "Traceback" not in err
    argv = ["train", "--env", "elden_kitchen/Thawing-v0", "--graph-rrd", "--out", str(tmp_path / "run")]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert 'pip install "elden-kitchen[viz]"' in err and "Traceback" not in err
    assert not (tmp_path / "run").exists()  # refused before anything was written
    with pytest.raises(MissingDependencyError, match=r"elden-kitchen\[viz\]"):
        open_recording("a.rrd")
    with pytest.raises(MissingDependencyError):
        Rrd("x.rrd")


def test_replay_script_runs_headless_end_to_end(recorded):
    """The console script in a fresh process: no display, summary on stdout, exit code 0."""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    code = "from elden_kitchen.cli import main; raise SystemExit(main())"
    proc = subprocess.run(
        [sys.executable, "-c", code, "replay", str(recorded[0])],
        capture_output=True, text=True, env=env, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert textwrap.dedent(proc.stdout).splitlines()[0].startswith(str(recorded[0]))


def test_colours_are_fixed_when_not_tracked(tmp_path):
    path = tmp_path / "fixed.rrd"
    model = make_model()
    data = mujoco.MjData(model)
    stream = open_recording(path)
    rec = SceneRecorder(model, stream, RecorderConfig(track_colors=False))
    mujoco.mj_forward(model, data)
    with rec.episode(data):
        for k in range(3):
            model.geom_rgba[model.geom("ball").id] = [k / 3, 0, 0, 1]
            mujoco.mj_step(model, data, nstep=N_SUB)
            rec.step(data)
    stream.disconnect()
    colors = Rrd(path).rows(rec.geom_entities[model.geom("ball").id], "Ellipsoids3D:colors")
    assert colors.times.tolist() == [0]  # the colour of the first state only


def test_the_kitchen_scene_records_every_geom_where_mujoco_has_it(tmp_path):
    """The real scene (dm_control names such as 'pot/' and 'pot/pot'): entities and poses."""
    scene = pytest.importorskip("elden_kitchen.scene")
    model = scene.build_scene().model
    data = mujoco.MjData(model)
    stream = open_recording(tmp_path / "kitchen.rrd")
    rec = SceneRecorder(model, stream)
    mujoco.mj_forward(model, data)
    lo, hi = model.actuator_ctrlrange.T
    data.ctrl[:] = lo + (hi - lo) * np.random.default_rng(0).random(model.nu)
    xpos = []
    with rec.episode(data):
        for _ in range(10):
            mujoco.mj_step(model, data, nstep=5)
            rec.step(data)
            xpos.append(data.geom_xpos.copy())
    stream.disconnect()
    rrd = Rrd(tmp_path / "kitchen.rrd")
    drawn = [g for g in range(model.ngeom) if model.geom_group[g] <= 2 and model.geom_rgba[g, 3] > 0]
    assert sorted(rec.geom_entities) == drawn and rec.skipped_geoms == []
    assert set("/" + e for e in rec.geom_entities.values()) <= set(rrd.entities())
    for g in drawn:
        body = int(model.geom_bodyid[g])
        if model.body_weldid[body] == 0:
            continue
        local = rrd.latest(rec.geom_entities[g])
        pos = rrd.rows(rec.body_entities[body], "Transform3D:translation").first()[-1]
        quat = rrd.rows(rec.body_entities[body], "Transform3D:quaternion").first()[-1]
        world = pos + quat_xyzw_to_mat(quat) @ np.array(local["Transform3D:translation"][0])
        np.testing.assert_allclose(world, xpos[-1][g], atol=1e-3)
