import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest


@pytest.fixture(autouse=True)
def _run_in_tmp(tmp_path, monkeypatch):
    """MuJoCo writes MUJOCO_LOG.TXT into the current folder on warnings: keep it out of the repo."""
    monkeypatch.chdir(tmp_path)
