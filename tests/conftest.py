import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest


@pytest.fixture(autouse=True)
def _run_in_tmp(tmp_path, monkeypatch):
    """MuJoCo writes MUJOCO_LOG.TXT into the current folder on warnings: keep it out of the repo."""
    monkeypatch.chdir(tmp_path)


@pytest.fixture
def one_torch_thread():
    """torch on one thread for the test (fastest for these small matrices on a busy 2-core
    machine), restored afterwards; modules opt in with `pytestmark = pytest.mark.usefixtures(...)`."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
