"""Counterfactual labels (`labels="counterfactual"`): exact restores, determinism, and hand-built scenes
whose answer is known."""

import gymnasium as gym
import numpy as np
import pytest
from test_sim import LAYOUT, butter_in_pot, pot_on_burner, set_switch

import elden_kitchen  # noqa: F401
from elden_kitchen.cooking import KitchenState
from elden_kitchen.counterfactual import (
    ANGLE_SHIFTS,
    GRIPPER_SHIFTS,
    PROGRESS_SHIFTS,
    SHIFTS,
    TOLERANCES,
    CounterfactualLabeller,
    changed_children,
    intervention_sizes,
)
from elden_kitchen.dependencies import ACTION, F
from elden_kitchen.errors import ConfigError
from elden_kitchen.kitchen_skills import (
    DROP,
    GRASP,
    MOVE_TO_BUTTER,
    MOVE_TO_POT_HANDLE,
    MOVE_TO_STOVE,
    MOVE_TO_SWITCH,
    TOGGLE,
)


def _env(labels="counterfactual"):
    env = gym.make("elden_kitchen/Kitchen-v0", labels=labels).unwrapped
    env.reset(seed=0)
    env.sim.reset(layout=LAYOUT)
    env._last_obs = env._observe(fresh=True)
    return env


def _edges(m) -> set[str]:
    names = (*F, "action")
    return {f"{names[c]}<-{names[p]}" for c, p in zip(*np.nonzero(m))}


def _step(env, action):
    _, _, _, _, info = env.step(action)
    return _edges(info["local_dependencies"])


def test_labels_argument_is_validated_with_one_clear_error():
    with pytest.raises(
        ConfigError, match=r"labels must be 'rules'.*'counterfactual'.*or 'none'.*got 'counterfactuals'"
    ):
        gym.make("elden_kitchen/Kitchen-v0", labels="counterfactuals")
    with pytest.raises(ConfigError, match=r"KitchenLowLevel-v0 has rule labels \(labels='rules'\) or none"):
        gym.make("elden_kitchen/KitchenLowLevel-v0", labels="counterfactual")


def test_rules_stay_the_default_and_counterfactual_keeps_them_beside():
    env = gym.make("elden_kitchen/Kitchen-v0").unwrapped
    assert env.config.labels == "rules" and env._labeller is None
    env.reset(seed=0)
    _, _, _, _, info = env.step(DROP)
    assert "local_dependencies_rules" not in info
    cf = _env()
    _, _, _, _, info = cf.step(DROP)
    assert info["local_dependencies"].shape == info["local_dependencies_rules"].shape == (7, 8)


@pytest.mark.parametrize("actions", [(MOVE_TO_BUTTER, GRASP), (MOVE_TO_SWITCH, TOGGLE), (DROP,)])
def test_an_unintervened_rerun_reproduces_the_factual_next_state_bit_for_bit(actions):
    env = _env()
    lab: CounterfactualLabeller = env._labeller
    for a in actions:
        before, prev = env.sim.get_state(), env._last_obs
        obs, *_ = env.step(a)
        after = env.sim.get_state()
        raw = lab.rerun(before, a, None, prev)
        assert raw is not None
        assert env.sim.get_state() == after  # the whole simulation, not only the observation
        factual = env._observe()
        assert all(np.array_equal(raw[k], factual[k]) for k in factual)
        env.sim.set_state(after)


def test_counterfactual_labels_leave_the_trajectory_unchanged():
    """Labelling re-runs the skill many times; the env must continue exactly as without labels."""
    runs = []
    for labels in ("rules", "counterfactual"):
        env = gym.make("elden_kitchen/Kitchen-v0", labels=labels).unwrapped
        obs, _ = env.reset(seed=3)
        out = [obs]
        for a in (MOVE_TO_POT_HANDLE, GRASP, MOVE_TO_STOVE, DROP):
            obs, *_ = env.step(a)
            out.append(obs)
        runs.append(out)
    for a, b in zip(*runs):
        assert all(np.array_equal(a[k], b[k]) for k in a)


