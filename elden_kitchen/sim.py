"""The simulated kitchen: `KitchenSim` composes the physics, the cooking and the task.

`KitchenSim` steps MuJoCo and, every `fact_substeps` physics steps (default 5: 20 ms) and at the end of
every `step` call, measures the `Facts` (`physics.FactMeter`) from the contacts and geometry *of the
state just reached* and advances the cooking state machine (`cooking.transition`) by the elapsed
simulated time; the task's predicates (`task.evaluate`) follow. Each physics step is run as `mj_step2`
(integrate from the current state) then `mj_step1` (kinematics and collisions at the new state), which
is bit for bit `mj_step`, so after `step()` the positions, contacts, facts, cooking state and
predicates all describe the same instant: nothing is a step late. The one thing `mj_step1` does not
compute is the constraint solve: `data.efc_force` after `step()` is whatever the arena held there (the
last solve's rows, for another contact set, or memory never written), so read the contact forces
through `constraint_forces()`, which solves them at this instant. `step(n, ctrl=...)` ramps the
actuator commands linearly to `ctrl` over its n steps (how a controller sends one control step).
While the cooking is at rest (`cooking.at_rest`, cold and off) and no waking fact holds
(`cooking.WAKES`), the cooking is skipped and the facts measured once at the end of the call.

The facts and the melted butter's puddle are `physics.py`'s (see there). When the butter has melted it stays where it melted: its geom becomes a thin puddle on the pot's floor
under the butter's centre (model `geom_type/size/pos/quat/rbound/sameframe` of that geom), stops colliding
(`geom_contype/conaffinity` 0), so it no longer blocks the meatball, and the inactive weld equality
`butter_melted` (assets/kitchen/arena.xml) is switched on with the current relative pose, so it follows
the pot. The body itself is not moved. `reset` undoes every such run-time model edit; `get_state` /
`set_state` capture them. The visible state (burner glow, butter fade, meatball colour, `appearance.py`)
is written into the model (`geom_rgba`, the burner material's `mat_rgba/mat_emission`) at the end of each
`step` call, and only for the parts whose colour changed.
"""

from __future__ import annotations

import copy
import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import cache

import mujoco
import numpy as np

from .appearance import burner_emission, burner_rgba, butter_rgba, meatball_rgba
from .cooking import WAKES, CookingParams, Facts, KitchenState, at_rest, idle, initial_state, transition
from .errors import ConfigError, InvalidNameError, PhysicsError
from .layout import Layout, LayoutParams, apply_layout, sample_layout
from .physics import POT_MAX_TILT as POT_MAX_TILT  # re-exported: the old import paths
from .physics import FactMeter, Views, Weld, melt_into_puddle
from .physics import PotGeometry as PotGeometry
from .scene import Scene, build_scene
from .task import Predicates, evaluate

SETTLE_TIME = 0.2
"""Simulated time the objects settle for at reset (they are placed 0.1 mm above the counter) [s]."""

# Run-time model edits that a snapshot captures and `reset` undoes: the layout moves fixtures
# (`body_pos`), the melt reshapes the butter geom and sets the weld's pose, the appearance recolours.
MODEL_FIELDS: tuple[str, ...] = (
    "body_pos",
    "geom_type",
    "geom_size",
    "geom_pos",
    "geom_quat",
    "geom_rbound",
    "geom_sameframe",
    "geom_contype",
    "geom_conaffinity",
    "geom_rgba",
    "mat_rgba",
    "mat_emission",
    "eq_data",
)
_STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
_BAD_WARNINGS = {
    int(mujoco.mjtWarning.mjWARN_BADQPOS): "bad qpos (NaN or huge)",
    int(mujoco.mjtWarning.mjWARN_BADQVEL): "bad qvel (NaN or huge)",
    int(mujoco.mjtWarning.mjWARN_BADQACC): "bad qacc (NaN or huge)",
    int(mujoco.mjtWarning.mjWARN_BADCTRL): "bad ctrl (NaN or huge)",
}
# Colours show progress in this many levels: finer than 8-bit colour, and a colour is rewritten only
# when its level changes, which spares the per-call cost while the heat creeps toward 1. Progress 1 (and
# 0) is exact.
_COLOUR_LEVELS = 512


