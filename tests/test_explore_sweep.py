"""`elden-kitchen sweep`: methods x seeds on a local Ray instance, one comparison table and plot."""

import csv
import json

from elden_kitchen.agent.explore.sweep import compare
from elden_kitchen.cli import main


def test_sweep_two_methods_on_local_ray_writes_the_comparison(tmp_path):
    out = tmp_path / "sweep"
    rc = main([
        "sweep", "--env", "elden_kitchen/Thawing-v0", "--methods", "none", "curiosity", "--seeds", "0",
        "--steps", "64", "--n-envs", "2", "--n-steps", "16", "--batch-size", "16", "--n-epochs", "1",
        "--warmup-steps", "32", "--pretrain-updates", "2", "--dyn-width", "8", "--ensemble", "2",
        "--out", str(out), "--no-progress",
    ])  # fmt: skip
    assert rc == 0
    runs = json.loads((out / "runs.json").read_text())
    assert [(r["method"], r["seed"], r["status"]) for r in runs] == [
        ("none", 0, "ok"),
        ("curiosity", 0, "ok"),
    ]
    for m in ("none", "curiosity"):
        assert (out / m / "seed0" / "progress.csv").is_file()
    with (out / "comparison.csv").open() as f:
        table = list(csv.DictReader(f))
    assert [r["method"] for r in table] == ["none", "curiosity"]
    assert all(r["seeds"] == "1" and r["steps"] == "64" for r in table)
    md = (out / "comparison.md").read_text()
    assert md.startswith("| method | seeds | steps | final success |") and "| curiosity | 1 | 64 |" in md
    assert (out / "curves.png").stat().st_size > 0
    with (out / "curves.csv").open() as f:
        steps = sorted({int(r["step"]) for r in csv.DictReader(f) if r["method"] == "none"})
    assert steps == [32, 64]


def test_compare_averages_seeds_on_a_common_grid(tmp_path):
    from elden_kitchen.agent.explore.runlog import CsvLog

    dirs = []
    for seed, values in ((0, [0.0, 0.5, 1.0]), (1, [0.0, float("nan"), 0.0])):
        d = tmp_path / f"elden{seed}"
        d.mkdir()
        (d / "config.json").write_text(json.dumps({"method": "elden", "seed": seed}))
        (d / "summary.json").write_text(json.dumps({"wall_s": 10.0}))
        log = CsvLog(d / "progress.csv")
        for step, v in zip((100, 200, 300), values):
            log.write({"step": step, "success_rate": v, "normalized_stage": v / 2})
        dirs.append(d)
    (row,) = compare(dirs, tmp_path / "cmp")
    assert row["seeds"] == 2 and row["steps"] == 300
    assert row["final_success_mean"] == 0.5 and row["final_success_std"] == 0.5  # last rows: 1.0 and 0.0
    assert row["first_success_step"] == 200 and row["seeds_with_success"] == 1
    assert row["steps_per_s"] == 30.0
    with (tmp_path / "cmp" / "curves.csv").open() as f:
        curve = {int(r["step"]): float(r["success_rate_mean"]) for r in csv.DictReader(f)}
    assert curve == {100: 0.0, 200: 0.25, 300: 0.5}  # seed 1's missing 200 is interpolated (0.0)


def test_a_sweep_without_ground_truth_takes_trains_default_per_run(tmp_path):
    """Given no --ground-truth, a sweep's new kitchen runs go without labels and a resumed run keeps
    the value it was saved with (True for runs saved before the field), as `train` decides it, so
    its config matches its checkpoint."""
    from elden_kitchen.agent.explore.config import TrainConfig
    from elden_kitchen.commands.sweep import Config, run_ground_truth

    base = Config(env="elden_kitchen/Kitchen-v0", methods=("none",), seeds=(0,)).base()
    assert base.ground_truth is False
    assert Config(env="elden_kitchen/Thawing-v0", methods=("none",), seeds=(0,)).base().ground_truth is True
    old, new = tmp_path / "old", tmp_path / "new"
    old.mkdir()
    (old / "checkpoint.pt").write_bytes(b"")
    (old / "config.json").write_text(json.dumps({"env": "elden_kitchen/Kitchen-v0"}))  # no ground_truth
    cfg = TrainConfig(env="elden_kitchen/Kitchen-v0", method="none", ground_truth=False, resume=True)
    assert run_ground_truth(cfg.replace(out=str(old))).ground_truth is True
    assert run_ground_truth(cfg.replace(out=str(new))).ground_truth is False
    assert run_ground_truth(cfg.replace(out=str(old), resume=False)).ground_truth is False
