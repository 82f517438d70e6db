"""Counterfactual local dependencies: the paper's local definition, answered by the simulator.

ELDEN's definition is local: s^i_t -> s^j_{t+1} when s^j_{t+1} depends on s^i_t near the visited
state. `CounterfactualLabeller` answers it by intervention. For a transition (a saved pre-step
`SimState`, the skill run from it, and the factual next observation) it restores the pre-step state,
applies one intervention on one parent, re-runs the same skill (or, for the action, another skill)
and compares every other factor's next value with the factual one. Child j <- parent i when *any*
valid intervention on i changes j's next value beyond `TOLERANCES`. Self edges are False.

## Interventions (`interventions`), per parent, in this fixed order (no randomness: same state and
action, same labels)

| parent   | interventions |
|----------|---------------|
| eef      | the tool moved `SHIFTS` (1 cm, 4 cm) horizontally, orientation kept: the arm's joints are solved by damped least squares and the arm servos' commands follow, so the arm holds the new pose |
| gripper  | the opening moved by `GRIPPER_SHIFTS` (5 mm, 20 mm), opening if there is room, else closing; the finger servo's command follows |
| butter   | position shifts as for eef; melt: progress shifts `PROGRESS_SHIFTS` (0.02, 0.2) and, if not melted, melted (1) |
| meatball | position shifts; status: each other class (cooked sets cook 1, raw caps cook below 1, overcooked keeps it) |
| pot      | position shifts |
| stove    | position shifts (a fixture: its frame moves); on: the other class; heat: progress shifts |
| switch   | position shifts (a fixture); angle: `ANGLE_SHIFTS` (0.02, 0.5 rad) toward the other side, within the hinge range (the large one crosses the latch's hysteresis band from anywhere) |
| action   | every other skill |

A position shift tries the directions +x, +y, -x, -y (world) in turn and takes the first one that is
physically valid. Progress shifts go up when there is room below 1, else down. Velocities are kept.

## What an intervention means physically
- **No interpenetration.** After the write, a contact of a moved geom that penetrates more than
  `PENETRATION` (1 mm) deeper than that pair did before is invalid: that direction is rejected (a
  pot shifted into the butter it holds, a hand pushed into the counter). A parent with no valid
  intervention in a state gets no edges from it there (`CounterfactualResult.invalid` counts them).
- **A held object moves with the hand.** While both pads hold an object, the only physically valid
  way to move the closed hand, or the held object, is to move both together: an eef shift carries the
  held object, and a shift of the held object moves the hand. Closing the hand on what it holds is
  rejected (penetration); opening it is valid (it lets go). So a held object's column and eef's are
  the same intervention, and `pot <- eef` for a carried pot means "where the hand holding it is
  matters" (it cannot be told apart from the pot's own pose).
- **Melted butter is part of the pot** (a puddle welded to it): its position cannot be intervened
  alone (rejected); its melt can.
- **Cooking variables are state-machine values.** Melt, heat, stove on, meatball status and cook are
  set in the cooking state the rules read (`KitchenState`), without the invariants that only the
  rules' history guarantees (e.g. butter below melt 1 under a cooking meatball: the rules then
  overcook it, which is the dependency meatball <- butter). The butter's shape is not changed by a
  melt intervention (a cube stays a cube). The stove's latch follows the switch angle during the
  skill, not at the write, so `stove <- switch` is a dependency of the next state.
- Orientations are not intervened (a factor's pose moves by translation); a dependency carried only
  by an orientation would be missed.

## Tolerances (`TOLERANCES`): what "changes" means
A child's next value changed when any of its variables differs from the factual one by more than:
position 2 mm; orientation 0.02 rad (the angle between the two rotations); gripper opening 1 mm;
switch angle 0.01 rad; melt, cook and heat 0.01; categorical variables (status, on): any class change.
They sit far above the re-run's noise (an unintervened re-run is bit for bit the factual one; an
intervention on a body that never touches the child leaves it within ~1e-6) and below the smallest
intervention (1 cm). Skills run in closed loop until a condition, so an intervention that changes a
skill's duration changes the time-driven cooking values (heat, melt, cook) too: such duration-mediated
dependencies are real at the skill level and are labelled when they exceed the tolerance.

Cost: about 30 re-runs of a skill per transition (fewer where interventions are invalid); the env
argument `labels="counterfactual"` turns it on (`elden_kitchen.envs.kitchen`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

from .cooking import KitchenState, MeatballStatus, unchecked_state
from .dependencies import ACTION, F, N
from .errors import PhysicsError
from .observation import FACTORS, SWITCH_RANGE, observe

if TYPE_CHECKING:
    from .kitchen_skills import KitchenSkills
    from .sim import KitchenSim, SimState

SHIFTS = (0.01, 0.04)
"""Position shifts of a factor: small and large [m]."""
GRIPPER_SHIFTS = (0.005, 0.02)
"""Gripper opening shifts: small and large [m]."""
PROGRESS_SHIFTS = (0.02, 0.2)
"""Shifts of melt and heat progress [1]."""
ANGLE_SHIFTS = (0.02, 0.5)
"""Switch angle shifts toward the other side [rad]: the large one crosses the latch's hysteresis band
(+-0.15 rad) from any resting angle, the hinge's limits (+-0.3, where TOGGLE leaves it) included, as
the switch's function is to flip it."""
PENETRATION = 1e-3
"""Extra penetration of a moved geom that makes an intervention invalid [m]."""
DIRECTIONS = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (-1.0, 0.0, 0.0), (0.0, -1.0, 0.0))
"""Directions a position shift tries, first valid wins (world frame)."""

