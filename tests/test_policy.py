"""The scripted oracle: it solves seeded kitchens within 100 skills, recovers from upsets, is deterministic."""

from __future__ import annotations

import numpy as np
import pytest

from elden_kitchen.cli import main
from elden_kitchen.kitchen_skills import DROP, SKILL_NAMES, KitchenSkills
from elden_kitchen.policy import ScriptedPolicy
from elden_kitchen.sim import KitchenSim

MAX_SKILLS = 100


def _episode(sim: KitchenSim, policy: ScriptedPolicy, seed: int, upset=None) -> list[str]:
    sim.reset(seed)
    policy.reset()
    names = []
    for k in range(MAX_SKILLS):
        if upset is not None:
            upset(sim, k)
        action = policy()
        policy.skills.run(action)
        names.append(SKILL_NAMES[action])
        if sim.predicates.success or sim.predicates.failed:
            break
    return names


def _solve(seeds) -> tuple[list[int], list[int]]:
    sim = KitchenSim()
    policy = ScriptedPolicy(sim, KitchenSkills(sim))
    solved, lengths = [], []
    for seed in seeds:
        names = _episode(sim, policy, seed)
        if sim.predicates.success:
            solved.append(seed)
            lengths.append(len(names))
    return solved, lengths


def test_scripted_policy_solves_10_layouts_in_25_to_40_skills():
    solved, lengths = _solve(range(10))
    assert solved == list(range(10))
    median = float(np.median(lengths))
    print(f"median skills per success: {median} (of {MAX_SKILLS})")
    assert 25 <= median <= 40, f"the cooking timings should make the solution 25-40 skills, got {median}"


@pytest.mark.slow
def test_scripted_policy_solves_at_least_95_of_100_layouts():
    solved, lengths = _solve(range(100, 200))
    print(f"solved {len(solved)}/100, median skills per success {np.median(lengths)}")
    assert len(solved) >= 95


def test_policy_waits_for_the_melt_before_fetching_the_meatball():
    sim = KitchenSim()
    policy = ScriptedPolicy(sim, KitchenSkills(sim))
    melted_at = []

    def watch(sim, k):
        melted_at.append(sim.cooking_state.butter_melted)

    names = _episode(sim, policy, 11, watch)
    assert sim.predicates.success
    first = names.index("move_to_meatball")
    assert melted_at[first], "the meatball was fetched before the butter had melted"
    assert names[first - 1] == SKILL_NAMES[DROP]  # the waits


def test_policy_recovers_when_the_butter_is_knocked_out_of_the_pot():
    sim = KitchenSim()
    policy = ScriptedPolicy(sim, KitchenSkills(sim))
    done = []

    def knock(sim, k):
        if (
            not done
            and sim.facts.butter_in_pot
            and sim.predicates.pot_on_stove
            and policy.skills.held() is None
        ):
            p, _ = sim.object_pose("pot")
            away = p[:2] + 0.18 * (-p[:2] / np.linalg.norm(p[:2]))  # toward the arm's base
            sim.set_object_pose("butter", [away[0], away[1], 0.9151])
            done.append(k)

    names = _episode(sim, policy, 5, knock)
    assert done, "the setup never put the butter in the pot on the stove"
    assert sim.predicates.success
    assert "move_to_butter" in names[done[0] :], "the policy did not go back for the butter"


def test_policy_is_deterministic():
    sims = [KitchenSim(), KitchenSim()]
    runs = []
    for sim in sims:
        policy = ScriptedPolicy(sim, KitchenSkills(sim))
        names = _episode(sim, policy, 7)
        runs.append((names, sim.data.qpos.copy(), sim.time))
    assert runs[0][0] == runs[1][0]
    assert runs[0][2] == runs[1][2]
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


def test_demo_command_prints_skills_outcomes_and_stages(capsys):
    assert main(["demo", "--episodes", "1", "--seed", "2"]) == 0
    out = capsys.readouterr().out
    assert "move_to_butter" in out and "toggle" in out and "ok" in out
    assert "episode 0: success after" in out and "stage 7/7" in out
    assert "solved 1 of 1 episodes" in out


def test_demo_command_rejects_bad_arguments(capsys):
    assert main(["demo", "--episodes", "0"]) == 2
    assert "--episodes must be >= 1, got 0" in capsys.readouterr().err
