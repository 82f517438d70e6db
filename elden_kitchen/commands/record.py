"""`elden-kitchen record`: run a policy in Kitchen-v0 and write every control step to a rerun `.rrd`.

Per control step: every visible geom's pose; melt, cook progress and burner heat as time series; stove,
butter and meatball states as state timelines. Per skill: the skill and its outcome as text, reward and
normalized stage, and the ground-truth local dependency graph (with `--dynamics MODEL`, the model's
predicted graph and score matrix beside it). Episodes are written as they finish, so an interrupted run
leaves a readable file of the finished ones. Replay with `elden-kitchen replay FILE.rrd`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from .checks import check_output_file, check_seed

_STATES = {
    "stove": (("off", "on"), ((0.35, 0.35, 0.35, 1.0), (1.0, 0.35, 0.0, 1.0))),
    "butter": (
        ("solid", "melting", "melted"),
        ((0.98, 0.9, 0.45, 1.0), (0.95, 0.75, 0.3, 1.0), (0.85, 0.6, 0.1, 1.0)),
    ),
    "meatball": (
        ("raw", "cooked", "overcooked"),
        ((0.85, 0.45, 0.45, 1.0), (0.5, 0.3, 0.15, 1.0), (0.1, 0.1, 0.1, 1.0)),
    ),
}


@dataclass(frozen=True)
class Config:
    policy: str = field(
        default="scripted",
        metadata={
            "help": "'scripted', 'random', or a trained policy: a checkpoint folder/zip of `elden-kitchen train`"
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
                f"--policy must be 'scripted', 'random' or an existing checkpoint, got {self.policy!r}"
            )
        if self.dynamics and not Path(self.dynamics).exists():
            raise ConfigError(f"--dynamics {self.dynamics!r} does not exist")
        check_seed(self.seed, span=self.episodes)
        check_output_file(self.out)


class _RandomPolicy:
    def __init__(self, env, seed: int):
        self.space = env.action_space
        self.space.seed(seed)

    def reset(self) -> None:
        pass

    def __call__(self, obs) -> int:
        return int(self.space.sample())


class _TrainedPolicy:
    def __init__(self, path: str):
        from ..errors import require

        require("stable_baselines3", "agent", "recording a trained policy")
        from stable_baselines3 import PPO

        p = Path(path)
        if p.is_dir():
            zips = sorted(p.rglob("policy*.zip")) or sorted(p.rglob("*.zip"))
            if not zips:
                raise ConfigError(f"no policy .zip found under {p}")
            p = zips[-1]
        self.model = PPO.load(str(p), device="cpu")

    def reset(self) -> None:
        pass

    def __call__(self, obs) -> int:
        action, _ = self.model.predict(obs, deterministic=True)
        return int(action)


def _scorer(path: str, spec):
    from ..errors import require

    require("torch", "agent", "logging predicted dependency graphs")
    import numpy as np

    from ..agent.graph import dependency_scores
    from ..agent.model import EnsembleDynamics

    model = EnsembleDynamics.load(path)

    def score(obs, action, next_obs):
        flat = spec.flatten(obs)[None]
        return (
            dependency_scores(model, flat, np.asarray([action])).mean(dim=1)[0].numpy()
        )  # (N, N + 1), ensemble mean

    return score, float(model.config.epsilon)


def run(cfg: Config) -> int:
    import gymnasium as gym

    from ..dependency_views import DependencyLogger
    from ..recording import RecorderConfig, SceneRecorder, default_blueprint, open_recording, record_episodes

    env = gym.make("elden_kitchen/Kitchen-v0", max_episode_steps=cfg.max_skills)
    base: Any = env.unwrapped
    policy: object
    if cfg.policy == "scripted":
        policy = base.make_scripted_policy()
    elif cfg.policy == "random":
        policy = _RandomPolicy(env, cfg.seed)
    else:
        policy = _TrainedPolicy(cfg.policy)
    cameras = ("overview",) if cfg.camera else ()
    stream = open_recording(
        cfg.out,
        recording_id=f"kitchen-{cfg.policy}-{cfg.seed}",
        blueprint=default_blueprint(cameras=cameras, dependencies=True),
    )
    recorder = SceneRecorder(base.model, stream, RecorderConfig(cameras=cameras))
    for name, (values, colors) in _STATES.items():
        recorder.declare_state(name, values, colors)
    names = base.factor_spec.names
    deps = None
    scorer = None
    if cfg.dynamics:
        scorer, eps = _scorer(cfg.dynamics, base.factor_spec)
        deps = DependencyLogger(recorder, names, threshold=eps)
    else:
        deps = DependencyLogger(recorder, names)

    def on_control_step(rec) -> None:
        st = base.sim.state
        rec.log_scalars({"melt": st.butter_melt, "cook": st.meatball_cook, "heat": st.heat})
        rec.log_state("stove", "on" if st.stove_on else "off")
        rec.log_state(
            "butter", "melted" if st.butter_melted else ("melting" if st.butter_melt > 0 else "solid")
        )
        rec.log_state("meatball", ("raw", "cooked", "overcooked")[int(st.meatball_status)])

    records = record_episodes(
        env,
        policy,  # type: ignore[arg-type]
        recorder,
        episodes=cfg.episodes,
        seed=cfg.seed,
        max_skill_steps=cfg.max_skills,
        action_label=lambda a: base.skill_names[int(a)],
        on_control_step=on_control_step,
        dependencies=deps,
        scorer=scorer,
    )
    recorder.close()
    env.close()
    size = Path(cfg.out).stat().st_size
    for i, r in enumerate(records):
        print(f"episode {i} (seed {cfg.seed + i}): {r}")
    print(
        f"wrote {cfg.out} ({size / 1e6:.2f} MB, {len(records)} episodes); replay: elden-kitchen replay {cfg.out}"
    )
    return 0
