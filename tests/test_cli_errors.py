"""The CLI battery: every subcommand fed its bad inputs answers with exactly one `error:` line (no
traceback), exit code 2, and writes nothing (the working folder, a tmp dir, is compared before/after).

Runs `elden_kitchen.cli.main` in-process: no subprocess per case, so the battery stays fast.
"""

import errno
import io
import os
from contextlib import contextmanager
from pathlib import Path

import pytest

from elden_kitchen.cli import COMMANDS, build_parser, main

BIG = str(2**31)

# (argv, a fragment the one error line must contain). Paths are relative to the tmp working folder,
# where `file.txt` (a file), `folder/` (a folder) and `ckpt/` (not a run) exist.
CASES = [
    (["demo", "--seed", "-1"], "--seed must be a whole number"),
    (["demo", "--seed", BIG], "--seed must be a whole number"),
    (["demo", "--seed", str(2**31 - 2), "--episodes", "3"], "episodes use seeds"),
    (["demo", "--episodes", "0"], "--episodes must be >= 1"),
    (["demo", "--seed", "abc"], "invalid int value"),
    (["render", "--seed", "-1"], "--seed"),
    (["render", "--out", "missing/scene.png"], "does not exist"),
    (["render", "--out", "folder"], "is a folder"),
    (["render", "--out", "file.txt/scene.png"], "is a file, not a folder"),
    (["render", "--settle", "nan"], "--settle must be a number in [0, 60]"),
    (["render", "--settle", "inf"], "--settle must be a number in [0, 60]"),
    (["render", "--settle", "-1"], "--settle"),
    (["render", "--width", "8"], "--width/--height"),
    (["train", "--seed", "-1"], "--seed"),
    (["train", "--seed", BIG], "--seed"),
    (["train", "--out", "file.txt"], "is a file, not a folder"),
    (["train", "--steps", "0"], "steps must be an integer >= 1"),
    (["train", "--lr", "nan"], "lr must be finite"),
    (["train", "--env", "nope/Nope-v0"], "unknown env"),
    (["train", "--method", "bogus"], "invalid choice"),
    (["train", "--n-steps", "1", "--batch-size", "1", "--n-envs", "1"], "must be >= 2"),
    (["quickstart", "--seed", "-3"], "--seed"),
    (["quickstart", "--out", "file.txt"], "is a file, not a folder"),
    (["quickstart", "--steps", "0"], "--steps must be >= 1"),
    (["record", "--seed", "-1"], "--seed"),
    (["record", "--out", "missing/ep.rrd"], "does not exist"),
    (["record", "--out", "folder"], "is a folder"),
    (["record", "--policy", "nothing-here"], "--policy must be"),
    (["evaluate", "ckpt"], "holds neither checkpoint.pt nor policy.zip"),
    (["evaluate", "file.txt"], "is neither a checkpoint (.pt) nor a policy (.zip)"),
    (["evaluate", "ckpt", "--out", "missing/result.json"], "does not exist"),
    (["evaluate", "ckpt", "--seed", "-1"], "--seed"),
    (["evaluate", "ckpt", "--episodes", "0"], "--episodes must be >= 1"),
    (["eval-detection"], "give exactly one of --env"),
    (["eval-detection", "--env", "synthetic", "--seed", "-1"], "--seed"),
    (["eval-detection", "--env", "synthetic", "--out", "file.txt"], "is a file, not a folder"),
    (["eval-detection", "--env", "synthetic", "--random-fraction", "2"], "--random-fraction"),
    (
        ["eval-detection", "--env", "synthetic", "--preset", "huge"],
        "'kitchen-cpu', 'grid-cpu', 'kitchen', 'grid'",
    ),
    (["eval-detection", "--data", "missing.npz", "--out", "folder"], "missing.npz"),
    (["sweep", "--methods", "none", "none"], "--methods lists none more than once"),
    (["sweep", "--seeds", "0", "0"], "--seeds lists 0 more than once"),
    (["sweep", "--seeds", "-1"], "--seeds must be a whole number"),
    (["sweep", "--methods", "bogus"], "unknown methods"),
    (["sweep", "--out", "file.txt"], "is a file, not a folder"),
    (["replay", "missing.rrd"], "no recording"),
    (["replay", "file.txt"], "cannot read"),
    (["replay", "file.txt", "--viewer", "always"], "--viewer always needs a display"),
    (["nonsense"], "unknown command"),
]


