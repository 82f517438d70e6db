"""Load the SB3 PPO zips `train` writes (policy.zip, and the one inside checkpoint.pt) without unpickling.

An SB3 zip stores its tensors as `.pth` files (SB3 reads them with `torch.load(weights_only=True)`)
and everything else in a JSON `data` file where objects that are not JSON (spaces, schedules, the
policy class, the last observation) are cloudpickled: `PPO.load` would run whatever code they hold.
`load_ppo` reads that JSON first and gives SB3 a replacement for every pickled entry, rebuilt from
what the caller knows (the run's TrainConfig, the env's spaces), so no pickle in the file is ever
loaded. An entry this module does not know is refused, never unpickled.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from collections import deque
from typing import Any

import torch
from gymnasium import spaces
from stable_baselines3 import PPO

from ..errors import AgentConfigError
from .config import TrainConfig

# The episode-statistics buffers SB3 keeps (`stats_window_size`, 100 by default).
_REPLACED = (
    "policy_class", "policy_kwargs", "observation_space", "action_space", "lr_schedule", "clip_range",
    "rollout_buffer_class", "_last_obs", "_last_episode_starts", "_last_original_obs", "ep_info_buffer",
    "ep_success_buffer",
)  # fmt: skip


def _pickled_keys(source: bytes, where: str) -> list[str]:
    try:
        with zipfile.ZipFile(io.BytesIO(source)) as z:
            data = json.loads(z.read("data"))
    except (zipfile.BadZipFile, KeyError, ValueError) as e:
        raise AgentConfigError(f"{where}: not a stable-baselines3 model zip ({e})") from e
    if not isinstance(data, dict):
        raise AgentConfigError(f"{where}: not a stable-baselines3 model zip (its data is not a mapping)")
    return [k for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v]


def load_ppo(
    source: bytes | str | os.PathLike[str],
    config: TrainConfig,
    observation_space: spaces.Space,
    action_space: spaces.Space,
    env: Any = None,
    state: dict[str, Any] | None = None,
) -> PPO:
    """The PPO model in `source` (the zip's bytes or its path) for a run of `config`, whose policy sees
    `observation_space` and acts in `action_space`; `env` as in `PPO.load`. `state` restores the
    mid-rollout fields a resume needs (`ppo_state`), else they start empty."""
    where = str(source) if not isinstance(source, bytes) else "the checkpoint's policy"
    if not isinstance(source, bytes):
        try:
            with open(source, "rb") as f:
                source = f.read()
        except OSError as e:
            raise AgentConfigError(f"cannot read {where}: {e.strerror}") from e
    unknown = sorted(set(_pickled_keys(source, where)) - set(_REPLACED))
    if unknown:
        raise AgentConfigError(
            f"{where} holds pickled entries this version does not load safely ({', '.join(unknown)}); "
            "it was written by another stable-baselines3 version or altered"
        )
    state = state or {}
    custom: dict[str, Any] = {
        "policy_class": PPO.policy_aliases["MultiInputPolicy"],
        "policy_kwargs": {"net_arch": list(config.net_arch), "activation_fn": torch.nn.Tanh},
        "observation_space": observation_space,
        "action_space": action_space,
        "lr_schedule": None,  # rebuilt by _setup_model from learning_rate
        "clip_range": float(config.clip_range),  # PPO wraps it in a FloatSchedule
        "rollout_buffer_class": None,  # chosen from the observation space
        "_last_obs": state.get("last_obs"),
        "_last_episode_starts": state.get("last_episode_starts"),
        "_last_original_obs": None,
        "ep_info_buffer": deque(state.get("ep_info_buffer", ()), maxlen=100),
        "ep_success_buffer": deque(state.get("ep_success_buffer", ()), maxlen=100),
    }
    try:
        return PPO.load(io.BytesIO(source), env=env, device="cpu", custom_objects=custom, force_reset=False)
    except (ValueError, KeyError, RuntimeError) as e:
        raise AgentConfigError(f"{where}: does not match the run's config and env ({e})") from e


def ppo_state(model: PPO) -> dict[str, Any]:
    """The fields of `model` that `load_ppo(state=...)` restores, as arrays, numbers and lists."""
    return {
        "last_obs": model._last_obs,
        "last_episode_starts": model._last_episode_starts,
        "ep_info_buffer": [{k: float(v) for k, v in ep.items()} for ep in model.ep_info_buffer or ()],
        "ep_success_buffer": [bool(s) for s in model.ep_success_buffer or ()],
    }
