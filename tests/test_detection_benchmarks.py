"""benchmarks/detect_budget.py (what a run and a `--load` of its model write, its arguments) and
benchmarks/rerun_fit.py (which re-runs it pairs with which factual transitions)."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from elden_kitchen.agent.data import TransitionDataset
from elden_kitchen.agent.synthetic import make_synthetic_dataset
from elden_kitchen.factors import FactorSpec

ROOT = Path(__file__).resolve().parents[1]


def load_script(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def bench():
    return load_script("detect_budget")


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
    with pytest.raises(SystemExit):
        run(bench, monkeypatch, "--data", data_path, "--out", str(tmp_path / "x"), "--load", "m.pt",
            "--lam", "0")  # fmt: skip
    assert "a --load model keeps the one it was trained with" in capsys.readouterr().err


def test_rerun_fit_pairs_a_rerun_with_the_factual_start_it_intervened_on():
    fit = load_script("rerun_fit")
    spec_dict = TransitionDataset.load(ROOT / "docs/results/kitchen_cf/reruns_1000.npz").spec_dict
    spec = FactorSpec.from_dict(spec_dict)
    melt, pot = spec.slice_of("butter", "melt"), spec.slice_of("pot")
    assert (melt.start, melt.stop) == (15, 16) and (pot.start, pot.stop) == (21, 28)
    assert spec.slice_of("pot", "pos") == slice(21, 24)
    with pytest.raises(KeyError, match="unknown variable of factor 'pot' 'melt'"):
        spec.slice_of("pot", "melt")

    d = spec.flat_size
    f_obs = np.zeros((2, d))
    f_obs[1, 0] = 1.0
    factual = TransitionDataset.from_arrays(
        spec_dict, f_obs, np.array([3, 3]), f_obs, np.zeros((2, 7, 8), bool), np.array([0, 0])
    )
    r_obs = np.repeat(f_obs[:1], 5, axis=0)
    r_obs[0, 21] += 0.01  # the pot shifted: a pair with factual 0
    r_obs[1, 21] += 0.01
    r_obs[1, 8] += 0.01  # ... and the butter too: not a re-run of the pot alone
    r_obs[2, 24] += 0.1  # the pot's quaternion only: no position shift
    r_obs[3, 22] += 0.04  # a pot shift, but another skill
    r_obs[4, 23] += 0.04  # a pot shift in another episode
    reruns = TransitionDataset.from_arrays(
        spec_dict,
        r_obs,
        np.array([3, 3, 3, 4, 3]),
        r_obs,
        np.zeros((5, 7, 8), bool),
        np.array([0, 0, 0, 0, 1]),
    )
    ir, jf = fit.paired_reruns(factual, reruns, pot, spec.slice_of("pot", "pos"), np.arange(2))
    assert ir.tolist() == [0] and jf.tolist() == [0]
    assert fit.along(np.array([[0.02, 0.0, 0.0]]), np.array([[0.01, 0.0, 0.0]])).tolist() == [2.0]
