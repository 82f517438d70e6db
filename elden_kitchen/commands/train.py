"""`elden-kitchen train`: PPO with ELDEN's intrinsic reward (or a baseline), headless on CPU.

    elden-kitchen train --env elden_kitchen/Thawing-v0 --method elden --seed 0 --steps 40000
    elden-kitchen train --env elden_kitchen/Thawing-v0 --method elden --seed 0 --steps 80000 --resume
    elden-kitchen train --method elden --workers 2        # Kitchen-v0; the default is one per core

The kitchen envs step in worker processes by default (`--workers`, one per core, each stepping
n_envs / workers envs one after the other); the result does not depend on the number of workers.

Every option is a field of `elden_kitchen.agent.explore.TrainConfig` (its docstring says where the
defaults differ from the ELDEN paper's Table 4). The run folder (default runs/<env>/<method>/seed<S>)
gets progress.csv, TensorBoard events in tb/, curves.png, checkpoint.pt every --checkpoint-every
steps, and at the end policy.zip, dynamics.pt and summary.json. With --graph-rrd (needs the viz
extra) it also gets graphs.rrd: the run's metrics and, once the dynamics model trains, the graph
statistics and mean local dependency graph over training (`TrainingRecorder`); a resumed run
writes graphs-from<STEP>.rrd beside it instead of overwriting what the first part logged.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ParamSpec, TypeVar

from ..agent.errors import AgentError
from ..agent.explore.config import TrainConfig
from ..errors import ConfigError, require
from ..registration import ENVS
from .checks import check_output_folder, check_seed

DEFAULT_ENV = "elden_kitchen/Kitchen-v0"
SETUP_MODULES = ("elden_kitchen",)  # imported by every worker process: registers the envs

P = ParamSpec("P")
R = TypeVar("R")


def check_env(env_id: str) -> None:
    """A registered Gymnasium id, or ConfigError listing this package's envs."""
    import gymnasium as gym

    import elden_kitchen  # noqa: F401  (registers the envs)

    if env_id not in gym.registry:
        valid = ", ".join(e for e in ENVS if e in gym.registry)
        hint = (
            "; Kitchen-v0 is not registered in this build yet, pick another" if env_id == DEFAULT_ENV else ""
        )
        raise ConfigError(
            f"unknown env {env_id!r}{hint}; valid envs: {valid} (or any registered factored env)"
        )


def check_env_kwargs(env_id: str, env_kwargs: dict[str, Any]) -> None:
    """Make the env once with `env_kwargs`, so that a wrong keyword or value (an unknown task) is one
    error line now, not a traceback from a worker process; ConfigError otherwise."""
    if not env_kwargs:
        return
    import gymnasium as gym

    from ..errors import EldenKitchenError

    try:
        gym.make(env_id, **env_kwargs).close()
    except EldenKitchenError as e:
        raise ConfigError(f"--env-kwargs: {e}") from None
    except TypeError as e:  # an argument the env does not take
        raise ConfigError(f"--env-kwargs: env {env_id!r} rejects {sorted(env_kwargs)} ({e})") from None


def agent_errors_as_config_errors(fn: Callable[P, R]) -> Callable[P, R]:
    """fn, with the agent layer's errors turned into the CLI's (exit code 2, message kept)."""

    def wrapped(*args: P.args, **kwargs: P.kwargs) -> R:
        try:
            return fn(*args, **kwargs)
        except AgentError as e:
            raise ConfigError(str(e)) from None

    return wrapped


KITCHEN_ENVS = ("elden_kitchen/Kitchen-v0", "elden_kitchen/KitchenLowLevel-v0")
"""The envs whose steps cost enough physics that worker processes pay (the grid worlds step in microseconds)."""


def default_workers(env_id: str) -> int:
    """One worker process per core for the kitchen envs; 1 (in this process) for the others."""
    from ..agent.explore.vec_env import default_workers as per_core

    return per_core() if env_id in KITCHEN_ENVS else 1


def default_ground_truth(env_id: str, out: Path, resume: bool, reads_labels: bool = False) -> bool:
    """`TrainConfig.ground_truth` when the user gives none: a resumed run's own (its envs continue, labels
    and all; True for a run saved before the field), else on where something reads the labels or the
    env is not a kitchen env (the grid worlds' labels cost nothing), off for the kitchen envs."""
    if resume and (out / "checkpoint.pt").is_file():
        try:
            saved = json.loads((out / "config.json").read_text()).get("ground_truth", True)
        except (OSError, ValueError, AttributeError):
            saved = True  # unreadable: a run that has labels is the safer guess; resume checks it
        return saved if isinstance(saved, bool) else True
    return reads_labels or env_id not in KITCHEN_ENVS


