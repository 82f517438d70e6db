"""Headless frames: not blank, different per camera; the render command writes a PNG."""

import numpy as np
import pytest

from elden_kitchen.cli import main
from elden_kitchen.errors import ConfigError, InvalidNameError
from elden_kitchen.layout import apply_layout, sample_layout
from elden_kitchen.render import FrameRenderer
from elden_kitchen.scene import build_scene


@pytest.fixture(scope="module")
def frames():
    scene = build_scene()
    d = scene.make_data()
    apply_layout(scene.model, d, scene.ids, sample_layout(0))
    with FrameRenderer(scene.model, 120, 160) as r:
        return {c: r.render(d, c) for c in ("overview", "stove/stove_close")}


def test_frames_are_not_blank_and_differ_between_cameras(frames):
    for rgb in frames.values():
        assert rgb.shape == (120, 160, 3) and rgb.dtype == np.uint8
        assert rgb.std() > 10, "frame looks blank"
    diff = np.abs(frames["overview"].astype(int) - frames["stove/stove_close"].astype(int)).mean()
    assert diff > 10


def test_unknown_camera_and_oversized_frame_are_clear_errors():
    scene = build_scene()
    with pytest.raises(ConfigError, match="offscreen buffer"):
        FrameRenderer(scene.model, 5000, 5000)
    with FrameRenderer(scene.model, 32, 32) as r, pytest.raises(InvalidNameError, match="overview"):
        r.render(scene.make_data(), "top")


def test_render_command_writes_png(tmp_path, capsys):
    out = tmp_path / "scene.png"
    assert main(["render", "--seed", "2", "--out", str(out), "--width", "96", "--height", "72"]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "pot" in capsys.readouterr().out
    assert main(["render", "--width", "4"]) == 2  # a clear error, not a traceback
