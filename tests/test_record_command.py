"""`elden-kitchen record` on Kitchen-v0: read the .rrd back and check it against the simulation."""

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("rerun")

import elden_kitchen  # noqa: F401
from elden_kitchen.cli import main
from elden_kitchen.viz.recording import RecorderConfig, SceneRecorder, open_recording
from elden_kitchen.viz.rrd import Rrd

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
    texts = rrd.rows("log/skill", "TextLog:text", "skill_step")
    assert texts.times.tolist() == list(range(1, len(names) + 1))  # skill k at skill_step k
    for k, (text, name) in enumerate(zip((v[0] for v in texts.values), names), start=1):
        assert text.startswith(f"skill {k}: "), text
        # A drop with an empty hand is the scripted policy's wait, and reads as one.
        assert f"skill {k}: {name} → " in text or (name == "drop" and f"skill {k}: wait " in text), text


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
    assert melt.ravel()[-1] == pytest.approx(base.sim.cooking_state.butter_melt, abs=1e-6)
    assert heat.ravel()[-1] == pytest.approx(base.sim.cooking_state.heat, abs=1e-6)


def test_ground_truth_graph_per_skill_step(recorded):
    rrd, _, names = recorded
    gt = rrd.rows("deps/ground_truth_matrix", "Tensor:data", "skill_step")
    assert len(gt) == len(names)


def test_predicted_graphs_equal_the_models_thresholded_scores(tmp_path):
    """`record --dynamics MODEL`: one predicted graph per skill step, equal to the model's graph at epsilon."""
    from elden_kitchen.agent.config import DynamicsConfig
    from elden_kitchen.agent.graph import dependency_scores
    from elden_kitchen.agent.model import EnsembleDynamics
    from elden_kitchen.viz.dependency_views import edges_of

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


# ---------------------------------------------------------------------- a whole episode, as a user sees it
@pytest.fixture(scope="module")
def full(tmp_path_factory):
    """The scripted policy's whole episode (seed 0 succeeds), and what `record` printed."""
    import contextlib
    import io

    out = tmp_path_factory.mktemp("full") / "ep.rrd"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["record", "--seed", "0", "--out", str(out)]) == 0
    return Rrd(out), buf.getvalue()


def test_the_episode_succeeds_and_its_final_state_has_a_width(full):
    """The last changes (stove off, the last stage done) happen at the last step; they are held one
    step longer, so the viewer's lanes show them instead of the state before."""
    rrd, printed = full
    assert "success" in printed
    end = rrd.timelines()["control_step"]["max"]
    for lane, final in (("state/stove", "off"), ("state/stage/7_stove_off_after_cooking", "done")):
        rows = rrd.rows(lane, "StateChange:state")
        values = [v[0] for v in rows.values]
        assert values[-1] == final and rows.times[-1] == end, lane
        first_final = len(values) - 1
        while first_final > 0 and values[first_final - 1] == final:
            first_final -= 1
        assert rows.times[first_final] < end, f"{lane}: the final {final!r} has no width"
    stages = sorted(e for e in rrd.entities() if e.startswith("/state/stage/"))
    assert [s.split("/")[-1] for s in stages] == [
        "1_butter_in_pot", "2_pot_on_stove", "3_stove_on", "4_butter_melted", "5_meatball_in_pot",
        "6_meatball_cooked", "7_stove_off_after_cooking",
    ]  # fmt: skip
    colors = rrd.static(stages[0])["StateConfiguration:colors"]
    assert len(set(colors)) == 2  # pending and done look different
    assert "/state/episode" not in rrd.entities()  # no lane that only says "0"


