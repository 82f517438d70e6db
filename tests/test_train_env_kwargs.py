"""`train --env-kwargs KEY=VALUE ...`: a run on a rung of the kitchen's task ladder (or any env
argument) is trained, saved, evaluated and recorded on the env made with those arguments."""

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import elden_kitchen  # noqa: F401
from elden_kitchen.agent.errors import AgentConfigError
from elden_kitchen.agent.explore.config import TrainConfig, parse_env_kwargs
from elden_kitchen.agent.explore.evaluate import evaluate, evaluate_random
from elden_kitchen.agent.explore.policy import load_policy
from elden_kitchen.cli import main

pytestmark = pytest.mark.usefixtures("one_torch_thread")

RUNG = ("task=butter_in_pot", "max_episode_steps=3")


def test_env_kwargs_parse_json_values_and_refuse_malformed_pairs():
    assert parse_env_kwargs(("task=butter_in_pot", "max_episode_steps=3", "end_on_failure=true")) == {
        "task": "butter_in_pot", "max_episode_steps": 3, "end_on_failure": True,
    }  # fmt: skip
    assert parse_env_kwargs(('layout={"pot": 1}',)) == {"layout": {"pot": 1}}
    for bad in (("task",), ("=3",), ("2x=1",)):
        with pytest.raises(AgentConfigError, match="KEY=VALUE"):
            TrainConfig(env="elden_kitchen/Kitchen-v0", env_kwargs=bad)
    with pytest.raises(AgentConfigError, match="twice"):
        TrainConfig(env="elden_kitchen/Kitchen-v0", env_kwargs=("task=full", "task=stove_on"))
    with pytest.raises(AgentConfigError, match="KEY=VALUE strings"):
        TrainConfig(env="elden_kitchen/Kitchen-v0", env_kwargs="task=full")  # type: ignore[arg-type]


def test_env_kwargs_survive_the_json_round_trip_and_name_the_run_folder():
    cfg = TrainConfig(env="elden_kitchen/Kitchen-v0", method="none", env_kwargs=RUNG)
    back = TrainConfig.from_dict(json.loads(cfg.to_json()))
    assert back == cfg and back.env_kwargs == RUNG
    assert str(cfg.run_dir()) == "runs/Kitchen-v0+task=butter_in_pot+max_episode_steps=3/none/seed0"
    assert str(TrainConfig(env="elden_kitchen/Kitchen-v0").run_dir()) == "runs/Kitchen-v0/elden/seed0"
    assert cfg.env_label == "elden_kitchen/Kitchen-v0 (task=butter_in_pot, max_episode_steps=3)"
    # a run saved before the field existed loads with no env arguments
    old = {k: v for k, v in cfg.to_dict().items() if k != "env_kwargs"}
    assert TrainConfig.from_dict(old).env_kwargs == ()