@cache  # at most 5 x (levels + 1) entries
def _level_colour(part: str, level: int, status: int = 0) -> tuple[np.ndarray, float]:
    """The colour (and, for the burner, the emission) of a part at a progress level: computed once
    per level, as the heat and the melt creep up one level after another."""
    t = level / _COLOUR_LEVELS
    if part == "burner":
        return burner_rgba(t), burner_emission(t)
    if part == "butter":
        return butter_rgba(t), 0.0
    return meatball_rgba(t, status), 0.0


def _colour_key(state: KitchenState) -> tuple[int, int, int, int]:
    return (
        int(state.heat * _COLOUR_LEVELS),
        int(state.butter_melt * _COLOUR_LEVELS),
        int(state.meatball_cook * _COLOUR_LEVELS),
        int(state.meatball_status),
    )


@dataclass(frozen=True, eq=False)
class SimState:
    """A full snapshot of a `KitchenSim`, restored exactly by `KitchenSim.set_state`.

    physics: MuJoCo's integration state (`mj_getState`, `mjSTATE_INTEGRATION`: time, qpos, qvel, act,
        warm start, ctrl, applied forces, equality activity, mocap, userdata)
    model_fields: copies of the run-time-edited model arrays (`MODEL_FIELDS`): the layout, the butter
        geom's shape and collision flags, the weld's pose, the colours
    cooking, facts, layout: the cooking state, the facts measured at this instant, the episode's layout
    Arrays are read-only; two snapshots compare equal when every array and value is identical.
    """

    physics: np.ndarray
    model_fields: Mapping[str, np.ndarray]
    cooking: KitchenState
    facts: Facts
    layout: Layout

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SimState):
            return NotImplemented
        return (
            np.array_equal(self.physics, other.physics)
            and self.model_fields.keys() == other.model_fields.keys()
            and all(np.array_equal(v, other.model_fields[k]) for k, v in self.model_fields.items())
            and (self.cooking, self.facts, self.layout) == (other.cooking, other.facts, other.layout)
        )

    __hash__ = None  # type: ignore[assignment]


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