def test_blueprint_frames_the_kitchen_and_holds_only_views_with_content(full):
    rrd, _ = full
    views = {v["name"]: v for v in rrd.views()}
    scene = views["Scene"]
    assert scene["kind"] == "3D" and scene["origin"] == "/world"
    eye = np.array(scene["properties"]["EyeControls3D:position"])
    target = np.array(scene["properties"]["EyeControls3D:look_target"])
    assert -0.2 < target[0] < 0.9 and abs(target[1]) < 0.7 and 0.9 <= target[2] < 1.5  # over the counter
    assert 1.0 < np.linalg.norm(eye - target) < 3.5  # close enough that the kitchen fills the view
    assert {"Series", "States", "Task stages", "Log", "Ground-truth dependencies"} <= set(views)
    assert not [n for n in views if "Predicted" in n or "Scores" in n or "Confidence" in n]
    entities = rrd.entities()
    for v in views.values():
        assert any(e == v["origin"] or e.startswith(v["origin"] + "/") for e in entities), v["name"]
    assert not [e for e in entities if e.split("/")[2:3] in (["predicted"], ["confidence"], ["errors"])]


def test_floor_is_sized_to_the_kitchen_and_objects_are_labelled(full):
    rrd, _ = full
    floor = [e for e in rrd.entities() if e.endswith("/floor")]
    assert len(floor) == 1
    half = np.array(rrd.latest(floor[0])["Boxes3D:half_sizes"][0])
    assert (
        0.9 < half[0] <= 1.5 and 0.9 < half[1] <= 1.5
    )  # the model's floor is 3 m; the counter reaches ~0.9 m
    color = rrd.latest(floor[0])["Boxes3D:colors"][0]
    assert ((color >> 24) & 255) < 200  # the floor texture's mean colour, not the material's white
    for name in ("butter", "meatball", "pot"):
        label = [e for e in rrd.entities() if e.endswith(f"/{name}\\/{name}/label")]
        assert label and rrd.static(label[0])["Points3D:labels"] == [name]


def test_series_colours_are_distinct(full):
    rrd, _ = full
    rgb = {}
    for name in ("melt", "cook", "heat", "reward", "normalized_stage"):
        c = rrd.static(f"metrics/{name}")["SeriesLines:colors"][0]
        rgb[name] = np.array([(c >> 24) & 255, (c >> 16) & 255, (c >> 8) & 255], float)
    names = list(rgb)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            assert np.linalg.norm(rgb[a] - rgb[b]) > 90, (a, b)


def test_ground_truth_table_names_rows_and_columns(full):
    rrd, _ = full
    doc = rrd.rows("deps/ground_truth_table", "TextDocument:text", "skill_step")
    gt = rrd.rows("deps/ground_truth_matrix", "Tensor:data", "skill_step")
    assert len(doc) == len(gt) > 0
    table = doc.values[0][0]
    header, _, *rows = table.splitlines()
    factors = ["eef", "gripper", "butter", "meatball", "pot", "stove", "switch"]
    assert [h.strip() for h in header.strip("|").split("|")][1:] == [*factors, "action"]
    assert [r.split("|")[1].strip().strip("*") for r in rows] == factors
    # every marked cell is an edge of the graph logged at the same step
    edges = rrd.rows("deps/ground_truth", "GraphEdges:edges", "skill_step").values
    assert len(edges) == len(doc) and sum(map(len, edges)) > 0
    for d, t in zip(doc.values, rrd.rows("deps/ground_truth", "GraphEdges:edges", "skill_step").values):
        lines = d[0].splitlines()[2:]
        marked = {
            (parent, factors[i])
            for i, line in enumerate(lines)
            for parent, cell in zip([*factors, "action"], line.strip("|").split("|")[1:])
            if cell.strip() == "●"
        }
        assert marked == {(e["first"], e["second"]) for e in t}


def test_waits_read_as_waits(full):
    rrd, _ = full
    texts = rrd.rows("log/skill", "TextLog:text", "skill_step")
    levels = rrd.rows("log/skill", "TextLog:level", "skill_step")
    waits = [k for k, v in enumerate(texts.values) if ": wait " in v[0]]
    assert waits and not [v[0] for v in texts.values if "nothing held" in v[0]]
    assert {levels.values[k][0] for k in waits} == {"DEBUG"}


