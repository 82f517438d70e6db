"""The seed's grid worlds: rules (and what must not happen), exact local dependencies, scripted
policies, env checkers, determinism, errors."""

import gymnasium as gym
import numpy as np
import pytest

import elden_kitchen  # noqa: F401  (registers the envs)
from elden_kitchen.envs.gridworlds import CarWashEnv, Minecraft2DEnv, ThawingEnv
from elden_kitchen.errors import ConfigError, InvalidActionError

IDS = ["elden_kitchen/Thawing-v0", "elden_kitchen/CarWash-v0", "elden_kitchen/Minecraft2D-v0"]


def edges(env, info) -> set[tuple[str, str]]:
    names = (*env.factor_spec.names, "action")
    d = info["local_dependencies"]
    return {(env.factor_spec.names[i], names[j]) for i, j in zip(*np.nonzero(d))}


def run(env, state, action):
    """Set `state`, take `action` (a name); return (changed 'factor.variable' -> new value, edges, ...)."""
    env.reset(seed=0)
    env.set_state(state)
    before = env.get_state()
    _, reward, terminated, _, info = env.step(env.action_names.index(action))
    after = env.get_state()
    changed = {
        f"{f.name}.{v.name}": int(after[f.name][k])
        for f in env.factor_spec.factors
        for k, v in enumerate(f.variables)
        if after[f.name][k] != before[f.name][k]
    }
    return changed, edges(env, info), reward, terminated, info


def rollout(env_id, seed, n_steps, policy_eps=None, action_seed=0):
    """[(obs before, action, obs, reward, terminated, truncated, info)] over n_steps (resetting at episode
    ends): random actions, or the scripted policy with probability 1 - policy_eps."""
    env = gym.make(env_id)
    policy = env.unwrapped.make_scripted_policy()
    rng = np.random.default_rng(action_seed)
    obs, _ = env.reset(seed=seed)
    out = []
    for _ in range(n_steps):
        if policy_eps is not None and rng.random() >= policy_eps:
            a = policy(obs)
        else:
            a = int(rng.integers(env.action_space.n))
        step = env.step(a)
        out.append((obs, a, *step))
        obs = step[0]
        if step[2] or step[3]:
            obs, _ = env.reset()
            policy.reset()
    return env, out


# --- Thawing ------------------------------------------------------------------------------------
# fridge at (2, 2), sink at (6, 2); (1, 2) facing east faces the fridge, (5, 2) facing east the sink.
def thaw(agent=(1, 2, 0), fridge_open=0, fish=(2, 2, 0)):
    return {"agent": agent, "fridge": (2, 2, fridge_open), "fish": fish, "sink": (6, 2)}


