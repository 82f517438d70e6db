"""What train / evaluate / quickstart tell the user, and what a run folder holds after odd histories."""

import csv

import pytest

from elden_kitchen.cli import main

pytestmark = pytest.mark.usefixtures("one_torch_thread")

TINY = [
    "--env", "elden_kitchen/Thawing-v0", "--method", "none", "--n-envs", "2", "--n-steps", "16",
    "--batch-size", "16", "--n-epochs", "1", "--checkpoint-every", "32", "--no-progress",
]  # fmt: skip


def test_steps_rounded_to_whole_rollouts_are_announced_and_resumed_csv_keeps_ints(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--out", str(out), *TINY, "--steps", "40"]) == 0
    assert "note: --steps 40 rounded up to 64: PPO collects whole rollouts of --n-envs x --n-steps = 32" in (
        capsys.readouterr().out
    )
    assert main(["train", "--out", str(out), *TINY, "--steps", "96", "--resume"]) == 0
    with (out / "progress.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [r["step"] for r in rows] == ["32", "64", "96"]
    for r in rows:  # the kept rows were rewritten on resume: ints stay ints
        assert "." not in r["episodes"] + r["dyn_updates"] + r["replay_size"], r


def test_a_run_that_fails_before_training_leaves_no_folder(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["train", "--out", str(out), *TINY[2:], "--env", "CartPole-v1", "--steps", "32"])
    assert rc == 2 and "factor_spec" in capsys.readouterr().err
    assert not out.exists()


def test_resume_into_a_folder_without_checkpoint_says_it_starts_afresh(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "progress.csv").write_text("step\n")  # what a run killed before its first checkpoint leaves
    assert main(["train", "--out", str(out), *TINY, "--steps", "32", "--resume"]) == 0
    err = capsys.readouterr().err
    assert "warning: --resume:" in err and "starts from step 0" in err


def test_evaluate_says_the_stage_is_prefix_based(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--out", str(out), *TINY, "--steps", "32"]) == 0
    capsys.readouterr()
    assert main(["evaluate", str(out), "--episodes", "2", "--out", str(tmp_path / "ev.json")]) == 0
    text = capsys.readouterr().out
    assert "prefix-based" in text and "in any order" in text
    assert (tmp_path / "ev.json").is_file()


@pytest.mark.slow
def test_quickstart_rerun_with_more_steps_continues(tmp_path, capsys):
    args = ["quickstart", "--env", "elden_kitchen/Thawing-v0", "--out", str(tmp_path / "q"), "--episodes", "1",
            "--no-progress"]  # fmt: skip
    assert main([*args, "--steps", "1024"]) == 0
    assert main([*args, "--steps", "2048"]) == 0  # used to refuse, naming --checkpoint-every
    assert "2048 steps" in capsys.readouterr().out
