"""A policy trained with default settings replays: `record --policy RUN` and `evaluate RUN` read
one rule (a run folder, its checkpoint.pt or its policy.zip) and feed the policy the observation
encoding its run was trained on."""

import shutil
import warnings

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("rerun")
pytest.importorskip("stable_baselines3")

import elden_kitchen  # noqa: F401
from elden_kitchen.agent.explore.config import TrainConfig
from elden_kitchen.agent.explore.policy import load_policy
from elden_kitchen.agent.explore.policy_obs import PolicyExtras, PolicyFeatures, extras_of
from elden_kitchen.agent.explore.train import train
from elden_kitchen.cli import main
from elden_kitchen.viz.rrd import Rrd

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SKILLS = 6


def tiny_run(out, env: str):
    """A few dozen PPO steps with the default settings otherwise (the `features` policy input)."""
    cfg = TrainConfig(
        env=env, method="none", seed=0, steps=32, n_envs=1, n_steps=32, batch_size=32, n_epochs=1,
        out=str(out), progress=False,
    )  # fmt: skip
    assert cfg.policy_obs == "features"  # the default (time and flags beside the factors)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # envs that cannot be pickled resume from a reset
        train(cfg, ("elden_kitchen",))
    return out


@pytest.fixture(scope="module")
def kitchen_run(tmp_path_factory):
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return tiny_run(tmp_path_factory.mktemp("runs") / "kitchen", "elden_kitchen/Kitchen-v0")
    finally:
        torch.set_num_threads(n)


@pytest.fixture(scope="module")
def thawing_run(tmp_path_factory):
    return tiny_run(tmp_path_factory.mktemp("runs") / "thawing", "elden_kitchen/Thawing-v0")


def policy_actions(run, seed: int, n: int) -> list[str]:
    """The skills the run's policy picks, computed here from policy.zip and the `features` encoding
    (the env wrapped in PolicyExtras, as in training)."""
    from stable_baselines3 import PPO

    model = PPO.load(str(run / "policy.zip"), device="cpu")  # our own file: SB3's plain loader is fine
    env = PolicyExtras(gym.make("elden_kitchen/Kitchen-v0"))
    base = env.unwrapped
    enc = PolicyFeatures(base.factor_spec, extras_of(env.observation_space))
    obs, _ = env.reset(seed=seed)
    with pytest.raises((ValueError, KeyError)):
        model.predict(obs, deterministic=True)  # the raw observation: what record used to feed it
    names = []
    for _ in range(n):
        a, _ = model.predict(enc.single(obs), deterministic=True)
        names.append(base.skill_names[int(a)])
        obs, _, term, trunc, _ = env.step(int(a))
        if term or trunc:
            break
    env.close()
    return names


def recorded_skills(path) -> list[str]:
    texts = [v[0] for v in Rrd(path).rows("log/skill", "TextLog:text", "skill_step").values]
    # "skill k: NAME → outcome", or "skill k: wait ... (drop with an empty hand)"
    return ["drop" if ": wait " in t else t.split(": ", 1)[1].split(" →")[0] for t in texts]


def test_record_a_trained_policy_end_to_end(kitchen_run, tmp_path, capsys):
    out = tmp_path / "trained.rrd"
    assert main(["record", "--policy", str(kitchen_run), "--max-skills", str(SKILLS), "--out", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    rrd = Rrd(out)
    assert rrd.summary()["steps"]["skill_steps"] == SKILLS
    assert recorded_skills(out) == policy_actions(kitchen_run, seed=0, n=SKILLS)


def test_run_folder_checkpoint_and_policy_zip_record_the_same_episode(kitchen_run, tmp_path):
    got = []
    for k, p in enumerate([kitchen_run, kitchen_run / "checkpoint.pt", kitchen_run / "policy.zip"]):
        out = tmp_path / f"r{k}.rrd"
        assert (
            main(["record", "--policy", str(p), "--max-skills", "3", "--seed", "2", "--out", str(out)]) == 0
        )
        got.append(recorded_skills(out))
    assert got[0] == got[1] == got[2] and len(got[0]) == 3


def test_evaluate_takes_what_record_takes(thawing_run, capsys):
    import json

    results = []
    for p in (thawing_run, thawing_run / "checkpoint.pt", thawing_run / "policy.zip"):
        assert main(["evaluate", str(p), "--episodes", "2", "--json"]) == 0
        results.append(json.loads(capsys.readouterr().out))
    assert results[0] == results[1] == results[2]
    assert results[0]["env"] == "elden_kitchen/Thawing-v0" and results[0]["step"] == 32


def test_a_policy_of_another_env_is_one_clear_error(thawing_run, tmp_path, capsys):
    out = tmp_path / "x.rrd"
    assert main(["record", "--policy", str(thawing_run), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("elden-kitchen record: error:")
    assert "elden_kitchen/Thawing-v0" in err and "elden_kitchen/Kitchen-v0" in err
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("what", ["zip alone", "empty folder", "not a policy"])
def test_unusable_policy_paths_are_one_clear_error(kitchen_run, tmp_path, capsys, what):
    if what == "zip alone":
        p = tmp_path / "policy.zip"
        shutil.copy(kitchen_run / "policy.zip", p)  # without the config.json beside it
        needle = "config.json"
    elif what == "empty folder":
        p = tmp_path / "run"
        p.mkdir()
        needle = "neither checkpoint.pt nor policy.zip"
    else:
        p = tmp_path / "checkpoint.pt"
        p.write_bytes(b"not a checkpoint")
        needle = "not a checkpoint"
    for argv in (["record", "--policy", str(p), "--out", str(tmp_path / "x.rrd")], ["evaluate", str(p)]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and needle in err, err
    assert not (tmp_path / "x.rrd").exists()


def test_a_policy_whose_config_disagrees_with_it_is_refused(kitchen_run, tmp_path):
    """The encoding is read from the run's config, and checked against the policy's input space."""
    import json

    from elden_kitchen.agent.errors import AgentConfigError

    run = tmp_path / "run"
    run.mkdir()
    shutil.copy(kitchen_run / "policy.zip", run / "policy.zip")
    cfg = json.loads((kitchen_run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**cfg, "policy_obs": "raw"}))
    with pytest.raises(AgentConfigError, match="does not match the run's config"):
        load_policy(run)
    trained = load_policy(kitchen_run / "policy.zip")
    assert trained.env == "elden_kitchen/Kitchen-v0" and trained.step == 32
    obs = trained.wrap_env(gym.make("elden_kitchen/Kitchen-v0")).reset(seed=0)[0]
    assert 0 <= trained.act(obs, deterministic=True) < 9
    assert np.asarray(trained.act(obs)).shape == ()
