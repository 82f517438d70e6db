"""Env throughput against the physics ceiling, measured in one run.

- Kitchen-v0 through `gymnasium.make`, one process: skill steps/s with the scripted policy (plus 20 %
  random skills), and the physics steps those skills ran; the physics-only time of the same number of
  bare `mj_step` calls on the same scene gives the ratio (env wall time / physics-only time).
- The same with 2 worker processes (SB3 SubprocVecEnv): total skill steps/s.
- KitchenLowLevel-v0: control steps/s with random actions, and its ratio to physics-only.

Run: `python benchmarks/env.py [--skills 300] [--low-steps 1000]`.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import mujoco
import numpy as np

import elden_kitchen  # noqa: F401
from elden_kitchen.layout import apply_layout, sample_layout
from elden_kitchen.scene import build_scene

KITCHEN = "elden_kitchen:elden_kitchen/Kitchen-v0"


def physics_only(nstep: int) -> float:
    """Seconds for `nstep` bare mj_step calls of the scene with the arm sweeping (the ceiling)."""
    scene = build_scene()
    m, d = scene.model, scene.make_data()
    apply_layout(m, d, scene.ids, sample_layout(0))
    home = d.ctrl.copy()
    t0 = time.perf_counter()
    for i in range(nstep):
        d.ctrl[:7] = home[:7] + 0.3 * np.sin(0.002 * i)
        mujoco.mj_step(m, d)
    return time.perf_counter() - t0


def skills_one_process(n_skills: int, seed: int = 0) -> tuple[float, int, int]:
    env = gym.make(KITCHEN)
    base = env.unwrapped
    policy = base.make_scripted_policy()
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    policy.reset()
    physics, done = 0, 0
    t0 = time.perf_counter()
    while done < n_skills:
        a = policy(obs) if rng.random() > 0.2 else int(rng.integers(9))
        steps0 = base.sim.data.time
        obs, _, term, trunc, info = env.step(a)
        physics += round((base.sim.data.time - steps0) / base.sim.model.opt.timestep)
        done += 1
        if term or trunc:
            obs, _ = env.reset()
            policy.reset()
    return time.perf_counter() - t0, done, physics


def skills_two_workers(n_skills: int) -> float:
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = make_vec_env(KITCHEN, n_envs=2, seed=0, vec_env_cls=SubprocVecEnv)
    venv.reset()
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for _ in range(n_skills // 2):
        venv.step(rng.integers(9, size=2))
    elapsed = time.perf_counter() - t0
    venv.close()
    return 2 * (n_skills // 2) / elapsed


def low_level(n: int) -> tuple[float, int]:
    env = gym.make("elden_kitchen/KitchenLowLevel-v0")
    env.action_space.seed(0)
    env.reset(seed=0)
    base = env.unwrapped
    t_sim0 = base.sim.data.time
    t0 = time.perf_counter()
    for _ in range(n):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()
    elapsed = time.perf_counter() - t0
    return elapsed, round((base.sim.data.time - t_sim0) / base.sim.model.opt.timestep)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skills", type=int, default=300, help="skill steps to time")
    ap.add_argument("--low-steps", type=int, default=1000, help="low-level control steps to time")
    args = ap.parse_args()

    wall, n, physics = skills_one_process(args.skills)
    ceiling = physics_only(physics)
    print(
        f"Kitchen-v0, 1 process: {n / wall:7.1f} skill steps/s ({wall / n * 1e3:.1f} ms per skill, {physics / n:.0f} physics steps each)"
    )
    print(
        f"  physics-only time of the same {physics} steps: {ceiling:.2f} s -> env / physics = {wall / ceiling:.2f}x"
    )
    two = skills_two_workers(args.skills)
    print(
        f"Kitchen-v0, 2 workers (SubprocVecEnv, random skills): {two:7.1f} skill steps/s total ({two / (n / wall):.2f}x one process)"
    )
    lw, lphys = low_level(args.low_steps)
    lceil = physics_only(lphys) if lphys else float("nan")
    print(
        f"KitchenLowLevel-v0: {args.low_steps / lw:7.1f} control steps/s; physics-only of its {lphys} steps "
        f"{lceil:.2f} s -> {lw / lceil:.2f}x"
    )


if __name__ == "__main__":
    main()
