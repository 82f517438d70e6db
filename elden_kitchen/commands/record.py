"""`elden-kitchen record`: run a policy in Kitchen-v0 and write every control step to a rerun `.rrd`.

Per control step: every visible geom's pose; melt, cook progress and burner heat as time series; stove,
butter and meatball states as state timelines. Per skill: the skill and its outcome as text, reward and
normalized stage, and the ground-truth local dependency graph (with `--dynamics MODEL`, the model's
predicted graph and score matrix beside it). Replay with `elden-kitchen replay FILE.rrd`.

Every input (the policy, the dynamics model, the output path) is checked before anything is written.
The recording goes to a temp file beside `--out` and replaces it only once the last episode is
written, so a failed run leaves an existing file as it was. A trained policy (`--policy RUN`: a
`train` run folder, its checkpoint.pt or its policy.zip, the rule `evaluate` follows too) sees the
observations encoded as its run's saved config says.
"""

from __future__ import annotations

import os
import secrets
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from .checks import check_output_file, check_seed

ENV_ID = "elden_kitchen/Kitchen-v0"


@dataclass(frozen=True)
class Config:
    policy: str = field(
        default="scripted",
        metadata={
            "help": "'scripted', 'random', or a trained policy: a `train` run folder, its checkpoint.pt or "
            "its policy.zip (as for `evaluate`)"
        },
    )
    episodes: int = field(default=1, metadata={"help": "episodes to record"})
    seed: int = field(default=0, metadata={"help": "episode k is reset with seed + k"})
    out: str = field(default="episode.rrd", metadata={"help": "output .rrd file"})
    max_skills: int = field(default=100, metadata={"help": "at most this many skills per episode"})
    camera: bool = field(
        default=False, metadata={"help": "also log overview camera frames (slow: software GL)"}
    )
    dynamics: str = field(
        default="", metadata={"help": "a trained ELDEN dynamics model file: log its predicted graphs"}
    )

    def __post_init__(self) -> None:
        if self.episodes < 1 or self.max_skills < 1:
            raise ConfigError(
                f"--episodes and --max-skills must be >= 1, got {self.episodes}, {self.max_skills}"
            )
        if self.policy not in ("scripted", "random") and not Path(self.policy).exists():
            raise ConfigError(
                f"--policy must be 'scripted', 'random' or a `train` run folder, its checkpoint.pt or its "
                f"policy.zip; {self.policy!r} does not exist"
            )
        if self.dynamics and not Path(self.dynamics).is_file():
            raise ConfigError(f"--dynamics {self.dynamics!r} is not a file; pass a dynamics.pt of `train`")
        check_seed(self.seed, span=self.episodes)
        check_output(self.out)


def check_output(out: str) -> Path:
    """The output path, if a recording can be written there; else ConfigError saying why."""
    check_output_file(out)
    if Path(out).suffix != ".rrd":
        raise ConfigError(f"--out {out!r} must end in .rrd, e.g. episode.rrd")
    return Path(out)


class _RandomPolicy:
    def __init__(self, env, seed: int):
        self.space = env.action_space
        self.space.seed(seed)

    def reset(self) -> None:
        pass

    def __call__(self, obs) -> int:
        return int(self.space.sample())


class _TrainedPolicy:
    """A `train` run's policy on Kitchen-v0's observations (most likely action)."""

    def __init__(self, path: str):
        from ..errors import require

        require("stable_baselines3", "agent", "recording a trained policy")
        from ..agent.explore.policy import load_policy
        from .train import agent_errors_as_config_errors

        self.trained = agent_errors_as_config_errors(load_policy)(path)
        if self.trained.env != ENV_ID:
            raise ConfigError(
                f"policy {str(self.trained.source)!r} was trained on {self.trained.env}; record runs "
                f"{ENV_ID}: pass a policy trained on {ENV_ID} (or evaluate this one with "
                f"`elden-kitchen evaluate {path}`)"
            )

    def reset(self) -> None:
        pass

    def __call__(self, obs) -> int:
        return int(self.trained.act(obs, deterministic=True))


def _scorer(path: str, spec):
    from ..errors import require

    require("torch", "agent", "logging predicted dependency graphs")
    import numpy as np

    from ..agent.graph import dependency_scores
    from ..agent.model import EnsembleDynamics
    from ..agent.spec import SpecView
    from .train import agent_errors_as_config_errors

    model = agent_errors_as_config_errors(EnsembleDynamics.load)(path)
    want = SpecView.of(spec)
    if model.spec != want:
        raise ConfigError(
            f"--dynamics {path!r} models factors {list(model.spec.names)}, not {ENV_ID}'s "
            f"{list(want.names)}: pass the dynamics.pt of a {ENV_ID} run"
        )

    def score(obs, action, next_obs):
        flat = spec.flatten(obs)[None]
        return (
            dependency_scores(model, flat, np.asarray([action])).mean(dim=1)[0].numpy()
        )  # (N, N + 1), ensemble mean

    return score, float(model.config.epsilon)


