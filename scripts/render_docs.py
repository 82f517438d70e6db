"""Regenerate the figures under docs/: `python scripts/render_docs.py` (headless, a few seconds).

- docs/overview.png: a randomized layout (seed 1) from the overview camera;
- docs/hot_stove.png: the stove switched on with the pot on it, the butter melted into a puddle and
  the meatball cooked in it (objects placed by direct state setting, then real simulated time).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import elden_kitchen  # noqa: F401  (headless GL before mujoco)
from elden_kitchen.sim import KitchenSim
from elden_kitchen.viz.render import FrameRenderer, write_png

DOCS = Path(__file__).resolve().parents[1] / "docs"


def hot_stove(sim: KitchenSim) -> None:
    sim.reset(0)
    ids, g = sim.ids, sim.geometry
    b = sim.data.site_xpos[ids.burner_site].copy()
    sim.set_object_pose("pot", (b[0], b[1], b[2] + 0.0005), (np.cos(0.3), 0, 0, np.sin(0.3)))
    far, right = np.array([-0.81, 0.58]), np.array([0.58, 0.815])  # in the camera's view
    p = 0.036 * far - 0.012 * right
    sim.set_object_pose(
        "butter", (b[0] + p[0], b[1] + p[1], b[2] + g.floor_z + 0.0155), (np.cos(0.2), 0, 0, np.sin(0.2))
    )
    sim.step(100)
    sim.data.qpos[ids.switch_qpos] = 0.3  # switch on
    sim.forward()
    while not sim.cooking_state.butter_melted:
        sim.step(10)
    p = 0.015 * far + 0.035 * right
    sim.set_object_pose("meatball", (b[0] + p[0], b[1] + p[1], b[2] + g.floor_z + 0.021))
    while not sim.cooking_state.meatball_cooked:
        sim.step(10)
    sim.step(250)


def main() -> None:
    sim = KitchenSim()
    with FrameRenderer(sim.model, 360, 480) as r:
        sim.reset(1)
        write_png(str(DOCS / "overview.png"), r.render(sim.data, "overview"))
        hot_stove(sim)
        write_png(str(DOCS / "hot_stove.png"), r.render(sim.data, "stove/stove_close"))
    print(f"wrote {DOCS / 'overview.png'} and {DOCS / 'hot_stove.png'}")


if __name__ == "__main__":
    main()
