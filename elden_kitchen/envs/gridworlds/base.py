"""What the grid worlds share: the layout, the skill bookkeeping, each change's provenance, the stages.

Coordinates: x is the column (0 at the left), y the row (0 at the top). Directions follow MiniGrid:
0 east (+x), 1 south (+y), 2 west (-x), 3 north (-y). The state is a flat list of class indices, one per
variable, named "factor.variable" (the factor spec's `variable_names`).

Ground-truth local dependencies are exact by construction: every rule writes state through
`Transition.set(name, value, reads, by_action=...)`, which records, for a value that actually changes, the
variables of the step's start state it was computed from (composed through earlier writes of the same
step) and whether the action caused it. A rule reads the agent and the entities it acts on or finds in
the cell it looks at; that some cell holds no other entity is guaranteed by the layout rules, not read.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ...errors import ConfigError, InvalidActionError, InvalidNameError
from ...factors import Factor, FactorSpec, Variable
from .render import Canvas

DIRECTION_NAMES = ("east", "south", "west", "north")
DIR_VEC = ((1, 0), (0, 1), (-1, 0), (0, -1))
AGENT = ("agent.x", "agent.y", "agent.dir")
AGENT_POS = ("agent.x", "agent.y")

# (factor name, ((variable name, class count), ...)) in flat order
FactorTable = Sequence[tuple[str, Sequence[tuple[str, int]]]]
Cell = tuple[int, int]


def pos(entity: str) -> tuple[str, str]:
    """The names of an entity's position variables."""
    return (f"{entity}.x", f"{entity}.y")


def manhattan(a: Cell, b: Cell) -> int:
    return abs(a[0] - b[0]) + abs(a[1] - b[1])


@dataclass(frozen=True)
class GridConfig:
    """Parameters every grid world takes.

    size: side of the square grid [cells]; positions are categorical with `size` classes
    """

    size: int = 10

    MIN_SIZE: ClassVar[int] = 4
    MAX_SIZE: ClassVar[int] = 32

    def __post_init__(self) -> None:
        self._check_int("size", self.MIN_SIZE, self.MAX_SIZE, "cells")

    def _check_int(self, name: str, low: int, high: int, unit: str) -> None:
        value = getattr(self, name)
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or not low <= value <= high:
            raise ConfigError(
                f"{type(self).__name__}.{name} must be an integer in [{low}, {high}] {unit}, got {value!r}; "
                f"pass e.g. {name}={min(max(getattr(type(self), name, low), low), high)}"
            )
        object.__setattr__(self, name, int(value))


@dataclass(frozen=True)
class Stage:
    """A semantic stage: latched the first step `reached(state)` holds once every stage in `requires` is.
    The last stage of a task is its success: when it holds, every stage counts as reached."""

    name: str
    reached: Callable[[StateView], bool]
    requires: tuple[str, ...] = ()


class StateView:
    """Read access to a grid world's state by "factor.variable" name."""

    __slots__ = ("_slot", "values")

    def __init__(self, values: list[int], slot: Mapping[str, int]):
        self.values = values
        self._slot = slot

    def __getitem__(self, name: str) -> int:
        return self.values[self._slot[name]]

    def pos(self, entity: str) -> Cell:
        return self.values[self._slot[entity + ".x"]], self.values[self._slot[entity + ".y"]]

    def faced_cell(self) -> Cell:
        dx, dy = DIR_VEC[self["agent.dir"]]
        return self["agent.x"] + dx, self["agent.y"] + dy

    def faces(self, entity: str) -> bool:
        """The agent looks at the entity's cell."""
        return self.faced_cell() == self.pos(entity)

    def holds(self, item: str) -> bool:
        """A carried item shares the agent's cell (the agent never stands on an entity's cell)."""
        return self.pos(item) == self.pos("agent")


