"""The viz sub-package: its modules keep their old import paths, and the kitchen's timelines use the
scene's own palette."""

import importlib

import numpy as np
import pytest

from elden_kitchen import appearance
from elden_kitchen.viz import kitchen


@pytest.mark.parametrize("name", ["recording", "dependency_views", "rrd", "render"])
def test_the_old_import_paths_are_the_viz_modules(name):
    old = importlib.import_module(f"elden_kitchen.{name}")
    assert old is importlib.import_module(f"elden_kitchen.viz.{name}")


def test_the_kitchen_timelines_are_drawn_in_the_scenes_colours():
    values, colors = kitchen.STATES["meatball"]
    assert values == ("raw", "cooked", "overcooked")
    np.testing.assert_allclose(colors[0][:3], appearance.MEATBALL_RAW[:3])
    np.testing.assert_allclose(colors[2][:3], appearance.MEATBALL_CHARRED[:3])
    _, stove = kitchen.STATES["stove"]
    np.testing.assert_allclose(stove[1][:3], appearance.BURNER_HOT[:3])
    assert all(c[3] == 1.0 for _, cs in kitchen.STATES.values() for c in cs)  # opaque bands
