"""Train stock stable-baselines3 PPO with an intrinsic reward on any factored env, headless on CPU.

    result = train(TrainConfig(env="elden_kitchen/Thawing-v0", method="elden", steps=40_000))

What a run folder holds (`config.run_dir()`):

| file | what |
|---|---|
| `config.json` | the run's TrainConfig |
| `progress.csv` | one row per rollout (columns in `runlog`) |
| `tb/` | the same metrics and SB3's own, as TensorBoard events |
| `checkpoint.pt` | the latest checkpoint (every `checkpoint_interval` steps and at the end; see `checkpoint`) |
| `curves.png` | learning curves, redrawn at every checkpoint |
| `policy.zip` | the final policy, SB3's format (`PPO.load`) |
| `dynamics.pt` | the final dynamics ensemble (`EnsembleDynamics.load`), unless method is none |
| `summary.json` | final metrics, wall time, steps/s |

The PPO loop is SB3's own: `learn` is called once per checkpoint interval with
`reset_num_timesteps=False`, so PPO continues where it stopped (its learning rate and clip range are
constants, which chunking cannot change). Resuming (`resume=True`) loads the checkpoint and restores
every state and RNG, so the resumed run continues exactly as an uninterrupted one would have: same
rollouts, same rewards, same CSV rows (but the timing columns). At most one checkpoint interval is
lost. Envs whose objects cannot be pickled (stdlib pickle; nothing is pickled by value) resume from a
seeded reset instead (a warning says so). Loading a checkpoint runs no code from it (see `checkpoint`).

One torch thread per run: on a 2-core machine, parallel runs (a sweep) scale, threads do not.
"""

from __future__ import annotations

import dataclasses
import importlib
import io
import math
import os
import pickle
import shutil
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from ..atomic import atomic_write_text, strict_json
from ..collect import make_env
from ..data import spec_to_dict
from ..errors import AgentConfigError
from ..safe_pickle import UnsafePickleError
from ..safe_pickle import loads as safe_loads
from ..spec import SpecView
from .callback import DynamicsCallback, RolloutHook
from .checkpoint import capture_rng, load_checkpoint, restore_rng, save_checkpoint
from .config import TrainConfig
from .learner import DynamicsLearner
from .policy import policy_observation
from .policy_obs import PolicyExtras
from .ppo_file import load_ppo, ppo_state
from .runlog import CsvLog, plot_run
from .vec_env import IntrinsicRewardVecEnv, WorkerVecEnv


@dataclass(frozen=True)
class TrainResult:
    """What a finished `train` call reports.

    steps: env steps done [steps]; wall_s: the run's wall time over all its sessions [s];
    steps_per_s: this session's throughput; resumed_from: the checkpoint step resumed from, if any
    """

    out: Path
    steps: int
    wall_s: float
    steps_per_s: float
    resumed_from: int | None
    final: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["out"] = str(self.out)
        return d


def import_modules(names: Sequence[str]) -> None:
    """Import the modules that register the envs (a fresh worker process knows none)."""
    for name in names:
        importlib.import_module(name)


def label_kinds(env_id: str) -> tuple[str, ...]:
    """The `labels=` values a registered env takes (its class's `LABEL_KINDS`; () for one without
    the argument), read from the registry without making the env."""
    import gymnasium as gym
    from gymnasium.envs.registration import load_env_creator

    try:
        entry = gym.spec(env_id).entry_point
    except gym.error.Error:
        return ()  # make_env reports an unknown id
    creator = load_env_creator(entry) if isinstance(entry, str) else entry
    return tuple(getattr(creator, "LABEL_KINDS", ()))


