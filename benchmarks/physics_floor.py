"""What the kitchen's physics alone allows: the skill steps/s a physics step's cost and a skill's
simulated time leave, before any of the env's own overhead (issue 13 items 1-2).

A skill step costs (physics steps per skill) x (time per physics step) of `mj_step` alone; one
process can never step skills faster than the inverse of that product, whatever the env does
around it. This measures both factors and the levers on each, in one run:

- Per physics step: the scripted mix (scripted policy + 20 % random skills, as in
  `benchmarks/env.py`) is run with `env.Probe` recording every control step (its start state, its
  commands and the model fields the kitchen changes: the layout's fixtures, the melted butter);
  those steps are replayed with bare `mj_step`, each with its own model fields, under MuJoCo's
  options that leave the kitchen's physics as it is up to the solver's tolerance (solver Newton /
  CG / PGS, dense or sparse Jacobians, constraint islands on or off), in `--turns` rounds, median
  per option. A replay restores each control step's recorded start, so an option's drift is bounded
  to one control step; that the kitchen's own options replay exactly the steps the env ran is
  checked and printed (`Probe.check`). One row is not a kitchen we ship and is marked so:
  `multiccd` off (the pot sinks 4 mm into the burner and rocks, assets/kitchen/README.md), an upper
  bound on what the flat contacts' extra points cost.
- The env's own stages: the same skills once more, with MuJoCo's step calls, IK, the dependency
  tracker, facts and cooking, the simulation's loop and the skills timed where the env makes them
  (only inside `env.step`), by the wall clock (`time.perf_counter`, ~0.2 us a call, where a
  thread-time call is a system call of 1-2 us: run it on an idle machine). Each stage's line is its
  own time, less the timing's own cost, measured on a no-op (the part inside a timed window off
  that stage, the part outside off its caller). The physics line is set against the same steps
  replayed by the same clock (median of `--turns`); the stages' sum against an untimed run of the
  same skills shows what the timing itself still adds.
- Per skill: physics steps per skill of the same mix, and whether the scripted policy still solves
  its episodes, under faster arm settings (`SkillParams`: an empty hand at 1.5 m/s and 10 m/s^2,
  below the Panda's rated 1.7 m/s and 13 m/s^2; then carrying at 1.5x the speed and 1.67x the
  acceleration; then lowering, grasp approach and presses 1.5x faster); the kitchen's own settings
  first.
- The cap: 1 / (physics steps per skill x the kitchen's us per step), in skill steps/s, for every
  arm setting, beside issue 13's 150. The env's own overhead comes on top.

Times are this thread's CPU time (`time.thread_time`) but for the stage timing. Run:
`python benchmarks/physics_floor.py [--skills 300] [--episodes 8] [--turns 3] [--seed 0]`.
"""

from __future__ import annotations

import argparse
import copy
import json
import logging
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import mujoco
import numpy as np

from elden_kitchen.kitchen_skills import KitchenSkillParams, KitchenSkills
from elden_kitchen.skills.ik import IKParams
from elden_kitchen.skills.params import SkillParams

sys.path.insert(0, str(Path(__file__).parent))
from env import KITCHEN, Probe, step_skills

wall = time.perf_counter
TARGET = 150.0  # issue 13 item 1: skill steps/s in one process

# (name, whether it is the kitchen's physics, how to set it on a copy of the model)
_D = mujoco.mjtDisableBit
OPTIONS: tuple[tuple[str, bool, Any], ...] = (
    ("Newton, Jacobian auto (dense here): the kitchen's", True, lambda m: None),
    ("CG solver", True, lambda m: setattr(m.opt, "solver", mujoco.mjtSolver.mjSOL_CG)),
    ("PGS solver", True, lambda m: setattr(m.opt, "solver", mujoco.mjtSolver.mjSOL_PGS)),
    ("sparse Jacobians", True, lambda m: setattr(m.opt, "jacobian", mujoco.mjtJacobian.mjJAC_SPARSE)),
    ("constraint islands off", True, lambda m: setattr(m.opt, "disableflags", m.opt.disableflags | int(_D.mjDSBL_ISLAND))),
    ("multiccd off (NOT the kitchen: the pot sinks into the burner)", False,
     lambda m: setattr(m.opt, "disableflags", m.opt.disableflags | int(_D.mjDSBL_MULTICCD))),
)  # fmt: skip

