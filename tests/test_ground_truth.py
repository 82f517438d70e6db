"""Ground-truth local dependencies checked by counterfactual re-simulation.

For sampled transitions (scripted and random skills): restore the pre-step state, shift one free object
(butter, meatball or pot) a few centimetres on the counter where that is physically valid (resting
on the counter, not held, touching nothing else), re-run the same skill, and compare every other
factor's next value with the factual one. A claimed non-parent must leave the child unchanged (within
a tolerance); a claimed parent should change it on most samples.
"""

import gymnasium as gym
import numpy as np
import pytest

import elden_kitchen  # noqa: F401
from elden_kitchen.entities import GRASPABLE, entity
from elden_kitchen.scene import COUNTER_TOP_Z

MOVABLE = GRASPABLE
REST_Z = {name: entity(name).rest_z for name in MOVABLE}
SHIFT = 0.04  # [m]


def _changed(spec, child, a, b) -> bool:
    """Whether factor `child` differs between two observations beyond per-variable tolerances."""
    f = spec.factor(child)
    for v in f.variables:
        x, y = a[child][f.variable_slice(v.name)], b[child][f.variable_slice(v.name)]
        tol = {"m": 4e-3, "rad": 0.02, "class": 0.5}.get(v.unit, 0.01)
        if v.name == "quat":
            d = 1 - abs(float(np.dot(x, y)))
            if d > 1e-3:
                return True
        elif np.abs(x - y).max() > tol:
            return True
    return False


