"""`elden-kitchen render`: render a randomized kitchen layout to PNG and print its summary."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..errors import ConfigError
from .checks import check_finite, check_output_file, check_seed


@dataclass(frozen=True)
class Config:
    seed: int = field(default=0, metadata={"help": "layout seed"})
    out: str = field(default="scene.png", metadata={"help": "output PNG path"})
    camera: str = field(
        default="overview", metadata={"help": "camera name (overview, front, stove/stove_close)"}
    )
    width: int = field(default=640, metadata={"help": "frame width [px]"})
    height: int = field(default=480, metadata={"help": "frame height [px]"})
    settle: float = field(
        default=0.5, metadata={"help": "simulated seconds to let the scene settle first [s]"}
    )

    def __post_init__(self) -> None:
        if self.width < 16 or self.height < 16:
            raise ConfigError(f"--width/--height must be >= 16, got {self.width}x{self.height}")
        check_finite(self.settle, "--settle", 0.0, 60.0, " s")
        check_seed(self.seed)
        check_output_file(self.out)


def run(cfg: Config) -> int:
    import mujoco

    from ..viz.render import check_gl_backend

    check_gl_backend()  # before the scene is built: a bad backend costs nothing

    from ..layout import apply_layout, sample_layout
    from ..scene import build_scene
    from ..viz.render import FrameRenderer, write_png

    scene = build_scene()
    m, d = scene.model, scene.make_data()
    layout = sample_layout(cfg.seed)
    apply_layout(m, d, scene.ids, layout)
    for _ in range(round(cfg.settle / m.opt.timestep)):
        mujoco.mj_step(m, d)
    with FrameRenderer(m, cfg.height, cfg.width) as r:
        write_png(cfg.out, r.render(d, cfg.camera))
    print(f"kitchen scene, seed {cfg.seed}: nq={m.nq} nv={m.nv} nu={m.nu} bodies={m.nbody} geoms={m.ngeom}")
    print(f"  timestep {m.opt.timestep * 1e3:.1f} ms, integrator implicitfast, elliptic cones")
    for name in ("stove", "switch", "pot", "butter", "meatball"):
        x, y = getattr(layout, name)
        extra = f" yaw {layout.pot_yaw:+.2f} rad" if name == "pot" else ""
        print(f"  {name:9s} at x={x:.3f} y={y:+.3f} m{extra}")
    print(f"wrote {cfg.out} ({cfg.width}x{cfg.height}, camera {cfg.camera})")
    return 0
