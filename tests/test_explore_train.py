"""`elden-kitchen train` / `evaluate`: files written, determinism, kill-and-resume, argument errors."""

import json
import math
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest

from elden_kitchen.agent.explore.checkpoint import load_checkpoint
from elden_kitchen.agent.explore.runlog import COLUMNS, TIMING_COLUMNS, read_csv
from elden_kitchen.cli import main

# 2 envs x 16 steps = 32 steps per rollout; 4 rollouts; a checkpoint after each.
TINY = [
    "--env", "elden_kitchen/Thawing-v0", "--n-envs", "2", "--n-steps", "16", "--batch-size", "16",
    "--n-epochs", "2", "--warmup-steps", "32", "--pretrain-updates", "4", "--dyn-width", "8",
    "--ensemble", "3", "--steps", "128", "--checkpoint-every", "32", "--no-progress",
]  # fmt: skip


def train(out: Path, *extra: str, method: str = "elden", seed: int = 0) -> int:
    return main(["train", "--method", method, "--seed", str(seed), "--out", str(out), *TINY, *extra])


def comparable(rows):
    """Rows without the timing columns, NaN as None (NaN != NaN would fail any comparison)."""
    return [
        {
            k: None if isinstance(v, float) and math.isnan(v) else v
            for k, v in r.items()
            if k not in TIMING_COLUMNS
        }
        for r in rows
    ]


def test_tiny_run_writes_checkpoint_logs_and_plot(tmp_path):
    out = tmp_path / "run"
    assert train(out) == 0
    for name in ("config.json", "progress.csv", "checkpoint.pt", "curves.png", "policy.zip", "dynamics.pt",
                 "summary.json"):  # fmt: skip
        assert (out / name).is_file(), name
    assert list((out / "tb").rglob("events.out.tfevents.*"))
    rows = read_csv(out / "progress.csv")
    assert [r["step"] for r in rows] == [32, 64, 96, 128]
    with (out / "progress.csv").open() as f:
        assert tuple(f.readline().strip().split(",")) == COLUMNS
    last = rows[-1]
    assert last["dyn_updates"] > 4 and last["replay_size"] == 128
    assert 0 <= last["graph_density"] <= 1 and last["r_int_raw_mean"] >= 0
    assert rows[0]["r_int_mean"] == 0.0  # warm-up: no intrinsic reward in the first rollout
    assert load_checkpoint(out)["num_timesteps"] == 128
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 128 and summary["config"]["method"] == "elden"

    # evaluate: seeded, repeatable, bounded
    res = tmp_path / "eval.json"
    assert main(["evaluate", str(out), "--episodes", "3", "--seed", "5", "--json", "--out", str(res)]) == 0
    ev = json.loads(res.read_text())
    assert ev["episodes"] == 3 and ev["step"] == 128 and 0 <= ev["success_rate"] <= 1
    assert [e["seed"] for e in ev["per_episode"]] == [5, 6, 7]
    assert set(ev["stage_rates"]) == {"fridge_open", "fish_out", "fish_thawed"}
    res2 = tmp_path / "eval2.json"
    main(
        [
            "evaluate",
            str(out / "checkpoint.pt"),
            "--episodes",
            "3",
            "--seed",
            "5",
            "--json",
            "--out",
            str(res2),
        ]
    )
    assert json.loads(res2.read_text())["per_episode"] == ev["per_episode"]

    # a second run in the same folder needs --resume; resuming a finished run changes nothing
    assert train(out) == 2
    assert train(out, "--resume") == 0
    assert comparable(read_csv(out / "progress.csv")) == comparable(rows)


