"""A trained exploration policy, loaded from what `train` wrote: one rule for every consumer.

`load_policy(path)` accepts

| path | what is read |
|---|---|
| a run folder | its `checkpoint.pt` (the newest state of the run: written at every checkpoint and at the end), else its `policy.zip` |
| `checkpoint.pt` | the PPO model, the run's config and factor spec, all inside the file |
| `policy.zip` | the PPO model; the run's config from the `config.json` beside it |

and returns a `TrainedPolicy` that acts on the env's own observations: it encodes each one the
way the policy saw observations in training, as the run's saved config says (`policy_observation`,
the one place that maps a config to its encoding), so `evaluate` and `record` never guess.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gymnasium import spaces
from stable_baselines3 import PPO

from ..errors import AgentConfigError
from ..spec import SpecView
from .checkpoint import load_checkpoint
from .config import TrainConfig
from .policy_obs import PolicyExtras, PolicyFeatures, extras_of
from .ppo_file import load_ppo
from .vec_env import PolicyObservation

CHECKPOINT, POLICY, CONFIG = "checkpoint.pt", "policy.zip", "config.json"


def policy_observation(
    config: TrainConfig, spec: Any, raw_space: spaces.Dict | None = None
) -> PolicyObservation | PolicyFeatures:
    """The policy's encoding of a factored observation, as the run `config` trained it
    (`raw_space`: the env's observation space, which the "raw" encoding passes through; for
    "features", the space of the env wrapped in `policy_obs.PolicyExtras`, whose extra keys it
    reads, and `spec` the env's own factor spec, whose declared bounds it normalizes by).

    Training and every reader of a trained policy go through here; a new encoding is one more
    case here."""
    if config.policy_obs == "features":
        return PolicyFeatures(spec, extras_of(raw_space) if raw_space is not None else {})
    return PolicyObservation(SpecView.of(spec), onehot=config.policy_obs == "onehot", raw_space=raw_space)


@dataclass(frozen=True)
class TrainedPolicy:
    """A PPO policy with the config and spec of the run that trained it.

    source: the file the model came from; step: env steps it was trained for"""

    source: Path
    config: TrainConfig
    spec: SpecView
    model: PPO
    encoder: PolicyObservation | PolicyFeatures
    step: int

    @property
    def env(self) -> str:
        """The Gymnasium id the policy was trained on."""
        return self.config.env

    @property
    def env_kwargs(self) -> dict[str, Any]:
        """The keyword arguments the run made its env with (`TrainConfig.env_kwargs`, e.g. a task rung)."""
        return self.config.env_kwargs_map

    @property
    def method(self) -> str:
        return self.config.method

    def wrap_env(self, env: Any) -> Any:
        """The env as the policy saw it in training: wrapped in `PolicyExtras` (episode time, the env's
        held/touched flags) for a `features` policy, else unchanged. Run the policy on this env."""
        if self.config.policy_obs != "features":
            return env
        import gymnasium as gym

        # time is a fraction of the training env's limit (its registered one), whatever env's is
        registered = self.config.env in gym.registry and gym.spec(self.config.env).max_episode_steps
        return PolicyExtras(env, horizon=registered or None)

    def act(self, obs: Mapping[str, Any], deterministic: bool = False) -> Any:
        """The action for one observation of the env (a Dict keyed by factor name; of the env
        `wrap_env` gives, for a `features` policy)."""
        try:
            encoded = self.encoder.single(obs)
        except KeyError as e:
            raise AgentConfigError(
                f"the observation has no factor {e.args[0]!r} ({sorted(obs)}); the policy was trained on "
                f"{self.env} (factors {list(self.spec.names)}): run it there"
            ) from None
        action, _ = self.model.predict(encoded, deterministic=deterministic)
        return action.item() if self.spec.action_n else action


def resolve_policy_path(path: str | Path) -> Path:
    """The file `load_policy(path)` reads (see the module docstring), or AgentConfigError."""
    p = Path(path)
    if p.is_dir():
        for name in (CHECKPOINT, POLICY):
            if (p / name).is_file():
                return p / name
        raise AgentConfigError(
            f"{str(p)!r} holds neither {CHECKPOINT} nor {POLICY}; pass the folder of a `train` run"
        )
    if not p.is_file():
        raise AgentConfigError(
            f"no policy at {str(p)!r}; pass a `train` run folder, its {CHECKPOINT} or its {POLICY}"
        )
    if p.suffix not in (".pt", ".zip"):
        raise AgentConfigError(
            f"{str(p)!r} is neither a checkpoint (.pt) nor a policy (.zip); pass a `train` run folder, "
            f"its {CHECKPOINT} or its {POLICY}"
        )
    return p


def load_policy(path: str | Path) -> TrainedPolicy:
    """The trained policy at `path`: a run folder, its checkpoint.pt or its policy.zip. Runs no
    code from the files (`checkpoint.load_checkpoint`, `ppo_file.load_ppo`)."""
    p = resolve_policy_path(path)
    if p.suffix == ".pt":
        payload = load_checkpoint(p)
        config = TrainConfig.from_dict(payload["config"])
        source: bytes | Path = payload["ppo"]
    else:
        config = _config_beside(p)
        source = p
    full_spec, raw_space, action_space = _env_spaces(
        config.env, config.policy_obs == "features", config.env_kwargs_map
    )
    spec = SpecView.of(full_spec)
    if p.suffix == ".pt" and SpecView.from_dict(payload["spec"]) != spec:
        raise AgentConfigError(
            f"{p}: the checkpoint's factor spec differs from env {config.env}'s; the env changed since "
            "the run was trained"
        )
    encoder = policy_observation(config, full_spec, raw_space)
    model = load_ppo(source, config, encoder.space, action_space)
    return TrainedPolicy(p, config, spec, model, encoder, int(model.num_timesteps))


def _config_beside(policy: Path) -> TrainConfig:
    cfg = policy.parent / CONFIG
    if not cfg.is_file():
        raise AgentConfigError(
            f"{policy} has no {CONFIG} beside it, so its env and observation encoding are unknown; pass "
            f"the `train` run folder it came from (or its {CHECKPOINT})"
        )
    try:
        return TrainConfig.from_dict(json.loads(cfg.read_text()))
    except (ValueError, TypeError) as e:
        raise AgentConfigError(f"{cfg}: not a run config written by `train` ({e})") from e


def _env_spaces(
    env_id: str, extras: bool = False, env_kwargs: Mapping[str, Any] | None = None
) -> tuple[Any, Any, Any]:
    """(factor spec, observation space, action space) of the run's env; with `extras`, the space of
    the env wrapped in `PolicyExtras` (a `features` policy's)."""
    from ..collect import make_env

    env = make_env(env_id, env_kwargs)
    try:
        spec = getattr(env.unwrapped, "factor_spec", None)
        if spec is None:
            raise AgentConfigError(f"env {env_id!r} has no factor_spec; it cannot be a `train` run's env")
        space = PolicyExtras(env).observation_space if extras else env.observation_space
        return spec, space, env.action_space
    finally:
        env.close()


__all__: Sequence[str] = ("TrainedPolicy", "load_policy", "policy_observation", "resolve_policy_path")