_SIZES: Mapping[str, tuple[tuple[float, ...], ...]] = {
    "pos": (SHIFTS, SHIFTS, ()),  # horizontal shifts only (`DIRECTIONS`): x, y; z is not intervened
    "quat": ((), (), (), ()),  # orientations are not intervened
    "opening": (GRIPPER_SHIFTS,),
    "melt": (PROGRESS_SHIFTS,),
    "heat": (PROGRESS_SHIFTS,),
    "cook": ((),),  # set through the meatball's status classes, not shifted
    "angle": (ANGLE_SHIFTS,),
}


def intervention_sizes(spec: Mapping[str, Any]) -> list[tuple[float, ...]]:
    """The labels' intervention sizes per flat state slot of a Kitchen-v0 factor spec (the spec dict
    of `elden_kitchen.factors` or of a saved dataset), each in its slot's unit: positions x and y
    `SHIFTS` [m], the gripper opening `GRIPPER_SHIFTS` [m], melt and heat `PROGRESS_SHIFTS`, the
    switch angle `ANGLE_SHIFTS` [rad]; an empty tuple for the slots the labels do not shift (z,
    orientations, cook, and categorical variables, whose interventions are their other classes).
    What a model is asked so that it answers the labels' own question
    (`agent.graph.intervention_scores(slot_shifts=...)`). Raises ValueError on a variable it does
    not know (a spec of another env)."""
    out: list[tuple[float, ...]] = []
    for f in spec["factors"]:
        for v in f["variables"]:
            if v["kind"] == "categorical":
                out.append(())
                continue
            sizes = _SIZES.get(v["name"])
            if sizes is None or len(sizes) != v["size"]:
                raise ValueError(
                    f"no counterfactual intervention size for {f['name']}.{v['name']} (size {v['size']}); "
                    f"this table covers Kitchen-v0's variables: {', '.join(_SIZES)}"
                )
            out.extend(sizes)
    return out


TOLERANCES: Mapping[str, float] = {
    "pos": 2e-3,  # [m]
    "quat": 0.02,  # [rad], angle between the rotations
    "opening": 1e-3,  # [m]
    "angle": 0.01,  # [rad]
    "melt": 0.01,
    "cook": 0.01,
    "heat": 0.01,
    "status": 0.5,  # class index: any change
    "on": 0.5,
}
"""Per variable: a child's next value differs from the factual one when beyond this."""