def test_a_rung_run_trains_evaluates_and_resumes_on_the_env_its_arguments_make(tmp_path, capsys):
    out = tmp_path / "rung"
    argv = ["train", "--env", "elden_kitchen/Kitchen-v0", "--env-kwargs", *RUNG, "--method", "none",
            "--steps", "8", "--n-envs", "2", "--n-steps", "4", "--batch-size", "8", "--n-epochs", "1",
            "--workers", "1", "--no-progress", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    assert "(task=butter_in_pot, max_episode_steps=3)" in capsys.readouterr().out
    saved = json.loads((out / "config.json").read_text())
    assert saved["env_kwargs"] == list(RUNG)
    trained = load_policy(out)
    assert trained.env_kwargs == {"task": "butter_in_pot", "max_episode_steps": 3}
    # the episodes 3 skills long: evaluate made the run's env, not Kitchen-v0's 100-skill default
    ev = evaluate(out, episodes=2, seed=5, setup_modules=("elden_kitchen",))
    assert ev.env_kwargs == trained.env_kwargs and [e["length"] for e in ev.per_episode] == [3.0, 3.0]
    rand = evaluate_random("elden_kitchen/Kitchen-v0", 2, seed=5, env_kwargs=trained.env_kwargs)
    assert [e["length"] for e in rand.per_episode] == [3.0, 3.0]
    # resuming with other env arguments is a different run: refused, naming the field
    assert main([*argv[:4], "task=stove_on", "max_episode_steps=3", *argv[6:], "--resume"]) == 2
    assert "env_kwargs" in capsys.readouterr().err
    # the kitchen run was made without labels; resuming it keeps that by default (it continues its
    # envs' episodes), and asking for labels then is refused, naming the field
    assert saved["ground_truth"] is False
    assert main([*argv, "--resume", "--steps", "16"]) == 0
    assert json.loads((out / "config.json").read_text())["ground_truth"] is False
    assert main([*argv, "--resume", "--steps", "24", "--ground-truth"]) == 2
    assert "ground_truth: checkpoint False, given True" in capsys.readouterr().err


@pytest.mark.parametrize(
    "pairs, says",
    [
        (["task=boil_water"], "unknown task 'boil_water'"),
        (["colour=3"], "unknown argument(s) colour"),
        (["task"], "KEY=VALUE"),
    ],
)
def test_bad_env_kwargs_are_one_error_line_and_write_nothing(tmp_path, capsys, pairs, says):
    out = tmp_path / "bad"
    argv = ["train", "--env-kwargs", *pairs, "--method", "none", "--steps", "8", "--workers", "1",
            "--out", str(out)]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "error:" in err[0] and says in err[0], err
    assert not out.exists()


def test_kitchen_training_makes_its_envs_without_labels_unless_something_reads_them(tmp_path):
    from elden_kitchen.agent.explore.config import RESUMABLE_CHANGES
    from elden_kitchen.agent.explore.train import make_venv
    from elden_kitchen.commands.train import Config

    kitchen = "elden_kitchen/Kitchen-v0"
    assert Config(env=kitchen, out="").ground_truth is False
    assert Config(env=kitchen, out="", graph_rrd=True).ground_truth is True
    assert Config(env="elden_kitchen/Thawing-v0", out="").ground_truth is True
    assert Config(env=kitchen, out="", graph_rrd=True, ground_truth=False).ground_truth is False
    from elden_kitchen.commands.sweep import Config as Sweep  # the sweep's runs default the same way

    assert Sweep(env=kitchen).base().ground_truth is False
    assert Sweep(env="elden_kitchen/Thawing-v0").base().ground_truth is True
    assert Sweep(env=kitchen, ground_truth=True).base().ground_truth is True
    # a resumed run keeps its own setting (its envs continue, labels and all): True for a run saved
    # before the field, whatever the kitchen's default is now; the field cannot change on resume
    run = tmp_path / "run"
    run.mkdir()
    (run / "checkpoint.pt").write_bytes(b"")
    for saved, expect in (({}, True), ({"ground_truth": False}, False), ({"ground_truth": True}, True)):
        (run / "config.json").write_text(json.dumps({"env": kitchen, **saved}))
        assert Config(env=kitchen, out=str(run), resume=True).ground_truth is expect
    (run / "config.json").unlink()  # unreadable: the labelled guess, which the resume then checks
    assert Config(env=kitchen, out=str(run), resume=True).ground_truth is True
    assert "ground_truth" not in RESUMABLE_CHANGES
    # the library's default keeps the labels, as a run saved before the field had them
    cfg = TrainConfig(env=kitchen, method="none", n_envs=2, workers=1)
    assert cfg.ground_truth is True
    old = {k: v for k, v in cfg.to_dict().items() if k != "ground_truth"}
    assert TrainConfig.from_dict(old).ground_truth is True
    with pytest.raises(AgentConfigError, match="ground_truth must be True or False"):
        cfg.replace(ground_truth="false")
    cases = ((True, (), True), (False, (), False), (False, ("labels=rules",), True),
             (False, ("variable_level=true",), True))  # fmt: skip
    for truth, kwargs, labelled in cases:
        venv = make_venv(cfg.replace(ground_truth=truth, env_kwargs=kwargs))
        try:
            venv.reset()
            venv.step_async(np.zeros(2, dtype=np.int64))
            *_, infos = venv.step_wait()
            assert all(("local_dependencies" in i) == labelled for i in infos), (truth, kwargs)
        finally:
            venv.close()


def test_ground_truth_off_on_an_env_without_a_labels_switch_is_one_clear_line(tmp_path, capsys):
    from elden_kitchen.agent.explore.train import label_kinds, training_env_kwargs

    assert label_kinds("elden_kitchen/Kitchen-v0") == ("rules", "counterfactual", "none")
    assert label_kinds("elden_kitchen/KitchenLowLevel-v0") == ("rules", "none")
    assert label_kinds("elden_kitchen/Thawing-v0") == ()
    thawing = TrainConfig(env="elden_kitchen/Thawing-v0", ground_truth=False)
    with pytest.raises(AgentConfigError, match=r"Thawing-v0. has no labels=.none..*--ground-truth"):
        training_env_kwargs(thawing)
    out = tmp_path / "t"
    argv = ["train", "--env", "elden_kitchen/Thawing-v0", "--no-ground-truth", "--method", "none",
            "--steps", "8", "--out", str(out)]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "has no labels='none'" in err[0], err
    assert not out.exists()
