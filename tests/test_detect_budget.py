"""benchmarks/detect_budget.py: what a run and a `--load` of its model write, and its arguments."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from elden_kitchen.agent.synthetic import make_synthetic_dataset

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "detect_budget.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("detect_budget", SCRIPT)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def run(bench, monkeypatch, *args: str) -> None:
    monkeypatch.setattr(sys, "argv", ["detect_budget.py", *args])
    bench.main()


@pytest.fixture(scope="module")
def data_path(tmp_path_factory):
    return str(make_synthetic_dataset(400, seed=5).save(tmp_path_factory.mktemp("d") / "syn"))


def test_a_run_and_a_load_of_its_model_write_the_same_figures(bench, data_path, tmp_path, monkeypatch):
    out, again = tmp_path / "run", tmp_path / "load"
    run(bench, monkeypatch, "--data", data_path, "--out", str(out), "--steps", "6", "--eval-at", "3", "6",
        "--scores", "jacobian", "--lam", "0.002")  # fmt: skip
    meta = json.loads((out / "budget.json").read_text())
    assert meta["dynamics"]["lam"] == 0.002
    assert [r["batches"] for r in meta["rows"]] == [3, 6]
    assert all(0.0 <= r["val_roc_auc"] <= 1.0 for r in meta["rows"])
    assert "penalty lam 0.002" in (out / "budget.md").read_text()
    scores = np.load(out / "test_scores.npy")
    assert scores.shape[0] == 1 and scores.shape[2] + 1 == scores.shape[3]

    run(bench, monkeypatch, "--data", data_path, "--out", str(again), "--load", str(out / "elden.pt"),
        "--scores", "jacobian")  # fmt: skip
    loaded = json.loads((again / "scored.json").read_text())["rows"]
    last = meta["rows"][-1]
    assert len(loaded) == 1
    for k in ("roc_auc", "f1", "pair_roc_auc", "val_roc_auc"):
        assert loaded[0][k] == pytest.approx(last[k], abs=1e-12)
    assert np.array_equal(np.load(again / "test_scores.npy"), scores)
    table = lambda p: (p / "pairs.md").read_text().split("\n\n", 1)[1]  # noqa: E731
    assert table(again) == table(out) and table(out).count("\n") > 2


def test_a_negative_penalty_is_one_usage_line(bench, data_path, tmp_path, monkeypatch, capsys):
    with pytest.raises(SystemExit) as exc:
        run(bench, monkeypatch, "--data", data_path, "--out", str(tmp_path / "x"), "--lam", "-1")
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].endswith("lam must be finite and >= 0, got -1.0")
    assert not (tmp_path / "x").exists()
