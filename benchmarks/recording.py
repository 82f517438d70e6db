"""What recording an episode to rerun costs on the kitchen scene: time per control step and file size.

Drives the arm with a new random joint target every skill (no IK: the recorder's cost does not depend on
what moves the bodies), flips the burner colour every other skill (as the glow does), and times only the
recorder's own calls. Compares the recorder (episode buffered, sent as columns) with one `log` call per
body and step, and optionally adds camera frames.
Run: `python benchmarks/recording.py [--control-steps 5000] [--substeps 5] [--skill-steps 50] [--camera]`.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np

from elden_kitchen.scene import build_scene
from elden_kitchen.viz.recording import RecorderConfig, SceneRecorder, open_recording, rerun_module


def run(model, path: Path, args, mode: str, cameras: tuple[str, ...] = ()) -> tuple[float, float, int]:
    """(recorder seconds, physics seconds, file bytes) of one episode."""
    rr = rerun_module()
    data = mujoco.MjData(model)
    lo, hi = model.actuator_ctrlrange.T
    targets = lo + (hi - lo) * np.random.default_rng(0).random(
        (args.control_steps // args.skill_steps + 1, model.nu)
    )
    burner = model.geom("stove/burner").id
    stream = open_recording(path, recording_id="bench")
    rec = SceneRecorder(model, stream, RecorderConfig(cameras=cameras))
    bodies = [(rec.body_entities[int(b)], int(b)) for b in rec.moving_bodies]
    mujoco.mj_forward(model, data)
    clock = time.perf_counter
    spent = physics = 0.0
    t0 = clock()
    if mode == "columns":
        rec.begin_episode(data)
    spent += clock() - t0
    for k in range(args.control_steps):
        if k % args.skill_steps == 0:
            skill = k // args.skill_steps
            data.ctrl[:] = targets[skill]
            model.geom_rgba[burner, 0] = 0.2 + 0.8 * (skill % 2)
            t0 = clock()
            if mode == "columns":
                rec.next_skill(f"skill {skill}")
                rec.log_scalars({"reward": 0.0})
                rec.log_state("stove", "on" if skill % 2 else "off")
            spent += clock() - t0
        t0 = clock()
        mujoco.mj_step(model, data, nstep=args.substeps)
        physics += clock() - t0
        t0 = clock()
        if mode == "columns":
            rec.step(data)
            rec.log_scalars({"melt": k / args.control_steps, "cook": 0.0, "heat": 0.5})
        else:
            stream.set_time("control_step", sequence=k)
            stream.set_time("sim_time", duration=data.time)
            for entity, b in bodies:
                stream.log(
                    entity, rr.Transform3D(translation=data.xpos[b], quaternion=data.xquat[b][[1, 2, 3, 0]])
                )
        spent += clock() - t0
    t0 = clock()
    if mode == "columns":
        rec.end_episode()
    stream.flush()
    spent += clock() - t0
    rec.close()
    stream.disconnect()
    return spent, physics, path.stat().st_size


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--control-steps", type=int, default=5000, help="control steps per episode (100 skills of 50)"
    )
    ap.add_argument("--substeps", type=int, default=5, help="physics steps per control step")
    ap.add_argument("--skill-steps", type=int, default=50, help="control steps per skill")
    ap.add_argument(
        "--camera", action="store_true", help="also record the overview camera, 240x320 every 0.5 s"
    )
    args = ap.parse_args()
    model = build_scene().model
    n = args.control_steps
    with tempfile.TemporaryDirectory() as tmp:
        rows = [
            ("recorder (buffered, columns)", "columns", ()),
            ("one log call per body and step", "rows", ()),
        ]
        if args.camera:
            rows.append(("recorder + overview camera", "columns", ("overview",)))
        moving = len(SceneRecorder(model, open_recording(Path(tmp) / "probe.rrd")).moving_bodies)
        print(
            f"kitchen: {model.ngeom} geoms, {moving} moving bodies with geoms; episode of {n} control steps "
            f"x {args.substeps} physics steps ({n * args.substeps * model.opt.timestep:.0f} s simulated)"
        )
        for label, mode, cams in rows:
            spent, physics, size = run(model, Path(tmp) / f"{mode}.rrd", args, mode, cams)
            print(
                f"  {label:<32} {1e6 * spent / n:8.1f} us per control step ({spent:.2f} s per episode; "
                f"physics {1e6 * physics / n:.0f} us), file {size / 1e6:.2f} MB ({size / n:.0f} B per step)"
            )


if __name__ == "__main__":
    main()