def test_the_reruns_are_the_transitions_the_labels_were_read_from():
    """info["counterfactual_reruns"]: one (intervened start, skill, next observation) per valid re-run;
    each label column is the OR of the changes its re-runs show against the factual next state."""
    env = _env()
    prev = env._last_obs
    n_interventions = len(env._labeller.interventions(env.sim.get_state(), MOVE_TO_BUTTER))
    obs, _, _, _, info = env.step(MOVE_TO_BUTTER)
    reruns, deps = info["counterfactual_reruns"], info["local_dependencies"]
    assert 0 < len(reruns) <= n_interventions
    slices = {
        f.name: {v.name: f.variable_slice(v.name) for v in f.variables} for f in env.factor_spec.factors
    }
    union = np.zeros_like(deps)
    tool_shifts = []
    for start, skill, nxt in reruns:
        assert set(start) == set(nxt) == set(obs)
        moved = [n for n in F if not np.array_equal(start[n], prev[n])]
        if skill == MOVE_TO_BUTTER:  # an intervention on one factor (the empty hand carries nothing)
            assert len(moved) == 1, moved
            parent = F[moved[0]]
            if moved == ["eef"]:
                tool_shifts.append(float(np.linalg.norm(start["eef"][:3] - prev["eef"][:3])))
                assert np.allclose(start["eef"][3:], prev["eef"][3:], atol=1e-6)  # orientation kept
        else:  # another skill from the factual state
            assert moved == []
            parent = ACTION
        union[:, parent] |= changed_children(slices, obs, nxt)
    np.fill_diagonal(union[:, : len(F)], False)
    assert np.allclose(sorted(tool_shifts), SHIFTS, atol=1e-3)  # the small and the large shift
    assert np.array_equal(union, deps)
    rules = gym.make("elden_kitchen/Kitchen-v0").unwrapped
    rules.reset(seed=0)
    assert "counterfactual_reruns" not in rules.step(DROP)[4]


def test_same_seed_same_labels():
    labels = []
    for _ in range(2):
        env = gym.make("elden_kitchen/Kitchen-v0", labels="counterfactual").unwrapped
        env.reset(seed=7)
        labels.append([env.step(a)[4]["local_dependencies"] for a in (MOVE_TO_BUTTER, GRASP)])
    assert all(np.array_equal(x, y) for x, y in zip(*labels))


def test_butter_on_the_counter_alone_depends_on_nothing_and_moves_nothing():
    env = _env()
    edges = _step(env, DROP)  # an empty-hand wait at home
    assert not {e for e in edges if e.startswith("butter<-") or e.endswith("<-butter")}
    # the hand's next pose depends on the skill (another one would move it), which a wait shows
    assert "eef<-action" in edges


def test_move_to_butter_depends_on_where_the_butter_is():
    edges = _step(_env(), MOVE_TO_BUTTER)
    assert {"eef<-butter", "eef<-action"} <= edges
    assert "butter<-eef" not in edges and "meatball<-eef" not in edges


def test_butter_in_the_pot_on_a_hot_burner_melts_by_the_heat_and_the_switch():
    env = _env()
    sim = env.sim
    pot_on_burner(sim)
    butter_in_pot(sim)
    set_switch(sim, 0.25)
    sim.cooking_state = KitchenState(switch_on=True, heat=0.9)
    sim.forward()
    env._last_obs = env._observe(fresh=True)
    _, _, _, _, info = env.step(DROP)  # wait while it melts
    edges = _edges(info["local_dependencies"])
    assert {"butter<-stove", "butter<-switch", "stove<-switch"} <= edges
    assert not {"butter<-meatball", "butter<-eef", "meatball<-butter", "pot<-butter"} & edges
    assert info["local_dependencies"][F["butter"], F["butter"]] == False  # noqa: E712 (no self edges)