# (name, SkillParams fields, IK collision detection distance [m]: it must exceed a control step's motion)
ARM: tuple[tuple[str, dict[str, float], float | None], ...] = (
    ("the kitchen's arm (SkillParams defaults)", {}, None),
    ("empty hand at 1.5 m/s, 10 m/s^2 (a Panda's rating: 1.7, 13)", {"move_speed": 1.5, "move_accel": 10.0}, 0.15),
    ("+ carrying at 0.9 m/s, 2.5 m/s^2 (1.5x, 1.67x)",
     {"move_speed": 1.5, "move_accel": 10.0, "carry_speed": 0.9, "carry_accel": 2.5}, 0.15),
    ("+ lowering, grasp approach and press 1.5x faster",
     {"move_speed": 1.5, "move_accel": 10.0, "carry_speed": 0.9, "carry_accel": 2.5,
      "lower_speed": 0.75, "slow_speed": 0.3, "press_speed": 0.15}, 0.15),
)  # fmt: skip


def make_env(fields: dict[str, float], detection: float | None) -> gym.Env:
    """Kitchen-v0 whose skills run with `SkillParams(**fields)` (the kitchen's defaults when empty)."""
    env = gym.make(KITCHEN)
    if fields:
        ik = IKParams() if detection is None else IKParams(collision_detection_distance=detection)
        base = env.unwrapped
        # Nothing else holds the skills of a rule-labelled env (the scripted policy is made after this);
        # a counterfactual labeller would keep the old ones.
        assert base._labeller is None, "make_env swaps the skills of a rule-labelled env only"
        base.skills = KitchenSkills(base.sim, KitchenSkillParams(skills=SkillParams(ik=ik, **fields)))
    return env


class _Timed:
    """Within the block, each of `PARTS` adds its wall time to `seconds[key]` and its calls to
    `calls[key]` while an `env.step` runs (resets are not counted): MuJoCo's step functions
    (KitchenSim._run looks them up on every call, so the env's own physics is what is timed) and the
    env's other stages. Make the env inside the block: the tracker's bound `observe` is taken then.
    A timed call's own cost is measured on a no-op when the block opens: `inside` [s] falls in the
    call's own window, `outside` [s] in its caller's."""

    ROOT = "env.step"

    def __init__(self) -> None:
        self.seconds: dict[str, float] = dict.fromkeys((key for _, _, key in PARTS), 0.0)
        self.calls: dict[str, int] = dict.fromkeys(self.seconds, 0)
        self.inside = self.outside = 0.0
        self._active = 0
        self._orig: list[tuple[Any, str, Any]] = []

    def _wrap(self, f: Any, key: str) -> Any:
        seconds, calls, root = self.seconds, self.calls, key == self.ROOT

        def timed(*args: Any, **kwargs: Any) -> Any:
            if not (self._active or root):
                return f(*args, **kwargs)
            self._active += 1
            t = wall()
            try:
                return f(*args, **kwargs)
            finally:
                seconds[key] += wall() - t
                calls[key] += 1
                self._active -= 1

        return timed

    @staticmethod
    def calibrate(n: int = 50_000) -> tuple[float, float]:
        """(inside, outside) [s]: what one timed call adds within its window and around it, from
        `n` calls of a wrapped no-op against the bare one (medians of 5 rounds)."""

        def noop() -> None:
            return None

        ins, outs = [], []
        for _ in range(5):
            probe = _Timed.__new__(_Timed)
            probe.seconds, probe.calls, probe._active = {"x": 0.0}, {"x": 0}, 1
            wrapped = _Timed._wrap(probe, noop, "x")
            t = wall()
            for _ in range(n):
                noop()
            bare = wall() - t
            t = wall()
            for _ in range(n):
                wrapped()
            total = wall() - t
            ins.append(max(0.0, (probe.seconds["x"] - bare) / n))
            outs.append(max(0.0, (total - probe.seconds["x"]) / n))
        return float(np.median(ins)), float(np.median(outs))

    def __enter__(self) -> _Timed:
        self.inside, self.outside = self.calibrate()
        try:
            for owner, name, key in PARTS:
                f = getattr(owner, name)
                self._orig.append((owner, name, f))
                setattr(owner, name, self._wrap(f, key))
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        for owner, name, f in reversed(self._orig):
            setattr(owner, name, f)
        self._orig.clear()


def _parts() -> tuple[tuple[Any, str, str], ...]:
    from elden_kitchen.dependencies import DependencyTracker
    from elden_kitchen.envs.kitchen import KitchenEnv
    from elden_kitchen.sim import KitchenSim
    from elden_kitchen.skills.ik import ArmIK

    physics = tuple((mujoco, name, "physics") for name in ("mj_step", "mj_step1", "mj_step2"))
    return (
        *physics,
        (KitchenEnv, "step", "env.step"),
        (KitchenSkills, "perform", "skills"),
        (KitchenSim, "step", "sim.step"),
        (ArmIK, "_solve_step", "IK"),
        (DependencyTracker, "observe", "dependency tracker"),
        (KitchenSim, "_advance", "facts + cooking"),
    )


