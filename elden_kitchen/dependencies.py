"""Ground-truth local dependencies, derived from what the simulation did during a transition.

Nothing here is written per skill. A `DependencyTracker` watches every physics step of a transition and
marks child <- parent (factor level) when:

1. **contact**: factor P's geoms push factor C's geoms while C moves, with a net contact force (normal
   plus friction) above `FORCE_FRACTION` of C's weight, so that a resting passenger does not "move" its
   carrier (the butter in a lifted pot: `butter <- pot`, not `pot <- butter`). The fingers belong to
   both `gripper` and `eef` (they ride on the hand); the arm and hand to `eef`, whose weight is the whole
   arm's, so the servo-driven arm is not "moved" by what it holds; the counter and floor to no factor.
   A carried object gets `object <- eef, gripper`. A finger contact is the gripper's (the opening's)
   doing only when its force lies mostly along the fingers' slide axis (`SQUEEZE_FRACTION`): a squeeze,
   which the finger servo sets; a press with the closed fingers' tips or faces across that axis is
   carried by the hand alone (`switch <- eef`, not `switch <- gripper`). The gripper's opening is set
   by what its fingers close on: `gripper <- X` when X squeezes the fingers while the opening changes.
2. **weld**: the melted butter is welded to the pot; while welded and moving, `butter <- pot`.
3. **action**: the action drives the arm: `eef <- action` when the end effector moved, `gripper <- action`
   when the opening changed.
4. **targeting**: a skill reports which factors set its motion (MOVE_TO butter reads the butter; MOVE_TO
   switch and TOGGLE read the switch and the stove's latch, which picks the end to press);
   `eef <- target` when the end effector moved, and `object <- target` for an object whose motion the
   goal sets (carried in the hand: the butter brought above the pot depends on where the pot is; the
   rocker a toggle presses).
5. **state machines**, compared step by step and derived from what each cooking rule declares it reads
   (`cooking.RULES`): when the fields a rule writes change, its factor depends on the factors of what
   it reads. Stove on/heat changed -> `stove <- switch`; melt progressed -> `butter <- pot, stove,
   switch`; cook progressed or the status changed -> `meatball <- butter, pot, stove, switch`.

Self edges are excluded. The factor-level matrix has shape (N, N + 1): child x (parents, action last).
The variable-level matrix (on request) marks every variable of a child factor that changed during the
transition as depending on every variable of each parent factor (and on the action column).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING

import numpy as np

from .cooking import RULES
from .entities import FACTORS, factor_names
from .factors import FactorSpec

if TYPE_CHECKING:
    from .cooking import KitchenState
    from .sim import KitchenSim

F = {name: i for i, name in enumerate(FACTORS)}
N = len(FACTORS)
ACTION = N  # column index of the action

# Motion thresholds as speeds: above the numerical jitter of resting bodies, below any real motion.
MOVE_SPEED = 5e-3  # [m/s]
TURN_SPEED = 5e-2  # [rad/s]
SCALAR_RATE = 2.5e-3  # gripper opening [m/s], switch angle [rad/s]
CHANGE_EPS = 1e-9  # the heat approaches its target only asymptotically: smaller changes are none
_CHANGE = {"heat": CHANGE_EPS}  # per cooking state field, the change that counts (others: any)
FORCE_FRACTION = 0.2  # of the child's weight: the least net contact force that counts as pushing it
SQUEEZE_FRACTION = 0.5  # of a finger contact's force along the slide axis, for it to be the gripper's


def _geom_factor_masks(sim: KitchenSim, f: dict[str, int]) -> np.ndarray:
    """(ngeom,) bitmask of the factors (indices `f`) each geom belongs to (0: the counter, the floor)."""
    m, ids = sim.model, sim.ids
    mask = np.zeros(m.ngeom, dtype=np.int64)
    fingers = {int(m.geom_bodyid[g]) for g in ids.pad_geoms} | set(ids.finger_bodies)
    for g in ids.arm_geoms:
        mask[g] |= 1 << f["eef"]
        if int(m.geom_bodyid[g]) in fingers:
            mask[g] |= 1 << f["gripper"]
    for e in ids.entities:  # each entity's geoms: its body's subtree
        for g in e.geoms:
            mask[g] |= 1 << f[e.name]
    return mask


def _min_masses(sim: KitchenSim, f: dict[str, int]) -> np.ndarray:
    """(n,) the mass [kg] a push must move, per factor (`Entity.mass_body`); inf for a fixture."""
    m, ids = sim.model, sim.ids
    mass = np.full(len(f), np.inf)
    mass[f["eef"]] = float(m.body_subtreemass[m.body("panda/link0").id])
    mass[f["gripper"]] = float(sum(m.body_mass[b] for b in ids.finger_bodies))
    for e in sim.scene.entities:
        if e.mass_body == "":
            mass[f[e.name]] = float(m.body_subtreemass[ids.entity(e.name).body])
        elif e.mass_body is not None:
            mass[f[e.name]] = float(m.body_mass[m.body(e.mass_body).id])
    return mass


class DependencyTracker:
    """Accumulates one transition's local dependencies: `begin`, then `observe` after every `sim.step`
    call (the env registers it in `sim.step_callbacks`, so it samples at the control rate), then `matrix()`."""

    def __init__(self, sim: KitchenSim):
        self.sim = sim
        self.factors = factor_names(sim.scene.entities)
        """The factors in matrix order (the kitchen's `FACTORS`, or those of the sim's entity table)."""
        f = {name: i for i, name in enumerate(self.factors)}
        N = len(f)
        self._f, self._n = f, N
        self._mask = _geom_factor_masks(sim, f)
        self._edges = np.zeros((N, N + 1), dtype=bool)
        self._moved_any = np.zeros(N, dtype=bool)
        self._prev: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._prev_state: KitchenState | None = None
        self._prev_time = 0.0
        m, ids = sim.model, sim.ids
        g = float(np.linalg.norm(m.opt.gravity))
        self._min_force = FORCE_FRACTION * _min_masses(sim, f) * g  # (N,) [N]
        self._shift = np.arange(N, dtype=np.int64)
        self._bit = (1 << self._shift).astype(np.int64)
        self._diag = np.eye(N, dtype=bool)
        # Rows 0, 1 (eef, gripper) are replaced by the tool's pose in `_poses`.
        self._pose_bodies = np.array(
            [ids.hand_body, ids.hand_body, *(ids.entity(n).body for n in self.factors[2:])]
        )
        self._fingers = (int(ids.finger_qpos[0]), int(ids.finger_qpos[1]))
        self._finger_joint = int(ids.finger_joints[0])
        self._is_finger = (self._mask & (1 << f["gripper"])) != 0
        # The state machines' rows, from what each cooking rule declares it reads (`cooking.RULES`).
        self._rules = [
            (r.writes, f[r.child], [f[p] for p in r.parents]) for r in RULES
        ]  # (ngeom,) finger geoms

    # ------------------------------------------------------------------ per-step measurement
    def _poses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d, ids = self.sim.data, self.sim.ids
        pos = d.xpos[self._pose_bodies]  # (N, 3) copies; rows 0, 1 (eef, gripper) replaced by the tool
        mat = d.xmat[self._pose_bodies]
        pos[:2] = d.site_xpos[ids.tcp_site]
        mat[:2] = d.site_xmat[ids.tcp_site]
        st = self.sim.cooking_state
        q = d.qpos
        scalars = np.array(
            [
                q[self._fingers[0]] + q[self._fingers[1]],
                q[ids.switch_qpos],
                st.butter_melt,
                st.meatball_cook,
                st.heat,
            ]
        )
        return pos, mat, scalars

    def begin(self) -> None:
        """Start a transition at the current simulation state."""
        self._edges[:] = False
        self._moved_any[:] = False
        self._prev = self._poses()
        self._prev_state = self.sim.cooking_state
        self._prev_time = float(self.sim.data.time)

    def observe(self) -> None:
        """Call after each `sim.step` of the transition (the contacts are those of the state reached)."""
        if self._prev is None:
            self.begin()
            return
        F = self._f
        pos, mat, sc = self._poses()
        ppos, pmat, psc = self._prev
        dpos = np.sqrt(((pos - ppos) ** 2).sum(axis=1))
        # rotation angle between consecutive orientations, from the trace of R_prev^T R
        tr = np.einsum("ij,ij->i", pmat, mat)
        drot = np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))
        dt = max(float(self.sim.data.time) - self._prev_time, 1e-9)
        moved = (dpos > MOVE_SPEED * dt) | (drot > TURN_SPEED * dt)
        moved[F["gripper"]] = abs(sc[0] - psc[0]) > SCALAR_RATE * dt
        moved[F["switch"]] |= abs(sc[1] - psc[1]) > SCALAR_RATE * dt
        self._moved_any |= moved

        d = self.sim.data
        if d.ncon:
            self._contact_edges(moved)
        if moved[F["butter"]] and self.sim.butter_welded:
            self._edges[F["butter"], F["pot"]] = True

        st, pst = self.sim.cooking_state, self._prev_state
        if pst is not None and st is not pst:
            for fields, child, parents in self._rules:
                for name in fields:
                    if abs(getattr(st, name) - getattr(pst, name)) > _CHANGE.get(name, 0.0):
                        self._edges[child, parents] = True
                        break
        self._prev = (pos, mat, sc)
        self._prev_state = st
        self._prev_time = float(d.time)

    def _contact_edges(self, moved: np.ndarray) -> None:
        F, N = self._f, self._n
        d = self.sim.data
        ncon = d.ncon
        geoms = d.contact.geom[:ncon]
        m1, m2 = self._mask[geoms[:, 0]], self._mask[geoms[:, 1]]
        moved_bits = int(np.dot(moved, self._bit))
        # Only contacts between two factors, one of which moved, can make an edge.
        keep = np.flatnonzero((m1 != 0) & (m2 != 0) & (m1 != m2) & (((m1 | m2) & moved_bits) != 0))
        if not len(keep):
            return
        adr = d.contact.efc_address[keep]
        dim = d.contact.dim[keep]
        keep, adr, dim = keep[adr >= 0], adr[adr >= 0], dim[adr >= 0]
        if not len(keep):
            return
        # Elliptic cones: the first efc rows of a contact are its normal and tangent forces, in the contact
        # frame (rows: normal from geom1 to geom2, tangent, tangent), acting on geom2.
        ef = d.efc_force
        local = np.zeros((len(keep), 3))
        local[:, 0] = ef[adr]
        has_t = dim >= 3
        local[has_t, 1] = ef[adr[has_t] + 1]
        local[has_t, 2] = ef[adr[has_t] + 2]
        on_2 = np.einsum("ij,ijk->ik", local, d.contact.frame[keep].reshape(-1, 3, 3))  # (k, 3) world
        A = (m1[keep, None] >> self._shift) & 1  # (k, N) factors of geom1
        B = (m2[keep, None] >> self._shift) & 1
        gr = F["gripper"]
        finger = self._is_finger[geoms[keep, 0]] | self._is_finger[geoms[keep, 1]]
        if finger.any():
            # A finger contact is the opening's doing only as a squeeze (force along the slide axis).
            along = np.abs(on_2 @ d.xaxis[self._finger_joint])
            across = finger & ~(along > SQUEEZE_FRACTION * np.linalg.norm(on_2, axis=1))
            A[across, gr] = 0
            B[across, gr] = 0
        # force[c, p]: net force on factor c from factor p (geom2's side gets +on_2, geom1's side -on_2)
        force = np.einsum("ic,ip,ik->cpk", B, A, on_2) - np.einsum("ic,ip,ik->cpk", A, B, on_2)
        pushed = np.linalg.norm(force, axis=2) > self._min_force[:, None]
        pushed[self._diag] = False
        self._edges[:, :N] |= pushed & moved[:, None]
        if moved[gr]:
            touch = (B[:, gr] @ A + A[:, gr] @ B) > 0  # factors touching the fingers
            touch[gr] = False
            self._edges[gr, :N] |= touch

    # ------------------------------------------------------------------ the result
    def matrix(self, targets: Iterable[str] = (), carried: Iterable[str] = ()) -> np.ndarray:
        """(N, N + 1) bool: child x (parent factors, action).

        targets: factors whose poses set the skill's motion (the end effector's goal);
        carried: objects in the hand during the skill, whose motion that goal sets too.
        """
        F, N = self._f, self._n
        e = self._edges.copy()
        targets = tuple(targets)
        if self._moved_any[F["eef"]]:
            e[F["eef"], N] = True  # the action column
            for t in targets:
                e[F["eef"], F[t]] = True
        for c in carried:
            if self._moved_any[F[c]]:
                for t in targets:
                    e[F[c], F[t]] = True
        if self._moved_any[F["gripper"]]:
            e[F["gripper"], N] = True
        np.fill_diagonal(e[:, :N], False)
        return e


def variable_level(
    factor_matrix: np.ndarray,
    spec: FactorSpec,
    obs_before: np.ndarray,
    obs_after: np.ndarray,
    tol: float = 1e-6,
) -> np.ndarray:
    """(D, D + 1) bool: each changed variable of a child factor <- every variable of its parent factors.

    obs_before, obs_after: flat observations (D,) per `spec`; the last column is the action.
    """
    D = spec.flat_size
    fidx = spec.variable_factor_index
    changed = np.abs(np.asarray(obs_after, float) - np.asarray(obs_before, float)) > tol
    out = np.zeros((D, D + 1), dtype=bool)
    for child in range(D):
        if not changed[child]:
            continue
        row = factor_matrix[fidx[child]]
        out[child, :D] = row[fidx]
        out[child, D] = row[-1]
    out[np.arange(D), np.arange(D)] = False
    return out