def test_pot_carried_by_its_handle_follows_the_burner_and_the_grip():
    env = _env()
    for a in (MOVE_TO_POT_HANDLE, GRASP):
        env.step(a)
    assert env.skills.held() == "pot"
    edges = _step(env, MOVE_TO_STOVE)
    # where it goes (the burner), that it is held (opening the hand drops it), which skill
    assert {"pot<-stove", "pot<-gripper", "pot<-action", "eef<-stove", "eef<-action"} <= edges
    assert not {"pot<-butter", "pot<-meatball", "pot<-switch", "meatball<-pot"} & edges


def test_switch_pressed_turns_the_stove_on():
    env = _env()
    env.step(MOVE_TO_SWITCH)
    _, _, _, _, info = env.step(TOGGLE)
    assert env.sim.cooking_state.stove_on
    edges = _edges(info["local_dependencies"])
    assert {"stove<-switch", "stove<-action", "switch<-action", "switch<-eef"} <= edges
    assert not {"stove<-butter", "stove<-meatball", "switch<-pot", "switch<-meatball"} & edges


def _intervention(lab, before, action, name):
    return next(i for i in lab.interventions(before, action) if i.name == name and i.parent != ACTION)


def test_a_shift_into_another_body_is_rejected_and_the_next_direction_taken():
    env = _env()
    sim, lab = env.sim, env._labeller
    pot = sim.object_pose("pot")[0]
    # the butter against the pot's outer wall on the +x side: a +x pot shift would push into it
    sim.set_object_pose("butter", (pot[0] + 0.0985 + 0.005, pot[1], pot[2] + 0.0155))
    before = sim.get_state()
    lab._held = None
    iv = next(i for i in lab.interventions(before, DROP) if i.parent == F["pot"] and i.name == "pos large")
    assert iv.apply(lab)
    moved = sim.object_pose("pot")[0] - pot
    assert np.allclose(moved, (0.0, 0.04, 0.0))  # +x rejected, +y taken
    sim.set_state(before)


def test_the_hand_closing_on_what_it_holds_is_rejected_so_the_gripper_opens():
    env = _env()
    for a in (MOVE_TO_BUTTER, GRASP):
        env.step(a)
    assert env.skills.held() == "butter"
    sim, lab = env.sim, env._labeller
    before = sim.get_state()
    q = sim.ids.finger_qpos
    opening = float(sim.data.qpos[q].sum())
    lab._held = env.skills.held()
    for name, size in (("opening small", 0.005), ("opening large", 0.02)):
        sim.set_state(before)
        iv = next(i for i in lab.interventions(before, DROP) if i.name == name)
        assert iv.apply(lab)
        assert float(sim.data.qpos[q].sum()) == pytest.approx(opening + size)  # opened, not closed
    # and a shift of the held butter moves the hand with it
    sim.set_state(before)
    tcp = sim.data.site_xpos[sim.ids.tcp_site].copy()
    iv = next(i for i in lab.interventions(before, DROP) if i.parent == F["butter"] and i.name == "pos small")
    assert iv.apply(lab)
    assert np.linalg.norm(sim.data.site_xpos[sim.ids.tcp_site] - tcp) == pytest.approx(0.01, abs=1e-4)
    sim.set_state(before)


def test_tolerances_are_far_above_the_noise_of_an_unrelated_intervention():
    """The meatball shifted on the counter during a move to the butter: every other factor's next value
    moves by far less than the tolerance (here: not at all)."""
    env = _env()
    lab = env._labeller
    before, prev = env.sim.get_state(), env._last_obs
    env.step(MOVE_TO_BUTTER)
    factual = env._observe()
    after = env.sim.get_state()
    iv = next(i for i in lab.interventions(before, MOVE_TO_BUTTER) if i.parent == F["meatball"])
    lab._held = None
    cf = lab.rerun(before, MOVE_TO_BUTTER, iv, prev)
    env.sim.set_state(after)
    assert cf is not None
    for k in ("eef", "gripper", "butter", "pot"):
        assert np.abs(cf[k] - factual[k]).max() < 1e-3 * TOLERANCES["pos"]


