"""Headless RGB frames of the scene from its named cameras (MUJOCO_GL=egl, set on package import)."""

from __future__ import annotations

import os

import mujoco
import numpy as np

from ..errors import ConfigError
from ..scene import CAMERAS, resolve


def check_gl_backend() -> None:
    """ConfigError when MUJOCO_GL asks for a windowing backend and there is no display (MuJoCo would
    fail deep in mjr_makeContext with a message about OpenGL platform libraries)."""
    gl = os.environ.get("MUJOCO_GL", "")
    if gl.lower() in ("glfw", "") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise ConfigError(
            f"MUJOCO_GL={gl or '(unset)'} renders through a window and there is no display (DISPLAY is "
            "unset); render headless with MUJOCO_GL=egl (or MUJOCO_GL=osmesa without a GPU)"
        )


class FrameRenderer:
    """A reusable offscreen renderer. Close it (or use `with`) to free the GL context."""

    def __init__(self, model: mujoco.MjModel, height: int = 480, width: int = 640):
        if height > model.vis.global_.offheight or width > model.vis.global_.offwidth:
            raise ConfigError(
                f"frame {width}x{height} exceeds the model's offscreen buffer "
                f"{model.vis.global_.offwidth}x{model.vis.global_.offheight}; ask for a smaller frame"
            )
        check_gl_backend()
        self.model = model
        self._renderer = mujoco.Renderer(model, height=height, width=width)

    def render(self, data: mujoco.MjData, camera: str = "overview") -> np.ndarray:
        """(height, width, 3) uint8 frame from a named camera (see scene.CAMERAS)."""
        cam = resolve(self.model, "camera", camera)
        self._renderer.update_scene(data, camera=cam)
        return self._renderer.render().copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None  # type: ignore[assignment]

    def __enter__(self) -> FrameRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_png(path: str, rgb: np.ndarray) -> None:
    """Write an (H, W, 3) uint8 frame as PNG with the standard library only (zlib)."""
    import struct
    import zlib

    rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[y].tobytes() for y in range(h))

    def chunk(tag: bytes, body: bytes) -> bytes:
        return (
            struct.pack(">I", len(body)) + tag + body + struct.pack(">I", zlib.crc32(tag + body) & 0xFFFFFFFF)
        )

    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b"")
    with open(path, "wb") as f:
        f.write(png)


__all__ = ["CAMERAS", "FrameRenderer", "write_png"]
