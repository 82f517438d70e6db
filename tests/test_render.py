"""Headless frames: not blank, different per camera; the render command writes a PNG."""

import numpy as np
import pytest

from elden_kitchen.cli import main
from elden_kitchen.errors import ConfigError, InvalidNameError
from elden_kitchen.layout import apply_layout, sample_layout
from elden_kitchen.scene import build_scene
from elden_kitchen.viz.render import FrameRenderer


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


def _project(model, data, camera: str, points: np.ndarray, height: int, width: int) -> np.ndarray:
    """(n, 2) pixel (column, row) of world points in a MuJoCo camera's frame of height x width
    (fovy is the vertical field of view; the camera looks along its -z axis, y up)."""
    import mujoco

    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    q = (points - data.cam_xpos[cam]) @ data.cam_xmat[cam].reshape(3, 3)  # (n, 3) camera frame
    assert np.all(q[:, 2] < 0), "a point lies behind the camera"
    f = (height / 2) / np.tan(np.radians(model.cam_fovy[cam]) / 2)
    return np.stack([width / 2 + f * q[:, 0] / -q[:, 2], height / 2 - f * q[:, 1] / -q[:, 2]], axis=1)


def _geom_box_corners(model, data, geoms) -> np.ndarray:
    """(8 n, 3) world corners of the geoms' bounding boxes."""
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    out = []
    for g in geoms:
        c, h = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
        out.append(data.geom_xpos[g] + (c + signs * h) @ data.geom_xmat[g].reshape(3, 3).T)
    return np.concatenate(out)


@pytest.mark.parametrize("camera", ["overview", "front"])
def test_cameras_frame_the_arm_at_home_and_the_counter(camera):
    """The whole arm at its home pose (base, links, hand, fingers) and the counter top's corners
    project inside the frame, at the docs' and the env's 4:3 aspect, so no gripper floats cut off."""
    import mujoco

    scene = build_scene()
    m = scene.model
    d = scene.make_data()
    mujoco.mj_resetDataKeyframe(m, d, m.key("panda/home").id)
    mujoco.mj_forward(m, d)
    arm = [g for g in range(m.ngeom) if m.body(int(m.geom_bodyid[g])).name.startswith("panda/")]
    arm = [g for g in arm if m.geom_group[g] < 3]  # drawn geoms
    named = {m.body(int(m.geom_bodyid[g])).name for g in arm}
    assert {"panda/link0", "panda/hand", "panda/left_finger", "panda/right_finger"} <= named
    top = m.geom("counter_top").id
    corners = d.geom_xpos[top] + np.array([[x, y, 1] for x in (-1, 1) for y in (-1, 1)]) * m.geom_size[top]
    for height, width in ((360, 480), (240, 320)):
        for what, pts in (("arm", _geom_box_corners(m, d, arm)), ("counter top", corners)):
            uv = _project(m, d, camera, pts, height, width)
            inside = (uv[:, 0] >= 0) & (uv[:, 0] < width) & (uv[:, 1] >= 0) & (uv[:, 1] < height)
            assert inside.all(), f"{camera}: {what} leaves the {width}x{height} frame at {uv[~inside][:3]}"
