"""Kitchen-v0 and KitchenLowLevel-v0: the Gymnasium environments over the kitchen's factored state."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..cooking import CookingParams
from ..dependencies import DependencyTracker, variable_level
from ..errors import ConfigError, InvalidActionError, PhysicsError
from ..layout import LayoutParams
from ..observation import POS_RANGE, kitchen_factor_spec, observe
from ..scene import COUNTER_TOP_Z
from ..sim import KitchenSim
from ..task import STAGES, Predicates, check_task, normalized_stage, reward, reward_terms, task_success

_RENDER_CAMERAS = ("overview", "front", "stove/stove_close")
LABELS = ("rules", "counterfactual", "none")
"""What `info["local_dependencies"]` means: "rules" (the fast default, `elden_kitchen.dependencies`),
"counterfactual" (re-simulated interventions, `elden_kitchen.counterfactual`), or "none" (no labels:
the key is absent and the dependency tracker does not run)."""
# An object whose body is this far below the counter top has left the counter: the arm (based on the
# counter) cannot reach it there, so the task can no longer be solved.
OFF_COUNTER_DROP = 0.05  # [m]


@dataclass(frozen=True)
class KitchenEnvConfig:
    """Arguments of both kitchen envs (pass them as keywords to `gymnasium.make`).

    cooking: timings and thresholds of the cooking state machines
    layout: where initial poses may be placed
    end_on_failure: end the episode (terminated) when the meatball is overcooked; by default the
        episode goes on, unsolvable, as in the paper
    variable_level: also put the variable-level dependency matrix in `info["local_dependencies_variables"]`
    labels: what `info["local_dependencies"]` holds: "rules" (default: derived from the contacts, motion
        and state machines of the skill, `elden_kitchen.dependencies`) or "counterfactual" (Kitchen-v0
        only: the skill re-run from the saved pre-step state with each parent intervened on,
        `elden_kitchen.counterfactual`; about 30 re-runs per step, the rule labels then in
        `info["local_dependencies_rules"]`), or "none": no `info["local_dependencies"]` at all, and
        the dependency tracker does not run at the control steps (0.92-0.98x the time per skill), for
        training runs that never read the ground truth; trajectories are the same either way
    render_size: (height, width) of `render()` frames [px]
    render_camera: camera of `render()`: "overview", "front" or "stove/stove_close"
    task: the rung of the task ladder whose goal pays and ends the episode (`elden_kitchen.task.TASKS`);
        "full", the seed's task, by default
    """

    cooking: CookingParams | None = None
    layout: LayoutParams | None = None
    end_on_failure: bool = False
    variable_level: bool = False
    labels: str = "rules"
    render_size: tuple[int, int] = (240, 320)
    render_camera: str = "overview"
    task: str = "full"

    def __post_init__(self) -> None:
        if not isinstance(self.labels, str) or self.labels not in LABELS:
            raise ConfigError(
                f"labels must be 'rules' (the fast default), 'counterfactual' (re-simulated "
                f"interventions, ~30x a step's cost) or 'none' (no ground truth), got {self.labels!r}"
            )
        check_task(self.task)
        for name, cls in (("cooking", CookingParams), ("layout", LayoutParams)):
            v = getattr(self, name)
            if isinstance(v, dict):  # the fields as a dict: build the params (a frozen field, hence setattr)
                valid = [f.name for f in fields(cls)]
                unknown = sorted(set(v) - set(valid))
                if unknown:
                    raise ConfigError(
                        f"{name}: unknown field(s) {', '.join(map(str, unknown))}; valid: {', '.join(valid)}"
                    )
                object.__setattr__(self, name, cls(**v))
            elif v is not None and not isinstance(v, cls):
                raise ConfigError(
                    f"{name} must be a {cls.__name__} (elden_kitchen.{cls.__module__.split('.')[-1]}) or a dict "
                    f"of its fields, got {type(v).__name__} {v!r}"
                )
        for name in ("end_on_failure", "variable_level"):
            v = getattr(self, name)
            if not isinstance(v, bool | np.bool_):
                raise ConfigError(f"{name} must be True or False, got {type(v).__name__} {v!r}")
            object.__setattr__(self, name, bool(v))
        if self.labels == "none" and self.variable_level:
            raise ConfigError(
                "variable_level=True refines the dependency labels, and labels='none' makes none: "
                "pass labels='rules' (or 'counterfactual') with it"
            )
        size = self.render_size
        if (
            not isinstance(size, tuple | list)
            or len(size) != 2
            or not all(isinstance(x, int | np.integer) and not isinstance(x, bool) for x in size)
            or not (16 <= size[0] <= 960 and 16 <= size[1] <= 1280)
        ):
            raise ConfigError(
                f"render_size must be (height, width), whole pixels within (16..960, 16..1280), got {size!r}"
            )
        object.__setattr__(self, "render_size", (int(size[0]), int(size[1])))
        if not isinstance(self.render_camera, str) or self.render_camera not in _RENDER_CAMERAS:
            raise ConfigError(
                f"render_camera must be one of {', '.join(_RENDER_CAMERAS)}, got {self.render_camera!r}"
            )

    @classmethod
    def from_kwargs(cls, env: str, kwargs: dict[str, Any], extra: tuple[str, ...] = ()) -> KitchenEnvConfig:
        valid = [f.name for f in fields(cls)] + list(extra)
        unknown = sorted(set(kwargs) - set(valid))
        if unknown:
            raise ConfigError(
                f"{env}: unknown argument(s) {', '.join(unknown)}; valid arguments: {', '.join(valid)}"
            )
        return cls(**{k: v for k, v in kwargs.items() if k not in extra})


class _KitchenBase(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}
    ENV_ID = ""
    LABEL_KINDS: tuple[str, ...] = LABELS
    """The `labels=` values this env takes (read by training to skip the labels it never reads)."""

    def __init__(self, render_mode: str | None, config: KitchenEnvConfig, spec_kwargs: dict[str, int]):
        if render_mode not in (None, "rgb_array"):
            raise ConfigError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.config = config
        self.sim = KitchenSim(cooking=config.cooking, layout_params=config.layout)
        self.factor_spec = kitchen_factor_spec(
            spec_kwargs.get("n_actions", 0), spec_kwargs.get("action_size", 0)
        )
        self.observation_space = self.factor_spec.observation_space()
        self._low = {f.name: f.low.astype(np.float32) for f in self.factor_spec.factors}
        self._high = {f.name: f.high.astype(np.float32) for f in self.factor_spec.factors}
        self._tracker: DependencyTracker | None = None  # labels="none": nothing to track
        if config.labels != "none":
            self._tracker = DependencyTracker(self.sim)
            self.sim.step_callbacks.append(self._tracker.observe)
        self.control_callbacks: list = []
        """Called after every control step (a `sim.step` call); e.g. the rerun recorder."""
        self.sim.step_callbacks.append(self._control_step)
        self._renderer: Any = None  # a FrameRenderer, made on the first render()
        self._broken = True  # until the first reset
        self._last_obs: dict[str, np.ndarray] | None = None

    # ------------------------------------------------------------------ pickling and copies
    def _init_kwargs(self) -> dict[str, Any]:
        """The keyword arguments that rebuild this env (its config's fields)."""
        return {f.name: getattr(self.config, f.name) for f in fields(self.config)}

    def _extra_state(self) -> dict[str, Any]:
        return {}

    def _set_extra_state(self, state: dict[str, Any]) -> None:
        pass

    def __getstate__(self) -> dict[str, Any]:
        """Plain data only (the config, the RNGs, the simulation's snapshot, the last observation):
        a copy is rebuilt by `__init__` and set to it, so a pickle holds no MuJoCo or mink object and
        a checkpoint's restricted unpickler (`agent.safe_pickle`) can load it. The renderer and the
        `control_callbacks` (a recorder) are not carried over."""
        return {
            "render_mode": self.render_mode,
            "kwargs": self._init_kwargs(),
            "spec": self.spec,
            "np_random": self._np_random,
            "np_random_seed": self._np_random_seed,
            "sim": None if self.sim.layout is None else self.sim.get_state(),
            "sim_rng": self.sim.layout_rng,
            "broken": self._broken,
            "last_obs": self._last_obs,
            "extra": self._extra_state(),
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        type(self).__init__(self, render_mode=state["render_mode"], **state["kwargs"])  # type: ignore[misc]
        self.spec = state["spec"]
        self._np_random, self._np_random_seed = state["np_random"], state["np_random_seed"]
        if state["sim"] is not None:
            self.sim.set_state(state["sim"])
        self.sim.layout_rng = state["sim_rng"]
        self._broken, self._last_obs = state["broken"], state["last_obs"]
        self._set_extra_state(state["extra"])

    @property
    def model(self):
        """The simulation's MjModel (read-only for users: the env edits it at reset and when butter melts)."""
        return self.sim.model

    @property
    def data(self):
        """The simulation's MjData (read-only for users)."""
        return self.sim.data

    # ------------------------------------------------------------------ helpers
    def _control_step(self) -> None:
        for cb in self.control_callbacks:
            cb()

    def _observe(self, fresh: bool = False) -> dict[str, np.ndarray]:
        obs = observe(self.sim, None if fresh else self._last_obs)
        return {k: np.clip(v, self._low[k], self._high[k]) for k, v in obs.items()}

    def _reset_sim(self, seed: int | None, options: dict | None) -> None:
        if options is not None and not (isinstance(options, dict) and not options):
            raise ConfigError(f"{self.ENV_ID} reset takes no options (pass options=None), got {options!r}")
        super().reset(seed=seed)
        layout_seed = int(self.np_random.integers(2**31 - 1))
        self.sim.reset(layout_seed)
        self._broken = False

    def _info(
        self,
        pred: Predicates | None,
        deps: np.ndarray | None,
        flats: tuple[np.ndarray, np.ndarray] | None = None,
        error: str | None = None,
    ) -> dict:
        """The one info builder of both envs (reset, step, physics error).

        pred: the predicates now (None after a physics error: every stage False, failed, no reward);
        deps: the factor-level dependency matrix (None with labels="none": no entry); flats: the flat
        observations before and after, for the variable-level matrix; error: the physics error's message (first key, `physics_error`)."""
        info: dict[str, Any] = {} if error is None else {"physics_error": error}
        task = self.config.task
        info["stages"] = pred.stages() if pred is not None else {s: False for s in STAGES}
        info["normalized_stage"] = float(normalized_stage(pred)) if pred is not None else 0.0
        info["success"] = bool(pred is not None and task_success(pred, task))
        info["failure"] = bool(pred.failed) if pred is not None else True
        info["reward_terms"] = reward_terms(pred, task)
        if deps is not None:
            info["local_dependencies"] = deps
        if pred is not None:
            info["sim_time"] = float(self.sim.time)
        info["objects_off_counter"] = []
        if self.config.variable_level and flats is not None and deps is not None:
            info["local_dependencies_variables"] = variable_level(deps, self.factor_spec, *flats)
        return info

    def _begin_tracking(self) -> DependencyTracker | None:
        """Start a transition's dependency tracking; the tracker, or None with labels="none"."""
        if self._tracker is not None:
            self._tracker.begin()
        return self._tracker

    def _no_dependencies(self) -> np.ndarray | None:
        if self._tracker is None:
            return None
        n = self.factor_spec.n_factors
        return np.zeros((n, n + 1), dtype=bool)

    def _reset_info(self, obs: dict[str, np.ndarray]) -> dict:
        """The info of `reset`: no transition yet, so the dependency matrices are all False."""
        flat = self.factor_spec.flatten(obs)
        return self._info(self.sim.predicates, self._no_dependencies(), (flat, flat))

    def _physics_error(self, err: PhysicsError, obs_before: dict[str, np.ndarray]) -> tuple:
        self._broken = True
        info = self._info(None, self._no_dependencies(), error=str(err))
        return {k: v.copy() for k, v in obs_before.items()}, reward(info["reward_terms"]), True, False, info

    def _finish(
        self,
        obs_before: dict[str, np.ndarray],
        labels: Callable[[], tuple[np.ndarray | None, dict[str, Any]]],
        what: str,
    ) -> tuple:
        """The step's tail, shared by both envs: observe, label (`labels()`: the dependency matrix and
        extra info entries), build the info, reward, check the objects, decide the episode's end."""
        obs = self._observe()
        if not all(np.isfinite(v).all() for v in obs.values()):
            return self._physics_error(PhysicsError(f"non-finite state after {what}"), obs_before)
        deps, extra = labels()  # deps None with labels="none"
        pred = self.sim.predicates
        info = self._info(pred, deps, (self.factor_spec.flatten(obs_before), self.factor_spec.flatten(obs)))
        info.update(extra)
        r = reward(info["reward_terms"])
        error = self._check_objects(obs_before, info)
        if error is not None:
            return error
        lost = bool(info["objects_off_counter"])
        terminated = bool(info["success"] or lost or (self.config.end_on_failure and pred.failed))
        self._last_obs = obs
        return obs, r, terminated, False, info

    def _objects_lost(self) -> tuple[list[str], list[str]]:
        """(off the counter, out of the room): the free objects below the counter top by more than
        OFF_COUNTER_DROP, and those outside POS_RANGE or non-finite (the simulation sent them flying:
        their observation would be clipped), read from the unclipped simulation."""
        off, out = [], []
        for e in self.sim.ids.entities:
            if e.qpos < 0:  # a fixture
                continue
            name, p = e.name, self.sim.data.xpos[e.body]
            if not (np.isfinite(p).all() and ((POS_RANGE[0] <= p) & (p <= POS_RANGE[1])).all()):
                out.append(name)
            elif p[2] < COUNTER_TOP_Z - OFF_COUNTER_DROP:
                off.append(name)
        return off, out

    def _check_objects(self, obs_before: dict[str, np.ndarray], info: dict) -> tuple | None:
        """The step's end checks: objects that left the room end it as a physics error (returned);
        objects off the counter are a failure, `info["objects_off_counter"]`, and end it."""
        off, out = self._objects_lost()
        if out:
            return self._physics_error(
                PhysicsError(f"{', '.join(out)} left the room (position outside {POS_RANGE} m): the "
                             "simulation became unstable, e.g. an object placed inside another"),
                obs_before,
            )  # fmt: skip
        info["objects_off_counter"] = off
        info["failure"] = bool(info["failure"] or off)
        return None

    def _check_ready(self) -> None:
        if self._broken:
            raise ConfigError("call reset() first: the episode has not started or ended with a physics error")

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        from ..viz.render import FrameRenderer

        if self._renderer is None:
            h, w = self.config.render_size
            self._renderer = FrameRenderer(self.sim.model, h, w)
        return self._renderer.render(self.sim.data, self.config.render_camera)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class KitchenEnv(_KitchenBase):
    """Kitchen-v0: cook a meatball in melted butter with a 7-DoF arm, one hard-coded skill per step.

    A Panda-kinematics arm with a two-finger gripper stands at a counter with a stove, a rocker switch,
    a pot, a pat of butter and a meatball. All physics is real (contacts, friction grasps, position
    servos); each action runs a closed-loop skill through mink IK until it succeeds, is blocked or
    times out. Cooking follows simulated time (`CookingParams`).

    ## Action space: `Discrete(9)`

    | action | skill              | what it does                                                     |
    |--------|--------------------|------------------------------------------------------------------|
    | 0      | move_to_butter     | hand to the butter (empty hand only)                             |
    | 1      | move_to_meatball   | hand to the meatball (empty hand only)                           |
    | 2      | move_to_pot        | above the pot; carrying butter/meatball: brings it above the pot |
    | 3      | move_to_pot_handle | hand to the pot's handle (empty hand only)                       |
    | 4      | move_to_stove      | above the burner; carrying the pot: brings it above the burner   |
    | 5      | move_to_switch     | hand above the switch's raised end (empty hand only)             |
    | 6      | grasp              | close on the nearest object within reach; fails fast otherwise   |
    | 7      | drop               | lower the held object, release, retreat; empty hand: a short wait |
    | 8      | toggle             | press the switch's raised end; only with the hand above it       |

    A skill whose precondition fails (or whose IK has no solution) is a failed skill that costs one
    zero-motion control step (80 ms), as in the original; DROP with an empty hand is the way to wait
    (a 0.24 s dwell). `info["skill"]` says what happened and why.

    ## Observation space: `Dict` keyed by factor (float32 `Box` each; categorical variables hold the
    class index)

    | factor   | variables                                                        |
    |----------|------------------------------------------------------------------|
    | eef      | pos (3) [m], quat (4) wxyz, sign continuous along the episode    |
    | gripper  | opening (1) [m], 0 to 0.08                                       |
    | butter   | pos (3) [m], quat (4), melt (1) in [0, 1]                        |
    | meatball | pos (3) [m], cook (1) in [0, 1], status: 0 raw, 1 cooked, 2 overcooked |
    | pot      | pos (3) [m], quat (4)                                            |
    | stove    | pos (3) [m], on: 0/1, heat (1) in [0, 1]                         |
    | switch   | pos (3) [m], angle (1) [rad] in [-0.3, 0.3], off at negative angles |

    Positions are world coordinates [m], each axis clipped to [-1.5, 2.0] (the room around the counter). `env.unwrapped.factor_spec` describes all of it
    (names, slices, units, kinds, class counts).

    ## Reward
    Sparse: 1 on the step that reaches success (the task's goal; by default meatball in the pot,
    cooked, stove off), else 0. `info["reward_terms"]` holds the terms; the reward is their sum.

    ## Tasks: `task=`, a ladder of nested goals
    Same scene, actions, factors, observation and ground truth for every rung; only what counts as
    success (reward 1, episode terminated) differs. Rung k succeeds when the first k stages of
    `elden_kitchen.task.STAGES` all hold (`task.task_success`), so each rung is a prefix of the next.
    Scripted length: skills the scripted policy (`make_scripted_policy()`) takes to reach the goal,
    the same on seeds 0-9 (one full-task episode per seed, the first step each goal holds).

    | task            | success when                                                     | scripted length |
    |-----------------|------------------------------------------------------------------|-----------------|
    | butter_in_pot   | the butter rests in the pot                                      | 4               |
    | pot_on_stove    | ... and the pot rests on the burner                              | 8               |
    | stove_on        | ... and the stove is on                                          | 10              |
    | butter_melted   | the butter has melted (in the pot, on the burning stove)         | 20              |
    | meatball_in_pot | the butter has melted and the meatball rests in the pot          | 24              |
    | meatball_cooked | ... and the meatball, in the pot, is cooked                      | 34              |
    | full (default)  | the meatball is in the pot, cooked, and the stove is off (the seed's task) | 36    |

    `info["normalized_stage"]` and `info["stages"]` stay those of the full chain on every rung, so
    stages are comparable across rungs. An unknown task raises `ConfigError` listing the valid ones.

    ## Starting state
    `reset(seed=s)` draws a collision-free, reachable layout from the seeded generator (the same seed
    gives the same episode bit for bit): stove, switch, pot (random yaw), butter and meatball on the
    counter; arm at home with the gripper open; switch off; butter solid, meatball raw.

    `reset(options=...)`: no options exist; anything but None (or `{}`) raises `ConfigError`, the one
    rule of every env in this package.

    ## Episode end
    Terminated on success; when the task becomes impossible because an object (pot, butter, meatball)
    fell off the counter (its body more than 5 cm below the counter top, out of the arm's reach:
    `info["objects_off_counter"]` names it, `info["failure"]` is True); on a physics error (a MuJoCo
    instability, or an object sent out of the room, whose observation would otherwise be clipped:
    `info["physics_error"]`); and on overcooking when `end_on_failure=True`. Truncated after 100
    skills by the registered `TimeLimit`. An overcooked meatball makes the episode unsolvable too; it
    goes on by default, as in the paper (the fall is not in the paper's task, so it ends, as Gymnasium
    envs do when the task becomes impossible).

    ## Info (every step)
    `skill` (name, success, reason, sim_time, control_steps), `stages` (the seven stage predicates),
    `normalized_stage` in [0, 1] (prefix-based: the fraction of the seven stages reached in order, so
    a later stage reached out of order does not count), `success`, `failure` (overcooked, or an object
    off the counter), `objects_off_counter` (names), `reward_terms`, `sim_time` [s], and
    `local_dependencies`: bool (7, 8), child factor x (parent factors, action last), derived from the
    simulation during the skill (see `elden_kitchen.dependencies`): contact between factors' bodies
    while the child moves (the fingers count as eef and gripper; as the gripper only in a squeeze: force
    along the fingers' slide axis from a finger sliding into the object, or an object held between both
    fingers), the melted butter's weld to the pot,
    the action driving eef and gripper when they move, the factor a skill's motion targets
    (`eef <- butter` for move_to_butter; a carried object gets the same edge; move_to_switch and
    toggle also read the stove's latch, which picks the end of the rocker to press, so `eef <- stove`
    and, for a toggle that moved the rocker, `switch <- stove`), and the cooking state machines (melt <- pot, stove, switch;
    cook <- butter, pot, stove, switch; stove <- switch). Self edges are False. With
    `variable_level=True`, `local_dependencies_variables` (D, D + 1) too. With `labels="none"` neither
    is there (nothing else changes). After a MuJoCo instability
    the episode ends with `info["physics_error"]`; `reset()` starts cleanly.

    ## Counterfactual labels (`labels="counterfactual"`)
    The paper's local definition, answered by re-simulation (`elden_kitchen.counterfactual`): from the
    saved pre-step state, each parent is intervened on and the skill re-run; child j <- parent i when
    any valid intervention of i changes j's next value beyond the tolerance. Interventions: positions
    shifted 1 cm and 4 cm horizontally (eef through the arm's joints; fixtures by their frame), the
    gripper opening by 5 and 20 mm, the switch angle by 0.02 and 0.5 rad toward the other side (across the latch's band), melt and
    heat by 0.02 and 0.2 (and the butter to melted), every other class of the categorical variables
    (stove on, meatball status), and the action: every other skill. An intervention that makes a moved
    body penetrate another more than 1 mm deeper is rejected (the next direction is tried); a held
    object moves with the hand; melted butter is part of the pot. Tolerances on the next value:
    position 2 mm, orientation 0.02 rad, opening 1 mm, switch angle 0.01 rad, melt/cook/heat 0.01,
    categorical: any change. Deterministic (no randomness), exact restores (an unintervened re-run is
    bit for bit the factual step), about 30 re-runs per step; the rule labels are then in
    `info["local_dependencies_rules"]`. For evaluation only. The valid re-runs themselves are in
    `info["counterfactual_reruns"]`, each (observation after the intervention, skill, next
    observation) with the observations in the env's own Dict layout: interventional transitions (from
    states the policy did not visit, re-simulated), for studies of what observational data cannot
    identify; they carry no labels.

    ## Arguments
    See `KitchenEnvConfig`: `cooking`, `layout`, `end_on_failure`, `variable_level`, `labels`
    ("rules", "counterfactual" or "none"), `render_size`, `render_camera`, `task`; and
    `render_mode=None | "rgb_array"`. Unknown keywords (and an unknown task), and values of the wrong type (`cooking`/`layout` take their params dataclass or a dict of its fields, the flags real bools,
    `render_size` two whole pixel counts), raise `ConfigError` naming what is valid. Invalid actions
    (outside [0, 8], non-integer, NaN) raise `InvalidActionError`.

    ## Version history
    - v0: first release.
    - v0, task ladder: the `task` argument (above); its default, `full`, is the first release's task.
    - v0, hardening revision: an object off the counter ends the episode (terminated, `failure`,
      `objects_off_counter`); an object out of the room is a physics error (it used to run on, clipped);
      `reset(options=...)` rejects options instead of ignoring them. The id was kept: no episode that
      could still be solved changes.
    - v0, revised before release (issue 13, "the kitchen at training speed"; the id is kept, as no
      version was published): a failed precondition costs one zero-motion control step instead of a
      0.5 s dwell; a deliberate wait (DROP with an empty hand, TOGGLE on a switch already past) dwells
      0.24 s instead of 0.5 s; the arm moves faster within the Panda's limits (empty hand 1.0 m/s peak,
      8 m/s^2; carrying 0.6 m/s, 1.5 m/s^2; lowering 0.5 m/s; short precise motions 0.2 m/s; switch
      press 0.1 m/s; gripper 0.3 s to close) and travels 3 cm higher (clear of a pot on the burner at
      speed); melt_time 5 -> 1.6 s and cook_time 6 -> 2.4 s keep the scripted solution at 33 skills
      (25-40). A skill now takes ~0.7 s simulated on average instead of ~1.2 s.
    - v0, collision reflex: a held object lowered onto another (butter brought to a burner the
      meatball lies on) stops the MOVE_TO there, failed with "blocked: the butter touched
      meatball/ball", instead of driving on and pressing the other object ~1 cm into the burner (the
      stored penetration later threw it off the counter: random-action fuzzing, 1 episode in 300).
    - v0, rule labels (issue 18): a finger contact is the gripper's doing (`child <- gripper`) only in a
      squeeze: its force along the fingers' slide axis and, besides, that finger sliding into the object
      at that step or both fingers pressing the object toward each other. A press by a
      finger that stands still or is pushed back (the toggle's pad on the rocker) is the hand's alone:
      `switch <- eef`, no longer `switch <- gripper`, as the counterfactual labels say. Trajectories
      are unchanged.
    - v0, ball grasp (issue 13's fuzz failure): the meatball is gripped with the fingers' slide axis
      along the arm's radius (a quarter turn of the wrist from before, to a winding of +pi/2 that keeps
      joint7 >= 1.7 rad from its limits; MOVE_TO_MEATBALL turns it there, GRASP keeps the heading). A carry swings the hand around the base; the ball's centripetal load now presses it into
      the outer pad instead of pulling it along both pads, where MuJoCo's velocity-level friction let it
      creep out of the grip (7-14 mm after 8 carries, lost after 9-15; now 0.4-3 mm after 8, held
      through 16 on 3 of 4 layouts: `benchmarks/grasp_drift.py`). A random-action episode could fling
      the escaped ball off the counter. The scripted solution is unchanged (100/100 layouts, median 33).
    - v0, contact forces of the rule labels: the contact rule read MjData's `efc_force` after
      `mj_step1`, before any solve at that state (the previous solve's rows, misaligned when the
      contact set changed, or never-written memory), so a label near the force threshold could differ
      between two processes running the same seed. It now solves the forces at the labelled instant
      (`KitchenSim.constraint_forces`). Trajectories, observations and rewards are bit for bit
      unchanged; 18 label entries in 16 of the 578 steps of `benchmarks/golden.py` changed, and
      the labels are the same in every process.
    - v0, `labels="none"` (issue 13): no `info["local_dependencies"]` and no dependency tracker at the
      control steps, for runs that do not read the ground truth (`elden-kitchen train` without
      `--graph-rrd`); observations, rewards and trajectories are those of the default labels.
    """

    ENV_ID = "Kitchen-v0"

    def __init__(self, render_mode: str | None = None, **kwargs: Any):
        from ..kitchen_skills import SKILL_NAMES, KitchenSkills

        config = KitchenEnvConfig.from_kwargs("Kitchen-v0", kwargs)
        super().__init__(render_mode, config, {"n_actions": len(SKILL_NAMES)})
        self.skill_names = SKILL_NAMES
        self.n_actions = len(SKILL_NAMES)
        self.action_space = spaces.Discrete(self.n_actions)
        self.skills = KitchenSkills(self.sim)
        self._labeller = None
        if config.labels == "counterfactual":
            from ..counterfactual import CounterfactualLabeller

            self._labeller = CounterfactualLabeller(self.sim, self.skills, self.factor_spec, self.n_actions)

    policy_flag_names: tuple[str, ...] = (
        "holds_butter", "holds_meatball", "holds_pot", "touches_butter", "touches_meatball", "touches_pot",
    )  # fmt: skip
    """What `policy_flags` reports, in order (for the policy's input, never the dynamics model's)."""

    def policy_flags(self) -> np.ndarray:
        """(6,) float32 0/1: the object both pads hold, and the objects either pad touches, now."""
        from ..kitchen_skills import GRASPABLE
        from ..skills.contact import contact_pairs, pads_touching

        pairs = contact_pairs(self.sim.data)
        held = self.skills.held()
        pads = self.skills.controller.pads
        touch = [any(pads_touching(pairs, pads, self.skills.objects[n].geoms)) for n in GRASPABLE]
        return np.asarray([held == n for n in GRASPABLE] + touch, np.float32)

    def _extra_state(self) -> dict[str, Any]:
        return {"last_result": self.skills.last_result, "last_target": self.skills.last_target}

    def _set_extra_state(self, state: dict[str, Any]) -> None:
        self.skills.last_result, self.skills.last_target = state["last_result"], state["last_target"]

    def make_scripted_policy(self):
        """The oracle (`elden_kitchen.policy.ScriptedPolicy`) bound to this env's simulation:
        `policy(obs) -> skill index`; call `policy.reset()` after each `env.reset()`."""
        from ..policy import ScriptedPolicy

        return ScriptedPolicy(self.sim, self.skills, task=self.config.task)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._reset_sim(seed, options)
        obs = self._observe(fresh=True)
        self._last_obs = obs
        return obs, self._reset_info(obs)

    def _action(self, action: Any) -> int:
        try:
            a = np.asarray(action)
        except (TypeError, ValueError):  # ragged sequences
            a = np.asarray(None)
        if a.shape not in ((), (1,)) or not np.issubdtype(a.dtype, np.integer):
            if (
                a.shape in ((), (1,))
                and np.issubdtype(a.dtype, np.floating)
                and np.isfinite(a).all()
                and float(a.reshape(())) == int(a.reshape(()))
            ):
                a = a.astype(np.int64)
            else:
                raise InvalidActionError(
                    f"Kitchen-v0 takes one integer skill index in [0, {self.n_actions - 1}], got {action!r}; "
                    f"skills: {', '.join(f'{i} {n}' for i, n in enumerate(self.skill_names))}"
                )
        i = int(a.reshape(()))
        if not 0 <= i < self.n_actions:
            raise InvalidActionError(
                f"skill index {i} is outside [0, {self.n_actions - 1}]; "
                f"skills: {', '.join(f'{k} {n}' for k, n in enumerate(self.skill_names))}"
            )
        return i

    def step(self, action: Any):
        index = self._action(action)
        self._check_ready()
        assert self._last_obs is not None
        obs_before = self._last_obs
        before = self.sim.get_state() if self._labeller is not None else None
        tracker = self._begin_tracking()
        try:
            report = self.skills.perform(index)
        except PhysicsError as err:
            return self._physics_error(err, obs_before)

        def labels() -> tuple[np.ndarray | None, dict[str, Any]]:
            # The skill reports what its goal read (targets) and moved besides the hand (carried).
            deps = rules = None if tracker is None else tracker.matrix(report.targets, carried=report.carried)
            extra: dict[str, Any] = {}
            if self._labeller is not None and before is not None:
                cf = self._labeller.label(before, index, obs_before)
                deps = cf.matrix
                extra["local_dependencies_rules"] = rules
                extra["counterfactual_reruns"] = cf.reruns
            result = report.result
            extra["skill"] = {
                "name": self.skill_names[index],
                "success": bool(result.success),
                "reason": result.reason,
                "sim_time": float(result.sim_time),
                "control_steps": int(result.control_steps),
            }
            extra["skill_result"] = f"{'ok' if result.success else 'failed'}: {result.reason}"
            return deps, extra

        return self._finish(obs_before, labels, "the skill")


class KitchenLowLevelEnv(_KitchenBase):
    """KitchenLowLevel-v0: the same kitchen, state and task, with continuous control at the control rate.

    ## Action space: `Box(-1, 1, (4,), float32)`
    (vx, vy, vz) the tool-centre velocity as a fraction of `max_speed` [m/s] (world frame), and the
    gripper command: -1 closes fully, +1 opens fully (the finger opening follows linearly). The tool
    stays pointing down with its heading fixed; each step runs one mink IK step and `substeps`
    physics steps (the skills' control period). NaN or infinite actions raise `InvalidActionError`;
    finite values outside [-1, 1] are clipped, as Gymnasium's `Box` convention expects.

    ## Observation, reward, starting state, info
    As Kitchen-v0 (same factor spec, sparse reward 1 on success, seeded layouts); `info` has no `skill`.
    `local_dependencies` cover one control step.

    ## Episode end
    As Kitchen-v0: terminated on success, on an object off the counter (`objects_off_counter`), on a
    physics error (an object out of the room included), or overcooking with `end_on_failure=True`;
    truncated after 2000 control steps (80 s simulated) by the registered `TimeLimit`. Actions must
    have shape (4,) exactly (a (2, 2) array is refused, not reshaped) and be numbers.

    ## Arguments
    Those of Kitchen-v0 (`task` included: the same ladder) plus `max_speed` (default 0.25 m/s).

    ## Version history
    - v0: first release.
    - v0, task ladder: `task` (as Kitchen-v0's).
    - v0, hardening revision: as Kitchen-v0's; wrong-shaped or non-numeric actions raise
      `InvalidActionError` (a (2, 2) action used to be flattened and run).
    - v0, contact forces of the rule labels: as Kitchen-v0's (solved at the labelled control step).
    - v0, `labels="none"`: as Kitchen-v0's.
    """

    ENV_ID = "KitchenLowLevel-v0"
    LABEL_KINDS = ("rules", "none")

    def __init__(self, render_mode: str | None = None, max_speed: float = 0.25, **kwargs: Any):
        from ..kitchen_skills import KitchenSkills

        config = KitchenEnvConfig.from_kwargs("KitchenLowLevel-v0", kwargs)
        if config.labels == "counterfactual":
            raise ConfigError(
                "KitchenLowLevel-v0 has rule labels (labels='rules') or none (labels='none'); "
                "counterfactual labels re-run Kitchen-v0's skills: use elden_kitchen/Kitchen-v0"
            )
        if (
            isinstance(max_speed, bool)
            or not isinstance(max_speed, int | float | np.number)
            or not (math.isfinite(max_speed) and 0 < max_speed <= 1.0)
        ):
            raise ConfigError(f"max_speed must be in (0, 1] m/s, got {max_speed}")
        super().__init__(render_mode, config, {"action_size": 4})
        self.max_speed = float(max_speed)
        self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
        self.skills = KitchenSkills(self.sim)
        self._yaw = 0.0
        self._target = np.zeros(3)

    def _init_kwargs(self) -> dict[str, Any]:
        return {**super()._init_kwargs(), "max_speed": self.max_speed}

    def _extra_state(self) -> dict[str, Any]:
        # The IK reference carries over from step to step (`track`), unlike a skill's, which starts
        # from the measured arm.
        return {"yaw": self._yaw, "target": self._target.copy(), "ik_q": self.skills.controller.ik.cfg.q}

    def _set_extra_state(self, state: dict[str, Any]) -> None:
        self._yaw, self._target = state["yaw"], state["target"]
        c = self.skills.controller
        c.begin()  # the IK model's fixtures mirrored from the restored layout, the posture target set
        c.ik.cfg.update(state["ik_q"])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._reset_sim(seed, options)
        c = self.skills.controller
        c.begin()
        self._yaw = c.tool_yaw()
        self._target = c.tool_pose()[0]
        obs = self._observe(fresh=True)
        self._last_obs = obs
        return obs, self._reset_info(obs)

    def step(self, action: Any):
        try:
            raw = np.asarray(action)
            ok = raw.dtype.kind in "biuf"
            a = raw.astype(np.float64) if ok else raw
        except (TypeError, ValueError):  # ragged sequences
            ok, a = False, np.asarray(None)
        if not ok or a.shape != (4,):
            got = f"shape {a.shape}" if ok else f"{action!r}"
            raise InvalidActionError(
                f"KitchenLowLevel-v0 takes an array of 4 numbers (vx, vy, vz, gripper), shape (4,), got {got}"
            )
        if not np.isfinite(a).all():
            raise InvalidActionError(f"KitchenLowLevel-v0 action must be finite, got {a.tolist()}")
        self._check_ready()
        assert self._last_obs is not None
        a = np.clip(a, -1.0, 1.0)
        obs_before = self._last_obs
        c = self.skills.controller
        tracker = self._begin_tracking()
        lo, hi = c.arm.gripper_range
        try:
            # Integrate the commanded velocity on the target, kept within a step of the reference so a
            # blocked hand does not wind up a far target.
            ref = c.reference_position()
            self._target = ref + np.clip(self._target - ref, -0.02, 0.02) + a[:3] * self.max_speed * c.dt
            c.track(self._target, self._yaw, lo + (a[3] + 1.0) / 2.0 * (hi - lo))
        except PhysicsError as err:
            return self._physics_error(err, obs_before)
        return self._finish(
            obs_before, lambda: (None if tracker is None else tracker.matrix(), {}), "the step"
        )
