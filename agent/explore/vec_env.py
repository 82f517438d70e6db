"""The VecEnv wrapper that adds the intrinsic reward, and the policy's view of a factored observation.

`IntrinsicRewardVecEnv` sits between SB3 and a `DummyVecEnv` of factored envs (a Dict observation
keyed by factor name). Per step it flattens s and s' in the spec's factor order (s' is the true last
observation `infos[i]["terminal_observation"]` when env i is done, since the returned observation is
then already the reset one), asks the `DynamicsLearner` for one intrinsic reward per env, scales it
by the coefficient and adds it to the env's reward. With `centre` (the default) the reward is first
centred by a running mean (`rewards.RunningCentre`), so it is never a living bonus that makes success
(which ends the episode) the worse choice; `step_stats` keep the uncentred mean as `r_int_raw`.
Each info gets `r_ext` and `r_int` (the scaled, centred part); at an episode's end it also gets `exploration_episode`: extrinsic and intrinsic return,
length, success (any step's `info["success"]`) and normalized stage (the largest
`info["normalized_stage"]` of the episode; NaN when the env reports none).

The policy sees the encoder's view: `policy_obs.PolicyFeatures` (the training default), or
`PolicyObservation`'s encoding: one float32 Box per factor, categorical variables
one-hot (so SB3's MultiInputPolicy reads classes, not class indices as magnitudes), continuous
variables as they are. The terminal observation in `infos` is encoded the same way, as SB3 bootstraps
time-outs from it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, cast

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from ..spec import FactorSpecLike, SpecView
from .learner import DynamicsLearner
from .rewards import RunningCentre


class PolicyObservation:
    """Factor-keyed observations -> the policy's Dict of float32 Box (`onehot`) or unchanged (`raw`)."""

    def __init__(self, spec: SpecView, onehot: bool = True, raw_space: spaces.Dict | None = None):
        self.spec, self.onehot = spec, onehot
        self._plan: dict[str, tuple[np.ndarray, np.ndarray, list[tuple[int, int, int]], int]] = {}
        for f in spec.factors:
            cont_src: list[int] = []
            cont_dst: list[int] = []
            cats: list[tuple[int, int, int]] = []
            slot = col = 0
            for v in f.variables:
                if v.kind == "continuous":
                    cont_src += range(slot, slot + v.size)
                    cont_dst += range(col, col + v.size)
                    col += v.size
                else:
                    cats.append((slot, col, v.n_classes))
                    col += v.n_classes
                slot += v.size
            self._plan[f.name] = (np.asarray(cont_src, np.int64), np.asarray(cont_dst, np.int64), cats, col)
        if onehot:
            self.space = spaces.Dict(
                {
                    name: spaces.Box(-np.inf, np.inf, (plan[3],), np.float32)
                    for name, plan in self._plan.items()
                }
            )
        else:
            self.space = raw_space or spaces.Dict(
                {f.name: spaces.Box(-np.inf, np.inf, (f.size,), np.float32) for f in spec.factors}
            )

    def __call__(self, obs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """A batch {factor: (n, size)} -> {factor: (n, width)}."""
        if not self.onehot:
            return {name: np.asarray(obs[name], np.float32) for name in self.spec.names}
        out = {}
        for name, (cont_src, cont_dst, cats, width) in self._plan.items():
            a = np.asarray(obs[name], np.float32)
            a = a.reshape(len(a), -1)
            enc = np.zeros((len(a), width), np.float32)
            enc[:, cont_dst] = a[:, cont_src]
            for slot, col, n_classes in cats:
                cls = np.clip(np.rint(a[:, slot]).astype(np.int64), 0, n_classes - 1)
                enc[np.arange(len(a)), col + cls] = 1.0
            out[name] = enc
        return out

    def single(self, obs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """One observation {factor: (size,)} -> {factor: (width,)}."""
        batch = self({k: np.asarray(obs[k])[None] for k in self.spec.names})
        return {k: v[0] for k, v in batch.items()}

    def flat(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """A batch {factor: (n, size)} -> (n, D) float32 in the spec's factor order."""
        return np.concatenate(
            [np.asarray(obs[name], np.float32).reshape(len(obs[name]), -1) for name in self.spec.names],
            axis=1,
        )


class IntrinsicRewardVecEnv(VecEnvWrapper):
    """Adds `coef` x the learner's intrinsic reward to every step's reward (see the module docstring).

    venv: a VecEnv of factored envs; spec: their factor spec (default: read from env 0's
    `factor_spec`); learner: the run's DynamicsLearner, or None for PPO alone (intrinsic reward
    exactly 0); coef: intrinsic reward coefficient; onehot: the policy's observation encoding;
    centre: subtract the intrinsic reward's running mean (see the module docstring); encoder: the
    policy's observation encoder in place of `PolicyObservation` (e.g. `policy_obs.PolicyFeatures`).
    """

    def __init__(
        self,
        venv: VecEnv,
        spec: FactorSpecLike | Any | None = None,
        learner: DynamicsLearner | None = None,
        coef: float = 1.0,
        onehot: bool = True,
        centre: bool = True,
        encoder: Any = None,
    ):
        if spec is None:
            spec = venv.get_attr("factor_spec", indices=[0])[0]
        self.spec = SpecView.of(spec)
        raw_space = venv.observation_space if isinstance(venv.observation_space, spaces.Dict) else None
        self.encoder = encoder or PolicyObservation(self.spec, onehot, raw_space)
        super().__init__(venv, observation_space=self.encoder.space)
        self.learner, self.coef = learner, float(coef)
        self.centre = RunningCentre() if centre else None
        n = self.num_envs
        self._last_flat: np.ndarray | None = None
        self._actions: np.ndarray | None = None
        self.last_transition: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self.completed: list[dict[str, float]] = []
        self.step_stats: dict[str, float] = {}
        self._ep = {k: np.zeros(n) for k in ("ext", "int", "len", "success")}
        self._ep["stage"] = np.full(n, np.nan)

    def reset(self) -> dict[str, np.ndarray]:
        obs = cast(dict[str, np.ndarray], self.venv.reset())
        self._last_flat = self.encoder.flat(obs)
        for k, v in self._ep.items():
            v[:] = np.nan if k == "stage" else 0.0
        return self.encoder(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.array(actions)
        self.venv.step_async(actions)

    def step_wait(self) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, list[dict]]:
        vec_obs, rew, dones, infos = self.venv.step_wait()
        obs = cast(dict[str, np.ndarray], vec_obs)
        if self._last_flat is None or self._actions is None:
            raise RuntimeError("step_wait before reset/step_async")
        next_flat = self.encoder.flat(obs)
        true_next = next_flat.copy()
        for d in np.flatnonzero(dones):
            term = infos[d].get("terminal_observation")
            if term is not None:
                true_next[d] = self.encoder.flat({k: np.asarray(term[k])[None] for k in self.spec.names})[0]
                infos[d]["terminal_observation"] = self.encoder.single(term)
        self.last_transition = (self._last_flat, self._actions, true_next)
        r_int = np.zeros(self.num_envs)
        if self.learner is not None and self.learner.started:
            raw, stats = self.learner.reward(self._last_flat, self._actions, true_next)
            stats = {**stats, "r_int_raw": float(np.mean(raw))}
            r_int = self.coef * (self.centre(raw) if self.centre is not None else raw)
            for k, v in stats.items():
                self.step_stats[k] = self.step_stats.get(k, 0.0) + v
            self.step_stats["n"] = self.step_stats.get("n", 0.0) + 1
        rew = np.asarray(rew, np.float64)
        ep = self._ep
        ep["ext"] += rew
        ep["int"] += r_int
        ep["len"] += 1
        for i, info in enumerate(infos):
            info["r_ext"], info["r_int"] = float(rew[i]), float(r_int[i])
            if info.get("success", False):
                ep["success"][i] = 1.0
            stage = info.get("normalized_stage")
            if stage is not None:
                ep["stage"][i] = np.fmax(ep["stage"][i], float(stage))
            if dones[i]:
                summary = {
                    "ext_return": float(ep["ext"][i]), "int_return": float(ep["int"][i]),
                    "length": float(ep["len"][i]), "success": float(ep["success"][i]),
                    "normalized_stage": float(ep["stage"][i]),
                }  # fmt: skip
                info["exploration_episode"] = summary
                self.completed.append(summary)
                for key, acc in ep.items():
                    acc[i] = np.nan if key == "stage" else 0.0
        self._last_flat = next_flat
        return self.encoder(obs), (rew + r_int).astype(np.float32), dones, infos

    def pop_completed(self) -> list[dict[str, float]]:
        out, self.completed = self.completed, []
        return out

    def pop_step_stats(self) -> dict[str, float]:
        """Mean per step of the reward statistics since the last call (graph density, ...)."""
        n = self.step_stats.pop("n", 0.0)
        out = {k: v / n for k, v in self.step_stats.items()} if n else {}
        self.step_stats = {}
        return out

    def state_dict(self) -> dict[str, Any]:
        return {
            "last_flat": None if self._last_flat is None else self._last_flat.copy(),
            "episode": {k: v.copy() for k, v in self._ep.items()},
            "completed": list(self.completed),
            "step_stats": dict(self.step_stats),
            "centre": None if self.centre is None else self.centre.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._last_flat = state["last_flat"]
        self._ep = {k: np.asarray(v).copy() for k, v in state["episode"].items()}
        self.completed = list(state["completed"])
        self.step_stats = dict(state["step_stats"])
        if self.centre is not None and state.get("centre") is not None:
            self.centre.load_state_dict(state["centre"])