THAWING_CASES = {
    "open the fridge": (thaw(), "open_fridge", {"fridge.open": 1}, {("fridge", "agent"), ("fridge", "action")}),
    "open the fridge not facing it": (thaw(agent=(1, 3, 0)), "open_fridge", {}, set()),
    "close the fridge": (thaw(fridge_open=1), "close_fridge", {"fridge.open": 0},
                         {("fridge", "agent"), ("fridge", "action")}),
    "no pick-up through a closed door": (thaw(), "pick_up_fish", {}, set()),
    "pick up from the open fridge": (
        thaw(fridge_open=1), "pick_up_fish", {"fish.x": 1},
        {("fish", "agent"), ("fish", "fridge"), ("fish", "action")},
    ),
    "pick up from the sink": (
        thaw(agent=(5, 2, 0), fish=(6, 2, 1)), "pick_up_fish", {"fish.x": 5},
        {("fish", "agent"), ("fish", "action")},
    ),
    "a move changes only the agent": (
        thaw(agent=(0, 0, 1)), "move_to_sink", {"agent.x": 5, "agent.y": 2, "agent.dir": 0},
        {("agent", "sink"), ("agent", "action")},
    ),
    "a move reads its target; ties go west, east, north, south": (
        thaw(agent=(9, 9, 0)), "move_to_fish", {"agent.x": 3, "agent.y": 2, "agent.dir": 2},
        {("agent", "fish"), ("agent", "action")},
    ),
    "the held fish comes along": (
        thaw(agent=(1, 2, 0), fish=(1, 2, 0)), "move_to_sink", {"agent.x": 5, "fish.x": 5},
        {("agent", "sink"), ("agent", "action"), ("fish", "agent"), ("fish", "sink"), ("fish", "action")},
    ),
    "moving to the held fish does nothing": (thaw(agent=(1, 2, 0), fish=(1, 2, 0)), "move_to_fish", {}, set()),
    "drop into the sink starts thawing": (
        thaw(agent=(5, 2, 0), fish=(5, 2, 0)), "drop_fish", {"fish.x": 6, "fish.thaw": 1},
        {("fish", "agent"), ("fish", "sink"), ("fish", "action")},
    ),
    "no drop into a closed fridge": (thaw(fish=(1, 2, 0)), "drop_fish", {}, set()),
    "drop into the open fridge": (
        thaw(fridge_open=1, fish=(1, 2, 2)), "drop_fish", {"fish.x": 2},
        {("fish", "agent"), ("fish", "fridge"), ("fish", "action")},
    ),
    "no drop facing nothing": (thaw(agent=(1, 3, 0), fish=(1, 3, 0)), "drop_fish", {}, set()),
    "thawing in the sink: fish <- sink only": (
        thaw(agent=(5, 2, 0), fish=(6, 2, 1)), "move_to_fridge",
        {"agent.x": 3, "agent.dir": 2, "fish.thaw": 2},
        {("agent", "fridge"), ("agent", "action"), ("fish", "sink")},
    ),
    "no thawing in the hands": (thaw(agent=(1, 2, 0), fish=(1, 2, 1)), "close_fridge", {}, set()),
    "no thawing in the open fridge": (thaw(fridge_open=1, fish=(2, 2, 1)), "close_fridge", {"fridge.open": 0},
                                      {("fridge", "agent"), ("fridge", "action")}),
}  # fmt: skip


@pytest.mark.parametrize("case", THAWING_CASES)
def test_thawing_rules(case):
    state, action, expected_changes, expected_edges = THAWING_CASES[case]
    changed, got_edges, reward, terminated, _ = run(ThawingEnv(), state, action)
    assert changed == expected_changes
    assert got_edges == expected_edges
    assert reward == 0.0 and not terminated


def test_thawing_success_when_the_fish_is_thawed():
    env = ThawingEnv()
    changed, got, reward, terminated, info = run(env, thaw(agent=(5, 2, 0), fish=(6, 2, 2)), "move_to_sink")
    assert changed == {"fish.thaw": 3} and got == {("fish", "sink")}
    assert reward == 1.0 and terminated and info["success"] and info["normalized_stage"] == 1.0


def test_thawing_fish_needs_thaw_steps_in_the_sink():
    env = ThawingEnv(thaw_steps=5)
    env.reset(seed=0)
    env.set_state(thaw(agent=(5, 2, 0), fish=(6, 2, 0)))
    levels = [int(env.step(2)[0]["fish"][2]) for _ in range(6)]  # move_to_sink: already there
    assert levels == [1, 2, 3, 4, 5, 5]


# --- CarWash ------------------------------------------------------------------------------------
# car (2, 2), sink (6, 2), bucket (2, 6), shelf (6, 6); from (1, y) or (5, y) facing east.
def wash(agent=(5, 6, 0), car_clean=0, sink_on=0, rag=(6, 6, 0, 1), soap=(6, 6)):
    return {"agent": agent, "car": (2, 2, car_clean), "sink": (6, 2, sink_on), "bucket": (2, 6),
            "shelf": (6, 6), "rag": rag, "soap": soap}  # fmt: skip


