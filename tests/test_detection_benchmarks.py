"""benchmarks/detect_budget.py (what a run and a `--load` of its model write, its arguments) and
benchmarks/rerun_fit.py (which re-runs it pairs with which factual transitions)."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from elden_kitchen.agent.config import DynamicsConfig
from elden_kitchen.agent.data import TransitionDataset, rerun_starts
from elden_kitchen.agent.model import EnsembleDynamics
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
        "--scores", "jacobian", "--lam", "0.002", "--lr", "0.001")  # fmt: skip
    meta = json.loads((out / "budget.json").read_text())
    assert meta["dynamics"]["lam"] == 0.002 and meta["dynamics"]["lr"] == 0.001
    assert [r["batches"] for r in meta["rows"]] == [3, 6]
    assert all(0.0 <= r["val_roc_auc"] <= 1.0 for r in meta["rows"])
    assert "lr 0.001, penalty lam 0.002" in (out / "budget.md").read_text()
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
    with pytest.raises(SystemExit):
        run(bench, monkeypatch, "--data", data_path, "--out", str(tmp_path / "x"), "--load", "m.pt",
            "--lr", "0.01")  # fmt: skip
    assert "--lr sets the learning rate of a training run" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        run(bench, monkeypatch, "--data", data_path, "--out", str(tmp_path / "x"), "--lr", "-1")
    assert capsys.readouterr().err.strip().splitlines()[-1].endswith("lr must be finite and >= 0, got -1.0")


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


def test_rerun_starts_finds_the_factual_start_of_each_kind_of_rerun():
    spec_dict = TransitionDataset.load(ROOT / "docs/results/kitchen_cf/reruns_1000.npz").spec_dict
    d = FactorSpec.from_dict(spec_dict).flat_size
    f_obs = np.zeros((3, d))
    f_obs[1, 0] = 1.0  # episode 0, a second step: its eef moved
    f_obs[2, 0] = 5.0  # episode 1
    factual = TransitionDataset.from_arrays(
        spec_dict, f_obs, np.array([3, 3, 2]), f_obs, np.zeros((3, 7, 8), bool), np.array([0, 0, 1])
    )
    r_obs = f_obs[[0, 1, 0, 0, 2, 0]].copy()
    r_obs[0, 21] += 0.01  # the pot shifted (one factor, the same skill): a re-run of factual 0
    r_obs[1, 8] += 0.01  # the butter shifted at step 1: factual 1
    # row 2: the same start, another skill: an action re-run of factual 0
    r_obs[3, 21] += 0.01
    r_obs[3, 8] += 0.01  # two factors changed: nobody's re-run
    r_obs[4, 33] += 0.2  # the switch in episode 1: factual 2
    r_obs[5, 21] += 0.01  # episode 2 has no factual transition
    reruns = TransitionDataset.from_arrays(
        spec_dict,
        r_obs,
        np.array([3, 3, 5, 3, 2, 3]),
        r_obs,
        np.zeros((6, 7, 8), bool),
        np.array([0, 0, 0, 0, 1, 2]),
    )
    assert rerun_starts(factual, reruns).tolist() == [0, 1, 0, -1, 2, -1]
    # the same start under the same skill is no intervention (episode 1 has one step)
    same = TransitionDataset.from_arrays(
        spec_dict, f_obs[2:], np.array([2]), f_obs[2:], np.zeros((1, 7, 8), bool), np.array([1])
    )
    assert rerun_starts(factual, same).tolist() == [-1]


def test_change_error_compares_differences_of_continuous_outputs_only():
    data = make_synthetic_dataset(40, seed=1)
    model = EnsembleDynamics(data.spec_dict, DynamicsConfig.grid_cpu(ensemble_size=2), seed=0)
    model.fit_normalization(data.obs, data.action, data.next_obs)
    a, b = model.targets(data.obs[:4], data.next_obs[:4]), model.targets(data.obs[4:8], data.next_obs[4:8])
    shape = (2, 4, model.layout.n, model.layout.o_max)
    offset = torch.randn(shape, generator=torch.Generator().manual_seed(0))
    raw_a, raw_b = a.cont.view(shape[1:]) + offset, b.cont.view(shape[1:]) + offset
    err = model.change_error(raw_a, raw_b, a, b)
    assert err.shape == shape[:3]
    assert torch.allclose(err, torch.zeros_like(err), atol=1e-6)  # the same offset: the change is exact
    cont = model._cont_out_mask.view(shape[2:])
    j, s = map(int, cont.nonzero()[0])
    raw_a[:, :, j, s] += 0.5  # a continuous output off by 0.5: 0.5 * 0.5^2 for that factor
    err = model.change_error(raw_a, raw_b, a, b)
    assert torch.allclose(err[:, :, j], torch.full((2, 4), 0.125), atol=1e-6)
    if (~cont & model.net.out_mask.bool()).any():  # a categorical slot changes nothing
        jc, sc = map(int, (~cont & model.net.out_mask.bool()).nonzero()[0])
        before = model.change_error(raw_a, raw_b, a, b)
        raw_a[:, :, jc, sc] += 3.0
        assert torch.equal(model.change_error(raw_a, raw_b, a, b), before)


def test_pair_weight_trains_on_the_reruns_differences(bench, tmp_path, monkeypatch, capsys):
    data = make_synthetic_dataset(400, seed=5)
    data_path = str(data.save(tmp_path / "syn"))
    factual = data.subset(np.arange(40))
    r_obs = factual.obs.copy()
    r_obs[:, 0] += 0.5  # the agent's x intervened on every start; the next states are another run's
    r_next = factual.next_obs.copy()
    r_next[:, 0] += 0.3
    reruns = TransitionDataset.from_arrays(
        data.spec_dict, r_obs, factual.action, r_next, factual.deps, factual.episode
    )
    fp, rp = str(factual.save(tmp_path / "f")), str(reruns.save(tmp_path / "r"))
    common = ["--data", data_path, "--steps", "4", "--eval-at", "4", "--scores", "jacobian", "--extra-train", fp, rp]  # fmt: skip
    run(bench, monkeypatch, *common, "--out", str(tmp_path / "plain"))
    run(bench, monkeypatch, *common, "--out", str(tmp_path / "paired"), "--pair-weight", "2",
        "--pairs-per-batch", "3")  # fmt: skip
    meta = json.loads((tmp_path / "paired" / "budget.json").read_text())
    assert meta["paired_reruns"] == {"weight": 2.0, "per_batch": 3, "pairs": 40}
    assert "paired re-run error x 2 (3 of 40 pairs" in (tmp_path / "paired" / "budget.md").read_text()
    plain = EnsembleDynamics.load(tmp_path / "plain" / "elden.pt").state_dict()
    paired = EnsembleDynamics.load(tmp_path / "paired" / "elden.pt").state_dict()
    assert any(not torch.equal(plain[k], paired[k]) for k in plain)  # the term reached the weights

    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        run(bench, monkeypatch, "--data", data_path, "--out", str(tmp_path / "x"), "--pair-weight", "1")
    assert exc.value.code == 2
    assert "give --extra-train FACTUAL RERUNS (the re-runs last)" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        run(bench, monkeypatch, *common, "--out", str(tmp_path / "x"), "--pair-weight", "nan")
    assert "--pair-weight must be a finite number >= 0, got nan" in capsys.readouterr().err
    elsewhere = TransitionDataset.from_arrays(  # the same re-runs, of episodes the factual data lacks
        data.spec_dict, r_obs, factual.action, r_next, factual.deps, factual.episode + 1000
    )
    ep = str(elsewhere.save(tmp_path / "e"))
    with pytest.raises(SystemExit, match=r"no transition of .* is a re-run of one of"):
        run(bench, monkeypatch, "--data", data_path, "--out", str(tmp_path / "x"), "--steps", "1",
            "--eval-at", "1", "--extra-train", fp, ep, "--pair-weight", "1")  # fmt: skip


def test_melted_fit_scores_a_model_on_the_pot_shift_reruns_of_melted_butter(tmp_path, capsys):
    fit = load_script("melted_fit")
    out = tmp_path / "row.json"
    assert fit.main(["--model", "mlp", "--steps", "5", "--out", str(out)]) == 0
    row = json.loads(out.read_text())
    # the committed re-runs: 721 pot shifts of melted-butter states, the puddle following its pot
    assert row["pairs"] == 721 and row["train transitions"] > 10 * row["pairs"]
    assert row["true"] == pytest.approx(0.991, abs=0.001)
    assert np.isfinite(row["fitted"]) and np.isfinite(row["mse"])
    assert fit.main(["--model", "elden", "--steps", "2", "--width", "8", "--out", str(out)]) == 0
    row = json.loads(out.read_text())
    assert row["model"] == "elden" and row["pairs"] == 721 and np.isfinite(row["nll"])
    with pytest.raises(SystemExit) as exc:
        fit.main(["--model", "elden", "--steps", "0"])
    assert exc.value.code == 2 and "--steps must be >= 1, got 0" in capsys.readouterr().err
