"""The entity table: one row says what an object is, and every layer picks it up from there.

A toy passive object (a small box) added as one row plus its asset file is composed into the model,
laid out on the counter with the others, observed as its own factor and tracked by the ground truth.
"""

import dataclasses

import numpy as np
import pytest

from elden_kitchen.dependencies import DependencyTracker
from elden_kitchen.entities import (
    ENTITIES,
    FACTORS,
    FREE_OBJECTS,
    GRASPABLE,
    Entity,
    check_entities,
    entity,
    pos_variable,
    quat_variable,
)
from elden_kitchen.errors import ConfigError, InvalidNameError
from elden_kitchen.layout import check_layout
from elden_kitchen.observation import kitchen_factor_spec, observe
from elden_kitchen.scene import COUNTER_TOP_Z, build_scene, resolve
from elden_kitchen.sim import KitchenSim

CRATE_XML = """<mujoco model="crate">
  <worldbody>
    <body name="crate">
      <geom name="box" type="box" size="0.02 0.02 0.02" mass="0.05" friction="0.8 0.005 0.0001"/>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    path = tmp_path_factory.mktemp("assets") / "crate.xml"
    path.write_text(CRATE_XML)
    crate = Entity(
        "crate",
        str(path),
        "free",
        spawn=(0.4, 0.6, 0.05),
        footprint=((0.0, 0.0, 0.03),),
        rest_z=0.02,
        variables=(pos_variable(), quat_variable()),
        factor_order=len(ENTITIES),
        yaw="inline",
    )
    table = (*ENTITIES, crate)
    scene = build_scene(table)
    sim = KitchenSim(scene)
    sim.reset(seed=4)
    return table, scene, sim


def test_the_kitchen_table_gives_the_published_factors_and_objects():
    assert FACTORS == ("eef", "gripper", "butter", "meatball", "pot", "stove", "switch")
    assert FREE_OBJECTS == ("pot", "butter", "meatball")
    assert GRASPABLE == ("butter", "meatball", "pot")
    spec = kitchen_factor_spec(n_actions=9)
    for e in ENTITIES:
        assert spec.factor(e.name).variables == e.variables


def test_the_table_is_checked_and_names_are_listed():
    with pytest.raises(ConfigError, match=r"factor_order values must be 0\.\.4"):
        check_entities((*ENTITIES[:-1], dataclasses.replace(ENTITIES[-1], factor_order=7)))
    with pytest.raises(ConfigError, match="unique"):
        check_entities((*ENTITIES, ENTITIES[0]))
    with pytest.raises(InvalidNameError, match="valid entitys: butter, meatball, pot, stove, switch"):
        entity("kettle")
    with pytest.raises(ConfigError, match="first variable must be 'pos'"):
        dataclasses.replace(ENTITIES[0], variables=ENTITIES[0].variables[1:])


def test_a_toy_object_is_composed(toy):
    table, scene, _ = toy
    m = scene.model
    ids = scene.ids.entity("crate")
    assert ids.body == resolve(m, "body", "crate/") and ids.qpos >= 0 and ids.dof >= 0
    assert ids.geoms == (resolve(m, "geom", "crate/box"),)
    # The kitchen's own elements keep their ids: the toy row is composed after them.
    kitchen = build_scene()
    for e in kitchen.ids.entities:
        assert scene.ids.entity(e.name) == e


def test_a_toy_object_is_laid_out_on_the_counter(toy):
    table, scene, sim = toy
    layout = sim.layout
    assert layout is not None and check_layout(layout, entities=table) == []
    x, y = layout.xy("crate")
    pos, _ = sim.object_pose("crate")
    np.testing.assert_allclose(pos[:2], (x, y), atol=2e-3)
    assert abs(pos[2] - (COUNTER_TOP_Z + 0.02)) < 2e-3  # resting on the counter after the settling
    # Seeded: the same seed lays it out the same way, another seed elsewhere.
    other = KitchenSim(scene)
    other.reset(seed=4)
    assert other.layout == layout
    other.reset(seed=5)
    assert other.layout.xy("crate") != (x, y)


def test_a_toy_object_is_observed_as_its_own_factor(toy):
    table, scene, sim = toy
    spec = kitchen_factor_spec(n_actions=9, entities=table)
    assert spec.names[-1] == "crate" and spec.factor("crate").size == 7
    obs = observe(sim)
    assert list(obs) == list(spec.names)
    pos, quat = sim.object_pose("crate")
    np.testing.assert_allclose(obs["crate"][:3], pos, atol=1e-6)
    np.testing.assert_allclose(np.abs(obs["crate"][3:]), np.abs(quat), atol=1e-6)
    assert spec.observation_space().contains(obs)


def test_a_toy_object_is_tracked_by_the_ground_truth(toy):
    table, scene, _ = toy
    sim = KitchenSim(scene)
    sim.reset(seed=4)
    tracker = DependencyTracker(sim)
    assert tracker.factors[-1] == "crate"
    # Push the crate with the butter: set it 5 mm into the butter's side and let the contact part them.
    b, _ = sim.object_pose("butter")
    sim.set_object_pose("crate", (b[0] + 0.03, b[1], COUNTER_TOP_Z + 0.0201))
    tracker.begin()
    for _ in range(10):
        sim.step(5)
        tracker.observe()
    deps = tracker.matrix()
    f = {n: i for i, n in enumerate(tracker.factors)}
    assert deps.shape == (8, 9)
    assert deps[f["crate"], f["butter"]], "the butter pushed the crate"
    assert not deps[f["crate"], f["stove"]] and not deps[f["crate"], -1]