CARWASH_CASES = {
    "rag off the shelf": (wash(), "pick_up_rag", {"rag.x": 5}, {("rag", "agent"), ("rag", "action")}),
    "a dry rag does not clean the car": (
        wash(agent=(1, 2, 0), rag=(1, 2, 0, 1)), "drop_rag", {"rag.x": 2},
        {("rag", "agent"), ("rag", "car"), ("rag", "action")},
    ),
    "the soaked rag cleans the car and gets dirty": (
        wash(agent=(1, 2, 0), rag=(1, 2, 1, 1)), "drop_rag", {"rag.x": 2, "car.clean": 1, "rag.clean": 0},
        {("rag", "agent"), ("rag", "car"), ("rag", "action"),
         ("car", "rag"), ("car", "agent"), ("car", "action")},
    ),
    "no soaking with the water off": (
        wash(agent=(5, 2, 0), rag=(5, 2, 0, 1)), "drop_rag", {"rag.x": 6},
        {("rag", "agent"), ("rag", "sink"), ("rag", "action")},
    ),
    "toggling the sink soaks the rag in it": (
        wash(agent=(5, 2, 0), rag=(6, 2, 0, 1)), "toggle_sink", {"sink.on": 1, "rag.soaked": 1},
        {("sink", "agent"), ("sink", "action"), ("rag", "sink"), ("rag", "agent"), ("rag", "action")},
    ),
    "a rag dropped under running water soaks": (
        wash(agent=(5, 2, 0), sink_on=1, rag=(5, 2, 0, 1)), "drop_rag", {"rag.x": 6, "rag.soaked": 1},
        {("rag", "agent"), ("rag", "sink"), ("rag", "action")},
    ),
    "running water does not soak a rag elsewhere": (
        wash(agent=(5, 2, 0), rag=(6, 6, 0, 1)), "toggle_sink", {"sink.on": 1},
        {("sink", "agent"), ("sink", "action")},
    ),
    "toggle needs to face the sink": (wash(agent=(5, 3, 0)), "toggle_sink", {}, set()),
    "soap and dirty rag in the bucket: the rag is washed": (
        wash(agent=(1, 6, 0), rag=(2, 6, 1, 0), soap=(1, 6)), "drop_soap", {"soap.x": 2, "rag.clean": 1},
        {("soap", "agent"), ("soap", "bucket"), ("soap", "action"),
         ("rag", "agent"), ("rag", "bucket"), ("rag", "soap"), ("rag", "action")},
    ),
    "no washing without the soap": (
        wash(agent=(1, 6, 0), car_clean=1, rag=(1, 6, 1, 0)), "drop_rag", {"rag.x": 2},
        {("rag", "agent"), ("rag", "bucket"), ("rag", "action")},
    ),
    "no washing outside the bucket": (
        wash(agent=(5, 2, 0), car_clean=1, rag=(6, 2, 1, 0), soap=(5, 2)), "drop_soap", {"soap.x": 6},
        {("soap", "agent"), ("soap", "sink"), ("soap", "action")},
    ),
    "both items come along": (
        wash(agent=(5, 6, 0), rag=(5, 6, 0, 1), soap=(5, 6)), "move_to_bucket",
        {"agent.x": 3, "agent.dir": 2, "rag.x": 3, "soap.x": 3},
        {("agent", "bucket"), ("agent", "action"), ("rag", "agent"), ("rag", "bucket"), ("rag", "action"),
         ("soap", "agent"), ("soap", "bucket"), ("soap", "action")},
    ),
    "moving to a held item does nothing": (wash(agent=(5, 6, 0), soap=(5, 6)), "move_to_soap", {}, set()),
    "no drop facing nothing": (wash(agent=(5, 5, 2), soap=(5, 5)), "drop_soap", {}, set()),
}  # fmt: skip