class Transition(StateView):
    """One step's edits to the state, with the provenance of every value it changes.

    src[i] is a bitmask over the start state's variables (bit j) and the action (bit n) that the current
    value of variable i was computed from.
    """

    __slots__ = ("action_bit", "src")

    def __init__(self, values: list[int], slot: Mapping[str, int]):
        super().__init__(list(values), slot)
        self.src = [1 << i for i in range(len(values))]
        self.action_bit = 1 << len(values)

    def set(self, name: str, value: int, reads: Iterable[str] = (), *, by_action: bool) -> bool:
        """Write one variable; a write that changes nothing records nothing. Returns whether it changed.

        reads: the variables the rule used to compute `value` (the variable's own old value always counts)
        by_action: the action's skill made this change (False for the world's own rules)
        """
        i = self._slot[name]
        if self.values[i] == value:
            return False
        mask = self.src[i]
        for r in reads:
            mask |= self.src[self._slot[r]]
        if by_action:
            mask |= self.action_bit
        self.src[i] = mask
        self.values[i] = int(value)
        return True


class GridScriptedPolicy:
    """A closed-loop oracle: reads the observation and returns the next skill's index.

    It decides from the current state alone, so it recovers from any perturbation (e.g. a data
    collector's random actions).
    """

    def __init__(self, spec: FactorSpec, action_names: Sequence[str]):
        self._names = spec.names
        self._slot = {name: i for i, name in enumerate(spec.variable_names)}
        self._index = {name: i for i, name in enumerate(action_names)}

    def reset(self) -> None:
        """The policy keeps no memory between steps; nothing to reset."""

    def __call__(self, obs: Mapping[str, np.ndarray]) -> int:
        values = [round(float(v)) for name in self._names for v in np.asarray(obs[name]).ravel()]
        return self._index[self.decide(StateView(values, self._slot))]

    def decide(self, s: StateView) -> str:
        raise NotImplementedError

    @staticmethod
    def go(s: StateView, entity: str, skill: str) -> str:
        """`skill` if the agent faces `entity`, else the move that makes it face it."""
        return skill if s.faces(entity) else f"move_to_{entity}"


