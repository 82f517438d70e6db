"""A tiny factored system whose local dependencies are known exactly: the detectors' answer key.

Four factors in a plane (positions in arbitrary length units):

| factor    | variables                                   | next state                                             |
|-----------|---------------------------------------------|--------------------------------------------------------|
| `agent`   | pos (2)                                     | pos + step * direction(action) + noise                 |
| `box`     | pos (2)                                     | pushed to distance `radius + push_margin` from the     |
|           |                                             | agent's new pos if the agent comes closer than         |
|           |                                             | `radius`; else unchanged                               |
| `light`   | pos (2, constant: the switch), on           | `on` flips when the action toggles while the agent is  |
|           | (categorical, 2 classes)                    | within `switch_radius` of `pos`                        |
| `drifter` | value (2)                                   | 0.9 * value + 0.1 * noise, whatever happens            |

Ground truth (`info["local_dependencies"]`, child x parent, action last), chosen so that each edge
is a *local* dependency: perturbing the parent near the current state changes the child's
next-state distribution.

- agent <- action: always.
- box <- agent, box <- action: exactly when the box is pushed (contact).
- light <- action: exactly when the agent is within `switch_radius` of the switch (there the action
  decides whether the light flips; away from it no action does). light <- agent is never labelled:
  moving the agent a little inside the radius does not change the outcome.
- drifter: no parents besides itself. Self edges are never labelled.

The switch sits at `switch_pos` (fixed by default; `None` draws it per episode, which makes the
light's dependency relational and much harder to learn in a short run).

Discrete actions (default): 0 +x, 1 -x, 2 +y, 3 -y, 4 no-op, 5 toggle. Continuous actions (3,) in
[-1, 1]: (dx, dy) scaled by `step`, and a toggle channel: within the radius the light flips with
probability sigmoid(toggle_gain * a[2]), a smooth dependency a gradient can see.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import gymnasium as gym
import numpy as np

from .errors import AgentConfigError
from .spec import FactorView, SpecView, VariableView

FACTORS = ("agent", "box", "light", "drifter")
_MOVES = np.array([[1, 0], [-1, 0], [0, 1], [0, -1], [0, 0], [0, 0]], np.float64)
TOGGLE = 5


@dataclass(frozen=True)
class SyntheticConfig:
    """Parameters of the synthetic push-and-switch system.

    action: "discrete" (6 actions) or "continuous" (3-vector in [-1, 1])
    step: agent displacement per unit action [length]
    radius: contact distance between agent and box [length]
    push_margin: how far past contact a push sends the box [length]; every push then moves it
        at least this much, so no labelled push is lost in the agent's noise
    switch_radius: distance from the switch within which the action matters [length]
    agent_noise: std of the agent's motion noise [length]
    toggle_gain: slope of the continuous toggle probability [1/action]
    episode_length: transitions per episode
    switch_pos: where the switch is [length]; None draws it per episode in [-1, 1]^2 (harder:
        the light's dependency is then relational, agent vs switch)
    """

    action: Literal["discrete", "continuous"] = "discrete"
    step: float = 0.1
    radius: float = 0.2
    push_margin: float = 0.05
    switch_radius: float = 0.25
    agent_noise: float = 0.002
    toggle_gain: float = 4.0
    episode_length: int = 50
    switch_pos: tuple[float, float] | None = (0.5, 0.5)

    def __post_init__(self) -> None:
        if self.action not in ("discrete", "continuous"):
            raise AgentConfigError(f"action must be 'discrete' or 'continuous', got {self.action!r}")
        for name in ("step", "radius", "switch_radius", "toggle_gain"):
            if not getattr(self, name) > 0:
                raise AgentConfigError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.push_margin < 0:
            raise AgentConfigError(f"push_margin must be >= 0, got {self.push_margin}")
        if self.agent_noise < 0 or self.episode_length < 1:
            raise AgentConfigError(
                f"agent_noise must be >= 0 and episode_length >= 1, got {self.agent_noise}, "
                f"{self.episode_length}"
            )


def synthetic_spec(action: str = "discrete") -> SpecView:
    cont = lambda name, size: VariableView(name, size, "continuous", 0)  # noqa: E731
    return SpecView(
        (
            FactorView("agent", (cont("pos", 2),)),
            FactorView("box", (cont("pos", 2),)),
            FactorView("light", (cont("pos", 2), VariableView("on", 1, "categorical", 2))),
            FactorView("drifter", (cont("value", 2),)),
        ),
        action_n=6 if action == "discrete" else 0,
        action_size=0 if action == "discrete" else 3,
    )


class SyntheticPushEnv(gym.Env):
    """The synthetic system as a Gymnasium env with this package's conventions (factor spec, Dict
    observation keyed by factor, `info["local_dependencies"]`, a scripted policy)."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, config: SyntheticConfig | None = None, **kwargs: Any):
        self.config = config or SyntheticConfig(**kwargs)
        self.factor_spec = synthetic_spec(self.config.action)
        self.observation_space = gym.spaces.Dict(
            {
                "agent": gym.spaces.Box(-np.inf, np.inf, (2,), np.float32),
                "box": gym.spaces.Box(-np.inf, np.inf, (2,), np.float32),
                "light": gym.spaces.Box(
                    np.array([-np.inf, -np.inf, 0], np.float32), np.array([np.inf, np.inf, 1], np.float32)
                ),
                "drifter": gym.spaces.Box(-np.inf, np.inf, (2,), np.float32),
            }
        )
        if self.config.action == "discrete":
            self.action_space: gym.Space = gym.spaces.Discrete(6)
        else:
            self.action_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
        self._t = 0
        self._agent = np.zeros(2)
        self._box = np.zeros(2)
        self._light = np.zeros(2)
        self._on = 0
        self._drifter = np.zeros(2)

    def _obs(self) -> dict[str, np.ndarray]:
        return {
            "agent": self._agent.astype(np.float32),
            "box": self._box.astype(np.float32),
            "light": np.array([*self._light, self._on], np.float32),
            "drifter": self._drifter.astype(np.float32),
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng, c = self.np_random, self.config
        self._agent = rng.uniform(-1, 1, 2)
        self._box = rng.uniform(-1, 1, 2)
        while np.linalg.norm(self._box - self._agent) < 2 * c.radius:
            self._box = rng.uniform(-1, 1, 2)
        sp = c.switch_pos
        self._light = rng.uniform(-1, 1, 2) if sp is None else np.asarray(sp, np.float64)
        self._on = int(rng.integers(2))
        self._drifter = rng.normal(0.0, 0.5, 2)
        self._t = 0
        return self._obs(), self._info(np.zeros((4, 5), bool))

    def _info(self, deps: np.ndarray) -> dict[str, Any]:
        return {
            "local_dependencies": deps,
            "stages": {"light_on": bool(self._on)},
            "normalized_stage": float(self._on),
            "success": False,
            "failure": False,
        }

    def step(self, action: Any):
        c, rng = self.config, self.np_random
        if c.action == "discrete":
            a = int(np.asarray(action).reshape(()))
            if not 0 <= a < 6:
                raise AgentConfigError(f"action must be an integer in [0, 6), got {action!r}")
            move = _MOVES[a] * c.step
        else:
            av = np.clip(np.asarray(action, np.float64).reshape(3), -1, 1)
            move = av[:2] * c.step
        in_switch = bool(np.linalg.norm(self._agent - self._light) < c.switch_radius)
        if c.action == "discrete":
            toggle = in_switch and a == TOGGLE
        else:
            toggle = in_switch and rng.random() < 1.0 / (1.0 + np.exp(-c.toggle_gain * av[2]))
        agent = self._agent + move + rng.normal(0.0, c.agent_noise, 2)
        gap = self._box - agent
        dist = float(np.linalg.norm(gap))
        contact = dist < c.radius
        if contact:
            self._box = agent + (c.radius + c.push_margin) * gap / max(dist, 1e-9)
        self._agent = agent
        if toggle:
            self._on = 1 - self._on
        self._drifter = 0.9 * self._drifter + 0.1 * rng.normal(0.0, 1.0, 2)
        self._t += 1

        deps = np.zeros((4, 5), bool)
        deps[0, 4] = True
        deps[1, 0] = deps[1, 4] = contact
        deps[2, 4] = in_switch
        truncated = self._t >= c.episode_length
        return self._obs(), 0.0, False, truncated, self._info(deps)

    def make_scripted_policy(self, seed: int = 0) -> ScriptedPushPolicy:
        return ScriptedPushPolicy(self.config, seed)


class ScriptedPushPolicy:
    """Pushes the box, visits and toggles the switch, and wanders, switching mode every few steps:
    it exposes every dependency of the system."""

    def __init__(self, config: SyntheticConfig, seed: int = 0):
        self.config = config
        self._rng = np.random.default_rng(seed)
        self._mode = "box"
        self._left = 0
        self._waypoint = np.zeros(2)

    def reset(self) -> None:
        self._left = 0

    def _action(self, direction: np.ndarray, toggle: bool) -> Any:
        c = self.config
        if c.action == "continuous":
            d = np.clip(direction / c.step, -1, 1)
            return np.array([d[0], d[1], 1.0 if toggle else -1.0], np.float32)
        if toggle:
            return TOGGLE
        if np.abs(direction).max() < c.step / 2:
            return 4
        k = int(np.argmax(np.abs(direction)))
        return (0 if direction[0] > 0 else 1) if k == 0 else (2 if direction[1] > 0 else 3)

    def __call__(self, obs: dict[str, np.ndarray]) -> Any:
        if self._left <= 0:
            self._mode = str(self._rng.choice(["box", "switch", "wander"], p=[0.45, 0.35, 0.2]))
            self._left = int(self._rng.integers(4, 12))
            self._waypoint = self._rng.uniform(-1, 1, 2)
        self._left -= 1
        agent = np.asarray(obs["agent"], np.float64)
        if self._mode == "box":
            target = np.asarray(obs["box"], np.float64)
        elif self._mode == "switch":
            target = np.asarray(obs["light"][:2], np.float64)
            if np.linalg.norm(target - agent) < self.config.switch_radius * 0.6:
                self._left = min(self._left, 1)
                return self._action(np.zeros(2), toggle=True)
        else:
            target = self._waypoint
        return self._action(target - agent, toggle=False)


def make_synthetic_dataset(
    n_transitions: int = 20_000,
    seed: int = 0,
    random_fraction: float = 0.2,
    progress: bool = False,
    **config: Any,
):
    """Collect a dataset from the synthetic system (see `collect.collect`)."""
    from .collect import collect

    return collect(
        lambda: SyntheticPushEnv(SyntheticConfig(**config)),
        max_transitions=n_transitions,
        random_fraction=random_fraction,
        seed=seed,
        progress=progress,
        env_id="synthetic" if not config else f"synthetic{config}",
    )


def random_transitions(
    spec: SpecView, n: int, seed: int = 0, noise: float = 0.1
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n random raw (obs, action, next_obs) that respect the spec's variable kinds: continuous
    slots standard normal with next = obs + N(0, noise), categorical ones uniform classes (next
    drawn independently), actions uniform. No dynamics: for shapes, timing and gradient checks."""
    rng = np.random.default_rng(seed)
    obs, nxt = [], []
    for f in spec.factors:
        for v in f.variables:
            if v.kind == "continuous":
                x = rng.normal(size=(n, v.size))
                obs.append(x)
                nxt.append(x + rng.normal(0, noise, x.shape))
            else:
                obs.append(rng.integers(0, v.n_classes, (n, 1)).astype(float))
                nxt.append(rng.integers(0, v.n_classes, (n, 1)).astype(float))
    if spec.action_n:
        act = rng.integers(0, spec.action_n, n)
    else:
        act = rng.uniform(-1, 1, (n, spec.action_size)).astype(np.float32)
    return np.concatenate(obs, 1).astype(np.float32), act, np.concatenate(nxt, 1).astype(np.float32)
