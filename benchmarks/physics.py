"""Physics-only throughput of the kitchen scene: the ceiling every env and skill figure is compared to.

Prints steps/s single-threaded (arm resting and arm moving along a smooth joint trajectory), the same
open-loop trajectories through `mujoco.rollout` with 1 and 2 threads, and the simulated-to-wall-clock
ratio. Run: `python benchmarks/physics.py [--seconds 3] [--repeats 3]`.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np
from mujoco import rollout

from elden_kitchen.layout import apply_layout, sample_layout
from elden_kitchen.scene import build_scene


def moving_controls(model, ids, home: np.ndarray, nstep: int) -> np.ndarray:
    """(nstep, nu) smooth joint targets sweeping the arm over the counter and opening/closing the hand."""
    t = np.arange(nstep) * model.opt.timestep
    ctrl = np.tile(np.concatenate([home[:7], [0.04]]), (nstep, 1))
    ctrl[:, 0] += 0.6 * np.sin(0.8 * t)
    ctrl[:, 1] += 0.25 * np.sin(0.6 * t)
    ctrl[:, 3] += 0.3 * np.sin(0.7 * t)
    ctrl[:, 7] = 0.02 + 0.02 * np.cos(1.5 * t)
    return ctrl


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="simulated seconds per measurement")
    ap.add_argument("--repeats", type=int, default=3, help="repeats (the median is printed)")
    args = ap.parse_args()

    scene = build_scene()
    m, ids = scene.model, scene.ids
    d = scene.make_data()
    apply_layout(m, d, ids, sample_layout(0))
    mujoco.mj_step(m, d, nstep=100)
    home = np.concatenate([d.qpos[ids.arm_qpos], d.qpos[ids.finger_qpos]])
    nstep = round(args.seconds / m.opt.timestep)
    ctrl = moving_controls(m, ids, home, nstep)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.zeros(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, state0, spec)

    def loop(moving: bool) -> float:
        times = []
        for _ in range(args.repeats):
            mujoco.mj_setState(m, d, state0, spec)
            t = time.perf_counter()
            for i in range(nstep):
                if moving:
                    d.ctrl[:] = ctrl[i]
                mujoco.mj_step(m, d)
            times.append(time.perf_counter() - t)
        return nstep / float(np.median(times))

    def batched(nthread: int, nbatch: int) -> float:
        times = []
        states = np.tile(state0, (nbatch, 1))
        controls = np.tile(ctrl, (nbatch, 1, 1))
        with rollout.Rollout(nthread=nthread) as r:
            for _ in range(args.repeats):
                t = time.perf_counter()
                r.rollout([m] * nbatch, [mujoco.MjData(m) for _ in range(max(1, nthread))], states, controls)
                times.append(time.perf_counter() - t)
        return nbatch * nstep / float(np.median(times))

    static, moving = loop(False), loop(True)
    r1, r2 = batched(1, 2), batched(2, 2)
    dt = m.opt.timestep
    print(f"kitchen scene: nq={m.nq} nv={m.nv} nu={m.nu} ngeom={m.ngeom}, timestep {dt * 1e3:.1f} ms")
    print(f"{'measurement':44s} {'steps/s':>10s} {'sim/wall':>9s}")
    for name, sps in (
        ("single thread, arm resting", static),
        ("single thread, arm moving (the ceiling)", moving),
        ("mujoco.rollout, 1 thread, 2 trajectories", r1),
        ("mujoco.rollout, 2 threads, 2 trajectories", r2),
    ):
        print(f"{name:44s} {sps:10,.0f} {sps * dt:8.1f}x")
    print(f"2-thread speed-up over 1 thread: {r2 / r1:.2f}x")


if __name__ == "__main__":
    main()