PARTS = _parts()


# Each timed stage's caller among the timed stages: a child's timing cost falls in its parent's time.
PARENT = {
    "physics": "sim.step", "dependency tracker": "sim.step", "facts + cooking": "sim.step",
    "IK": "skills", "sim.step": "skills", "skills": "env.step",
}  # fmt: skip


def split(
    seconds: dict[str, float], calls: dict[str, int], inside: float, outside: float
) -> dict[str, float]:
    """The timed stages without what they contain (env.step > skills > sim.step > physics, tracker,
    facts; skills > IK): the seconds each part spends itself, each less the timing's cost (`inside`
    per call of its own, `outside` per timed call it makes). A melt's own `mj_step1` inside
    `_advance` (once an episode at most) counts as physics and stays in facts + cooking's time."""
    own = {key: sec - inside * calls[key] for key, sec in seconds.items()}
    for child, parent in PARENT.items():
        own[parent] -= seconds[child] + outside * calls[child]
    return {
        "physics (mj_step)": own["physics"],
        "IK (one QP per control step)": own["IK"],
        "the simulation's own loop (ramp, ctrl, warnings, predicates)": own["sim.step"],
        "the skills' own Python (paths, contacts, checks)": own["skills"],
        "dependency tracker (the rule labels)": own["dependency tracker"],
        "facts + cooking": own["facts + cooking"],
        "the env around the skill (observation, reward, info)": own["env.step"],
    }


def scripted(env: gym.Env, episodes: int, seed: int) -> tuple[int, list[int]]:
    """(episodes the scripted policy solved, skills each took) on seeds seed, seed + 1, ..."""
    base = env.unwrapped
    solved, lengths = 0, []
    for s in range(seed, seed + episodes):
        obs, _ = env.reset(seed=s)
        policy = base.make_scripted_policy()
        policy.reset()
        term = trunc = False
        k = 0
        while not (term or trunc):  # the env's time limit ends every episode
            obs, reward, term, trunc, _ = env.step(policy(obs))
            k += 1
        solved += bool(term and reward > 0)
        lengths.append(k)
    return solved, lengths


def run(skills: int, episodes: int, turns: int, seed: int) -> dict[str, Any]:
    env = gym.make(KITCHEN)  # untimed and unprobed, as benchmarks/env.py's figure
    busy, busy_wall, steps = step_skills(env, "mix", skills, seed)
    env.close()
    env = gym.make(KITCHEN)
    probe = Probe(env)
    _, _, probed_steps = step_skills(env, "mix", skills, seed)
    model = env.unwrapped.sim.model
    env.close()
    with _Timed() as timed:  # the same skills again, the env's own stages timed
        env = gym.make(KITCHEN)
        _, _, timed_steps = step_skills(env, "mix", skills, seed)
        env.close()
    assert probed_steps == steps == timed_steps, "the probed and timed runs must repeat the first one"
    compared, off, worst = probe.check()
    replay_wall = float(np.median([probe.replay(timer=wall)[0] for _ in range(turns)]))
    logging.getLogger("absl").setLevel(logging.ERROR)  # PGS diverges on some steps: the time is still its
    times: dict[str, list[float]] = {name: [] for name, _, _ in OPTIONS}
    unrestored: list[float] = []  # the replay as benchmarks/env.py ran it before session 17
    for _ in range(turns):
        for name, _, apply in OPTIONS:
            m = copy.deepcopy(model)
            apply(m)
            seconds, replayed = probe.replay(m)
            times[name].append(1e6 * seconds / replayed)
        seconds, replayed = probe.replay(copy.deepcopy(model), restore=False)
        unrestored.append(1e6 * seconds / replayed)
    options = [
        {"option": name, "kitchen_physics": same, "us_per_step": float(np.median(times[name])),
         "turns": times[name]}
        for name, same, _ in OPTIONS
    ]  # fmt: skip
    us = options[0]["us_per_step"]
    arms = []
    for name, fields, detection in ARM:
        arm_env = make_env(fields, detection)
        _, _, arm_steps = step_skills(arm_env, "mix", skills, seed)
        solved, lengths = scripted(arm_env, episodes, seed)
        arm_env.close()
        per_skill = arm_steps / skills
        arms.append({
            "arm": name, "fields": fields, "physics_steps_per_skill": per_skill,
            "simulated_s_per_skill": per_skill * float(model.opt.timestep),
            "scripted_solved": solved, "episodes": episodes, "scripted_median_skills": float(np.median(lengths)),
            "cap_skill_steps_per_s": 1e6 / (per_skill * us),
        })  # fmt: skip
    return {
        "skills": skills, "seed": seed, "turns": turns,
        "env_skill_steps_per_s": skills / busy, "physics_steps": steps,
        "env_over_physics": busy / (steps * us * 1e-6), "options": options, "arms": arms,
        "unrestored_us_per_step": float(np.median(unrestored)),
        "replay_check": {"compared": compared, "not_exact": off, "largest_difference": worst},
        "in_env_parts_s": split(timed.seconds, timed.calls, timed.inside, timed.outside),
        "in_env_timed_s": timed.seconds["env.step"], "untimed_wall_s": busy_wall, "replay_wall_s": replay_wall,
        "timing_us_per_call": {"inside": 1e6 * timed.inside, "outside": 1e6 * timed.outside},
        "timed_calls": timed.calls,
    }  # fmt: skip