def test_printed_size_and_counts_agree_with_replay_and_the_file(full, capsys):
    import json
    import re

    rrd, printed = full
    m = re.search(r"wrote \S+ \(([\d.]+) MB; (\d+) episodes, (\d+) skills, (\d+) control steps\)", printed)
    assert m, printed
    mb, episodes, skills, control = float(m[1]), int(m[2]), int(m[3]), int(m[4])
    assert mb == round(rrd.path.stat().st_size / 1e6, 2)  # printed after rerun flushed the file
    assert main(["replay", str(rrd.path), "--json", "--viewer", "never"]) == 0
    steps = json.loads(capsys.readouterr().out)["steps"]
    assert steps == {"episodes": episodes, "skill_steps": skills, "control_steps": control}
    # and both agree with the data itself: a text per skill, a hand pose per state (reset + steps)
    assert len(rrd.rows("log/skill", "TextLog:text")) == skills
    hand = next(e for e in rrd.entities() if e.endswith("panda\\/hand"))  # MuJoCo's '/' is escaped
    assert len(rrd.rows(hand, "Transform3D:translation")) == control + episodes
    ep = re.search(r"episode 0 \(seed 0\): (\d+) skills, (\d+) control steps", printed)
    assert ep and (int(ep[1]), int(ep[2])) == (skills, control)


# ---------------------------------------------------------------------- a failed record changes nothing
def _bad_inputs(tmp_path):
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"this is no model")
    return {
        "dynamics file": ["--dynamics", str(garbage)],
        "missing policy": ["--policy", str(tmp_path / "nowhere")],
        "bad policy file": ["--policy", str(garbage)],
    }


@pytest.mark.parametrize("what", ["dynamics file", "missing policy", "bad policy file", "crash mid-run"])
def test_a_failed_record_leaves_an_existing_file_byte_identical(tmp_path, monkeypatch, capsys, what):
    out = tmp_path / "good.rrd"
    out.write_bytes(b"a precious recording" * 1000)
    before = out.read_bytes()
    if what == "crash mid-run":
        import elden_kitchen.viz.recording as recording

        def crash(*args, **kwargs):
            raise RuntimeError("simulated crash")

        monkeypatch.setattr(recording, "record_episodes", crash)
        with pytest.raises(RuntimeError, match="simulated crash"):
            main(["record", "--max-skills", "2", "--out", str(out)])
    else:
        assert main(["record", *_bad_inputs(tmp_path)[what], "--max-skills", "2", "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "error:" in err
    assert out.read_bytes() == before
    assert not [p for p in tmp_path.iterdir() if "partial" in p.name]  # no temp file left behind


def test_a_successful_record_replaces_the_old_file(tmp_path):
    out = tmp_path / "ep.rrd"
    out.write_bytes(b"old")
    assert main(["record", "--max-skills", "2", "--out", str(out)]) == 0
    assert Rrd(out).summary()["steps"]["skill_steps"] == 2
    assert [p.name for p in tmp_path.iterdir()] == ["ep.rrd"]


def test_an_interrupted_record_keeps_the_old_file_and_says_where_the_finished_episodes_are(
    tmp_path, monkeypatch, capsys
):
    import elden_kitchen.viz.recording as recording

    out = tmp_path / "good.rrd"
    out.write_bytes(b"old recording")

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(recording, "record_episodes", interrupted)
    assert main(["record", "--max-skills", "2", "--out", str(out)]) == 130
    assert out.read_bytes() == b"old recording"
    err = capsys.readouterr().err
    partial = [p for p in tmp_path.iterdir() if p.name.endswith(".partial.rrd")]
    assert len(partial) == 1 and str(partial[0]) in err and "left as it was" in err
    assert Rrd(partial[0]).summary()["steps"]["episodes"] == 0  # readable, holds what had finished