_IK_ITERS = 30
_IK_DAMPING = 1e-4


@dataclass(frozen=True)
class Intervention:
    """One intervention on one parent: `parent` (a factor index, or ACTION), a readable `name`, and
    `apply(labeller) -> bool` that writes it into the restored state (False: physically invalid)."""

    parent: int
    name: str
    apply: Callable[[CounterfactualLabeller], bool] = field(repr=False)
    action: int | None = None  # the skill re-run (None: the factual one)


@dataclass(frozen=True)
class CounterfactualResult:
    """matrix: (N, N + 1) bool child x (parents, action); run / invalid: per parent column, how many
    interventions were re-run and how many were rejected as physically invalid (or diverged);
    effects: per intervention, (its name, the children it changed, or None if invalid); reruns: the
    valid re-runs as transitions, (observation after the intervention, skill run, next observation):
    interventional data, e.g. to train a model on (`Kitchen-v0`'s `info["counterfactual_reruns"]`)."""

    matrix: np.ndarray
    run: np.ndarray
    invalid: np.ndarray
    effects: tuple[tuple[str, tuple[str, ...] | None], ...] = ()
    reruns: tuple[tuple[dict[str, np.ndarray], int, dict[str, np.ndarray]], ...] = ()


def changed_children(
    spec_slices: Mapping[str, Mapping[str, slice]], a: Mapping[str, np.ndarray], b: Mapping[str, np.ndarray]
) -> np.ndarray:
    """(N,) bool: which factors differ between observations `a` and `b` beyond `TOLERANCES`."""
    out = np.zeros(N, dtype=bool)
    for name, variables in spec_slices.items():
        x, y = a[name], b[name]
        for var, s in variables.items():
            if var == "quat":
                dot = min(abs(float(np.dot(x[s].astype(float), y[s].astype(float)))), 1.0)
                differs = 2.0 * math.acos(dot) > TOLERANCES["quat"]
            else:
                differs = bool(np.abs(x[s].astype(float) - y[s].astype(float)).max() > TOLERANCES[var])
            if differs:
                out[F[name]] = True
                break
    return out


