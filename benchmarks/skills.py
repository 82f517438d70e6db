"""What a kitchen skill costs: wall time per skill, IK time per call, control steps, and the ratio of a
skill's wall time to the physics-only time of the same physics steps.

Runs the scripted policy for a few episodes, each twice: once bare, for the wall time of every skill,
then again (the simulation is deterministic: the same skills from the same states) with a probe. For
every skill the probe records each `KitchenSim.step` call the controller made (the commands at its
start, the ramp target, the number of physics steps), then replays the same per-physics-step commands
from the skill's start state with bare `mj_step` calls on a scratch `MjData` of the same model, right
after the skill: that is the physics-only time of exactly those steps (the commands are precomputed,
so the replay costs one `ctrl` write and one `mj_step` per physics step, or one `mj_step(nstep=n)`
while they are held). The ratios use the bare wall time; the probed one (which carries the probe's
own cost, and a cold cache after each replay) is printed beside them. A probed skill's time splits
into the IK (timed per call), the simulation wrapper (`KitchenSim.step`: the ramp, facts and cooking,
minus the replayed physics) and the rest (the controller, the skill's planning, the probe).

Times are this thread's CPU time by default (`--clock cpu`, `time.thread_time`): on a shared machine
other processes then do not inflate them, and on an idle core they equal wall time (`--clock wall`).
Run: `python benchmarks/skills.py [--episodes 5] [--seed 0] [--fact-substeps K] [--clock cpu|wall]`;
pin it to one core for stable figures: `taskset -c 0 python benchmarks/skills.py`.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from collections import defaultdict

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np

from elden_kitchen.kitchen_skills import SKILL_NAMES, KitchenSkillParams, KitchenSkills
from elden_kitchen.policy import ScriptedPolicy
from elden_kitchen.sim import KitchenSim

_STATE = mujoco.mjtState.mjSTATE_INTEGRATION
clock = time.thread_time


class _Probe:
    """Times the IK and the sim's step calls, and records the commands of one skill."""

    def __init__(self, skills: KitchenSkills):
        self.skills, self.sim = skills, skills.sim
        ctl = skills.controller
        self.ik_times: list[float] = []
        self.step_time = 0.0
        self.calls = 0
        self.commands: list[tuple[np.ndarray, np.ndarray | None, int]] = []
        sim_step, data = ctl.step_fn, self.sim.data

        def timed(ik_step):
            def run(*args, **kwargs):
                t = clock()
                out = ik_step(*args, **kwargs)
                self.ik_times.append(clock() - t)
                return out

            return run

        def timed_step(n: int, ctrl: np.ndarray | None = None) -> None:
            self.commands.append((data.ctrl.copy(), None if ctrl is None else np.array(ctrl), n))
            self.calls += 1
            t = clock()
            sim_step(n, ctrl)
            self.step_time += clock() - t

        self._bare = (ctl.ik.step, ctl.ik.step_down, ctl.step_fn)
        self._timed = (timed(ctl.ik.step), timed(ctl.ik.step_down), timed_step)

    def attach(self, on: bool) -> None:
        ctl = self.skills.controller
        ctl.ik.step, ctl.ik.step_down, ctl.step_fn = self._timed if on else self._bare  # type: ignore[method-assign]

    def start(self) -> np.ndarray:
        self.commands.clear()
        self.step_time = 0.0
        m, d = self.sim.model, self.sim.data
        state = np.empty(mujoco.mj_stateSize(m, _STATE))
        mujoco.mj_getState(m, d, state, _STATE)
        return state

    def replay(self, state: np.ndarray, scratch: mujoco.MjData) -> float:
        """Physics-only seconds of the recorded commands from `state`."""
        m = self.sim.model
        steps: list[tuple[np.ndarray, int]] = []
        for start, target, n in self.commands:
            if target is None:
                steps.append((start, n))
            else:  # KitchenSim.step's ramp, precomputed
                steps.extend(((target - start) * (i / n) + start, 1) for i in range(1, n))
                steps.append((target, 1))
        mujoco.mj_setState(m, scratch, state, _STATE)
        mujoco.mj_forward(m, scratch)
        step = mujoco.mj_step
        t = clock()
        for ctrl, n in steps:
            scratch.ctrl[:] = ctrl
            step(m, scratch, nstep=n)
        return clock() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-skills", type=int, default=100)
    ap.add_argument(
        "--fact-substeps", type=int, default=None, help="KitchenSim fact_substeps (default: the sim's own)"
    )
    ap.add_argument("--control-dt", type=float, default=None, help="SkillParams.control_dt [s]")
    ap.add_argument("--clock", choices=("cpu", "wall"), default="cpu", help="thread CPU time or wall time")
    args = ap.parse_args()
    global clock
    clock = time.thread_time if args.clock == "cpu" else time.perf_counter

    sim = KitchenSim() if args.fact_substeps is None else KitchenSim(fact_substeps=args.fact_substeps)
    params = KitchenSkillParams()
    if args.control_dt is not None:
        detect = max(
            params.skills.ik.collision_detection_distance, 1.3 * params.skills.move_speed * args.control_dt
        )
        ik = dataclasses.replace(params.skills.ik, collision_detection_distance=detect)
        skill_params = dataclasses.replace(params.skills, control_dt=args.control_dt, ik=ik)
        params = dataclasses.replace(params, skills=skill_params)
    skills = KitchenSkills(sim, params)
    policy = ScriptedPolicy(sim, skills)
    probe = _Probe(skills)
    scratch = mujoco.MjData(sim.model)
    # Per skill: bare wall, probed wall, physics-only, KitchenSim.step time [s], control and physics steps.
    rows: dict[str, list[tuple[float, float, float, float, int, int]]] = defaultdict(list)
    episodes = []
    ik_total = 0.0
    for ep in range(args.episodes):
        # Bare: the wall time of each skill, without the probe's own cost.
        probe.attach(False)
        sim.reset(args.seed + ep)
        policy.reset()
        actions, walls = [], []
        for _ in range(args.max_skills):
            actions.append(policy())
            t = clock()
            skills.run(actions[-1])
            walls.append(clock() - t)
            if sim.predicates.success or sim.predicates.failed:
                break
        # Probed: the same episode again, for the IK and step times, the commands and their replay.
        probe.attach(True)
        sim.reset(args.seed + ep)
        policy.reset()
        n_skills = 0
        for expected, wall in zip(actions, walls):
            action = policy()
            if action != expected:
                raise RuntimeError("the probed episode took another course than the bare one")
            state = probe.start()
            n_ik = len(probe.ik_times)
            t = clock()
            result = skills.run(action)
            probed = clock() - t
            ik = float(np.sum(probe.ik_times[n_ik:]))
            ik_total += ik
            physics = probe.replay(state, scratch)
            row = (wall, probed, physics, probe.step_time, result.control_steps, result.physics_steps)
            rows[SKILL_NAMES[action]].append(row)
            rows["(all)"].append(row)
            n_skills += 1
            if sim.predicates.success or sim.predicates.failed:
                break
        episodes.append((sim.predicates.success, n_skills, sim.time))

    ts = sim.model.opt.timestep
    ctl = skills.controller
    print(
        f"kitchen skills, {args.episodes} episodes from seed {args.seed}: physics step {ts * 1e3:g} ms, "
        f"control step {ctl.dt * 1e3:g} ms ({ctl.n_physics} physics steps), KitchenSim fact_substeps "
        f"{sim.fact_substeps}; times are {'thread CPU' if args.clock == 'cpu' else 'wall'} time"
    )
    ok = [e for e in episodes if e[0]]
    print(
        f"  episodes solved {len(ok)}/{len(episodes)}; skills per episode "
        f"{np.median([e[1] for e in episodes]):.0f} (median); simulated {np.median([e[2] for e in episodes]):.1f} s"
    )
    print(
        f"{'skill':18s} {'n':>4s} {'wall ms':>8s} {'p90':>7s} {'ctrl st':>8s} {'phys st':>8s} "
        f"{'phys ms':>8s} {'ratio':>6s} {'vs sim':>7s}"
    )
    for name in [*SKILL_NAMES, "(all)"]:
        r = np.array(rows.get(name, []), dtype=float).reshape(-1, 6)
        if not len(r):
            continue
        sk_wall, sk_phys, sk_step = r[:, 0], r[:, 2], r[:, 3]
        print(
            f"{name:18s} {len(r):4d} {np.median(sk_wall) * 1e3:8.2f} {np.percentile(sk_wall, 90) * 1e3:7.2f} "
            f"{np.median(r[:, 4]):8.0f} {np.median(r[:, 5]):8.0f} {np.median(sk_phys) * 1e3:8.2f} "
            f"{sk_wall.sum() / sk_phys.sum():6.2f} {sk_wall.sum() / sk_step.sum():7.2f}"
        )
    r = np.array(rows["(all)"], dtype=float)
    wall, probed, phys, step = (float(r[:, i].sum()) for i in range(4))
    ik_calls = np.array(probe.ik_times)
    print(
        f"IK: {np.median(ik_calls) * 1e6:.0f} us per call (median; p90 {np.percentile(ik_calls, 90) * 1e6:.0f} us), "
        f"{len(ik_calls)} calls"
    )
    n_ctrl = int(r[:, 4].sum())
    print(
        f"KitchenSim.step calls: {probe.calls / max(n_ctrl, 1):.2f} per control step; "
        f"{len(ik_calls)} IK steps, {n_ctrl} control steps"
    )
    print(
        f"where a probed skill's time goes: physics {phys / probed:.0%}, KitchenSim.step overhead "
        f"{(step - phys) / probed:.0%}, IK {ik_total / probed:.0%}, controller and probe "
        f"{(probed - step - ik_total) / probed:.0%}"
    )
    print(
        f"ratio of skill wall time to physics-only time (bare mj_step): {wall / phys:.2f}x overall "
        f"({probed / phys:.2f}x probed); to KitchenSim.step time: {wall / step:.2f}x "
        f"({probed / step:.2f}x probed); KitchenSim.step to bare mj_step: {step / phys:.2f}x"
    )
    print(
        f"median skill {np.median(r[:, 0]) * 1e3:.2f} ms, p90 {np.percentile(r[:, 0], 90) * 1e3:.2f} ms; "
        f"physics {phys / max(r[:, 5].sum(), 1) * 1e6:.1f} us per step"
    )


if __name__ == "__main__":
    main()