class _SkillText:
    """The log's line for a skill: its name and outcome; a DROP with an empty hand (the scripted
    policy's way to wait, e.g. for the butter to melt) reads as the wait it is."""

    def __init__(self, base: Any):
        from ..kitchen_skills import DROP

        self.base, self.drop = base, DROP
        self._empty_hand = False

    def label(self, action: Any) -> str:
        self._empty_hand = self.base.skills.held() is None  # before the skill runs
        return str(self.base.skill_names[int(action)])

    def text(self, action: Any, info: dict) -> tuple[str, str]:
        skill = info.get("skill", {})
        if int(action) == self.drop and self._empty_hand and skill.get("success"):
            return f"wait {skill.get('sim_time', 0.0):.2f} s (drop with an empty hand)", "DEBUG"
        name = skill.get("name", self.base.skill_names[int(action)])
        return f"{name} → {info.get('skill_result', '?')}", "INFO" if skill.get("success", True) else "WARN"


def viewpoint(base: Any) -> tuple[Any, Any]:
    """(eye, target) [m] for the 3D view: from the overview camera's position, looking at the middle
    of what it frames: the box around the counter top and the arm at its home pose."""
    import mujoco
    import numpy as np

    m = base.model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "panda/home"))
    mujoco.mj_forward(m, d)  # cam_xpos comes from mj_camlight, after kinematics
    cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "overview")
    top = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "counter_top")
    corners = (
        d.geom_xpos[top] + np.array([[sx, sy, 1.0] for sx in (-1, 1) for sy in (-1, 1)]) * m.geom_size[top]
    )
    arm = [b for b in range(m.nbody) if m.body(b).name.startswith("panda/")]
    pts = np.concatenate([corners, d.xpos[arm]])
    return np.array(d.cam_xpos[cam]), (pts.min(axis=0) + pts.max(axis=0)) / 2


def run(cfg: Config) -> int:
    import gymnasium as gym

    from ..viz.dependency_views import DependencyLogger
    from ..viz.kitchen import declare_kitchen, log_kitchen
    from ..viz.recording import (
        RecorderConfig,
        SceneRecorder,
        default_blueprint,
        open_recording,
        record_episodes,
    )

    out = check_output(cfg.out)
    trained = None if cfg.policy in ("scripted", "random") else _TrainedPolicy(cfg.policy)
    # a trained policy's episodes are of the env its run trained on (its task rung, say)
    env_kwargs = {**(trained.trained.env_kwargs if trained else {}), "max_episode_steps": cfg.max_skills}
    env = gym.make(ENV_ID, **env_kwargs)
    base: Any = env.unwrapped
    policy: object
    if cfg.policy == "scripted":
        policy = base.make_scripted_policy()
    elif cfg.policy == "random":
        policy = _RandomPolicy(env, cfg.seed)
    else:
        assert trained is not None
        policy = trained
        env = trained.trained.wrap_env(env)  # a `features` policy reads the episode time and flags
    scorer = _scorer(cfg.dynamics, base.factor_spec) if cfg.dynamics else None
    # Every input is valid: write to a temp file beside the output, replace the output at the end.
    # rerun creates the file (so it gets the umask's mode); the name only has to be unused.
    tmp = out.parent / f".{out.stem}.{os.getpid()}-{secrets.token_hex(4)}.partial.rrd"
    done = False
    try:
        cameras = ("overview",) if cfg.camera else ()
        eye, target = viewpoint(base)
        stream = open_recording(
            tmp,
            recording_id=f"kitchen-{Path(cfg.policy).name}-{cfg.seed}",
            blueprint=default_blueprint(
                cameras=cameras,
                dependencies=True,
                predictions=scorer is not None,
                eye=eye,
                look_target=target,
            ),
        )
        recorder = SceneRecorder(base.model, stream, RecorderConfig(cameras=cameras))
        declare_kitchen(recorder)
        names = base.factor_spec.names
        if scorer is not None:
            deps = DependencyLogger(recorder, names, threshold=scorer[1])
        else:
            deps = DependencyLogger(recorder, names, predictions=False)

        def on_control_step(rec) -> None:
            log_kitchen(rec, base.sim.cooking_state)

        skill_text = _SkillText(base)
        try:
            records = record_episodes(
                env,
                policy,  # type: ignore[arg-type]
                recorder,
                episodes=cfg.episodes,
                seed=cfg.seed,
                max_skill_steps=cfg.max_skills,
                action_label=skill_text.label,
                skill_text=skill_text.text,
                on_control_step=on_control_step,
                dependencies=deps,
                scorer=None if scorer is None else scorer[0],
            )
        except KeyboardInterrupt:
            finished = recorder.n_episodes - 1
            recorder.close()
            stream.disconnect()
            done = True  # keep the partial file: it holds the finished episodes
            print(
                f"interrupted: {cfg.out} left as it was; the {finished} finished episode(s) are in {tmp}",
                file=sys.stderr,
            )
            raise
        recorder.close()
        stream.disconnect()  # flushes and writes the footer: the file is complete on disk now
        os.replace(tmp, out)
        done = True
    finally:
        env.close()
        if not done:
            tmp.unlink(missing_ok=True)
    size = out.stat().st_size
    for i, r in enumerate(records):
        outcome = "success" if r.info.get("success") else "failure" if r.info.get("failure") else "no success"
        print(
            f"episode {i} (seed {r.seed}): {r.skill_steps} skills, {r.control_steps} control steps, "
            f"return {r.total_reward:g}, {outcome}"
        )
    n_skills = sum(r.skill_steps for r in records)
    control = sum(r.control_steps for r in records)
    print(
        f"wrote {cfg.out} ({size / 1e6:.2f} MB; {len(records)} episodes, {n_skills} skills, {control} control "
        f"steps); replay: elden-kitchen replay {cfg.out}"
    )
    return 0