class CounterfactualLabeller:
    """Counterfactual local dependencies of Kitchen-v0 transitions (see the module docstring).

    sim, skills: the env's simulation and skills; spec: its factor spec. `label` leaves the simulation
    exactly at the factual post-step state it found.
    """

    def __init__(self, sim: KitchenSim, skills: KitchenSkills, spec, n_actions: int):
        self.sim, self.skills, self.n_actions = sim, skills, int(n_actions)
        self._slices = {f.name: {v.name: f.variable_slice(v.name) for v in f.variables} for f in spec.factors}
        m, ids = sim.model, sim.ids
        self._arm_qpos = np.asarray(ids.arm_qpos, dtype=int)
        self._arm_dofs = np.asarray(ids.arm_dofs, dtype=int)
        self._arm_act = np.asarray(ids.arm_actuators, dtype=int)
        self._jnt_lo = m.jnt_range[list(ids.arm_joints), 0]
        self._jnt_hi = m.jnt_range[list(ids.arm_joints), 1]
        self._qadr = {e.name: e.qpos for e in ids.entities if e.qpos >= 0}  # free objects
        self._fixtures = {e.name: e.body for e in ids.entities if e.qpos < 0}
        # Geoms each factor's intervention moves (an entity's: its body's subtree).
        self._geoms: dict[str, np.ndarray] = {
            "eef": np.asarray(ids.arm_geoms, dtype=int),
            "gripper": np.asarray([g for g in ids.arm_geoms if int(m.geom_bodyid[g]) in ids.finger_bodies]),
            **{e.name: np.asarray(e.geoms, dtype=int) for e in ids.entities},
        }
        self._held: str | None = None
        self._moved = np.zeros(m.ngeom, dtype=bool)
        self._before_depth: dict[tuple[int, int], float] = {}

    # ------------------------------------------------------------------ the labels
    def label(
        self, before: SimState, action: int, prev_obs: Mapping[str, np.ndarray]
    ) -> CounterfactualResult:
        """Counterfactual labels of the transition from `before` under skill `action`; the simulation
        must be at its factual next state. `prev_obs` is the observation at `before` (quaternion signs)."""
        sim, skills = self.sim, self.skills
        factual = observe(sim, dict(prev_obs))
        after = sim.get_state()
        last_result, last_target = skills.last_result, skills.last_target
        callbacks, sim.step_callbacks = sim.step_callbacks, []  # no tracking or recording of re-runs
        matrix = np.zeros((N, N + 1), dtype=bool)
        run = np.zeros(N + 1, dtype=np.int64)
        invalid = np.zeros(N + 1, dtype=np.int64)
        effects: list[tuple[str, tuple[str, ...] | None]] = []
        reruns: list[tuple[dict[str, np.ndarray], int, dict[str, np.ndarray]]] = []
        try:
            sim.set_state(before)
            self._held = skills.held()
            for iv in self.interventions(before, action):
                start: dict[str, dict[str, np.ndarray]] = {}
                next_obs = self.rerun(before, action, iv, prev_obs, start)
                parent = (*FACTORS, "action")[iv.parent]
                if next_obs is None:
                    invalid[iv.parent] += 1
                    effects.append((f"{parent}: {iv.name}", None))
                    continue
                reruns.append((start["obs"], action if iv.action is None else iv.action, next_obs))
                run[iv.parent] += 1
                changed = changed_children(self._slices, factual, next_obs)
                matrix[:, iv.parent] |= changed
                effects.append((f"{parent}: {iv.name}", tuple(FACTORS[c] for c in np.flatnonzero(changed))))
        finally:
            sim.step_callbacks = callbacks
            sim.set_state(after)
            skills.last_result, skills.last_target = last_result, last_target
        np.fill_diagonal(matrix[:, :N], False)
        return CounterfactualResult(matrix, run, invalid, tuple(effects), tuple(reruns))

    def rerun(
        self,
        before: SimState,
        action: int,
        intervention: Intervention | None,
        prev_obs: Mapping[str, np.ndarray],
        start: dict[str, dict[str, np.ndarray]] | None = None,
    ) -> dict[str, np.ndarray] | None:
        """Restore `before`, apply `intervention` (None: none), run the skill; the next observation, or
        None when the intervention is physically invalid or the re-run diverged. With `start`, its
        "obs" entry is set to the observation the skill starts from (after the intervention)."""
        sim = self.sim
        sim.set_state(before)
        skill = action
        if intervention is not None:
            if not intervention.apply(self):
                return None
            if intervention.action is not None:
                skill = intervention.action
        if start is not None:
            start["obs"] = observe(sim, dict(prev_obs))
        try:
            self.skills.run(skill)
        except PhysicsError:
            for w in sim.data.warning:  # MuJoCo keeps the counts until a reset; the next re-run is clean
                w.number = 0
            return None
        return observe(sim, dict(prev_obs))

    def interventions(self, before: SimState, action: int) -> list[Intervention]:
        """The interventions of one transition, in order (see the module docstring)."""
        out: list[Intervention] = []
        st = before.cooking
        for name in FACTORS:
            p = F[name]
            for k, size in enumerate(SHIFTS if name != "gripper" else GRIPPER_SHIFTS):
                label = ("small", "large")[k]
                if name == "gripper":
                    out.append(Intervention(p, f"opening {label}", _gripper(size)))
                else:
                    out.append(Intervention(p, f"pos {label}", _position(name, size)))
            if name == "butter":
                for v in _progress_values(st.butter_melt):
                    out.append(Intervention(p, f"melt {v:.3f}", _cooking(butter_melt=v)))
                if st.butter_melt < 1.0:
                    out.append(Intervention(p, "melted", _cooking(butter_melt=1.0)))
            elif name == "meatball":
                for c in MeatballStatus:
                    if c != st.meatball_status:
                        cook = {
                            MeatballStatus.COOKED: 1.0,
                            MeatballStatus.RAW: min(st.meatball_cook, 1.0 - PROGRESS_SHIFTS[0]),
                            MeatballStatus.OVERCOOKED: st.meatball_cook,
                        }[c]
                        out.append(
                            Intervention(
                                p, f"status {c.name.lower()}", _cooking(meatball_status=c, meatball_cook=cook)
                            )
                        )
            elif name == "stove":
                out.append(
                    Intervention(p, "on" if not st.switch_on else "off", _cooking(switch_on=not st.switch_on))
                )
                for v in _progress_values(st.heat):
                    out.append(Intervention(p, f"heat {v:.3f}", _cooking(heat=v)))
            elif name == "switch":
                for k, size in enumerate(ANGLE_SHIFTS):
                    out.append(Intervention(p, f"angle {('small', 'large')[k]}", _angle(size)))
        for a in range(self.n_actions):
            if a != action:
                out.append(Intervention(ACTION, f"skill {a}", _nothing, action=a))
        return out

    # ------------------------------------------------------------------ writing interventions
    def _begin_write(self, factors: tuple[str, ...]) -> None:
        """Remember the penetration of every contact of the geoms that `factors`' intervention moves."""
        self._moved[:] = False
        for f in factors:
            self._moved[self._geoms[f]] = True
        self._before_depth = self._depths()

    def _depths(self) -> dict[tuple[int, int], float]:
        d = self.sim.data
        n = d.ncon
        out: dict[tuple[int, int], float] = {}
        if n == 0:
            return out
        geoms, dist = d.contact.geom[:n], d.contact.dist[:n]
        for (g1, g2), dd in zip(geoms.tolist(), dist.tolist()):
            if self._moved[g1] or self._moved[g2]:
                key = (min(g1, g2), max(g1, g2))
                out[key] = min(out.get(key, 0.0), dd)
        return out

    def _finish_write(self) -> bool:
        """Kinematics and contacts at the written state; False if a moved geom penetrates deeper."""
        sim = self.sim
        mujoco.mj_forward(sim.model, sim.data)
        for key, dd in self._depths().items():
            if dd < -PENETRATION and dd < self._before_depth.get(key, 0.0) - PENETRATION:
                return False
        sim.facts = sim.measure_facts()
        return True

    def _shift_tool(self, delta: np.ndarray) -> bool:
        """Move the tool by `delta` [m] keeping its orientation: arm joints by damped least squares, the
        arm servo commands by the same joint change. False if the arm cannot reach it."""
        sim = self.sim
        m, d, ids = sim.model, sim.data, sim.ids
        site = ids.tcp_site
        target = d.site_xpos[site] + delta
        r_target = d.site_xmat[site].reshape(3, 3).copy()
        q0 = d.qpos[self._arm_qpos].copy()
        jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        err = np.zeros(6)
        for _ in range(_IK_ITERS):
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            err[:3] = target - d.site_xpos[site]
            r = d.site_xmat[site].reshape(3, 3)
            err[3:] = 0.5 * (
                np.cross(r[:, 0], r_target[:, 0])
                + np.cross(r[:, 1], r_target[:, 1])
                + np.cross(r[:, 2], r_target[:, 2])
            )
            if np.linalg.norm(err[:3]) < 1e-5 and np.linalg.norm(err[3:]) < 1e-4:
                break
            mujoco.mj_jacSite(m, d, jacp, jacr, site)
            J = np.vstack([jacp[:, self._arm_dofs], jacr[:, self._arm_dofs]])  # (6, 7)
            dq = J.T @ np.linalg.solve(J @ J.T + _IK_DAMPING * np.eye(6), err)
            d.qpos[self._arm_qpos] = np.clip(d.qpos[self._arm_qpos] + dq, self._jnt_lo, self._jnt_hi)
        else:
            return False
        d.ctrl[self._arm_act] += d.qpos[self._arm_qpos] - q0
        return True