def training_env_kwargs(config: TrainConfig) -> dict[str, Any]:
    """The keyword arguments the run's envs are made with: `env_kwargs`, plus labels='none' where
    `ground_truth` is off and the env can skip its labels (unless env_kwargs set labels, or ask for
    variable-level labels, which need them); AgentConfigError for ground_truth off on an env that
    cannot."""
    kwargs = config.env_kwargs_map
    if config.ground_truth or "labels" in kwargs or kwargs.get("variable_level"):
        return kwargs
    if "none" not in label_kinds(config.env):
        raise AgentConfigError(
            f"ground_truth=False: env {config.env!r} has no labels='none' to skip its labels (the kitchen "
            "envs do); leave ground_truth on (--ground-truth) for it"
        )
    return {"labels": "none", **kwargs}


def make_venv(config: TrainConfig, setup_modules: Sequence[str] = ()) -> DummyVecEnv | WorkerVecEnv:
    """config.n_envs envs, each wrapped in SB3's Monitor (extrinsic episode stats): in this process
    (DummyVecEnv) with config.workers 1, else in that many worker processes (WorkerVecEnv, which
    imports `setup_modules` once for all its workers)."""

    kwargs = training_env_kwargs(config)

    def factory() -> Any:
        env = make_env(config.env, kwargs)
        if config.policy_obs == "features" and hasattr(env.unwrapped, "factor_spec"):
            env = PolicyExtras(env)  # (an env without a factor spec is refused below)
        return Monitor(env)

    venv: DummyVecEnv | WorkerVecEnv
    if config.workers > 1:
        preload = (*setup_modules, "stable_baselines3.common.monitor")
        venv = WorkerVecEnv([factory] * config.n_envs, workers=config.workers, preload=preload)
    else:
        venv = DummyVecEnv([factory] * config.n_envs)
    if not venv.env_method("has_wrapper_attr", "factor_spec", indices=[0])[0]:
        venv.close()
        raise AgentConfigError(
            f"env {config.env!r} has no factor_spec; exploration needs a factored env (a Dict observation "
            "keyed by factor name and env.unwrapped.factor_spec)"
        )
    return venv


def build_ppo(config: TrainConfig, venv: IntrinsicRewardVecEnv) -> PPO:
    """Stock SB3 PPO with a MultiInputPolicy: tanh MLPs of config.net_arch for policy and value."""
    return PPO(
        "MultiInputPolicy",
        venv,
        learning_rate=config.lr,
        n_steps=config.n_steps,
        batch_size=config.batch_size,
        n_epochs=config.n_epochs,
        gamma=config.gamma,
        gae_lambda=config.gae_lambda,
        clip_range=config.clip_range,
        ent_coef=config.ent_coef,
        policy_kwargs={"net_arch": list(config.net_arch), "activation_fn": torch.nn.Tanh},
        seed=config.seed,
        device="cpu",
        verbose=0,
    )


