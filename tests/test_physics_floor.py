"""benchmarks/physics_floor.py: the arm settings it compares are the ones the env runs, the kitchen's
row is the plain env's trajectory, and a faster arm spends fewer physics steps per skill."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def floor():
    spec = importlib.util.spec_from_file_location("physics_floor", ROOT / "benchmarks" / "physics_floor.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def result(floor):
    return floor.run(skills=12, episodes=1, turns=1, seed=3)


def test_arm_settings_reach_the_controller(floor):
    name, fields, detection = floor.ARM[-1]
    env = floor.make_env(fields, detection)
    params = env.unwrapped.skills.controller.params
    assert (params.move_speed, params.carry_accel, params.press_speed) == (1.5, 2.5, 0.15)
    assert params.ik.collision_detection_distance == detection
    env.close()
    plain = floor.make_env({}, None)
    assert plain.unwrapped.skills.controller.params.move_speed == floor.SkillParams().move_speed
    plain.close()


def test_the_kitchens_row_is_the_probed_run(result):
    # The first arm row runs the kitchen's settings on a fresh env: the same seeded mix, so the same
    # physics steps as the probed run the per-step times were replayed from (the probe changes nothing).
    kitchen = result["arms"][0]
    assert kitchen["fields"] == {}
    assert kitchen["physics_steps_per_skill"] * result["skills"] == result["physics_steps"]
    assert kitchen["scripted_solved"] == 1


def test_the_envs_own_physics_is_timed_and_released(floor, result):
    import mujoco

    assert result["replay_wall_s"] > 0
    assert type(mujoco.mj_step).__name__ != "function"  # a builtin before the block
    with floor._Timed() as timed:
        assert type(mujoco.mj_step).__name__ == "function"
        m = mujoco.MjModel.from_xml_string(
            "<mujoco><worldbody><body><freejoint/><geom size='.1'/></body></worldbody></mujoco>"
        )
        d = mujoco.MjData(m)
        mujoco.mj_step(m, d, 50)  # outside an env.step (as a reset's settling is): not counted
        assert d.time > 0 and timed.calls["physics"] == 0 and timed.seconds["physics"] == 0
    assert type(mujoco.mj_step).__name__ != "function"  # the original builtin is back


def test_a_failure_inside_the_block_restores_everything(floor):
    before = [getattr(owner, name) for owner, name, _ in floor.PARTS]
    with pytest.raises(RuntimeError, match="boom"), floor._Timed():
        raise RuntimeError("boom")
    assert [getattr(owner, name) for owner, name, _ in floor.PARTS] == before


def test_split_takes_each_stage_its_own_time_and_the_timings_cost(floor):
    # Known seconds and calls, 0.01 s inside a timed window and 0.02 s around it per call.
    seconds = {"physics": 10.0, "dependency tracker": 1.0, "facts + cooking": 1.0, "IK": 2.0,
               "sim.step": 15.0, "skills": 20.0, "env.step": 21.0}  # fmt: skip
    calls = {"physics": 100, "dependency tracker": 10, "facts + cooking": 10, "IK": 10,
             "sim.step": 10, "skills": 2, "env.step": 2}  # fmt: skip
    parts = floor.split(seconds, calls, 0.01, 0.02)
    assert parts["physics (mj_step)"] == pytest.approx(10 - 1.0)
    assert parts["IK (one QP per control step)"] == pytest.approx(2 - 0.1)
    # sim.step's own: 15 - 0.1 - (10 + 2) - (1 + 0.2) - (1 + 0.2)
    assert parts["the simulation's own loop (ramp, ctrl, warnings, predicates)"] == pytest.approx(0.5)
    # skills' own: 20 - 0.02 - (15 + 0.2) - (2 + 0.2)
    assert parts["the skills' own Python (paths, contacts, checks)"] == pytest.approx(2.58)
    # env.step's own: 21 - 0.02 - (20 + 0.04)
    assert parts["the env around the skill (observation, reward, info)"] == pytest.approx(0.94)
    # The parts sum to the root's window less every timed call's cost beneath it.
    cost = sum(0.01 * calls[k] for k in calls) + sum(0.02 * calls[k] for k in calls if k != "env.step")
    assert sum(parts.values()) == pytest.approx(21 - cost)


def test_the_replay_runs_the_steps_the_env_ran(floor):
    # Two episodes on two layouts: each control step, replayed with its own model fields, ends
    # exactly where the env's next one started; on the last episode's model alone it does not.
    env = floor.gym.make(floor.KITCHEN)
    probe = floor.Probe(env)
    base = env.unwrapped
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        policy = base.make_scripted_policy()
        policy.reset()
        for _ in range(8):  # through the pot's carry to the burner: contacts with a fixture
            obs, *_ = env.step(policy(obs))
    compared, off, worst = probe.check()
    assert compared >= 20 and off == 0 and worst == 0.0
    _, off_unrestored, worst_unrestored = probe.check(restore=False)
    assert off_unrestored > 0 and worst_unrestored > 1e-3
    env.close()


def test_the_envs_time_splits_into_nested_parts(result):
    # Each part is a stage's own time (its nested stages subtracted): negative would mean a stage
    # is not where the split assumes it runs (e.g. the tracker outside sim.step).
    parts = result["in_env_parts_s"]
    assert all(sec >= 0 for sec in parts.values()), parts
    assert parts["IK (one QP per control step)"] > 0 and parts["dependency tracker (the rule labels)"] > 0
    cost = result["timing_us_per_call"]
    assert 0 < cost["inside"] + cost["outside"] < 20
    calls = result["timed_calls"]
    assert calls["env.step"] == result["skills"] and calls["skills"] == result["skills"]
    assert calls["physics"] >= result["physics_steps"] / 20  # at least one call per control step
    assert result["replay_check"]["compared"] > 0


def test_faster_arms_take_less_simulated_time(result):
    steps = [a["physics_steps_per_skill"] for a in result["arms"]]
    assert steps[-1] < steps[0]
    for a in result["arms"]:
        assert a["simulated_s_per_skill"] == pytest.approx(a["physics_steps_per_skill"] * 0.004)


def test_caps_follow_from_the_measured_step(result):
    us = result["options"][0]["us_per_step"]
    assert result["options"][0]["kitchen_physics"]
    assert [o["kitchen_physics"] for o in result["options"]].count(False) == 1  # multiccd off is marked
    for o in result["options"]:
        assert o["us_per_step"] > 0 and len(o["turns"]) == 1
    for a in result["arms"]:
        assert a["cap_skill_steps_per_s"] == pytest.approx(1e6 / (a["physics_steps_per_skill"] * us))
    # The env runs the replayed physics and more (IK, skills, facts, ~0.6x the physics besides): it
    # cannot step skills faster than its physics alone allows.
    assert result["env_over_physics"] > 1
    assert result["env_skill_steps_per_s"] < result["arms"][0]["cap_skill_steps_per_s"]


def test_report_names_every_row(floor, result):
    text = floor.report(result)
    for o in result["options"]:
        assert o["option"] in text
    for a in result["arms"]:
        assert f"cap {a['cap_skill_steps_per_s']:.0f} skill steps/s" in text


def test_bad_counts_get_a_usage_line(floor, monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["physics_floor.py", "--turns", "0"])
    with pytest.raises(SystemExit) as e:
        floor.main()
    assert e.value.code == 2
    assert "--turns must be >= 1, got 0" in capsys.readouterr().err