@pytest.mark.parametrize("case", CARWASH_CASES)
def test_carwash_rules(case):
    state, action, expected_changes, expected_edges = CARWASH_CASES[case]
    changed, got_edges, reward, terminated, _ = run(CarWashEnv(), state, action)
    assert changed == expected_changes
    assert got_edges == expected_edges
    assert reward == 0.0 and not terminated


def test_carwash_success_when_the_rag_is_washed_after_the_car():
    env = CarWashEnv()
    env.reset(seed=0)
    env.set_state(wash(agent=(1, 6, 0), car_clean=1, rag=(2, 6, 1, 0), soap=(1, 6)))
    _, reward, terminated, _, info = env.step(env.action_names.index("drop_soap"))
    assert reward == 1.0 and terminated and info["success"] and all(info["stages"].values())
    assert info["normalized_stage"] == 1.0


# --- Minecraft2D --------------------------------------------------------------------------------
# river column x = 6 crossing at y = 4; table (1, 1), tree (1, 5), grass (4, 1), stone (4, 7), gem (8, 3).
INV = ("wood", "grass", "stone", "rope", "bridge", "stick", "wood_pickaxe", "stone_pickaxe")


def craft(agent=(0, 1, 0), bridged=0, collected=0, **inventory):
    return {"agent": agent, "inventory": [inventory.get(k, 0) for k in INV], "crafting_table": (1, 1),
            "tree": (1, 5), "grass": (4, 1), "stone": (4, 7), "river": (6, 4, bridged),
            "gem": (8, 3, collected)}  # fmt: skip


TABLE = {("inventory", "agent"), ("inventory", "crafting_table"), ("inventory", "action")}
MINECRAFT_CASES = {
    "craft a rope at the table": (
        craft(grass=1), "craft_rope", {"inventory.grass": 0, "inventory.rope": 1}, TABLE,
    ),
    "no crafting away from the table": (craft(agent=(0, 5, 0), grass=1), "craft_rope", {}, set()),
    "no crafting without the materials": (craft(rope=1), "craft_bridge", {}, set()),
    "a bridge from wood and rope": (
        craft(wood=2, rope=1), "craft_bridge",
        {"inventory.wood": 1, "inventory.rope": 0, "inventory.bridge": 1}, TABLE,
    ),
    "a wood pickaxe needs a stick": (craft(wood=2), "craft_wood_pickaxe", {}, set()),
    "a wood pickaxe from wood and a stick": (
        craft(wood=1, stick=1), "craft_wood_pickaxe",
        {"inventory.wood": 0, "inventory.stick": 0, "inventory.wood_pickaxe": 1}, TABLE,
    ),
    "one tool of a kind": (craft(stone=1, stick=1, stone_pickaxe=1), "craft_stone_pickaxe", {}, set()),
    "collect wood": (craft(agent=(0, 5, 0)), "use", {"inventory.wood": 1},
                     {("inventory", "agent"), ("inventory", "tree"), ("inventory", "action")}),
    "materials stop at the cap": (craft(agent=(0, 5, 0), wood=4), "use", {}, set()),
    "no stone without a wood pickaxe": (craft(agent=(3, 7, 0)), "use", {}, set()),
    "stone with a wood pickaxe": (
        craft(agent=(3, 7, 0), wood_pickaxe=1), "use", {"inventory.stone": 1},
        {("inventory", "agent"), ("inventory", "stone"), ("inventory", "action")},
    ),
    "the river is approached from the west": (
        craft(agent=(0, 9, 1)), "move_to_river", {"agent.x": 5, "agent.y": 4, "agent.dir": 0},
        {("agent", "river"), ("agent", "action")},
    ),
    "no bridge without one in the inventory": (craft(agent=(5, 4, 0)), "use", {}, set()),
    "build the bridge": (
        craft(agent=(5, 4, 0), bridge=1), "use", {"river.bridged": 1, "inventory.bridge": 0},
        {("river", "agent"), ("river", "inventory"), ("river", "action"),
         ("inventory", "agent"), ("inventory", "river"), ("inventory", "action")},
    ),
    "the gem is out of reach without the bridge": (craft(agent=(5, 4, 0)), "move_to_gem", {}, set()),
    "over the bridge to the gem": (
        craft(agent=(5, 4, 0), bridged=1), "move_to_gem", {"agent.x": 7, "agent.y": 3},
        {("agent", "gem"), ("agent", "river"), ("agent", "action")},
    ),
    "no gem without a stone pickaxe": (craft(agent=(7, 3, 0), bridged=1, wood_pickaxe=1), "use", {}, set()),
}  # fmt: skip