def _pickle_envs(venv: DummyVecEnv | WorkerVecEnv) -> bytes | None:
    try:
        if isinstance(venv, WorkerVecEnv):
            return venv.snapshot()
        return pickle.dumps(venv.envs, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception as e:  # an env holding an unpicklable resource (a renderer, a socket)
        warnings.warn(
            f"the envs cannot be pickled ({type(e).__name__}: {e}); checkpoints will resume them from a "
            "seeded reset instead of mid-episode",
            RuntimeWarning,
            stacklevel=2,
        )
        return None


def _env_package(venv: DummyVecEnv | WorkerVecEnv) -> str:
    """The module of env 0's unwrapped class (the package a checkpoint's envs may come from)."""
    if isinstance(venv, WorkerVecEnv):
        return venv.unwrapped_module(0)
    return type(venv.envs[0].unwrapped).__module__


class Run:
    """One run's objects, built fresh or from a checkpoint; `train` drives it."""

    def __init__(
        self,
        config: TrainConfig,
        rollout_hooks: Sequence[RolloutHook] = (),
        setup_modules: Sequence[str] = (),
    ):
        self.config = config
        self.out = config.run_dir()
        self.ckpt_path = self.out / "checkpoint.pt"
        if self.out.exists() and not self.out.is_dir():
            raise AgentConfigError(f"out {str(self.out)!r} is a file, not a run folder; choose another out")
        payload = None
        if config.resume and not self.ckpt_path.exists() and self.out.is_dir() and any(self.out.iterdir()):
            warnings.warn(
                f"--resume: {self.out} holds no checkpoint.pt (a run that stopped before its first "
                "checkpoint?), so this run starts from step 0 there",
                RuntimeWarning,
                stacklevel=2,
            )
        if self.ckpt_path.exists():
            if not config.resume:
                raise AgentConfigError(
                    f"{self.out} already holds a run (checkpoint.pt); pass resume=True (--resume) to continue "
                    "it or choose another out folder"
                )
            payload = load_checkpoint(self.ckpt_path)
            saved = TrainConfig.from_dict(payload["config"])
            diff = saved.differences(config)
            if diff:
                lines = "; ".join(f"{k}: checkpoint {a!r}, given {b!r}" for k, (a, b) in diff.items())
                raise AgentConfigError(
                    f"cannot resume {self.out}: the config differs from the checkpoint's ({lines}); only "
                    "steps, progress and out may change"
                )
        # before the folder exists: a bad env leaves nothing behind
        self.raw_venv = make_venv(config, setup_modules)
        created = not self.out.exists()
        self.out.mkdir(parents=True, exist_ok=True)
        try:
            self._build(config, payload, rollout_hooks)
        except BaseException:
            self.raw_venv.close()
            if created:  # a run that never started leaves no folder for a later --resume to trip on
                shutil.rmtree(self.out, ignore_errors=True)
            raise

    def _build(
        self, config: TrainConfig, payload: dict[str, Any] | None, rollout_hooks: Sequence[RolloutHook]
    ) -> None:
        spec = self.raw_venv.get_attr("factor_spec", indices=[0])[0]
        self.spec = SpecView.of(spec)
        self.spec_dict = spec_to_dict(spec)
        self.learner = DynamicsLearner(spec, config) if config.uses_model else None
        space = self.raw_venv.observation_space
        encoder = policy_observation(config, spec, space if isinstance(space, spaces.Dict) else None)
        self.venv = IntrinsicRewardVecEnv(
            self.raw_venv, spec, self.learner, config.intrinsic_coef, centre=config.intrinsic_centre,
            encoder=encoder, defer=config.reward_at == "rollout",
        )  # fmt: skip
        self.log = CsvLog(self.out / "progress.csv")
        self.resumed_from: int | None = None
        if payload is None:
            self.log.truncate(0)
            self.model = build_ppo(config, self.venv)
        else:
            self.model = load_ppo(
                payload["ppo"], config, self.venv.observation_space, self.venv.action_space, env=self.venv,
                state=payload["ppo_state"],
            )  # fmt: skip
        self.model.set_logger(configure(str(self.out / "tb"), ["tensorboard"]))
        self.callback = DynamicsCallback(
            config, self.venv, self.learner, self.log, rollout_hooks=rollout_hooks
        )
        self._envs_picklable = True
        if payload is not None:
            self._restore(payload)
        atomic_write_text(self.out / "config.json", config.to_json())

    def _restore(self, payload: dict[str, Any]) -> None:
        step = int(payload["num_timesteps"])
        self.resumed_from = step
        self.log.truncate(step)
        self.venv.load_state_dict(payload["wrapper"])
        envs = None
        if payload["envs"] is not None:
            package = _env_package(self.raw_venv)
            try:
                envs = safe_loads(payload["envs"], trusted=(package,))
            except UnsafePickleError as e:
                raise AgentConfigError(f"{self.ckpt_path}: refused to load its envs: {e}") from None
        if envs is not None:  # the episodes continue where the checkpoint left them
            if isinstance(self.raw_venv, WorkerVecEnv):
                self.raw_venv.restore(envs)
            else:
                self.raw_venv.envs = envs
        else:
            self.raw_venv.seed(self.config.seed + step)
            self.model._last_obs = self.venv.reset()  # type: ignore[assignment]
            self.model._last_episode_starts = np.ones(self.config.n_envs, dtype=bool)
        if self.learner is not None:
            self.learner.load_state_dict(payload["learner"])
        self.callback.load_state_dict(payload["callback"])
        for k, v in payload["logger_values"].items():
            self.model.logger.record(k, v)
        restore_rng(payload["rng"])
        self.callback.mark_resumed()

    def checkpoint(self) -> Path:
        if self.learner is not None:
            self.learner.wait()  # the model and the replay are read below
        buf = io.BytesIO()
        self.model.save(buf)
        envs = _pickle_envs(self.raw_venv) if self._envs_picklable else None
        self._envs_picklable = envs is not None
        payload = {
            "config": self.config.to_dict(),
            "spec": self.spec_dict,
            "num_timesteps": int(self.model.num_timesteps),
            "ppo": buf.getvalue(),
            "ppo_state": ppo_state(self.model),
            "envs": envs,
            "wrapper": self.venv.state_dict(),
            "learner": self.learner.state_dict() if self.learner is not None else None,
            "callback": self.callback.state_dict(),
            "logger_values": {
                k: float(v) for k, v in self.model.logger.name_to_value.items() if k.startswith("train/")
            },
            "rng": capture_rng(),
        }
        return save_checkpoint(self.ckpt_path, payload)

    def finish(self, steps_per_s: float) -> TrainResult:
        tmp = self.out / "policy.tmp.zip"
        self.model.save(tmp)
        os.replace(tmp, self.out / "policy.zip")
        if self.learner is not None:
            self.learner.model.save(self.out / "dynamics.pt")
        result = TrainResult(
            self.out, int(self.model.num_timesteps), self.callback.wall_s, steps_per_s, self.resumed_from,
            self.callback.last_row,
        )  # fmt: skip
        summary = {"config": self.config.to_dict(), **result.to_dict()}
        atomic_write_text(self.out / "summary.json", strict_json(summary, indent=2))
        return result

    def close(self) -> None:
        if self.learner is not None:
            self.learner.close()
        self.venv.close()


def train(
    config: TrainConfig, setup_modules: Sequence[str] = (), rollout_hooks: Sequence[RolloutHook] = ()
) -> TrainResult:
    """Run (or resume) `config` to `config.total_steps`; checkpoints every `checkpoint_interval`.
    `rollout_hooks` are called at each rollout's end (see `callback.RolloutHook`)."""
    if not config.env:
        raise AgentConfigError("TrainConfig.env is empty; pass a registered Gymnasium id")
    import_modules(setup_modules)
    torch.set_num_threads(1)
    run = Run(config, rollout_hooks, setup_modules)
    model, total, interval = run.model, config.total_steps, config.checkpoint_interval
    bar = None
    if config.progress:
        from tqdm.auto import tqdm

        bar = tqdm(
            total=total, initial=int(model.num_timesteps), unit="step", dynamic_ncols=True, mininterval=0.5,
            desc=f"{config.method} seed {config.seed}",
        )  # fmt: skip
    run.callback.progress = bar
    t0, start = time.perf_counter(), int(model.num_timesteps)
    try:
        while model.num_timesteps < total:
            nxt = (model.num_timesteps // interval + 1) * interval
            model.learn(
                min(nxt, total) - model.num_timesteps, callback=run.callback, reset_num_timesteps=False,
                log_interval=1,
            )  # fmt: skip
            run.checkpoint()
            plot_run(
                run.log.path,
                run.out / "curves.png",
                f"{config.env_label} · {config.method} · seed {config.seed}",
            )
        if not run.ckpt_path.exists():
            run.checkpoint()
            plot_run(
                run.log.path,
                run.out / "curves.png",
                f"{config.env_label} · {config.method} · seed {config.seed}",
            )
        done = int(model.num_timesteps) - start
        elapsed = time.perf_counter() - t0
        return run.finish(done / elapsed if done and elapsed > 0 else math.nan)
    finally:
        if bar is not None:
            bar.close()
        run.close()