def _progress_values(value: float) -> list[float]:
    """Progress interventions: `PROGRESS_SHIFTS` up if there is room below 1, else down, within [0, 1]."""
    out = []
    for s in PROGRESS_SHIFTS:
        v = value + s if value + s <= 1.0 else value - s
        out.append(float(min(max(v, 0.0), 1.0)))
    return out


def _nothing(lab: CounterfactualLabeller) -> bool:
    return True


def _position(name: str, size: float) -> Callable[[CounterfactualLabeller], bool]:
    def apply(lab: CounterfactualLabeller) -> bool:
        sim = lab.sim
        held = lab._held
        if name == "butter" and sim.butter_welded:
            return False  # the puddle is part of the pot
        hand = name == "eef" or name == held  # a held object moves with the hand
        moved: tuple[str, ...] = (("eef", held) if held else ("eef",)) if hand else (name,)
        snapshot = sim.get_state()
        for direction in DIRECTIONS:
            delta = size * np.asarray(direction)
            lab._begin_write(moved)
            ok = True
            if hand:
                ok = lab._shift_tool(delta)
                if ok and held:
                    a = lab._qadr[held]
                    sim.data.qpos[a : a + 3] += delta
            elif name in lab._fixtures:
                sim.model.body_pos[lab._fixtures[name]] += delta
            else:
                a = lab._qadr[name]
                sim.data.qpos[a : a + 3] += delta
            if ok and lab._finish_write():
                return True
            sim.set_state(snapshot)
        return False

    return apply