def test_graph_rrd_logs_metrics_and_graphs_over_training_and_resume_keeps_the_first_file(tmp_path):
    pytest.importorskip("rerun")
    import numpy as np

    from elden_kitchen.envs.gridworlds.thawing import ThawingEnv
    from elden_kitchen.viz.rrd import Rrd

    out = tmp_path / "run"
    assert train(out, "--graph-rrd") == 0
    rrd = Rrd(out / "graphs.rrd")
    rows = read_csv(out / "progress.csv")
    success = rrd.rows("train/metrics/success_rate", "Scalars:scalars", "env_steps")
    logged = [r for r in rows if not math.isnan(r["success_rate"])]
    assert success.times.tolist() == [r["step"] for r in logged]
    assert [v[0] for v in success.values] == pytest.approx([r["success_rate"] for r in logged])
    density = rrd.rows("train/graph/density", "Scalars:scalars", "env_steps")
    assert density.times.tolist()[-1] == 128 and len(density.times) >= 2  # the model trained from step 32
    for stat in ("precision", "recall", "f1", "edges_per_sample"):  # Thawing reports its ground truth
        vals = [v[0] for v in rrd.rows(f"train/graph/{stat}", "Scalars:scalars", "env_steps").values]
        assert len(vals) == len(density.times) and all(np.isfinite(vals)), stat
    n = len(ThawingEnv().factor_spec.factors)
    mean = rrd.rows("train/graph/mean_over_training", "Tensor:data", "env_steps").values[-1][0]
    m = np.reshape(mean["buffer"], (n, n + 1))
    assert ((m >= 0) & (m <= 1)).all()
    size = (out / "graphs.rrd").stat().st_size

    assert train(out, "--graph-rrd", "--resume", "--steps", "192") == 0
    assert (out / "graphs.rrd").stat().st_size == size  # the first part's file is kept as it was
    resumed = Rrd(out / "graphs-from128.rrd").rows("train/graph/density", "Scalars:scalars", "env_steps")
    assert resumed.times.tolist() == [160, 192]


def test_rollout_hooks_get_the_models_graphs_of_the_rollout_and_its_ground_truth(tmp_path):
    import numpy as np

    from elden_kitchen.agent.explore.config import TrainConfig
    from elden_kitchen.agent.explore.train import train as train_fn

    calls = []
    cfg = TrainConfig(env="elden_kitchen/Thawing-v0", method="curiosity", n_envs=2, n_steps=16, batch_size=16,
                      n_epochs=1, steps=64, checkpoint_every=64, warmup_steps=32, pretrain_updates=2,
                      dyn_width=8, ensemble=3, out=str(tmp_path / "run"), progress=False)  # fmt: skip
    train_fn(cfg, ("elden_kitchen",), [lambda *a: calls.append(a)])
    assert [c[0] for c in calls] == [32, 64]
    step, row, graphs, truth = calls[-1]
    assert row["step"] == 64
    assert graphs is not None and truth is not None and graphs.shape == truth.shape
    b, n, t = graphs.shape
    assert b == 32 and t == n + 1  # every transition of a 32-step rollout, under the 256 cap
    assert set(np.unique(truth)) <= {0.0, 1.0} and truth.any()
    ens = np.unique(graphs * 3)  # edge frequencies over 3 members
    np.testing.assert_allclose(ens, np.round(ens))