@pytest.mark.parametrize("case", MINECRAFT_CASES)
def test_minecraft_rules(case):
    state, action, expected_changes, expected_edges = MINECRAFT_CASES[case]
    changed, got_edges, reward, terminated, _ = run(Minecraft2DEnv(), state, action)
    assert changed == expected_changes
    assert got_edges == expected_edges
    assert reward == 0.0 and not terminated


def test_minecraft_collecting_the_gem_is_success():
    changed, got, reward, terminated, info = run(
        Minecraft2DEnv(), craft(agent=(7, 3, 0), bridged=1, stone_pickaxe=1), "use"
    )
    assert changed == {"gem.collected": 1}
    assert got == {("gem", "agent"), ("gem", "inventory"), ("gem", "action")}
    assert reward == 1.0 and terminated and info["stages"]["collect_gem"]


def test_minecraft_layout_keeps_the_gem_across_the_river():
    env = Minecraft2DEnv()
    for seed in range(50):
        s = env.reset(seed=seed)[0]
        rx = s["river"][0]
        assert all(s[e][0] <= rx - 2 for e in ("crafting_table", "tree", "grass", "stone"))
        assert s["gem"][0] >= rx + 2 and s["agent"][0] < rx


# --- every env ----------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", IDS)
def test_scripted_policy_solves_100_of_100_seeds(env_id):
    env = gym.make(env_id)
    policy = env.unwrapped.make_scripted_policy()
    solved = 0
    for seed in range(100):
        obs, _ = env.reset(seed=seed)
        policy.reset()
        stages = 0.0
        while True:
            obs, reward, terminated, truncated, info = env.step(policy(obs))
            assert info["normalized_stage"] >= stages  # stages only latch
            stages = info["normalized_stage"]
            if terminated or truncated:
                break
        solved += bool(terminated and reward == 1.0 and info["success"] and stages == 1.0)
    assert solved == 100


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_trajectory_different_seeds_differ(env_id):
    def trace(seed):
        _, steps = rollout(env_id, seed, 150, policy_eps=0.3)
        return [(a, *map(np.ndarray.tobytes, obs.values()), r, te, tr, info["local_dependencies"].tobytes())
                for _, a, obs, r, te, tr, info in steps]  # fmt: skip

    assert trace(7) == trace(7)
    starts = {tuple(np.concatenate(list(gym.make(env_id).reset(seed=s)[0].values()))) for s in range(20)}
    assert len(starts) == 20


@pytest.mark.parametrize("env_id", IDS)
def test_observations_and_dependency_labels_are_consistent(env_id):
    env, steps = rollout(env_id, 0, 1500, policy_eps=0.3)
    u = env.unwrapped
    spec, n = u.factor_spec, u.factor_spec.n_factors
    for before, _, obs, _, _, _, info in steps:
        assert u.observation_space.contains(obs) and all(v.dtype == np.float32 for v in obs.values())
        assert not any(np.shares_memory(obs[f], before[f]) for f in spec.names)
        deps, var = info["local_dependencies"], info["local_dependencies_variables"]
        assert deps.shape == (n, n + 1) and deps.dtype == bool and not deps[np.arange(n), np.arange(n)].any()
        assert var.shape == (spec.flat_size, spec.flat_size + 1) and not var.diagonal().any()
        reduced = spec.factor_matrix(var)
        reduced[np.arange(n), np.arange(n)] = False
        assert np.array_equal(reduced, deps)
        changed = [not np.array_equal(before[f], obs[f]) for f in spec.names]
        assert deps.any(axis=1).tolist() == changed  # a factor has parents iff it changed
        assert deps[:, -1].any() == info["skill_effective"]  # the action is a parent iff its skill acted
        assert not info["failure"]