class GridWorldEnv(gym.Env[dict[str, np.ndarray], np.int64]):
    """Base of the pure-NumPy grid worlds; subclasses declare the layout, rules, stages and drawing.

    Subclasses set ENV_ID, CONFIG, ACTIONS, STATICS (entities that never move), ITEMS (entities that are
    carried or sit in a receptacle) and RECEPTACLES, and implement `_factor_table`, `_initial_state`,
    `_apply` (the action's skill), `_passive` (the world's own rules, every step, after the skill),
    `_stage_list`, `_draw` and `make_scripted_policy`.

    `reset(options=...)` takes no options (None or `{}`; anything else raises `ConfigError`), the rule
    of every env in this package. The envs pickle and deepcopy: the stage predicates (closures) are
    rebuilt from the config on unpickling, so a copy steps exactly as the original.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    ENV_ID: ClassVar[str] = ""
    CONFIG: ClassVar[type[GridConfig]] = GridConfig
    ACTIONS: ClassVar[tuple[str, ...]] = ()
    STATICS: ClassVar[tuple[str, ...]] = ()
    ITEMS: ClassVar[tuple[str, ...]] = ()
    RECEPTACLES: ClassVar[tuple[str, ...]] = ()

    def __init__(self, render_mode: str | None = None, **kwargs: Any):
        valid = [f.name for f in dataclasses.fields(self.CONFIG)]
        unknown = sorted(set(kwargs) - set(valid))
        if unknown:
            raise ConfigError(
                f"unknown argument {unknown[0]!r} for {self.ENV_ID}; valid arguments: "
                f"{', '.join(['render_mode', *valid])}"
            )
        self.config = self.CONFIG(**kwargs)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ConfigError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.size = self.config.size
        self.factor_spec = FactorSpec(
            tuple(
                Factor(f, tuple(Variable(v, 1, "class", "categorical", n) for v, n in variables))
                for f, variables in self._factor_table()
            ),
            action_n=len(self.ACTIONS),
        )
        spec = self.factor_spec
        self._n = spec.flat_size
        self._slot = {name: i for i, name in enumerate(spec.variable_names)}
        self._n_classes = [v.n_classes for f in spec.factors for v in f.variables]
        self._slot_factor = [int(i) for i in spec.variable_factor_index]
        self._factor_bits = [sum(1 << i for i in range(s.start, s.stop)) for s in spec.slices]
        self.observation_space = spec.observation_space()
        self.action_space = spaces.Discrete(len(self.ACTIONS))
        self._stages = tuple(self._stage_list())
        seen: set[str] = set()
        for st in self._stages:
            if not set(st.requires) <= seen:
                raise ConfigError(f"stage {st.name!r} requires stages not listed before it: {st.requires}")
            seen.add(st.name)
        self._values = [0] * self._n
        self._latched = dict.fromkeys((st.name for st in self._stages), False)

    # Stages hold predicates made in `_stage_list` (closures, often lambdas), which do not pickle:
    # a pickled or copied env carries everything else and rebuilds them from its config.
    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        del state["_stages"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._stages = tuple(self._stage_list())

    # --- what subclasses provide ---------------------------------------------------------------
    def _factor_table(self) -> FactorTable:
        raise NotImplementedError

    def _initial_state(self, rng: np.random.Generator) -> dict[str, int]:
        raise NotImplementedError

    def _apply(self, t: Transition, action: str) -> None:
        raise NotImplementedError

    def _passive(self, t: Transition) -> None:
        """The world's own rules; none by default."""

    def _stage_list(self) -> Sequence[Stage]:
        raise NotImplementedError

    def _draw(self, canvas: Canvas, s: StateView) -> None:
        raise NotImplementedError

    def make_scripted_policy(self) -> GridScriptedPolicy:
        raise NotImplementedError

    # --- gymnasium API -------------------------------------------------------------------------
    @property
    def action_names(self) -> tuple[str, ...]:
        return self.ACTIONS

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if options is not None and not (isinstance(options, dict) and not options):
            raise ConfigError(f"{self.ENV_ID} reset takes no options (pass options=None), got {options!r}")
        init = self._initial_state(self.np_random)
        self._values = [int(init[name]) for name in self.factor_spec.variable_names]
        self._restart_stages()
        return self._obs(), self._info(None)

    def step(self, action: Any):
        a = self._action_index(action)
        before = self._values
        t = Transition(before, self._slot)
        self._apply(t, self.ACTIONS[a])
        effective = t.values != before
        self._passive(t)
        self._values = t.values
        success = self._update_stages()
        info = self._info(self._dependencies(before, t))
        info["action_name"] = self.ACTIONS[a]
        info["skill_effective"] = effective
        return self._obs(), 1.0 if success else 0.0, success, False, info

    def render(self) -> np.ndarray | None:
        """An (size·16, size·16, 3) uint8 top view; None (with a warning) when render_mode is None."""
        if self.render_mode is None:
            gym.logger.warn(
                f"{self.ENV_ID}: render() called with render_mode=None; pass render_mode='rgb_array'"
            )
            return None
        canvas = Canvas(self.size)
        self._draw(canvas, StateView(self._values, self._slot))
        return canvas.finish()

    # --- the policy's flags (agent.explore.policy_obs reads them; the dynamics model does not) -----
    @property
    def policy_flag_names(self) -> tuple[str, ...]:
        """`holds_<item>` for each item, then `faces_<entity>` for each item and static entity."""
        return tuple(f"holds_{i}" for i in self.ITEMS) + tuple(
            f"faces_{e}" for e in (*self.ITEMS, *self.STATICS)
        )

    def policy_flags(self) -> np.ndarray:
        """(len(policy_flag_names),) float32 0/1 of the current state, in `policy_flag_names` order."""
        s = StateView(self._values, self._slot)
        flags = [s.holds(i) for i in self.ITEMS] + [s.faces(e) for e in (*self.ITEMS, *self.STATICS)]
        return np.asarray(flags, np.float32)

    # --- state access (tests, counterfactual analysis) -----------------------------------------
    def get_state(self) -> dict[str, np.ndarray]:
        """The state as int64 class indices per factor (a copy)."""
        v = np.asarray(self._values, dtype=np.int64)
        return {f.name: v[s].copy() for f, s in zip(self.factor_spec.factors, self.factor_spec.slices)}

    def set_state(self, state: Mapping[str, Sequence[int] | np.ndarray]) -> None:
        """Replace the state (every factor, class indices in spec order); stages restart from it.

        Raises ConfigError if a factor is missing or misshaped, a value is out of its class range, or
        the layout breaks the env's rules (see `layout_errors`).
        """
        spec = self.factor_spec
        missing = [n for n in spec.names if n not in state]
        extra = [n for n in state if n not in spec.names]
        if missing or extra:
            raise InvalidNameError("factor", (missing or extra)[0], spec.names)
        values: list[int] = []
        for f in spec.factors:
            arr = np.asarray(state[f.name])
            if arr.shape != (f.size,) or not np.all(arr == np.round(arr)):
                raise ConfigError(f"{f.name}: expected {f.size} integer class indices, got {arr.tolist()}")
            values += [int(x) for x in arr]
        for name, v, n in zip(spec.variable_names, values, self._n_classes):
            if not 0 <= v < n:
                raise ConfigError(f"{name} = {v} is outside its classes 0..{n - 1}")
        errors = self.layout_errors(StateView(values, self._slot))
        if errors:
            raise ConfigError(f"{self.ENV_ID}: invalid state: {'; '.join(errors)}")
        self._values = values
        self._restart_stages()

    def layout_errors(self, s: StateView) -> list[str]:
        """What makes a state impossible under the rules: static entities closer than 2 cells
        (Manhattan), the agent on an entity's cell, an item neither carried nor in a receptacle."""
        errors = []
        cells = {e: s.pos(e) for e in self.STATICS}
        for i, a in enumerate(self.STATICS):
            for b in self.STATICS[i + 1 :]:
                if manhattan(cells[a], cells[b]) < 2:
                    errors.append(f"{a} at {cells[a]} and {b} at {cells[b]} must be >= 2 cells apart")
        agent = s.pos("agent")
        on = [e for e, c in cells.items() if c == agent]
        if on:
            errors.append(f"agent at {agent} stands on {on[0]}")
        for item in self.ITEMS:
            c = s.pos(item)
            if c != agent and all(c != cells[r] for r in self.RECEPTACLES):
                errors.append(f"{item} at {c} is neither carried nor in one of {self.RECEPTACLES}")
        return errors

    # --- rule helpers ---------------------------------------------------------------------------
    def _approach_cells(self, t: StateView, target: str) -> list[tuple[int, int, int]]:
        """(x, y, direction facing the target) for each in-grid side: west, east, north, south."""
        x, y = t.pos(target)
        cells = [(x - 1, y, 0), (x + 1, y, 2), (x, y - 1, 1), (x, y + 1, 3)]
        return [c for c in cells if 0 <= c[0] < self.size and 0 <= c[1] < self.size]

    def _move(self, t: Transition, target: str, extra_reads: tuple[str, ...] = ()) -> None:
        """Go to the side of `target` nearest the agent (ties: west, east, north, south) and face it;
        carried items come along."""
        ax, ay = t.pos("agent")
        x, y, d = min(self._approach_cells(t, target), key=lambda c: abs(c[0] - ax) + abs(c[1] - ay))
        held = [item for item in self.ITEMS if t.holds(item)]
        reads = pos(target) + AGENT_POS + extra_reads
        t.set("agent.x", x, reads, by_action=True)
        t.set("agent.y", y, reads, by_action=True)
        t.set("agent.dir", d, reads, by_action=True)
        for item in held:
            self._take(t, item, pos(item))

    def _take(self, t: Transition, item: str, reads: tuple[str, ...]) -> None:
        """The item goes into the agent's hands (its position becomes the agent's)."""
        ax, ay = t.pos("agent")
        t.set(f"{item}.x", ax, reads + AGENT_POS, by_action=True)
        t.set(f"{item}.y", ay, reads + AGENT_POS, by_action=True)

    def _put(self, t: Transition, item: str, receptacle: str, reads: tuple[str, ...]) -> None:
        x, y = t.pos(receptacle)
        t.set(f"{item}.x", x, reads + pos(receptacle), by_action=True)
        t.set(f"{item}.y", y, reads + pos(receptacle), by_action=True)

    @staticmethod
    def _entity_at(t: StateView, cell: Cell, entities: Iterable[str]) -> str | None:
        """The entity in `cell` among `entities` (a lookup, not a read: only the one found is read)."""
        for e in entities:
            if t.pos(e) == cell:
                return e
        return None

    # --- layout sampling ------------------------------------------------------------------------
    def _sample_cells(
        self,
        rng: np.random.Generator,
        names: Sequence[str],
        allowed: Callable[[int, int], bool],
        taken: dict[str, Cell],
    ) -> None:
        """Place `names` one by one, uniformly among allowed cells >= 2 cells (Manhattan) from every
        entity in `taken` (updated in place)."""
        for name in names:
            free = [
                (x, y)
                for y in range(self.size)
                for x in range(self.size)
                if allowed(x, y) and all(manhattan((x, y), c) >= 2 for c in taken.values())
            ]
            if not free:  # the size minimum makes this unreachable; kept as a clear failure
                raise ConfigError(f"{self.ENV_ID}: no room for {name} on a {self.size}x{self.size} grid")
            taken[name] = free[int(rng.integers(len(free)))]

    def _place_agent(
        self, rng: np.random.Generator, taken: Mapping[str, Cell], allowed: Callable[[int, int], bool]
    ) -> dict[str, int]:
        occupied = set(taken.values())
        free = [
            (x, y)
            for y in range(self.size)
            for x in range(self.size)
            if (x, y) not in occupied and allowed(x, y)
        ]
        x, y = free[int(rng.integers(len(free)))]
        return {"agent.x": x, "agent.y": y, "agent.dir": int(rng.integers(4))}

    # --- internals ------------------------------------------------------------------------------
    def _action_index(self, action: Any) -> int:
        a = np.asarray(action)
        n = len(self.ACTIONS)
        if a.size != 1 or a.ndim > 1 or a.dtype.kind not in "iu" or not 0 <= int(a.reshape(())) < n:
            listing = ", ".join(f"{i} {name}" for i, name in enumerate(self.ACTIONS))
            raise InvalidActionError(
                f"invalid action {action!r} for {self.ENV_ID}: expected one integer in 0..{n - 1} ({listing})"
            )
        return int(a.reshape(()))

    def _obs(self) -> dict[str, np.ndarray]:
        v = np.asarray(self._values, dtype=np.float32)
        return {f.name: v[s].copy() for f, s in zip(self.factor_spec.factors, self.factor_spec.slices)}

    def _restart_stages(self) -> None:
        self._latched = dict.fromkeys(self._latched, False)
        self._update_stages()

    def _update_stages(self) -> bool:
        """Latch the stages reached; success is the last stage's predicate on the state alone (an episode
        cannot reach it without the others, and a state set by `set_state` has no history)."""
        view = StateView(self._values, self._slot)
        if self._stages[-1].reached(view):
            self._latched = dict.fromkeys(self._latched, True)
            return True
        for st in self._stages:
            if not self._latched[st.name] and all(self._latched[r] for r in st.requires) and st.reached(view):
                self._latched[st.name] = True
        return False

    def _dependencies(self, before: list[int], t: Transition) -> tuple[np.ndarray, np.ndarray]:
        """(variable-level (n, n + 1), factor-level (N, N + 1)) child × parent matrices, action last."""
        n, nf = self._n, len(self._factor_bits)
        var = np.zeros((n, n + 1), dtype=bool)
        fac = np.zeros((nf, nf + 1), dtype=bool)
        for i in range(n):
            if t.values[i] == before[i]:
                continue
            mask = t.src[i] & ~(1 << i)
            fi = self._slot_factor[i]
            m = mask
            while m:
                low = m & -m
                var[i, low.bit_length() - 1] = True
                m ^= low
            for k, bits in enumerate(self._factor_bits):
                if k != fi and mask & bits:
                    fac[fi, k] = True
            if mask & t.action_bit:
                fac[fi, nf] = True
        return var, fac

    def _info(self, deps: tuple[np.ndarray, np.ndarray] | None) -> dict[str, Any]:
        if deps is None:
            nf = self.factor_spec.n_factors
            deps = np.zeros((self._n, self._n + 1), dtype=bool), np.zeros((nf, nf + 1), dtype=bool)
        success = self._latched[self._stages[-1].name]
        return {
            "local_dependencies": deps[1],
            "local_dependencies_variables": deps[0],
            "stages": dict(self._latched),
            "normalized_stage": sum(self._latched.values()) / len(self._latched),
            "success": success,
            "failure": False,
        }
