"""Loading run files runs no code from them: crafted checkpoints, PPO zips and env pickles are refused.

Each payload, if executed, creates a file; the tests assert the refusal and that the file never appears.
Also: run files follow the umask, summary.json is strict JSON, version-1 checkpoints name their version.
"""

import base64
import json
import math
import os
import pickle
import stat
import zipfile
from pathlib import Path

import cloudpickle
import pytest
import torch

from elden_kitchen.agent.atomic import atomic_write_text, strict_json
from elden_kitchen.agent.errors import AgentConfigError
from elden_kitchen.agent.explore.checkpoint import FORMAT, load_checkpoint
from elden_kitchen.agent.explore.runlog import CsvLog
from elden_kitchen.agent.safe_pickle import UnsafePickleError, loads
from elden_kitchen.cli import main

pytestmark = pytest.mark.usefixtures("one_torch_thread")

TINY = [
    "--env", "elden_kitchen/Thawing-v0", "--method", "none", "--n-envs", "2", "--n-steps", "16",
    "--batch-size", "16", "--n-epochs", "1", "--steps", "32", "--no-progress",
]  # fmt: skip


class _Touch:
    """Unpickling this runs Path(target).touch(): the proof that code ran."""

    def __init__(self, target: Path):
        self.target = target

    def __reduce__(self):
        return (Path.touch, (Path(self.target),))


class _NewCsv:
    """A trusted class's constructor with a side effect (CsvLog creates its file)."""

    def __init__(self, target: Path):
        self.target = target

    def __reduce__(self):
        return (CsvLog, (str(self.target),))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("sec") / "run"
    assert main(["train", "--out", str(out), *TINY]) == 0
    return out


def _rewrite(src: Path, dst: Path, **changes) -> Path:
    payload = load_checkpoint(src)
    payload.update(changes)
    dst.mkdir(parents=True, exist_ok=True)
    torch.save(payload, dst / "checkpoint.pt")
    for name in ("config.json", "progress.csv"):
        (dst / name).write_bytes((src / name).read_bytes())
    return dst


def test_a_crafted_top_level_object_is_refused_and_not_run(tmp_path, capsys):
    evidence = tmp_path / "pwned"
    d = tmp_path / "run"
    d.mkdir()
    torch.save({"format": FORMAT, "version": 2, "x": _Touch(evidence)}, d / "checkpoint.pt")
    with pytest.raises(AgentConfigError, match="refused"):
        load_checkpoint(d)
    assert main(["evaluate", str(d), "--episodes", "1"]) == 2
    assert not evidence.exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "error:" in err[0] and "refused" in err[0]


def test_a_crafted_env_pickle_in_a_real_checkpoint_does_not_run_on_resume(run_dir, tmp_path, capsys):
    for i, payload in enumerate((_Touch(tmp_path / "pwned0"), _NewCsv(tmp_path / "pwned1"))):
        d = _rewrite(run_dir, tmp_path / f"run{i}", envs=pickle.dumps(payload))
        assert main(["train", "--out", str(d), *TINY, "--steps", "64", "--resume"]) == 2
        assert "refused to" in capsys.readouterr().err
    assert not (tmp_path / "pwned0").exists() and not (tmp_path / "pwned1").exists()


def test_a_crafted_ppo_zip_entry_is_never_unpickled(run_dir, tmp_path, capsys):
    evidence = tmp_path / "pwned"
    ckpt = load_checkpoint(run_dir)
    src = zipfile.ZipFile(__import__("io").BytesIO(ckpt["ppo"]))
    data = json.loads(src.read("data"))
    evil = base64.b64encode(cloudpickle.dumps(_Touch(evidence))).decode()
    data["observation_space"][":serialized:"] = evil
    buf = __import__("io").BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name in src.namelist():
            z.writestr(name, json.dumps(data) if name == "data" else src.read(name))
    d = _rewrite(run_dir, tmp_path / "run", ppo=buf.getvalue())
    assert main(["evaluate", str(d), "--episodes", "1", "--json"]) == 0  # the entry is replaced, not read
    assert not evidence.exists()
    data["some_new_entry"] = {":type:": "x", ":serialized:": evil}
    buf = __import__("io").BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name in src.namelist():
            z.writestr(name, json.dumps(data) if name == "data" else src.read(name))
    d = _rewrite(run_dir, tmp_path / "run2", ppo=buf.getvalue())
    capsys.readouterr()
    assert main(["evaluate", str(d), "--episodes", "1"]) == 2
    assert "some_new_entry" in capsys.readouterr().err and not evidence.exists()


class _Opaque:  # what version 1 held: pickled Python objects
    pass


def test_a_version_1_checkpoint_fails_naming_its_version(tmp_path):
    for i, extra in enumerate(({"envs": b"x"}, {"obj": _Opaque()})):
        d = tmp_path / f"v1-{i}"
        d.mkdir()
        torch.save({"format": FORMAT, "version": 1, **extra}, d / "checkpoint.pt")
        with pytest.raises(AgentConfigError, match="format version 1"):
            load_checkpoint(d)


def test_resume_from_a_real_checkpoint_still_restores_the_envs(run_dir, tmp_path):
    payload = load_checkpoint(run_dir)
    envs = loads(payload["envs"], trusted=("elden_kitchen",))
    assert type(envs[0].unwrapped).__name__ == "ThawingEnv" and len(envs) == 2


@pytest.mark.parametrize(
    "data",
    [
        pickle.dumps(_Touch(Path("unused"))),
        b"cos\nsystem\n(S'true'\ntR.",  # protocol 0 os.system
        pickle.dumps(_NewCsv(Path("unused"))),
    ],
    ids=["path-touch", "os-system", "trusted-constructor"],
)
def test_safe_pickle_refuses_calls(data):
    with pytest.raises(UnsafePickleError):
        loads(data, trusted=("elden_kitchen",))
    assert not Path("unused").exists()


def test_safe_pickle_loads_plain_data():
    import numpy as np

    value = {"a": np.arange(3), "b": (1, 2.5, "x"), "c": {3, 4}, "g": np.random.default_rng(1)}
    out = loads(pickle.dumps(value, protocol=5))
    assert out["a"].tolist() == [0, 1, 2] and out["c"] == {3, 4}
    assert out["g"].integers(1000) == np.random.default_rng(1).integers(1000)


def test_run_files_follow_the_umask(run_dir, tmp_path):
    old = os.umask(0o022)
    try:
        p = atomic_write_text(tmp_path / "x.txt", "hi")
    finally:
        os.umask(old)
    assert stat.S_IMODE(p.stat().st_mode) == 0o644
    # the run written by the fixture: every file as policy.zip (written with a plain open)
    want = stat.S_IMODE((run_dir / "policy.zip").stat().st_mode)
    for name in ("checkpoint.pt", "config.json", "progress.csv", "summary.json", "curves.png"):
        assert stat.S_IMODE((run_dir / name).stat().st_mode) == want, name


def test_summary_json_is_strict_json(run_dir):
    def strict(text):
        return json.loads(text, parse_constant=lambda c: pytest.fail(f"bare {c} in JSON"))

    summary = strict((run_dir / "summary.json").read_text())
    assert summary["final"]["dyn_loss"] is None  # method none: no dynamics loss, NaN in the CSV
    assert strict(strict_json({"x": math.nan, "y": [math.inf, 1.0]})) == {"x": None, "y": [None, 1.0]}