def _snapshot(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): (p.read_bytes() if p.is_file() else b"") for p in sorted(root.rglob("*"))
    }


def _run(argv, capsys) -> tuple[int, list[str]]:
    try:
        rc = main(argv)
    except SystemExit as e:  # argparse's own errors exit
        rc = e.code
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return rc, [ln for ln in err.splitlines() if ln.strip()]


def _one_error(lines: list[str], fragment: str) -> None:
    errors = [ln for ln in lines if "error:" in ln]
    assert len(errors) == 1, lines
    assert fragment in errors[0], errors[0]


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    for var in ("DISPLAY", "WAYLAND_DISPLAY"):  # headless, as the CLI's users run it
        monkeypatch.delenv(var, raising=False)
    (tmp_path / "file.txt").write_text("not a recording, not a folder")
    (tmp_path / "folder").mkdir()
    (tmp_path / "ckpt").mkdir()
    return tmp_path


@pytest.mark.parametrize("argv, fragment", CASES, ids=[" ".join(a) for a, _ in CASES])
def test_bad_input_is_one_error_line_exit_2_nothing_written(workdir, capsys, argv, fragment):
    before = _snapshot(workdir)
    rc, lines = _run(argv, capsys)
    assert rc == 2
    _one_error(lines, fragment)
    assert _snapshot(workdir) == before


def test_every_subcommand_is_in_the_battery():
    assert {a[0] for a, _ in CASES} >= set(COMMANDS)


def test_glfw_without_a_display_says_to_use_egl(workdir, capsys, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "glfw")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    rc, lines = _run(["render", "--out", "scene.png"], capsys)
    assert rc == 2
    _one_error(lines, "MUJOCO_GL=egl")
    assert not (workdir / "scene.png").exists()


def test_an_unreachable_sweep_address_is_one_line(workdir, capsys):
    pytest.importorskip("ray")
    rc, lines = _run(
        ["sweep", "--address", "127.0.0.1:1", "--out", "sw", "--env", "elden_kitchen/Thawing-v0"], capsys
    )
    assert rc == 2
    _one_error(lines, "cannot reach the Ray cluster at '127.0.0.1:1'")
    assert not (workdir / "sw").exists()


def test_a_closed_stdout_is_quiet(capsys, monkeypatch):
    class Closed(io.StringIO):
        def write(self, s):
            raise BrokenPipeError(errno.EPIPE, "Broken pipe")

    monkeypatch.setattr("sys.stdout", Closed())
    import elden_kitchen.commands.replay as replay

    monkeypatch.setattr(replay, "rerun_module", lambda purpose: None)
    monkeypatch.setattr(replay, "Rrd", lambda path: type("R", (), {"summary": lambda self: {"x": 1}})())
    rc = main(["replay", "x.rrd", "--json", "--viewer", "never"])
    assert rc == 141 and capsys.readouterr().err == ""


def test_disk_full_during_a_checkpoint_names_the_cause(workdir, capsys, monkeypatch):
    pytest.importorskip("stable_baselines3")
    import elden_kitchen.agent.explore.checkpoint as ckpt

    real = ckpt.atomic_open

    @contextmanager
    def full_disk(path, suffix=".tmp"):
        with real(path, suffix):

            class Full:
                def write(self, data):
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

            yield Full()

    monkeypatch.setattr(ckpt, "atomic_open", full_disk)
    tiny = ["train", "--env", "elden_kitchen/Thawing-v0", "--method", "none", "--n-envs", "1", "--n-steps", "16",
            "--batch-size", "16", "--n-epochs", "1", "--steps", "16", "--no-progress", "--out", "run"]  # fmt: skip
    rc, lines = _run(tiny, capsys)
    assert rc == 2
    _one_error(lines, "No space left on device")
    assert "the previous checkpoint is intact" in lines[-1]
    assert not (workdir / "run" / "checkpoint.pt").exists()
    assert not [p for p in (workdir / "run").iterdir() if p.name.startswith(".")]  # no temp file left


def test_help_texts_say_each_default_once(capsys):
    for name in COMMANDS:
        with pytest.raises(SystemExit):
            main([name, "--help"])
        text = capsys.readouterr().out
        flat = " ".join(text.split())
        for chunk in flat.split("--")[1:]:
            assert chunk.count("(default") <= 1, chunk
    build_parser()