def _valid_shift(env, name, rng):
    """Shift `name` by SHIFT in a random direction if it rests alone on the counter; else None."""
    sim = env.sim
    if env.skills.held() == name:
        return None
    pos, quat = sim.object_pose(name)
    if abs(pos[2] - (COUNTER_TOP_Z + REST_Z[name])) > 3e-3:
        return None  # in the pot, on the stove or in the air
    m, d = sim.model, sim.data
    body = {"butter": sim.ids.butter_body, "meatball": sim.ids.meatball_body, "pot": sim.ids.pot_body}[name]
    for _ in range(4):
        ang = rng.uniform(0, 2 * np.pi)
        new = pos + SHIFT * np.array([np.cos(ang), np.sin(ang), 0.0])
        sim.set_object_pose(name, new, quat)
        ok = True
        counter = set(sim.ids.counter_geoms)
        for c in d.contact[: d.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            b1, b2 = int(m.body_rootid[m.geom_bodyid[g1]]), int(m.body_rootid[m.geom_bodyid[g2]])
            if body in (b1, b2) and not ({g1, g2} & counter):
                ok = False  # touching something other than the counter
        if ok:
            return new
    return None


def _agreement(n_transitions, seed=0):
    env = gym.make("elden_kitchen/Kitchen-v0").unwrapped
    spec = env.factor_spec
    names = spec.names
    rng = np.random.default_rng(seed)
    policy = env.make_scripted_policy()
    stats = {"nonparent": [0, 0], "parent": [0, 0]}
    misses: list[tuple] = []
    done = 0
    episode = 0
    while done < n_transitions:
        obs, _ = env.reset(seed=seed + episode)
        policy.reset()
        episode += 1
        for _ in range(40):
            action = policy(obs) if rng.random() > 0.3 else int(rng.integers(9))
            before = env.sim.get_state()
            last_obs = {k: v.copy() for k, v in obs.items()}
            obs, _, term, trunc, info = env.step(action)
            labels = info["local_dependencies"]
            after = env.sim.get_state()
            factual = obs
            for p in MOVABLE:
                env.sim.set_state(before)
                env._last_obs = last_obs
                if _valid_shift(env, p, rng) is None:
                    continue
                cf, *_ = env.step(action)
                for c in names:
                    if c == p:
                        continue
                    kind = "parent" if labels[names.index(c), names.index(p)] else "nonparent"
                    changed = _changed(spec, c, factual, cf)
                    agree = changed if kind == "parent" else not changed
                    stats[kind][0] += int(agree)
                    stats[kind][1] += 1
                    if not agree:
                        misses.append((env.skill_names[action], c, p, kind))
            env.sim.set_state(after)
            env._last_obs = obs
            done += 1
            if term or trunc or done >= n_transitions:
                break
    rates = {k: (a / n if n else float("nan"), n) for k, (a, n) in stats.items()}
    return rates, misses


def test_labels_agree_with_counterfactual_resimulation():
    rates, misses = _agreement(40)
    (np_rate, np_n), (p_rate, p_n) = rates["nonparent"], rates["parent"]
    assert np_n > 50 and np_rate >= 0.95, (rates, misses[:20])
    if p_n >= 5:
        assert p_rate >= 0.5, (rates, misses[:20])


@pytest.mark.slow
def test_labels_agree_with_counterfactual_resimulation_200():
    rates, misses = _agreement(200, seed=100)
    print("counterfactual agreement:", rates)
    assert rates["nonparent"][0] >= 0.95, (rates, misses[:30])
    assert rates["parent"][0] >= 0.5, (rates, misses[:30])


def test_restoring_a_snapshot_repeats_the_skill_exactly():
    env = gym.make("elden_kitchen/Kitchen-v0").unwrapped
    obs, _ = env.reset(seed=5)
    s = env.sim.get_state()
    a, *_ = env.step(0)
    env.sim.set_state(s)
    env._last_obs = obs
    b, *_ = env.step(0)
    assert all(np.array_equal(a[k], b[k]) for k in a)


def _toggle_on_layout(labels: str = "rules"):
    """Kitchen-v0 on test_sim's LAYOUT after MOVE_TO_SWITCH and TOGGLE: (env, move info, toggle info)."""
    from test_sim import LAYOUT

    from elden_kitchen.kitchen_skills import MOVE_TO_SWITCH, TOGGLE

    env = gym.make("elden_kitchen/Kitchen-v0", labels=labels).unwrapped
    env.reset(seed=0)
    env.sim.reset(layout=LAYOUT)
    env._last_obs = env._observe(fresh=True)
    move = env.step(MOVE_TO_SWITCH)[4]
    toggle = env.step(TOGGLE)[4]
    return env, move, toggle


def test_the_latch_picks_the_press_end_and_a_grasp_is_the_grippers():
    """Rule fixes found by the counterfactual labels (docs/results/label_agreement.md): the latch
    (stove.on) picks the end of the rocker the hand goes to and presses, so move_to_switch and toggle
    read the stove; a grasp squeezes along the fingers' slide axis, so both gripper edges stay."""
    from elden_kitchen.dependencies import F
    from elden_kitchen.kitchen_skills import GRASP, MOVE_TO_BUTTER

    env, move, toggle = _toggle_on_layout()
    sw, gr, eef, st = F["switch"], F["gripper"], F["eef"], F["stove"]
    deps = move["local_dependencies"]
    assert deps[eef, sw] and deps[eef, st]
    deps = toggle["local_dependencies"]
    assert env.sim.cooking_state.stove_on
    assert deps[sw, eef] and not deps[gr, sw]
    assert deps[sw, st] and deps[eef, st]
    env.step(MOVE_TO_BUTTER)
    deps = env.step(GRASP)[4]["local_dependencies"]
    assert env.skills.held() == "butter"
    assert deps[F["butter"], gr] and deps[gr, F["butter"]]


def test_a_press_with_the_closed_fingers_is_not_the_grippers_doing():
    """The toggle presses the rocker with the closed hand: the opening plays no part (the
    counterfactual labels agree), so the rule labels must not mark switch <- gripper."""
    from elden_kitchen.dependencies import F

    _, _, toggle = _toggle_on_layout()
    assert not toggle["local_dependencies"][F["switch"], F["gripper"]]


def test_a_carried_object_is_the_grippers_while_the_opening_stands_still():
    """A carry: the opening does not change, but the butter is held between both fingers' pads along
    their slide axis, so it moves with the hand and the gripper (another opening would drop it)."""
    from elden_kitchen.dependencies import F
    from elden_kitchen.kitchen_skills import GRASP, MOVE_TO_BUTTER, MOVE_TO_POT

    env = gym.make("elden_kitchen/Kitchen-v0").unwrapped
    env.reset(seed=0)
    env.step(MOVE_TO_BUTTER)
    env.step(GRASP)
    assert env.skills.held() == "butter"
    before = env.sim.data.qpos[list(env.sim.ids.finger_qpos)].sum()
    info = env.step(MOVE_TO_POT)[4]
    after = env.sim.data.qpos[list(env.sim.ids.finger_qpos)].sum()
    assert info["skill"]["success"] and env.skills.held() == "butter"
    assert abs(after - before) < 1e-3  # the opening stood still: only the squeeze counts
    deps = info["local_dependencies"]
    assert deps[F["butter"], F["gripper"]] and deps[F["butter"], F["eef"]]


def _labelled_episode(poison: bool, seed: int = 1, steps: int = 12):
    """(labels, observations) of a seeded random episode; with `poison`, every control step first
    overwrites MjData's constraint forces with huge values (what an unsolved arena can hold)."""
    env = gym.make("elden_kitchen/Kitchen-v0").unwrapped
    d = env.sim.data
    if poison:
        env.sim.step_callbacks.insert(0, lambda: d.efc_force.fill(1e4))
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    labels, observations = [], []
    for _ in range(steps):
        obs, _, term, trunc, info = env.step(int(rng.integers(env.n_actions)))
        labels.append(info["local_dependencies"].copy())
        observations.append(np.concatenate([np.ravel(v) for v in obs.values()]))
        if term or trunc:
            break
    return labels, observations


def test_contact_labels_read_forces_solved_at_the_step_they_label():
    """`sim.step` ends with `mj_step1`, which leaves `efc_force` unsolved (stale rows of another
    contact set, or never-written memory: labels that changed from one process to the next). The
    contact rule must solve the forces itself, so garbage in the buffer changes no label, and the
    buffer's content never reaches the physics."""
    clean, obs_clean = _labelled_episode(False)
    poisoned, obs_poisoned = _labelled_episode(True)
    assert len(clean) == len(poisoned)
    for a, b in zip(obs_clean, obs_poisoned):
        np.testing.assert_array_equal(a, b)
    for t, (a, b) in enumerate(zip(clean, poisoned)):
        assert np.array_equal(a, b), (t, np.argwhere(a != b))
    assert sum(int(m[:, :-1].sum()) for m in clean) > 0  # the episode has contact edges to check


def test_constraint_forces_are_a_fresh_solve_that_leaves_the_trajectory_alone():
    import copy

    import mujoco

    from elden_kitchen.kitchen_skills import GRASP, MOVE_TO_BUTTER

    def run(solve: bool):
        env = gym.make("elden_kitchen/Kitchen-v0").unwrapped
        env.reset(seed=0)
        sim = env.sim
        seen = []
        if solve:

            def check():
                ref = copy.copy(sim.data)  # an independent MjData at the same state
                mujoco.mj_forward(sim.model, ref)
                f = sim.constraint_forces()
                assert sim.data.nefc == ref.nefc
                np.testing.assert_array_equal(f[: ref.nefc], ref.efc_force[: ref.nefc])
                seen.append(int(sim.data.ncon))

            sim.step_callbacks.insert(0, check)
        env.step(MOVE_TO_BUTTER)
        env.step(GRASP)
        return sim.data.qpos.copy(), sim.data.qvel.copy(), seen

    q0, v0, _ = run(False)
    q1, v1, seen = run(True)
    assert seen and max(seen) > 0  # solved with contacts present
    np.testing.assert_array_equal(q0, q1)
    np.testing.assert_array_equal(v0, v1)