def test_no_dependency_outside_the_rules():
    """The union of labels over long noisy rollouts is exactly what the rules allow."""
    allowed = {
        "elden_kitchen/Thawing-v0": {
            "agent": {"fridge", "fish", "sink", "action"}, "fridge": {"agent", "action"},
            "fish": {"agent", "fridge", "sink", "action"}, "sink": set(),
        },
        "elden_kitchen/Minecraft2D-v0": {
            "agent": {"crafting_table", "tree", "grass", "stone", "river", "gem", "action"},
            "inventory": {"agent", "crafting_table", "tree", "grass", "stone", "river", "action"},
            "crafting_table": set(), "tree": set(), "grass": set(), "stone": set(),
            "river": {"agent", "inventory", "action"}, "gem": {"agent", "inventory", "action"},
        },
    }  # fmt: skip
    for env_id, rows in allowed.items():
        env, steps = rollout(env_id, 0, 3000, policy_eps=0.3)
        seen = {c: set() for c in rows}
        for *_, info in steps:
            for child, parent in edges(env.unwrapped, info):
                seen[child].add(parent)
        assert seen == rows


def test_reset_states_follow_the_layout_rules():
    for cls in (ThawingEnv, CarWashEnv, Minecraft2DEnv):
        env = cls()
        for seed in range(30):
            env.reset(seed=seed)
            env.set_state(env.get_state())  # validates the layout


def test_set_state_rejects_impossible_layouts():
    env = ThawingEnv()
    env.reset(seed=0)
    with pytest.raises(
        ConfigError, match=r"fridge at \(2, 2\) and sink at \(3, 2\) must be >= 2 cells apart"
    ):
        env.set_state({"agent": (0, 0, 0), "fridge": (2, 2, 0), "fish": (2, 2, 0), "sink": (3, 2)})
    with pytest.raises(ConfigError, match=r"fish at \(8, 8\) is neither carried nor in one of"):
        env.set_state(thaw(fish=(8, 8, 0)))
    with pytest.raises(ConfigError, match=r"fish.thaw = 4 is outside its classes 0..3"):
        env.set_state(thaw(fish=(2, 2, 4)))


@pytest.mark.parametrize("env_id, n_actions", list(zip(IDS, (7, 11, 12))))
def test_invalid_actions_name_the_valid_range(env_id, n_actions):
    env = gym.make(env_id)
    env.reset(seed=0)
    for bad in (n_actions, -1, 1.5, "move", [0, 1]):
        with pytest.raises(
            InvalidActionError, match=rf"expected one integer in 0..{n_actions - 1} \(0 move_to_"
        ):
            env.step(bad)
    env.step(np.int64(0))
    env.step(np.array([1]))


def test_unknown_and_invalid_arguments_are_clear():
    message = (
        "unknown argument 'thaw' for elden_kitchen/Thawing-v0; valid arguments: render_mode, size, thaw_steps"
    )
    with pytest.raises(ConfigError, match=message):
        gym.make("elden_kitchen/Thawing-v0", thaw=2)
    with pytest.raises(ConfigError, match=r"thaw_steps must be an integer in \[1, 19\] steps, got 0"):
        ThawingEnv(thaw_steps=0)
    with pytest.raises(
        ConfigError, match=r"Minecraft2DConfig.size must be an integer in \[8, 32\] cells, got 6"
    ):
        Minecraft2DEnv(size=6)
    with pytest.raises(ConfigError, match="render_mode must be None or one of"):
        CarWashEnv(render_mode="human")