def test_same_seed_gives_identical_rollouts_and_rewards(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    short = ("--steps", "64")
    assert train(a, *short, method="curiosity") == 0
    assert train(b, *short, method="curiosity") == 0
    assert train(c, *short, method="curiosity", seed=1) == 0
    ra, rb, rc = (read_csv(p / "progress.csv") for p in (a, b, c))
    assert comparable(ra) == comparable(rb)
    assert ra[-1]["r_int_raw_mean"] > 0  # the intrinsic reward took part
    assert [r["rollout_digest"] for r in ra] != [r["rollout_digest"] for r in rc]


def test_updates_in_a_background_thread_give_the_same_run(tmp_path, monkeypatch):
    """--overlap-updates runs each step's dynamics updates beside the next env step; every other use
    of the learner waits for them, so rollouts, rewards, losses and the model are bit for bit those
    of the in-line updates."""
    import torch

    from elden_kitchen.agent.explore.learner import DynamicsLearner

    calls = []
    inner = DynamicsLearner.update_in_background
    monkeypatch.setattr(
        DynamicsLearner, "update_in_background", lambda self, n: (calls.append(n), inner(self, n))[1]
    )
    inline, overlap = tmp_path / "inline", tmp_path / "overlap"
    assert train(inline, "--no-overlap-updates") == 0
    assert not calls
    assert train(overlap, "--overlap-updates") == 0
    assert len(calls) >= 40  # (128 - 32 warm-up steps) / 2 envs: the background path ran
    assert comparable(read_csv(inline / "progress.csv")) == comparable(read_csv(overlap / "progress.csv"))
    a, b = (torch.load(p / "dynamics.pt", weights_only=True)["state_dict"] for p in (inline, overlap))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_rollout_blocks_in_a_background_thread_give_the_same_run(tmp_path, monkeypatch):
    """With train_at=rollout and --overlap-updates each rollout's block of updates runs beside PPO's
    update and the next rollout's collection, whose transitions are staged until the block is done:
    rollouts, rewards, losses and the model are bit for bit those of the in-line block. A row's
    dynamics columns count the updates through the previous block (those behind its rewards)."""
    import torch

    from elden_kitchen.agent.explore.learner import DynamicsLearner

    staged = []
    inner = DynamicsLearner.add
    monkeypatch.setattr(
        DynamicsLearner, "add", lambda self, *a: (staged.append(self._future is not None), inner(self, *a))[1]
    )
    inline, overlap = tmp_path / "inline", tmp_path / "overlap"
    common = ("--train-at", "rollout", "--checkpoint-every", "128")
    assert train(inline, *common, "--no-overlap-updates") == 0
    assert not any(staged)
    staged.clear()
    assert train(overlap, *common, "--overlap-updates") == 0
    assert sum(staged) >= 16  # a rollout's steps of 2 envs arrived while a block ran: staged
    ra, rb = (read_csv(p / "progress.csv") for p in (inline, overlap))
    assert comparable(ra) == comparable(rb)
    # warm-up ends at rollout 1's last step: 4 pre-training updates, then 1 pending; 16 per rollout after
    assert [r["dyn_updates"] for r in ra] == [4, 5, 21, 37]
    a, b = (torch.load(p / "dynamics.pt", weights_only=True)["state_dict"] for p in (inline, overlap))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_an_error_in_a_background_update_is_raised_by_the_next_call():
    from elden_kitchen.agent.explore.config import TrainConfig
    from elden_kitchen.agent.explore.learner import DynamicsLearner
    from elden_kitchen.agent.synthetic import random_transitions, synthetic_spec

    spec = synthetic_spec()
    learner = DynamicsLearner(spec, TrainConfig(env="x", method="elden", warmup_steps=64, pretrain_updates=0,
                                                dyn_width=8, ensemble=2))  # fmt: skip
    obs, act, nxt = random_transitions(spec, 64, noise=0.05, seed=0)
    learner.add(obs, act, nxt)
    assert learner.started

    def broken(n):
        raise RuntimeError("update failed")

    learner._update = broken  # type: ignore[method-assign]
    learner.update_in_background(1)
    size = len(learner.replay)
    learner.add(obs[:2], act[:2], nxt[:2])  # staged while the update runs: nothing to raise yet
    with pytest.raises(RuntimeError, match="update failed"):
        _ = learner.updates
    learner._update = lambda n: None  # type: ignore[method-assign]
    learner.wait()  # the error was raised once; the staged transitions then enter the replay
    assert len(learner.replay) == size + 2
    learner.close()


@pytest.mark.parametrize(
    "schedule", [(), ("--train-at", "rollout")], ids=["train_at_step", "train_at_rollout"]
)
def test_killed_run_resumes_exactly_where_it_stopped(tmp_path, schedule):
    """kill -9 after a checkpoint, --resume: the same rows and model as an unbroken run (with
    train_at=rollout a block may still be running in the background when the checkpoint is due)."""
    ref, killed = tmp_path / "ref", tmp_path / "killed"
    cmd = [sys.executable, "-m", "elden_kitchen.cli", "train", "--method", "elden", "--seed", "0",
           "--out", str(killed), *TINY, *schedule]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env={**os.environ})
    ckpt = killed / "checkpoint.pt"
    try:
        deadline = time.monotonic() + 120
        while not ckpt.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert ckpt.exists(), (
            proc.stderr.read().decode() if proc.poll() is not None else "no checkpoint in 120 s"
        )
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    stopped_at = load_checkpoint(killed)["num_timesteps"]
    assert 32 <= stopped_at < 128

    assert train(killed, "--resume", *schedule) == 0
    assert train(ref, *schedule) == 0
    resumed, full = read_csv(killed / "progress.csv"), read_csv(ref / "progress.csv")
    assert [r["step"] for r in resumed] == [32, 64, 96, 128]
    assert comparable(resumed) == comparable(full)  # the rows after the resume point included
    assert json.loads((killed / "summary.json").read_text())["resumed_from"] == stopped_at
    import torch

    a, b = (torch.load(p / "dynamics.pt", weights_only=True)["state_dict"] for p in (killed, ref))
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_bad_arguments_exit_2_with_the_valid_choices(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["train", "--method", "rnd"])
    assert e.value.code == 2
    assert "choose from 'elden', 'curiosity', 'disagreement', 'cai', 'none'" in capsys.readouterr().err
    assert main(["train", "--env", "elden_kitchen/Nope-v0", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "unknown env 'elden_kitchen/Nope-v0'" in err and "elden_kitchen/Thawing-v0" in err
    assert main(["train", "--env", "elden_kitchen/Thawing-v0", "--steps", "0"]) == 2
    assert "steps must be an integer >= 1, got 0" in capsys.readouterr().err
    assert main(["train", "--env", "elden_kitchen/Thawing-v0", "--batch-size", "900"]) == 2
    assert "batch_size 900 exceeds the rollout size" in capsys.readouterr().err
    assert main(["evaluate", str(tmp_path / "missing")]) == 2
    assert "no policy at" in capsys.readouterr().err


def test_resume_with_a_different_config_names_the_differences(tmp_path, capsys):
    out = tmp_path / "run"
    assert train(out, "--steps", "32", method="none") == 0
    assert train(out, "--steps", "32", "--resume", "--lr", "0.001", method="none") == 2
    err = capsys.readouterr().err
    assert "lr: checkpoint 0.0001, given 0.001" in err


def test_a_checkpoint_from_before_a_field_existed_resumes_only_with_the_old_behaviour(tmp_path, capsys):
    """A config saved before `per_priority` existed reads back as the behaviour it ran with
    ("after"), so resuming it with today's default ("step") names the difference instead of
    silently changing how the run trains; passing the old value resumes it."""
    from elden_kitchen.agent.explore.checkpoint import save_checkpoint
    from elden_kitchen.agent.explore.config import TrainConfig

    out = tmp_path / "run"
    assert train(out, "--steps", "32", method="none") == 0
    payload = load_checkpoint(out)
    del payload["config"]["per_priority"]
    payload.pop("format"), payload.pop("version")
    save_checkpoint(out / "checkpoint.pt", payload)
    assert TrainConfig.from_dict(load_checkpoint(out)["config"]).per_priority == "after"
    assert train(out, "--steps", "64", "--resume", method="none") == 2
    assert "per_priority: checkpoint 'after', given 'step'" in capsys.readouterr().err
    assert train(out, "--steps", "64", "--resume", "--per-priority", "after", method="none") == 0


class _UnpicklableThawing:
    """Thawing with a lock attribute, like an env that holds a renderer: its objects cannot be pickled."""

    def __new__(cls, **kw):
        import threading

        from elden_kitchen.envs.gridworlds.thawing import ThawingEnv

        env = ThawingEnv(**kw)
        env._lock = threading.Lock()
        return env


def test_envs_that_cannot_be_pickled_resume_from_a_seeded_reset(tmp_path):
    import gymnasium as gym

    if "test_explore/Unpicklable-v0" not in gym.registry:
        gym.register("test_explore/Unpicklable-v0", entry_point=_UnpicklableThawing, max_episode_steps=20)
    from elden_kitchen.agent.explore.config import TrainConfig
    from elden_kitchen.agent.explore.train import train as train_fn

    cfg = TrainConfig(env="test_explore/Unpicklable-v0", method="none", n_envs=2, n_steps=16, batch_size=16,
                      n_epochs=1, steps=32, checkpoint_every=32, out=str(tmp_path / "run"), progress=False)  # fmt: skip
    with pytest.warns(RuntimeWarning, match="cannot be pickled"):
        train_fn(cfg)
    assert load_checkpoint(tmp_path / "run")["envs"] is None
    with pytest.warns(RuntimeWarning, match="cannot be pickled"):
        result = train_fn(cfg.replace(steps=96, resume=True))
    assert result.resumed_from == 32 and result.steps == 96
    assert [r["step"] for r in read_csv(tmp_path / "run" / "progress.csv")] == [32, 64, 96]


def test_quickstart_trains_then_compares_with_random_actions(tmp_path, capsys):
    out = tmp_path / "qs"
    argv = ["quickstart", "--env", "elden_kitchen/Thawing-v0", "--method", "none", "--steps", "1600",
            "--episodes", "5", "--out", str(out), "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "learning curve" in text and "random actions" in text and "trained (  1600)" in text
    assert (out / "curves.png").is_file() and load_checkpoint(out)["num_timesteps"] == 1600
    assert main(argv) == 0  # a finished run is resumed (nothing to do) and re-evaluated
    assert capsys.readouterr().out.count("trained (  1600)") == 1
    assert main(["quickstart", "--steps", "0"]) == 2


def test_quickstart_defaults_to_elden_on_the_kitchens_lowest_rung(tmp_path, capsys):
    from elden_kitchen.commands.quickstart import PRESETS, Config

    cfg = Config()
    assert (cfg.env, cfg.method, cfg.env_kwargs) == (
        "elden_kitchen/Kitchen-v0",
        "elden",
        ("task=butter_in_pot",),
    )
    assert (cfg.steps, cfg.episodes) == (PRESETS[cfg.env].steps, PRESETS[cfg.env].episodes)
    assert Config(env="elden_kitchen/Thawing-v0").env_kwargs == ()  # a preset per env
    out = tmp_path / "qk"
    # one rollout (8 envs x 50 skills) and 5-skill episodes: the plumbing, not the learning
    argv = ["quickstart", "--steps", "400", "--episodes", "2", "--out", str(out), "--no-progress",
            "--env-kwargs", "task=butter_in_pot", "max_episode_steps=5"]  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("always")  # an SB3 warning is printed, however often it was seen before
        assert main(argv) == 0
    cap = capsys.readouterr()
    text = cap.out
    assert "mini-batch" not in cap.err  # the preset's batch divides the rollout: no SB3 warning
    assert "elden on elden_kitchen/Kitchen-v0 (task=butter_in_pot, max_episode_steps=5)" in text
    assert "random actions" in text and "trained (   400)" in text
    assert load_checkpoint(out)["num_timesteps"] == 400
    saved = json.loads((out / "config.json").read_text())
    assert saved["env_kwargs"] == ["task=butter_in_pot", "max_episode_steps=5"] and saved["n_steps"] == 50
    assert saved["batch_size"] == 40
    assert main([*argv[:-3], "--env-kwargs", "task=boil_water"]) == 2
    assert "unknown task 'boil_water'" in capsys.readouterr().err


def test_random_baseline_is_seeded_and_curve_rows_weight_by_episodes():
    from elden_kitchen.agent.explore.evaluate import evaluate_random
    from elden_kitchen.commands.quickstart import curve_rows

    a = evaluate_random("elden_kitchen/Thawing-v0", 6, seed=3, setup_modules=("elden_kitchen",))
    b = evaluate_random("elden_kitchen/Thawing-v0", 6, seed=3, setup_modules=("elden_kitchen",))
    assert a.per_episode == b.per_episode and a.method == "random" and a.step == 0
    assert [e["seed"] for e in a.per_episode] == list(range(3, 9))
    rows = [
        {"step": 10, "episodes": 1, "success_rate": 0.0, "normalized_stage": 0.5},
        {"step": 20, "episodes": 4, "success_rate": 1.0, "normalized_stage": math.nan},
        {"step": 30, "episodes": 4, "success_rate": math.nan, "normalized_stage": math.nan},
    ]
    ((first, last, success, stage),) = curve_rows(rows, bins=1)
    assert (first, last) == (0, 20) and success == pytest.approx(3 / 4) and stage == pytest.approx(0.5)


def test_update_every_makes_k_times_fewer_dynamics_updates(tmp_path):
    """2 envs: the model starts at vector step 16 (32 transitions) and trains from that step on, 49
    vector steps of 64: 4 pretraining updates + 49 at update_every 1, + 12 at update_every 4."""
    counts = {}
    for k in (1, 4):
        out = tmp_path / f"every{k}"
        assert train(out, "--update-every", str(k), "--graph-score", "probe:1:top2") == 0
        counts[k] = read_csv(out / "progress.csv")[-1]["dyn_updates"]
    assert counts == {1: 4 + 49, 4: 4 + 12}


def _buffers_after(tmp_path, name: str, **kw):
    """One tiny ELDEN Run (model frozen within a rollout, fixed threshold, no centring), 3 rollouts;
    the last rollout buffer's rewards, returns and advantages, and the CSV rows."""
    import numpy as np
    import torch

    from elden_kitchen.agent.explore.config import TrainConfig
    from elden_kitchen.agent.explore.train import Run

    torch.set_num_threads(1)
    config = TrainConfig(
        env="elden_kitchen/Thawing-v0", method="elden", seed=0, steps=96, out=str(tmp_path / name),
        n_envs=2, n_steps=16, batch_size=16, n_epochs=2, warmup_steps=32, pretrain_updates=4,
        dyn_width=8, ensemble=3, progress=False, train_at="rollout", threshold="fixed",
        intrinsic_centre=False, graph_score="jacobian", epsilon=1e-3, **kw,
    )  # fmt: skip
    run = Run(config)
    try:
        run.model.learn(96, callback=run.callback, reset_num_timesteps=False)
        buf = run.model.rollout_buffer
        out = {k: np.array(getattr(buf, k)) for k in ("rewards", "returns", "advantages", "actions")}
        rows = read_csv(run.log.path)
    finally:
        run.close()
    return out, rows


def test_reward_at_rollout_end_gives_the_per_step_rewards_returns_and_advantages(tmp_path):
    """With the model unchanged within a rollout, scoring the whole rollout at its end in one batch
    and recomputing SB3's returns gives what scoring each step did."""
    import numpy as np

    step, rows_step = _buffers_after(tmp_path, "step", reward_at="step")
    end, rows_end = _buffers_after(tmp_path, "end", reward_at="rollout")
    np.testing.assert_array_equal(step["actions"], end["actions"])
    assert rows_step[-1]["r_int_mean"] > 0 and rows_step[-1]["int_return"] > 0  # it took part
    for k in ("rewards", "returns", "advantages"):
        np.testing.assert_allclose(end[k], step[k], rtol=1e-5, atol=1e-6, err_msg=k)
    for a, b in zip(rows_step, rows_end, strict=True):
        for col in ("r_int_mean", "r_int_raw_mean", "int_return", "ext_return", "graph_density"):
            va, vb = a[col], b[col]
            assert (math.isnan(va) and math.isnan(vb)) or va == pytest.approx(vb, rel=1e-4, abs=1e-7), col