def _gripper(size: float) -> Callable[[CounterfactualLabeller], bool]:
    def apply(lab: CounterfactualLabeller) -> bool:
        sim = lab.sim
        d, ids = sim.data, sim.ids
        q = ids.finger_qpos
        opening = float(d.qpos[q].sum())
        hi = 2.0 * float(sim.model.jnt_range[ids.finger_joints[0], 1])
        snapshot = sim.get_state()
        for sign in (1.0, -1.0):
            new = opening + sign * size
            if not 0.0 <= new <= hi:
                continue
            lab._begin_write(("gripper",))
            d.qpos[q] += sign * size / 2.0
            d.ctrl[ids.gripper_actuator] += sign * size / 2.0  # the tendon: the mean finger travel
            if lab._finish_write():
                return True
            sim.set_state(snapshot)
        return False

    return apply


def _angle(size: float) -> Callable[[CounterfactualLabeller], bool]:
    def apply(lab: CounterfactualLabeller) -> bool:
        sim = lab.sim
        d, ids = sim.data, sim.ids
        angle = float(d.qpos[ids.switch_qpos])
        lo, hi = (0.97 * SWITCH_RANGE[0], 0.97 * SWITCH_RANGE[1])
        new = float(np.clip(angle - size if angle >= 0 else angle + size, lo, hi))
        lab._begin_write(("switch",))
        d.qpos[ids.switch_qpos] = new
        return lab._finish_write()

    return apply


def _cooking(**changes: Any) -> Callable[[CounterfactualLabeller], bool]:
    def apply(lab: CounterfactualLabeller) -> bool:
        st = lab.sim.cooking_state
        v: dict[str, Any] = {
            "switch_on": st.switch_on,
            "heat": st.heat,
            "butter_melt": st.butter_melt,
            "meatball_cook": st.meatball_cook,
            "meatball_status": st.meatball_status,
        }
        v.update(changes)
        # The rules' own unchecked constructor: an intervention may leave the states their history
        # reaches (melt below 1 under a cooking meatball), and the rules are defined there too.
        new: KitchenState = unchecked_state(
            bool(v["switch_on"]),
            float(v["heat"]),
            float(v["butter_melt"]),
            float(v["meatball_cook"]),
            MeatballStatus(v["meatball_status"]),
        )
        lab.sim.cooking_state = new
        return True

    return apply


__all__ = [
    "ANGLE_SHIFTS",
    "GRIPPER_SHIFTS",
    "PROGRESS_SHIFTS",
    "SHIFTS",
    "TOLERANCES",
    "CounterfactualLabeller",
    "CounterfactualResult",
    "Intervention",
    "changed_children",
    "intervention_sizes",
]
