"""Detection end to end: the known-answer check on the synthetic system and `eval-detection`."""

import json

import numpy as np
import pytest

from elden_kitchen.agent.collect import collect
from elden_kitchen.agent.config import DynamicsConfig
from elden_kitchen.agent.detection import DetectionConfig, format_table, run_detection
from elden_kitchen.agent.errors import AgentConfigError
from elden_kitchen.agent.synthetic import make_synthetic_dataset
from elden_kitchen.cli import main

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_elden_and_pcmi_recover_the_synthetic_local_graph():
    """20K transitions, a small ensemble, 1000 batches: both detectors find the known graph."""
    data = make_synthetic_dataset(20_000, seed=0)
    dyn = DynamicsConfig(
        ensemble_size=2,
        encoder_mlp=(32, 32),
        attn_heads=2,
        attn_dim=8,
        attn_out=32,
        post_attn_mlp=(32, 32),
        batch_size=64,
        lr=1e-3,
        n_batches=1000,
        penalty_every=4,  # as eval-detection's default preset
    )
    res = run_detection(
        data,
        DetectionConfig(methods=("elden", "pcmi", "attn"), dynamics=dyn, elden_scores=("intervention",)),
        progress=False,
    )
    elden, pcmi, attn = (res.methods[k].metrics for k in ("elden", "pcmi", "attn"))
    assert elden.roc_auc >= 0.95, format_table(res)
    assert pcmi.roc_auc >= 0.95, format_table(res)
    # Beyond telling pairs apart: within the pairs whose label varies (box <- agent only while
    # pushed, light <- action only near the switch), ELDEN ranks the local state correctly.
    assert elden.pair_roc_auc >= 0.75, format_table(res)
    assert (1, 0, False) not in elden.constant_pairs and (0, 4, True) in elden.constant_pairs
    assert 0.0 <= attn.roc_auc <= 1.0 and res.methods["attn"].shared_with == "elden"
    assert elden.f1 > 0.7 and pcmi.f1 > 0.7
    # The model's own counterfactuals on the same weights (measured: 0.992, F1 0.880).
    inter = res.methods["elden:intervention"].metrics
    assert inter.roc_auc >= 0.97 and inter.f1 > 0.8, format_table(res)