@dataclass(frozen=True)
class Config(TrainConfig):
    env: str = field(default=DEFAULT_ENV, metadata={"help": "registered env id (elden_kitchen/...)"})
    workers: int = field(
        default=0,
        metadata={
            "help": "env worker processes, each stepping n_envs / workers envs; 0: one per core for the "
            "kitchen envs, 1 (in this process) for the grid worlds"
        },
    )
    ground_truth: bool | None = field(  # type: ignore[assignment]
        default=None,
        metadata={
            "help": "make the envs with their ground-truth labels (info['local_dependencies']); training "
            "never reads them (off: the kitchen envs are made with labels='none', a little faster, the "
            "same trajectories). (default: a resumed run's own setting; else on with --graph-rrd, "
            "which logs the graphs beside them, and for the grid worlds, off for the kitchen envs)"
        },
    )
    graph_rrd: bool = field(
        default=False,
        metadata={
            "help": "also write the metrics and the graphs over training to <run>/graphs.rrd (viz extra)"
        },
    )

    def __post_init__(self) -> None:
        if self.workers == 0:
            object.__setattr__(self, "workers", default_workers(self.env))
        if self.ground_truth is None:
            object.__setattr__(
                self,
                "ground_truth",
                default_ground_truth(self.env, self.run_dir(), self.resume, self.graph_rrd),
            )
        agent_errors_as_config_errors(super().__post_init__)()
        check_seed(self.seed)
        check_output_folder(self.run_dir())

    def train_config(self) -> TrainConfig:
        known = {f.name for f in dataclasses.fields(TrainConfig)}
        return TrainConfig.from_dict({k: v for k, v in self.to_dict().items() if k in known})


def rounding_note(config: TrainConfig) -> str:
    """A line saying that --steps was rounded up to whole rollouts, or "" if it was not."""
    if config.total_steps == config.steps:
        return ""
    return (
        f"note: --steps {config.steps} rounded up to {config.total_steps}: PPO collects whole rollouts of "
        f"--n-envs x --n-steps = {config.rollout_size} steps"
    )


def graph_rrd_path(config: TrainConfig) -> Path:
    """graphs.rrd in the run folder, or graphs-from<STEP>.rrd when resuming a run that has one."""
    out = config.run_dir()
    path = out / "graphs.rrd"
    ckpt = out / "checkpoint.pt"
    if config.resume and ckpt.exists():
        from ..agent.explore.checkpoint import load_checkpoint

        step = int(load_checkpoint(ckpt)["num_timesteps"])
        path = out / f"graphs-from{step}.rrd"
    return path


def factor_names(env_id: str) -> list[str]:
    import gymnasium as gym

    env = gym.make(env_id)
    try:
        return [f.name for f in env.unwrapped.factor_spec.factors]  # type: ignore[attr-defined]
    finally:
        env.close()


def run(config: Config) -> int:
    require("stable_baselines3", "agent", "elden-kitchen train")
    check_env(config.env)
    from ..agent.explore.train import train, training_env_kwargs

    tc = config.train_config()
    check_env_kwargs(tc.env, agent_errors_as_config_errors(training_env_kwargs)(tc))
    note = rounding_note(tc)
    if note:
        print(note)
    hooks = []
    recorder = None
    if config.graph_rrd:
        require("rerun", "viz", "elden-kitchen train --graph-rrd")
        from ..viz.dependency_views import TrainingRecorder

        path = graph_rrd_path(tc)
        path.parent.mkdir(parents=True, exist_ok=True)
        recorder = TrainingRecorder(path, factor_names(config.env))
        hooks.append(recorder)
    try:
        result = agent_errors_as_config_errors(train)(tc, SETUP_MODULES, hooks)
    finally:
        if recorder is not None:
            recorder.close()
    final = result.final
    print(
        f"{config.method} on {config.env_label}, seed {config.seed}: {result.steps} steps in {result.wall_s:.0f} s "
        f"({result.steps_per_s:.1f} steps/s this session)"
    )
    keys = ("success_rate", "normalized_stage", "ext_return", "int_return", "dyn_loss", "graph_density")
    print(json.dumps({k: final.get(k) for k in keys}))
    print(f"run folder: {result.out}")
    if recorder is not None:
        print(f"graphs over training: {recorder.path} (elden-kitchen replay {recorder.path})")
    return 0
