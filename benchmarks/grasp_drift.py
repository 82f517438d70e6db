"""How far a held object moves in the grip over repeated carries, under physics variants, in one run.

    python benchmarks/grasp_drift.py [--object meatball] [--carries 8] [--seeds 3 7] \
        [--variants base impratio=100 noslip_iterations=30 pad_solref=0.008 pad_slide=2 ...]

Grasps the object on layout SEED, carries it MOVE_TO pot / MOVE_TO stove in turns, and prints its
offset from the tool centre in the tool frame [mm] after the last carry and the largest |x| (the
pads' long axis; the pads are 9 mm half-long, so an offset near 20 mm is a ball on the pad's edge).
Why: random-action fuzzing (tests/test_kitchen_env.py::test_random_actions_fuzz_300_episodes)
found a meatball that crept ~4 mm along the pads per carry until it squeezed out of the grip
mid-carry; a real rubber-padded gripper at ~20 N does not let a 35 g ball creep at all.

Variants: `impratio=`, `noslip_iterations=` (MuJoCo options: compiled into the scene's MJCF, since
setting noslip on a live model crashed MuJoCo 4.1.0), `pad_solimp_dmax=`, `pad_slide=`, `pad_spin=`,
`pad_condim=`, `pad_solref=` (the pads' contact time constant [s]; geom fields, set on the sim's
model). Each row prints the settings read back from the model the sim steps, so a variant that did
not reach it shows.

What it found (MuJoCo 4.1.0, layout 7, x after 8 carries): base 13.7 mm; impratio 100: 11.2;
noslip_iterations 10 or 30: 11.0; pad friction, condim, solimp: no change; finger damping 0, the
gripper's kv 0, the arm's joint damping 0: no change; pad solref 0.005 s (MuJoCo raises it to
2 x timestep = 0.008): 7.3; 0.02: the ball squeezes out after 4 carries. The creep rate follows the
contact's time constant, i.e. the damping b of MuJoCo's velocity-level friction (reference
acceleration -b v, no position term), and not its regularisation (impratio, noslip). With noslip the
ball still slides 1-4 mm/s along both pads at once during a carry. That fits a tangential
acceleration the constraint does not model: MuJoCo's constraint acceleration is J qacc without the
velocity-product term (J-dot qvel), and a ball carried on an arc around the arm's base at ~0.6 m/s
and ~0.5 m needs ~0.7 m/s^2 of centripetal acceleration, along the pads' long axis (the tool's x axis
points away from the base); friction then supplies it only by slipping at v = a / b ~ 3.5 mm/s, the
measured rate, outward along that axis, as measured.

The fix (session 6): the skills grip the ball a quarter turn from that heading, with the fingers'
slide axis along the arm's radius (`KitchenSkills.grasp_pose`), so the centripetal load presses the
ball into the outer pad. Layouts 1 / 3 / 7 / 11, 16 carries: before, the ball was lost after 12 / 15 /
10 / 9 carries (x 13.7 mm on layout 7 after 8); after, x after 16 carries 3.2 / -5.5 / -0.5 mm and
layout 11 lost after 13 (a residual ~0.4-0.7 mm per carry along the pads' long axis, which no physics
variant above changes: pad solref 0.008, impratio 100, noslip 10 all lose or creep the same there).
"""

from __future__ import annotations

import argparse
import re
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
from elden_kitchen.scene import Scene, SceneIds, build_scene
from elden_kitchen.sim import KitchenSim

OPTIONS = ("impratio", "noslip_iterations")
"""Variants that are MuJoCo options, compiled into the MJCF."""


def _pads(model: mujoco.MjModel) -> list[int]:
    return [
        g
        for g in range(model.ngeom)
        if (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or "").endswith("_pad")
    ]


def _scene(variant: str) -> Scene:
    """The kitchen, with the variant's MuJoCo option written into the `<option>` element."""
    if variant == "base" or variant.split("=")[0] not in OPTIONS:
        return build_scene()
    key, value = variant.split("=")
    base = build_scene()
    head, sep, tail = base.xml.partition("<option ")
    if not sep:
        raise SystemExit("the scene's MJCF has no <option> element")
    tail = re.sub(rf'\b{key}="[^"]*" ?', "", tail, count=1)
    xml = f'{head}<option {key}="{value}" {tail}'
    model = mujoco.MjModel.from_xml_string(xml)  # the composed MJCF needs no asset files
    return Scene(model=model, ids=SceneIds.from_model(model, base.entities), xml=xml, entities=base.entities)


def _apply(model: mujoco.MjModel, variant: str) -> None:
    if variant == "base" or variant.split("=")[0] in OPTIONS:
        return
    key, value = variant.split("=")
    pads = _pads(model)
    if key == "pad_solimp_dmax":
        model.geom_solimp[pads, 1] = float(value)
    elif key == "pad_slide":
        model.geom_friction[pads, 0] = float(value)
    elif key == "pad_spin":
        model.geom_friction[pads, 1] = float(value)
    elif key == "pad_condim":
        model.geom_condim[pads] = int(value)
    elif key == "pad_solref":
        model.geom_solref[pads, 0] = float(value)
    else:
        raise SystemExit(
            f"unknown variant {variant!r}: base, impratio=, noslip_iterations=, pad_solimp_dmax=, pad_slide=, "
            "pad_spin=, pad_condim=, pad_solref="
        )


def settings(model: mujoco.MjModel) -> str:
    """The settings a variant may change, read from `model`."""
    pad = _pads(model)[0]
    return (
        f"impratio {model.opt.impratio:g}, noslip {model.opt.noslip_iterations}, pad friction "
        f"{' '.join(f'{v:g}' for v in model.geom_friction[pad])}, condim {model.geom_condim[pad]}, solref "
        f"{' '.join(f'{v:g}' for v in model.geom_solref[pad])}, dmax {model.geom_solimp[pad, 1]:g}"
    )


def drift(variant: str, seed: int, obj: str, carries: int) -> tuple[np.ndarray, float, str]:
    sim = KitchenSim(_scene(variant))
    sim.reset(seed)
    ks = KitchenSkills(sim)
    _apply(sim.model, variant)
    live = settings(ks.controller.model)  # the model the skills step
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
    return np.array(offsets) * 1e3, (time.perf_counter() - t0) / max(sim.data.time - sim0, 1e-9), live


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--object", default="meatball", choices=("meatball", "butter"))
    p.add_argument("--carries", type=int, default=8)
    p.add_argument("--seeds", type=int, nargs="+", default=[3, 7])
    p.add_argument("--variants", nargs="+", default=["base", "impratio=100", "pad_slide=2"])
    a = p.parse_args()
    print(
        "| variant | layout | carries held | offset x, y, z after the last [mm] | max abs x [mm] | wall / sim "
        "time | the stepped model's settings |"
    )
    print("|---|---|---|---|---|---|---|")
    for variant in a.variants:
        for seed in a.seeds:
            o, ratio, live = drift(variant, seed, a.object, a.carries)
            print(
                f"| {variant} | {seed} | {len(o)} | {', '.join(f'{v:.1f}' for v in o[-1])} | "
                f"{np.abs(o[:, 0]).max():.1f} | {ratio:.3f} | {live} |"
            )


if __name__ == "__main__":
    main()