class KitchenSim:
    """A simulation of the kitchen: MuJoCo physics, the measured facts and the cooking state.

    Args:
        scene: the composed kitchen; its model is copied, so this sim owns `model` and may edit it at
            run time (layout, melted butter, colours). Default: `build_scene()`.
        cooking: timings and thresholds of the cooking state machines (default `CookingParams()`).
        layout_params: where `reset(seed)` may place things (default `LayoutParams()`).
        fact_substeps: measure the facts and advance the cooking state every this many physics steps
            (and at the end of every `step` call) [1]. The default 5 (20 ms at the 4 ms step) costs a
            fifth of measuring after every step (1), about a tenth of the physics, while the cooking takes
            seconds. A trajectory does not depend on how `step` calls chunk it as long as each call is a
            whole multiple of fact_substeps (every control step of the skills is); with 1, any chunking.

    Attributes (current, after the last physics step): `cooking_state` (KitchenState; `state` is its
    deprecated old name), `facts` (Facts),
    `predicates` (Predicates), `layout` (Layout); `scene`, `model`, `data`, `ids`, `cooking`,
    `geometry` (PotGeometry). Call `reset` before stepping.

    After writing `data.qpos` / `data.qvel` directly (test setups), call `forward()`.
    """

    def __init__(
        self,
        scene: Scene | None = None,
        cooking: CookingParams | None = None,
        layout_params: LayoutParams | None = None,
        fact_substeps: int = 5,
    ):
        if (
            isinstance(fact_substeps, bool)
            or not isinstance(fact_substeps, int | np.integer)
            or fact_substeps < 1
        ):
            raise ConfigError(
                f"fact_substeps must be a whole number of physics steps >= 1, got {fact_substeps!r}; "
                "1 measures the facts after every physics step"
            )
        if scene is None:
            scene = build_scene()
        else:
            scene = Scene(model=copy.copy(scene.model), ids=scene.ids, xml=scene.xml, entities=scene.entities)
        self.scene = scene
        self.model: mujoco.MjModel = scene.model
        self.ids = scene.ids
        self.data = mujoco.MjData(self.model)
        self.cooking = cooking if cooking is not None else CookingParams()
        self.layout_params = layout_params if layout_params is not None else LayoutParams()
        self.fact_substeps = int(fact_substeps)
        self.geometry = PotGeometry.from_model(self.model, scene)

        m, ids = self.model, self.ids
        self.weld = Weld.from_model(m, ids)
        """The melted butter's weld equality (`physics.Weld`)."""
        self._burner_mat = int(m.geom_matid[ids.burner_geom])
        self._pristine = {k: np.array(getattr(m, k), copy=True) for k in MODEL_FIELDS}
        self._dt = float(m.opt.timestep)
        self._settle_steps = round(SETTLE_TIME / self._dt)
        self._bind_views()
        self._fractions: dict[int, np.ndarray] = {}  # ramp fractions i / n, i = 1..n, by n
        self.layout_rng = np.random.default_rng()
        """Draws the layout seed of a `reset()` without one (seeded by `reset(seed)`)."""
        self._pending = 0
        self._shown: tuple[int, ...] | None = None
        free = [e for e in ids.entities if e.qpos >= 0]
        self._bodies = {e.name: e.body for e in free}
        self._qadr = {e.name: e.qpos for e in free}
        self._dadr = {e.name: e.dof for e in free}
        self._meter = FactMeter(ids, self.geometry, self.weld, self.cooking)

        self.step_callbacks: list[Callable[[], None]] = []
        """Called at the end of every `step` call (e.g. once per control step): ground-truth tracking,
        recording. They must not change the simulation."""
        self.cooking_state: KitchenState = initial_state()
        self.facts: Facts = Facts()
        self.predicates: Predicates = evaluate(self.cooking_state, self.facts)
        self.layout: Layout | None = None

    # ------------------------------------------------------------------ copies
    _LIVE = ("_views", "_ctrl", "_warnings", "_woken")

    def _bind_views(self) -> None:
        """The persistent views into `data` (a copy of the sim needs its own, on its own data)."""
        self._views = Views(self.data)
        self._ctrl = self.data.ctrl  # a view, valid for the data's lifetime
        self._warnings = [self.data.warning[i] for i in _BAD_WARNINGS]  # live views
        # Cheap tests of the facts that wake a cooking state at rest (`cooking.WAKES`), without
        # measuring every fact: while none holds, the physics loop skips the cooking.
        qpos, switch, on_angle = self._views.qpos, self.ids.switch_qpos, self.cooking.switch_on_angle
        wake_tests: dict[str, Callable[[], bool]] = {
            "switch_past_on": lambda: not qpos[switch] < on_angle,
        }
        missing = sorted(set(WAKES) - set(wake_tests))
        if missing:
            raise ConfigError(
                f"KitchenSim has no physics test for the waking fact(s) {missing} (cooking.WAKES)"
            )
        tests = [wake_tests[f] for f in WAKES]
        self._woken: Callable[[], bool] = tests[0] if len(tests) == 1 else (lambda: any(t() for t in tests))

    def __getstate__(self) -> dict:
        # pickle and copy.deepcopy would turn the views into detached arrays: rebuilt on the copy.
        return {k: v for k, v in self.__dict__.items() if k not in self._LIVE}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind_views()

    # ------------------------------------------------------------------ episode control
    def reset(self, seed: int | None = None, layout: Layout | None = None) -> None:
        """Start an episode: undo run-time model edits, apply the layout, settle briefly, cooking initial.

        `layout` wins over `seed`; `seed` gives `sample_layout(seed)` and seeds the draws of later
        `reset()` calls without one; with neither, a layout seed is drawn. Simulated time restarts at 0
        after the settling.
        """
        if layout is None:
            if seed is not None:
                self.layout_rng = np.random.default_rng(seed)
            else:
                seed = int(self.layout_rng.integers(2**31))
            layout = sample_layout(int(seed), self.layout_params, self.scene.entities)
        m, d = self.model, self.data
        for k, v in self._pristine.items():
            getattr(m, k)[...] = v
        apply_layout(
            m, d, self.ids, layout, self.scene.entities
        )  # mj_resetData (weld inactive) and mj_forward
        for _ in range(self._settle_steps):
            mujoco.mj_step2(m, d)
            mujoco.mj_step1(m, d)
        d.time = 0.0
        self.layout = layout
        self.cooking_state = initial_state()
        self._pending = 0
        self._shown = None
        self.forward()

    def step(self, n: int = 1, ctrl: np.ndarray | Sequence[float] | None = None) -> None:
        """Advance `n` physics steps (`model.opt.timestep` each [s]).

        ctrl: optional actuator command target (nu,): `data.ctrl` moves linearly from its current value
            to `ctrl` over the `n` steps, a slice before every physics step, and equals `ctrl` for the
            last one (with `n` 0 it is set at once). A controller's new command thus reaches the
            actuators as a ramp over its control period rather than as a step.

        After each step (or every `fact_substeps`, and always at the end of the call) the facts are
        measured at the state just reached and the cooking state advances by the elapsed time; melting
        turns the butter into a puddle at the step it completes. Then the `step_callbacks` run, once.
        Raises PhysicsError if MuJoCo reported a diverging simulation.
        """
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
            raise ConfigError(f"n must be a whole number of physics steps >= 0, got {n!r}")
        if self.layout is None:
            raise ConfigError("call reset() before step()")
        d = self.data
        n = int(n)
        if ctrl is None:
            self._run(n, None)
        else:
            target = self._ctrl_target(ctrl)
            if n == 0:
                d.ctrl[:] = target
            else:
                start = d.ctrl.copy()
                fractions = self._fractions.get(n)
                if fractions is None:
                    fractions = self._fractions[n] = np.arange(1, n + 1) / n
                ramp = np.multiply.outer(fractions, target - start)  # (n, nu)
                ramp += start
                ramp[-1] = target
                self._run(n, ramp)
        self._check_warnings()
        self._show(self.cooking_state)
        self.predicates = evaluate(self.cooking_state, self.facts)
        for callback in self.step_callbacks:
            callback()

    def _run(self, n: int, ramp: np.ndarray | None) -> None:
        """`n` physics steps (with `ramp`, data.ctrl = ramp[i] before step i), facts and cooking.

        The steps between two fact measurements run as `mj_step2`, then `mj_step` for each further
        step (`mj_step1` then `mj_step2`: `mj_step1` reads no `ctrl`, so writing the next command
        before it changes nothing), then `mj_step1` at the state reached: bit for bit the same as
        `mj_step2` + `mj_step1` per step, in fewer calls; with the commands held, the middle steps are
        one `mj_step(nstep)` call.
        """
        m, d, k = self.model, self.data, self.fact_substeps
        step, step1, step2 = mujoco.mj_step, mujoco.mj_step1, mujoco.mj_step2
        woken = self._woken
        now = self._ctrl
        stale = False
        pending = self._pending
        i = 0
        while i < n:
            c = min(k - pending, n - i)  # physics steps up to the next measurement, or the call's end
            if ramp is None:
                step2(m, d)  # integrate from the state step1 prepared
                if c > 1:
                    step(m, d, c - 1)
            else:
                now[:] = ramp[i]
                step2(m, d)
                for j in range(i + 1, i + c):
                    now[:] = ramp[j]
                    step(m, d)
            step1(m, d)  # kinematics, collisions and constraints at the new state
            i += c
            pending += c
            if pending >= k:
                if at_rest(self.cooking_state) and not woken():
                    # At rest and nothing of `cooking.WAKES` holds: `_advance` would only measure the
                    # facts (the early part of every episode); they are measured once, at the end.
                    stale = True
                else:
                    self._pending = pending
                    self._advance()
                    stale = False
                pending = 0
        self._pending = pending
        if pending or stale:
            self._advance()

    def _ctrl_target(self, ctrl: np.ndarray | Sequence[float]) -> np.ndarray:
        target = np.array(ctrl, dtype=float)  # a copy: `ctrl` may be a view of data.ctrl
        nu = self.model.nu
        if target.shape != (nu,) or not math.isfinite(float(target.sum())):
            raise ConfigError(
                f"ctrl must be {nu} finite actuator commands (one per actuator, model order), got "
                f"shape {target.shape}; pass a copy of data.ctrl with the commands you change"
            )
        return target

    def forward(self) -> None:
        """Recompute everything at the current qpos/qvel (after direct writes): kinematics, contacts, facts.

        The cooking state takes a zero-time transition, so the switch latch follows a written hinge angle
        at once; no time passes, so nothing heats, melts or cooks.
        """
        mujoco.mj_forward(self.model, self.data)
        self.facts = self.measure_facts()
        self.cooking_state = transition(self.cooking_state, self.facts, 0.0, self.cooking)
        self._show(self.cooking_state)
        self.predicates = evaluate(self.cooking_state, self.facts)

    # ------------------------------------------------------------------ measurement
    def constraint_forces(self) -> np.ndarray:
        """`data.efc_force` solved at the current state: the constraint (contact, joint-limit, weld)
        forces that the contacts and `efc_address` of `data` refer to.

        `step()` ends with `mj_step1` (kinematics, collisions and the constraint rows at the new state),
        which leaves the solve to the next step's `mj_step2`; this runs the acceleration stage now
        (`mj_forwardSkip` from the velocity stage, no sensors) with the current `data.ctrl`. It writes
        only what `mj_step2` recomputes before it integrates (`qacc`, `qfrc_actuator`,
        `qfrc_constraint`, `efc_force`, the solver's statistics; `qacc_warmstart` is untouched), so
        the trajectory stays bit for bit the same. Returns the live `data.efc_force` (nefc,).
        """
        mujoco.mj_forwardSkip(self.model, self.data, mujoco.mjtStage.mjSTAGE_VEL, 1)
        return self.data.efc_force

    def measure_facts(self, data: mujoco.MjData | None = None) -> Facts:
        """The facts at the current state of `data` (default this sim's), from its last kinematics and
        collision pass (kept current by `step`, `forward`, `reset`): no lag."""
        v = self._views if data is None or data is self.data else Views(data)
        return self._meter.measure(v)

    def object_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """World pose of a free object ("pot", "butter", "meatball"): position (3,) [m], quaternion wxyz (4,) (copies)."""
        b = self._body(name)
        return self.data.xpos[b].copy(), self.data.xquat[b].copy()

    @property
    def state(self) -> KitchenState:
        """Deprecated name of `cooking_state` (it read like `get_state()`, the full snapshot)."""
        warnings.warn(
            "KitchenSim.state is now KitchenSim.cooking_state (get_state() is the full snapshot)",
            DeprecationWarning,
            stacklevel=2,
        )
        return self.cooking_state

    @property
    def time(self) -> float:
        """Simulated time since the end of the reset's settling [s]."""
        return float(self.data.time)

    @property
    def butter_welded(self) -> bool:
        """The melted butter is a puddle welded to the pot."""
        return bool(self.data.eq_active[self.weld.id])

    # ------------------------------------------------------------------ setup helpers (tests, scripted setups)
    def set_object_pose(
        self, name: str, pos: Sequence[float], quat: Sequence[float] = (1.0, 0.0, 0.0, 0.0)
    ) -> None:
        """Place a free object ("pot", "butter", "meatball") at rest: position [m], quaternion wxyz.

        A kinematic write for setting up a situation (tests, counterfactuals), never a skill's tool.
        """
        self._body(name)
        p = np.asarray(pos, dtype=float)
        q = np.asarray(quat, dtype=float)
        if p.shape != (3,) or q.shape != (4,) or not (np.isfinite(p).all() and np.isfinite(q).all()):
            raise ConfigError(f"pos must be 3 finite numbers and quat 4 (wxyz), got {pos!r}, {quat!r}")
        if np.linalg.norm(q) < 1e-9:
            raise ConfigError(f"quat must be a non-zero quaternion (wxyz), got {quat!r}")
        a, dof = self._qadr[name], self._dadr[name]
        self.data.qpos[a : a + 3] = p
        self.data.qpos[a + 3 : a + 7] = q / np.linalg.norm(q)
        self.data.qvel[dof : dof + 6] = 0.0
        self.forward()

    # ------------------------------------------------------------------ snapshots
    def get_state(self) -> SimState:
        """A full snapshot: physics, run-time model edits, cooking state, facts and layout."""
        if self.layout is None:
            raise ConfigError("call reset() before get_state()")
        m, d = self.model, self.data
        phys = np.empty(mujoco.mj_stateSize(m, _STATE_SPEC))
        mujoco.mj_getState(m, d, phys, _STATE_SPEC)
        return SimState(
            physics=_frozen(phys),
            model_fields={k: _frozen(getattr(m, k)) for k in MODEL_FIELDS},
            cooking=self.cooking_state,
            facts=self.facts,
            layout=self.layout,
        )

    def set_state(self, snapshot: SimState) -> None:
        """Restore a snapshot exactly: stepping on from here repeats the original trajectory bit for bit."""
        m, d = self.model, self.data
        size = mujoco.mj_stateSize(m, _STATE_SPEC)
        if snapshot.physics.shape != (size,) or snapshot.model_fields.keys() != set(MODEL_FIELDS):
            raise ConfigError(
                f"snapshot does not fit this model (physics state of {snapshot.physics.shape}, expected "
                f"({size},)); take it with get_state() of a KitchenSim built on the same scene"
            )
        for k, v in snapshot.model_fields.items():
            getattr(m, k)[...] = v
        mujoco.mj_setState(m, d, snapshot.physics, _STATE_SPEC)
        mujoco.mj_forward(m, d)
        self.layout = snapshot.layout
        self.cooking_state = snapshot.cooking
        self.facts = snapshot.facts
        self._pending = 0
        self._shown = _colour_key(snapshot.cooking)  # the colours came with model_fields
        self.predicates = evaluate(self.cooking_state, self.facts)

    # ------------------------------------------------------------------ internals
    def _body(self, name: str) -> int:
        if name not in self._bodies:
            raise InvalidNameError("object", name, self._bodies)
        return self._bodies[name]

    def _advance(self) -> None:
        dt = self._pending * self._dt
        self._pending = 0
        facts = self.measure_facts()
        self.facts = facts
        st = self.cooking_state
        if idle(st, facts):  # `transition` would return the state unchanged (tested)
            return
        new = transition(st, facts, dt, self.cooking)
        if new.butter_melt >= 1.0 and st.butter_melt < 1.0:
            self.cooking_state = new
            melt_into_puddle(self.model, self.data, self.ids, self.geometry, self.weld)
            # Redo collisions and constraints at this state: without the butter's contacts, with the weld.
            mujoco.mj_step1(self.model, self.data)
            return
        self.cooking_state = new

    def _show(self, state: KitchenState) -> None:
        """Write the state's colours into the model, each part only when its colour changed visibly.

        The colours are those of the progress rounded down to `_COLOUR_LEVELS` levels: a pure function of
        the current state, whatever the history or the chunking of `step` calls.
        """
        key = _colour_key(state)
        shown = self._shown
        if key == shown:
            return
        m, ids = self.model, self.ids
        if shown is None or key[0] != shown[0]:
            rgba, emission = _level_colour("burner", key[0])
            m.geom_rgba[ids.burner_geom] = rgba
            if self._burner_mat >= 0:
                m.mat_rgba[self._burner_mat] = rgba
                m.mat_emission[self._burner_mat] = emission
        if shown is None or key[1] != shown[1]:
            m.geom_rgba[ids.butter_geom] = _level_colour("butter", key[1])[0]
        if shown is None or key[2:] != shown[2:]:
            m.geom_rgba[ids.meatball_geom] = _level_colour("meatball", key[2], key[3])[0]
        self._shown = key

    def _check_warnings(self) -> None:
        if not any(w.number for w in self._warnings):
            return
        bad = [f"{what} x{w.number}" for w, what in zip(self._warnings, _BAD_WARNINGS.values()) if w.number]
        raise PhysicsError(
            f"the simulation diverged at t = {self.data.time:.3f} s ({', '.join(bad)}); MuJoCo reset its "
            "state. Call reset(); if it recurs, lower the controller gains or the timestep"
        )


__all__ = [
    "MODEL_FIELDS",
    "POT_MAX_TILT",
    "KitchenSim",
    "PotGeometry",
    "SimState",
]
