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


def test_predicted_graphs_equal_the_models_thresholded_scores(tmp_path):
    """`record --dynamics MODEL`: one predicted graph per skill step, equal to the model's graph at epsilon."""
    from elden_kitchen.agent.config import DynamicsConfig
    from elden_kitchen.agent.graph import dependency_scores
    from elden_kitchen.agent.model import EnsembleDynamics
    from elden_kitchen.dependency_views import edges_of

    env = gym.make("elden_kitchen/Kitchen-v0")
    base = env.unwrapped
    spec = base.factor_spec
    cfg = DynamicsConfig(
        ensemble_size=2, encoder_mlp=(16,), attn_dim=8, attn_out=16, post_attn_mlp=(16,), epsilon=0.02
    )
    model = EnsembleDynamics(spec, cfg, seed=0)
    policy = base.make_scripted_policy()
    obs, _ = env.reset(seed=0)
    policy.reset()
    steps = []
    for _ in range(4):
        a = policy(obs)
        nxt, *_ = env.step(a)
        steps.append((spec.flatten(obs), a, spec.flatten(nxt)))
        obs = nxt
    o, a, n = (np.array(x) for x in zip(*steps))
    model.fit_normalization(o, a, n)
    path = tmp_path / "dyn.pt"
    model.save(path)
    out = tmp_path / "dyn.rrd"
    assert main(["record", "--max-skills", "4", "--dynamics", str(path), "--out", str(out)]) == 0
    rec = Rrd(out)
    rows = rec.rows("deps/predicted", "GraphEdges:edges", "skill_step").values
    got = [sorted((e["first"], e["second"]) for e in row) for row in rows]
    names = list(spec.names)
    want = []
    for o_i, a_i, _ in steps:
        s = dependency_scores(model, o_i[None], np.array([a_i])).mean(dim=1)[0].numpy()
        want.append(sorted(edges_of(s >= cfg.epsilon, [*names, "action"], names)))
    assert len(got) == len(want) == 4
    assert got == want
    assert any(got), "an untrained model still has some edges above epsilon: the comparison is not vacuous"
