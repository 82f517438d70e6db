"""`elden-kitchen record` on Kitchen-v0: read the .rrd back and check it against the simulation."""

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("rerun")

import elden_kitchen  # noqa: F401
from elden_kitchen.cli import main
from elden_kitchen.recording import RecorderConfig, SceneRecorder, open_recording
from elden_kitchen.rrd import Rrd

SKILLS = 12


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    out = tmp_path_factory.mktemp("rec") / "ep.rrd"
    assert (
        main(["record", "--episodes", "1", "--seed", "4", "--max-skills", str(SKILLS), "--out", str(out)])
        == 0
    )
    # The same episode again, without recording: the env is deterministic.
    env = gym.make("elden_kitchen/Kitchen-v0")
    base = env.unwrapped
    policy = base.make_scripted_policy()
    obs, _ = env.reset(seed=4)
    policy.reset()
    names = []
    for _ in range(SKILLS):
        a = policy(obs)
        names.append(base.skill_names[a])
        obs, r, term, trunc, info = env.step(a)
        if term or trunc:
            break
    return Rrd(out), base, names


def test_every_visible_geom_has_its_entity(recorded):
    rrd, base, _ = recorded
    rec = SceneRecorder(base.model, open_recording(str(rrd.path.with_name("probe1.rrd"))), RecorderConfig())
    entities = {e.lstrip("/") for e in rrd.entities()}
    missing = [e for e in rec.geom_entities.values() if e.lstrip("/") not in entities]
    assert missing == [] and len(rec.geom_entities) > 40


def test_skill_texts_in_order(recorded):
    rrd, _, names = recorded
    texts = [v[0] for v in rrd.rows("log/skill", "TextLog:text", "skill_step").values]
    done = [t for t in texts if "→" in t]
    assert [t.split(": ", 1)[1].split(" →")[0] for t in done] == names


def test_poses_and_series_match_the_final_state(recorded):
    rrd, base, _ = recorded
    d = base.sim.data
    rec = SceneRecorder(base.model, open_recording(str(rrd.path.with_name("probe2.rrd"))), RecorderConfig())
    for name in ("pot/pot", "butter/butter", "meatball/meatball", "panda/hand"):
        body = base.model.body(name).id
        pos = rrd.rows(rec.body_entities[body], "Transform3D:translation").first()
        assert len(pos) > SKILLS  # a row per control step
        assert np.linalg.norm(pos[-1] - d.xpos[body]) < 1e-3, name
    melt = rrd.rows("metrics/melt", "Scalars:scalars").first()
    heat = rrd.rows("metrics/heat", "Scalars:scalars").first()
    assert melt.ravel()[-1] == pytest.approx(base.sim.state.butter_melt, abs=1e-6)
    assert heat.ravel()[-1] == pytest.approx(base.sim.state.heat, abs=1e-6)


def test_ground_truth_graph_per_skill_step(recorded):
    rrd, _, names = recorded
    gt = rrd.rows("deps/ground_truth_matrix", "Tensor:data", "skill_step")
    assert len(gt) == len(names)
