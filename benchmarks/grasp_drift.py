"""How far a held object moves in the grip over repeated carries, under physics variants, in one run.

    python benchmarks/grasp_drift.py [--object meatball] [--carries 8] [--seeds 3 7] \
        [--variants base impratio=100 pad_solimp_dmax=0.999 pad_slide=2 pad_spin=0.2 pad_condim=6]

Grasps the object on layout SEED, carries it MOVE_TO pot / MOVE_TO stove in turns, and prints its
offset from the tool centre in the tool frame [mm] after the last carry and the largest |x| (the
pads' long axis; the pads are 9 mm half-long, so an offset near 20 mm is a ball on the pad's edge).
Why: random-action fuzzing (tests/test_kitchen_env.py::test_random_actions_fuzz_300_episodes)
found a meatball that crept ~4 mm along the pads per carry until it squeezed out of the grip
mid-carry; a real rubber-padded gripper at ~20 N does not let a 35 g ball creep at all.
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

from elden_kitchen.kitchen_skills import (
    GRASP,
    MOVE_TO_BUTTER,
    MOVE_TO_MEATBALL,
    MOVE_TO_POT,
    MOVE_TO_STOVE,
    KitchenSkills,
)
from elden_kitchen.sim import KitchenSim


def _apply(model: mujoco.MjModel, variant: str) -> None:
    if variant == "base":
        return
    key, value = variant.split("=")
    pads = [
        g
        for g in range(model.ngeom)
        if (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or "").endswith("_pad")
    ]
    if key == "impratio":
        model.opt.impratio = float(value)
    elif key == "pad_solimp_dmax":
        model.geom_solimp[pads, 1] = float(value)
    elif key == "pad_slide":
        model.geom_friction[pads, 0] = float(value)
    elif key == "pad_spin":
        model.geom_friction[pads, 1] = float(value)
    elif key == "pad_condim":
        model.geom_condim[pads] = int(value)
    else:
        raise SystemExit(
            f"unknown variant {variant!r}: base, impratio=, pad_solimp_dmax=, pad_slide=, pad_spin=, pad_condim="
        )


def drift(variant: str, seed: int, obj: str, carries: int) -> tuple[np.ndarray, float]:
    sim = KitchenSim()
    sim.reset(seed)
    ks = KitchenSkills(sim)
    _apply(sim.model, variant)
    body = sim.ids.meatball_body if obj == "meatball" else sim.ids.butter_body
    for skill in (MOVE_TO_MEATBALL if obj == "meatball" else MOVE_TO_BUTTER, GRASP):
        r = ks.run(skill)
        if not r.success:
            raise SystemExit(f"layout {seed}: {r.name} failed ({r.reason}); pick another --seeds")
    offsets = []
    t0, sim0 = time.perf_counter(), sim.data.time
    for i in range(carries):
        ks.run(MOVE_TO_POT if i % 2 == 0 else MOVE_TO_STOVE)
        tool, rot = ks.controller.tool_pose()
        offsets.append(rot.T @ (sim.data.xpos[body] - tool))
        if ks.held() != obj:
            break
    return np.array(offsets) * 1e3, (time.perf_counter() - t0) / max(sim.data.time - sim0, 1e-9)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--object", default="meatball", choices=("meatball", "butter"))
    p.add_argument("--carries", type=int, default=8)
    p.add_argument("--seeds", type=int, nargs="+", default=[3, 7])
    p.add_argument("--variants", nargs="+", default=["base", "impratio=100", "pad_slide=2"])
    a = p.parse_args()
    print(
        "| variant | layout | carries held | offset x, y, z after the last [mm] | max abs x [mm] | wall / sim time |"
    )
    print("|---|---|---|---|---|---|")
    for variant in a.variants:
        for seed in a.seeds:
            o, ratio = drift(variant, seed, a.object, a.carries)
            print(
                f"| {variant} | {seed} | {len(o)} | {', '.join(f'{v:.1f}' for v in o[-1])} | "
                f"{np.abs(o[:, 0]).max():.1f} | {ratio:.3f} |"
            )


if __name__ == "__main__":
    main()