def report(r: dict[str, Any]) -> str:
    us = r["options"][0]["us_per_step"]
    parts = r["in_env_parts_s"]
    phys = parts["physics (mj_step)"]
    total = sum(parts.values())
    rest = total - phys
    chk, cost = r["replay_check"], r["timing_us_per_call"]
    lines = [
        f"Kitchen-v0, scripted + 20 % random, {r['skills']} skills (seed {r['seed']}): {r['env_skill_steps_per_s']:.1f} "
        f"skill steps/s through env.step, {r['physics_steps'] / r['skills']:.1f} physics steps per skill; "
        f"env / physics-only {r['env_over_physics']:.2f}x",
        f"  the replay: {chk['compared']} control steps compared with the env's, {chk['not_exact']} not exact (the "
        f"butter melted in them), largest state difference {chk['largest_difference']:.3g}",
        f"  the env's own stages by the wall clock, in a repeat of the same skills (a timed call costs "
        f"{cost['inside']:.2f} us in its window and {cost['outside']:.2f} us around it, both taken out):",
        f"    {'physics (mj_step)':62s} {phys:6.2f} s  {phys / r['replay_wall_s']:.2f}x the same steps replayed "
        f"({r['replay_wall_s']:.2f} s)",
        *(
            f"    {part:62s} {sec:6.2f} s  {sec / phys:.2f}x the physics"
            for part, sec in list(parts.items())[1:]
        ),
        f"    {'everything but the physics':62s} {rest:6.2f} s  {rest / phys:.2f}x the physics",
        f"    the stages' sum {total:.2f} s against {r['untimed_wall_s']:.2f} s of env.step untimed: the timing still "
        f"adds {total - r['untimed_wall_s']:+.2f} s",
        f"per physics step, bare mj_step on the recorded steps (thread time, median of {r['turns']} turns):",
    ]
    for o in r["options"]:
        lines.append(f"  {o['option']:64s} {o['us_per_step']:6.1f} us  ({o['us_per_step'] / us:.2f}x)")
    old, label = (
        r["unrestored_us_per_step"],
        "(the same, on the last episode's model: the replay before s17)",
    )
    lines.append(f"  {label:64s} {old:6.1f} us  ({old / us:.2f}x)")
    lines.append(f"per skill, and the physics-only cap at {us:.1f} us per step (issue 13 asks {TARGET:.0f}):")
    for a in r["arms"]:
        lines.append(
            f"  {a['arm']:64s} {a['physics_steps_per_skill']:6.1f} steps ({a['simulated_s_per_skill']:.2f} s), "
            f"scripted {a['scripted_solved']}/{a['episodes']} solved in a median {a['scripted_median_skills']:.0f} "
            f"skills -> cap {a['cap_skill_steps_per_s']:.0f} skill steps/s"
        )
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--skills", type=int, default=300, help="skills of the mix per measurement")
    p.add_argument("--episodes", type=int, default=8, help="scripted episodes per arm setting")
    p.add_argument("--turns", type=int, default=3, help="rounds of the per-step options")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", type=Path, help="also write the figures here")
    a = p.parse_args()
    for flag in ("skills", "episodes", "turns"):
        if getattr(a, flag) < 1:
            p.error(f"--{flag} must be >= 1, got {getattr(a, flag)}")
    r = run(a.skills, a.episodes, a.turns, a.seed)
    print(report(r))
    if a.json:
        a.json.write_text(json.dumps(r, indent=1) + "\n")


if __name__ == "__main__":
    main()