@pytest.mark.parametrize("env_id, limit", list(zip(IDS, (20, 100, 100))))
def test_episodes_truncate_at_the_registered_length(env_id, limit):
    env = gym.make(env_id)
    env.reset(seed=0)
    truncated, n = False, 0
    while not truncated:
        _, reward, terminated, truncated, _ = env.step(0)  # move_to_<first entity>: repeats are no-ops
        n += 1
        assert reward == 0.0 and not terminated
    assert n == limit == env.spec.max_episode_steps


@pytest.mark.parametrize("env_id", IDS)
def test_render_draws_the_state(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    obs, _ = env.reset(seed=1)
    first = env.render()
    assert first.shape == (160, 160, 3) and first.dtype == np.uint8
    policy = env.unwrapped.make_scripted_policy()
    env.step(policy(obs))
    assert not np.array_equal(first, env.render())  # with seed 1 the first scripted skill is a move


def test_factor_spec_class_counts():
    spec = gym.make("elden_kitchen/Minecraft2D-v0").unwrapped.factor_spec
    counts = {f"{f.name}.{v.name}": v.n_classes for f in spec.factors for v in f.variables}
    assert counts["agent.x"] == 10 and counts["agent.dir"] == 4 and counts["inventory.wood"] == 5
    assert counts["inventory.stone_pickaxe"] == 2 and counts["river.bridged"] == 2
    assert all(v.kind == "categorical" for f in spec.factors for v in f.variables)
    assert spec.action_n == 12


def _counterfactual_parents(env, start, action, child):
    """Factors whose change (one variable, to any value that keeps the state valid) changes `child`'s
    next value under the same action."""
    env.set_state(start)
    env.step(action)
    factual = env.get_state()[child]
    found = set()
    for f in env.factor_spec.factors:
        if f.name == child:
            continue
        for k, v in enumerate(f.variables):
            for value in set(range(v.n_classes)) - {int(start[f.name][k])}:
                state = {name: x.copy() for name, x in start.items()}
                state[f.name][k] = value
                try:
                    env.set_state(state)
                except ConfigError:
                    continue
                env.step(action)
                if not np.array_equal(env.get_state()[child], factual):
                    found.add(f.name)
    return found


@pytest.mark.parametrize("cls", [ThawingEnv, CarWashEnv, Minecraft2DEnv])
def test_labels_agree_with_counterfactual_resimulation(cls):
    """Every factor that counterfactually changes a changed child is labelled its parent. Conversely, in
    Minecraft (no containment) every labelled parent has such an effect; in Thawing and CarWash an item
    inside a receptacle cannot be moved apart from it in a valid state, so that direction is not testable.
    The one documented gap: a rule that reads a factor but does not fire adds no edge (the rag dropped
    into the bucket without the soap is not washed, yet the soap would have washed it)."""
    env = cls()
    policy = env.make_scripted_policy()
    rng = np.random.default_rng(1)
    obs, _ = env.reset(seed=3)
    names = env.factor_spec.names
    for _ in range(200):
        a = policy(obs) if rng.random() > 0.3 else int(rng.integers(env.action_space.n))
        start = env.get_state()
        obs, _, terminated, truncated, info = env.step(a)
        after = env.get_state()
        for i, child in enumerate(names):
            if np.array_equal(start[child], after[child]):
                continue
            labelled = {names[j] for j in np.flatnonzero(info["local_dependencies"][i, :-1])}
            found = _counterfactual_parents(env, start, a, child)
            missing = found - labelled
            if cls is CarWashEnv and env.action_names[a] == "drop_rag":
                missing -= {"soap"}
            assert not missing, (env.action_names[a], child, missing)
            if cls is Minecraft2DEnv:
                assert labelled == found, (env.action_names[a], child)
        env.set_state(after)
        obs = env.reset()[0] if terminated or truncated else obs