def test_eval_detection_cli_writes_table_json_and_plot(tmp_path, capsys):
    out = tmp_path / "det"
    args = [
        "eval-detection",
        "--env",
        "synthetic",
        "--out",
        str(out),
        "--steps",
        "20",
        "--transitions",
        "1500",
        "--preset",
        "grid",
        "--ensemble",
        "2",
        "--no-progress",
    ]
    assert main(args) == 0
    printed = capsys.readouterr().out
    methods = ("elden", "pcmi", "attn", "input_mask", "attn_mask")
    assert "| method | ROC AUC |" in printed and all(f"| {m} |" in printed for m in methods)
    report = json.loads((out / "detection.json").read_text())
    assert report["env_id"] == "synthetic" and list(report["methods"]) == list(methods)
    assert report["dynamics"]["n_batches"] == 20 and report["dynamics"]["ensemble_size"] == 2
    for m in methods:
        r = report["methods"][m]
        assert 0.0 <= r["roc_auc"] <= 1.0 and 0.0 <= r["f1"] <= 1.0 and "threshold" in r
    assert report["methods"]["elden"]["train"]["steps"] + report["methods"]["elden"]["train"]["skipped"] == 20
    md = (out / "detection.md").read_text()
    assert md.startswith("# Local dependency detection: synthetic") and "| attn_mask |" in md
    png = (out / "roc.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert (out / "dataset.npz").is_file() and (out / "elden.pt").is_file()

    # The saved dataset runs again through --data, for a subset of the methods.
    again = tmp_path / "again"
    assert (
        main(
            [
                "eval-detection",
                "--data",
                str(out / "dataset.npz"),
                "--out",
                str(again),
                "--methods",
                "elden",
                "attn",
                "--steps",
                "5",
                "--preset",
                "grid",
                "--ensemble",
                "2",
                "--no-progress",
            ]
        )
        == 0
    )
    assert list(json.loads((again / "detection.json").read_text())["methods"]) == ["elden", "attn"]

    # --extra-train: more transitions for training only; validation and test stay the dataset's own.
    more = make_synthetic_dataset(300, seed=5)
    more.save(tmp_path / "more.npz")
    plus = tmp_path / "plus"
    common = ["--methods", "elden", "--steps", "5", "--preset", "grid", "--ensemble", "2", "--no-progress"]
    assert main(["eval-detection", "--data", str(out / "dataset.npz"), "--out", str(plus), *common,
                 "--extra-train", str(tmp_path / "more.npz")]) == 0  # fmt: skip
    base_n = json.loads((again / "detection.json").read_text())["transitions"]
    plus_n = json.loads((plus / "detection.json").read_text())["transitions"]
    assert plus_n == {**base_n, "train": base_n["train"] + 300, "extra train": 300}


def test_eval_detection_rejects_bad_flags(tmp_path, capsys):
    assert main(["eval-detection", "--env", "synthetic", "--data", "x.npz"]) == 2
    assert "exactly one of --env" in capsys.readouterr().err
    assert main(["eval-detection", "--data", str(tmp_path / "none.npz")]) == 2
    assert "no dataset file" in capsys.readouterr().err
    assert main(["eval-detection", "--env", "synthetic", "--methods", "cdl"]) == 2
    assert "unknown methods ['cdl']; valid methods: elden, pcmi" in capsys.readouterr().err
    out = tmp_path / "det"
    args = ["eval-detection", "--env", "synthetic", "--out", str(out), "--transitions", "50"]
    assert main([*args, "--extra-train", str(tmp_path / "missing.npz")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "missing.npz" in err and "no dataset file" in err
    assert not out.exists()  # refused before anything was collected or written
    other = make_synthetic_dataset(60, seed=1, action="continuous")
    other.save(tmp_path / "other.npz")
    args[-1] = "600"  # enough episodes to split
    assert main([*args, "--extra-train", str(tmp_path / "other.npz"), "--steps", "2", "--no-progress"]) == 2
    assert "another factor spec" in capsys.readouterr().err
    assert (out / "dataset.npz").is_file()  # the collected dataset is kept


def test_eval_detection_defaults_to_the_cpu_preset():
    from elden_kitchen.commands.eval_detection import _PRESETS, Config

    assert Config(env="synthetic").preset == "kitchen-cpu"
    built = {k: getattr(DynamicsConfig, v)() for k, v in _PRESETS.items()}
    assert built["kitchen-cpu"] == DynamicsConfig.kitchen_cpu() and built["grid"] == DynamicsConfig.grid()
    assert built["kitchen-cpu"].attn_out == 32 and built["kitchen"].attn_out == 128


def test_eval_detection_labels_are_kitchen_only_and_counterfactual_by_default(capsys):
    from elden_kitchen.commands.eval_detection import Config

    assert Config(env="elden_kitchen/Kitchen-v0").labels is None  # counterfactual when collecting
    assert main(["eval-detection", "--env", "synthetic", "--labels", "rules"]) == 2
    assert "--labels applies to elden_kitchen/Kitchen-v0; 'synthetic' has one kind of label" in (
        capsys.readouterr().err
    )


def test_collect_passes_env_kwargs_and_records_them():
    import elden_kitchen  # noqa: F401

    data = collect(
        "elden_kitchen/Kitchen-v0",
        max_transitions=2,
        random_fraction=0.0,
        progress=False,
        env_kwargs={"labels": "counterfactual"},
    )
    assert data.meta["env_kwargs"] == {"labels": "counterfactual"}
    assert data.deps.shape == (2, 7, 8)
    with pytest.raises(AgentConfigError, match="env 'synthetic' takes no arguments"):
        collect("synthetic", max_transitions=2, progress=False, env_kwargs={"labels": "rules"})


def test_detection_config_validates():
    with pytest.raises(AgentConfigError, match="valid methods: elden, pcmi, attn, input_mask, attn_mask"):
        DetectionConfig(methods=("elden", "cdl"))
    with pytest.raises(AgentConfigError, match="listed twice"):
        DetectionConfig(methods=("elden", "elden"))
    one_class = make_synthetic_dataset(500, seed=0)
    deps = np.zeros_like(one_class.deps)
    flat = type(one_class)(
        one_class.obs, one_class.action, one_class.next_obs, deps, one_class.episode, one_class.spec_dict, {}
    )
    with pytest.raises(AgentConfigError, match="labels of one class only"):
        run_detection(flat, DetectionConfig(methods=("elden",)), progress=False)


def test_paper_reference_matches_the_task_not_the_namespace():
    from elden_kitchen.agent.detection import paper_reference

    assert paper_reference("elden_kitchen/Kitchen-v0") == ("kitchen", 0.66, 0.25)
    assert paper_reference("elden_kitchen/Thawing-v0") == ("thawing", 0.71, 0.57)
    assert paper_reference("elden_kitchen/CarWash-v0") == ("carwash", 0.78, 0.66)
    assert paper_reference("elden_kitchen/Minecraft2D-v0") is None  # not in Table 3
    assert paper_reference("synthetic") is None and paper_reference(None) is None


def test_a_run_stopped_in_a_later_method_keeps_the_finished_methods_reports(tmp_path, monkeypatch):
    import elden_kitchen.agent.detection as detection

    real = detection.make_method

    def make(name, *args, **kw):
        method = real(name, *args, **kw)
        if name == "pcmi":

            def interrupted(*a, **k):
                raise KeyboardInterrupt  # as a Ctrl-C during pCMI's training

            method.fit = interrupted
        return method

    monkeypatch.setattr(detection, "make_method", make)
    data = make_synthetic_dataset(1500, seed=0)
    cfg = DetectionConfig(
        methods=("elden", "pcmi"), dynamics=DynamicsConfig.grid(n_batches=10, ensemble_size=2)
    )
    with pytest.raises(KeyboardInterrupt):
        run_detection(data, cfg, out_dir=tmp_path, progress=False)
    report = json.loads((tmp_path / "detection.json").read_text())
    assert list(report["methods"]) == ["elden"]
    assert "| elden |" in (tmp_path / "detection.md").read_text()
    assert (tmp_path / "roc.png").is_file() and (tmp_path / "elden.pt").is_file()


def test_elden_scores_add_rows_scored_on_elden_s_own_model():
    data = make_synthetic_dataset(400, seed=0)
    dyn = DynamicsConfig(
        ensemble_size=2, encoder_mlp=(8, 8), attn_heads=2, attn_dim=4, attn_out=8, post_attn_mlp=(8, 8),
        n_batches=3,
    )  # fmt: skip
    res = run_detection(
        data, DetectionConfig(methods=("elden", "pcmi"), dynamics=dyn, elden_scores=("probe:1", "jacobian")),
        progress=False,
    )  # fmt: skip
    assert list(res.methods) == ["elden", "elden:probe:1", "elden:jacobian", "pcmi"]
    assert res.methods["elden:probe:1"].shared_with == "elden"
    assert res.methods["elden:jacobian"].metrics.roc_auc == res.methods["elden"].metrics.roc_auc
    assert res.methods["elden:probe:1"].metrics.roc_auc != res.methods["elden"].metrics.roc_auc
    with pytest.raises(AgentConfigError, match=r"unknown graph score 'probe:x'.*probe:P"):
        DetectionConfig(methods=("elden",), elden_scores=("probe:x",))
    with pytest.raises(AgentConfigError, match="add 'elden' to the methods"):
        DetectionConfig(methods=("pcmi",), elden_scores=("probe:1",))