@pytest.mark.parametrize("angle", [0.3, -0.3, 0.0])
def test_the_large_switch_shift_crosses_the_latch_band_even_from_the_hinge_limits(angle):
    env = _env()
    sim, lab = env.sim, env._labeller
    set_switch(sim, angle)  # TOGGLE leaves the rocker at a limit
    before = sim.get_state()
    iv = next(i for i in lab.interventions(before, DROP) if i.name == "angle large")
    assert iv.apply(lab)
    new, c = float(sim.data.qpos[sim.ids.switch_qpos]), sim.cooking
    assert new <= c.switch_off_angle if angle >= 0 else new >= c.switch_on_angle
    assert sim.cooking_state == before.cooking  # the latch follows during the skill, not at the write


def test_intervention_sizes_follow_the_labels_interventions_slot_by_slot():
    """What the labels shift, and by how much, per flat slot of Kitchen-v0's state (the sizes a model
    is asked with in `intervention_scores(slot_shifts=...)`)."""
    env = gym.make("elden_kitchen/Kitchen-v0")
    spec = env.unwrapped.factor_spec.to_dict()
    sizes = intervention_sizes(spec)
    flat = env.unwrapped.factor_spec.flat_size
    assert len(sizes) == flat
    at = {}
    k = 0
    for f in spec["factors"]:
        for v in f["variables"]:
            at[f"{f['name']}.{v['name']}"] = sizes[k : k + v["size"]]
            k += v["size"]
    for factor in ("eef", "butter", "meatball", "pot", "stove", "switch"):
        assert at[f"{factor}.pos"] == [SHIFTS, SHIFTS, ()]  # horizontal shifts only
    assert at["gripper.opening"] == [GRIPPER_SHIFTS]
    assert at["butter.melt"] == [PROGRESS_SHIFTS] and at["stove.heat"] == [PROGRESS_SHIFTS]
    assert at["switch.angle"] == [ANGLE_SHIFTS]
    for name in ("eef.quat", "butter.quat", "pot.quat", "meatball.cook", "meatball.status", "stove.on"):
        assert all(s == () for s in at[name]), name
    other = {
        "factors": [{"name": "car", "variables": [{"name": "wetness", "size": 1, "kind": "continuous"}]}]
    }
    with pytest.raises(ValueError, match=r"car\.wetness"):
        intervention_sizes(other)
    env.close()


def test_the_collector_keeps_the_reruns_as_an_unlabelled_dataset(tmp_path):
    from elden_kitchen.agent.collect import collect
    from elden_kitchen.agent.data import TransitionDataset
    from elden_kitchen.agent.errors import DatasetError

    out, reruns = tmp_path / "cf.npz", tmp_path / "cf.reruns.npz"
    data = collect(
        "elden_kitchen/Kitchen-v0", max_transitions=3, seed=2, progress=False, out=str(out),
        env_kwargs={"labels": "counterfactual"}, reruns_out=str(reruns),
    )  # fmt: skip
    r = TransitionDataset.load(reruns)
    assert 3 * 20 < len(r) <= 3 * 40  # about 30 valid re-runs per step
    assert not r.deps.any() and r.meta["labels"] == "none"
    assert set(r.episode) <= set(data.episode)
    # only the re-runs of another skill start exactly at a factual state (8 other skills per step);
    # every other one starts from an intervened copy of it
    same_start = (r.obs[:, None, :] == data.obs[None, :, :]).all(-1).any(1)
    assert same_start.sum() == 3 * 8  # the 8 other skills of each step
    with pytest.raises(DatasetError, match="labels='counterfactual'"):
        collect(
            "elden_kitchen/Kitchen-v0", max_transitions=1, progress=False, reruns_out=str(tmp_path / "x.npz")
        )
