"""Ground-truth local dependencies, derived from what the simulation did during a transition.

Nothing here is written per skill. A `DependencyTracker` watches every control step (each `sim.step`
call) of a transition and marks child <- parent (factor level) when:

1. **contact**: factor P's geoms push factor C's geoms while C moves, with a net contact force (normal
   plus friction) above `FORCE_FRACTION` of C's weight, so that a resting passenger does not "move" its
   carrier (the butter in a lifted pot: `butter <- pot`, not `pot <- butter`). The fingers belong to
   both `gripper` and `eef` (they ride on the hand); the arm and hand to `eef`, whose weight is the whole
   arm's, so the servo-driven arm is not "moved" by what it holds; the counter and floor to no factor.
   A carried object gets `object <- eef, gripper`. A finger contact is the gripper's (the opening's)
   doing only as a squeeze, which the finger servo sets: its force lies mostly along the fingers' slide
   axis (`SQUEEZE_FRACTION`) *and* either that finger slides along its joint into the object at that
   step (it closes on it, or opens against it: it does work on it) or both fingers press the object
   toward each other (it is held between them). A press with the closed fingers across that axis,
   or with a finger that stands still or is pushed back, is carried by the hand alone (`switch <- eef`,
   not `switch <- gripper`): the toggle's closed-loop press flips the rocker whatever the opening, as
   the counterfactual labels confirm. A limit of the rule: a still finger pushing a body with its
   outer face also counts as the hand's, though another opening would move that face. The gripper's opening is set by what
   presses on its fingers along that axis: `gripper <- X` while the opening changes (X blocks the
   closing fingers, or pushes a finger back).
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

import math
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


def _accumulate(
    sums: dict[tuple[int, int], list[float]],
    children: tuple[int, ...],
    parents: tuple[int, ...],
    f: list[float],
) -> None:
    """Add force `f` (3,) to `sums[c, p]` for every child factor c and parent factor p."""
    for c in children:
        for p in parents:
            acc = sums.setdefault((c, p), [0.0, 0.0, 0.0])
            acc[0] += f[0]
            acc[1] += f[1]
            acc[2] += f[2]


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
        self._prev: tuple | None = None
        self._prev_state: KitchenState | None = None
        self._prev_time = 0.0
        m, ids = sim.model, sim.ids
        g = float(np.linalg.norm(m.opt.gravity))
        self._min_force = FORCE_FRACTION * _min_masses(sim, f) * g  # (N,) [N]
        # Rows 0, 1 (eef, gripper) are replaced by the tool's pose in `_poses`.
        self._pose_bodies = np.array(
            [ids.hand_body, ids.hand_body, *(ids.entity(n).body for n in self.factors[2:])]
        )
        self._fingers = (int(ids.finger_qpos[0]), int(ids.finger_qpos[1]))
        self._finger_joints = (int(ids.finger_joints[0]), int(ids.finger_joints[1]))
        self._is_finger = (self._mask & (1 << f["gripper"])) != 0
        # Which finger each finger geom rides on: 0 left, 1 right (the pads' bodies and the fingers').
        sides = [{int(ids.finger_bodies[k]), int(m.geom_bodyid[ids.pad_geoms[k]])} for k in (0, 1)]
        self._finger_side = [
            (0 if int(b) in sides[0] else 1 if int(b) in sides[1] else -1) if fing else -1
            for b, fing in zip(m.geom_bodyid, self._is_finger)
        ]
        self._mask_list = [int(v) for v in self._mask]
        self._is_finger_list = [bool(v) for v in self._is_finger]
        self._bits_of = [tuple(i for i in range(N) if v >> i & 1) for v in range(1 << N)]  # set bits
        self._min_force_list = [float(v) for v in self._min_force]
        bodies = [int(b) for b in self._pose_bodies[2:]]
        self._span = slice(min(bodies), max(bodies) + 1)
        self._rows = [b - min(bodies) for b in bodies]
        self._tcp = int(ids.tcp_site)
        self._switch_qpos = int(ids.switch_qpos)
        self._gripper, self._switch = f["gripper"], f["switch"]
        # The state machines' rows, from what each cooking rule declares it reads (`cooking.RULES`).
        self._rules = [(r.writes, f[r.child], [f[p] for p in r.parents]) for r in RULES]
        self._bind_views()

    _LIVE = ("_xpos", "_xmat", "_tcp_xpos", "_tcp_xmat", "_qpos")

    def _bind_views(self) -> None:
        d = self.sim.data  # views, valid for the data's lifetime
        self._xpos, self._xmat, self._qpos = d.xpos, d.xmat, d.qpos
        self._tcp_xpos, self._tcp_xmat = d.site_xpos[self._tcp], d.site_xmat[self._tcp]

    def __getstate__(self) -> dict:
        # pickle and copy.deepcopy would detach the views: a copy binds its own, on its sim's data.
        return {k: v for k, v in self.__dict__.items() if k not in self._LIVE}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind_views()

    # ------------------------------------------------------------------ per-step measurement
    # Per control step this runs on a handful of numbers (7 factors, ~10 contacts): Python floats
    # beat NumPy's per-call cost there, so the measurement works on lists read once from MjData.
    def _poses(self) -> tuple[list[list[float]], list[list[float]], tuple[float, float]]:
        """(positions (N, 3), rotations (N, 9) row-major, (gripper opening, switch angle)); rows 0, 1
        (eef, gripper) are the tool's pose."""
        span, rows = self._span, self._rows
        xpos, xmat = self._xpos[span].tolist(), self._xmat[span].tolist()  # basic slices: cheap
        tcp_pos, tcp_mat = self._tcp_xpos.tolist(), self._tcp_xmat.tolist()
        pos = [tcp_pos, tcp_pos, *(xpos[r] for r in rows)]
        mat = [tcp_mat, tcp_mat, *(xmat[r] for r in rows)]
        q = self._qpos
        f0, f1 = self._fingers
        return pos, mat, (float(q[f0] + q[f1]), float(q[self._switch_qpos]))

    def begin(self) -> None:
        """Start a transition at the current simulation state."""
        self._edges[:] = False
        self._moved_any[:] = False
        self._prev = self._poses()
        self._prev_fingers = self._finger_positions()
        self._prev_state = self.sim.cooking_state
        self._prev_time = float(self.sim.data.time)

    def _finger_positions(self) -> tuple[float, float]:
        q = self._qpos
        return float(q[self._fingers[0]]), float(q[self._fingers[1]])

    def _moved(self, now: tuple, prev: tuple, dt: float) -> list[bool]:
        """Per factor: moved (or turned, or for the gripper and switch, its scalar changed) faster than
        the thresholds over `dt` [s]."""
        pos, mat, sc = now
        ppos, pmat, psc = prev
        move, turn = MOVE_SPEED * dt, TURN_SPEED * dt
        moved = []
        for p, pp, r, pr in zip(pos, ppos, mat, pmat):
            dx, dy, dz = p[0] - pp[0], p[1] - pp[1], p[2] - pp[2]
            if math.sqrt(dx * dx + dy * dy + dz * dz) > move:
                moved.append(True)
                continue
            # rotation angle between consecutive orientations, from the trace of R_prev^T R
            tr = (
                pr[0] * r[0] + pr[1] * r[1] + pr[2] * r[2] + pr[3] * r[3] + pr[4] * r[4]
                + pr[5] * r[5] + pr[6] * r[6] + pr[7] * r[7] + pr[8] * r[8]
            )  # fmt: skip
            moved.append(math.acos(min(max((tr - 1.0) / 2.0, -1.0), 1.0)) > turn)
        rate = SCALAR_RATE * dt
        moved[self._gripper] = abs(sc[0] - psc[0]) > rate
        moved[self._switch] = moved[self._switch] or abs(sc[1] - psc[1]) > rate
        return moved

    def observe(self) -> None:
        """Call after each `sim.step` of the transition (the contacts are those of the state reached)."""
        if self._prev is None:
            self.begin()
            return
        F = self._f
        now = self._poses()
        d = self.sim.data
        dt = max(float(d.time) - self._prev_time, 1e-9)
        moved = self._moved(now, self._prev, dt)
        bits = 0
        for i, mv in enumerate(moved):
            if mv:
                bits |= 1 << i
        if bits:
            self._moved_any |= moved
        fingers = self._finger_positions()
        if d.ncon and bits:  # a contact edge needs a factor that moved
            pf, rate = self._prev_fingers, SCALAR_RATE * dt
            # each finger's slide since the last step, where it is motion (not jitter)
            s0, s1 = fingers[0] - pf[0], fingers[1] - pf[1]
            slid = (s0 if abs(s0) > rate else 0.0, s1 if abs(s1) > rate else 0.0)
            self._contact_edges(moved, bits, slid)
        if moved[F["butter"]] and self.sim.butter_welded:
            self._edges[F["butter"], F["pot"]] = True

        st, pst = self.sim.cooking_state, self._prev_state
        if pst is not None and st is not pst:
            for fields, child, parents in self._rules:
                for name in fields:
                    if abs(getattr(st, name) - getattr(pst, name)) > _CHANGE.get(name, 0.0):
                        self._edges[child, parents] = True
                        break
        self._prev = now
        self._prev_fingers = fingers
        self._prev_state = st
        self._prev_time = float(d.time)

    def _contact_edges(self, moved: list[bool], moved_bits: int, slid: tuple[float, float]) -> None:
        """Contact edges of one step; `slid`: each finger's slide [m] along its joint since the last
        step (0 where below the motion threshold)."""
        d = self.sim.data
        ncon = d.ncon
        con = d.contact
        mask = self._mask_list
        geoms = con.geom[:ncon].tolist()
        # Only contacts between two factors, one of which moved, can make an edge.
        keep = []
        for i, (g1, g2) in enumerate(geoms):
            a, b = mask[g1], mask[g2]
            if a and b and a != b and (a | b) & moved_bits:
                keep.append(i)
        if not keep:
            return
        adr_all = con.efc_address[:ncon].tolist()
        keep = [i for i in keep if adr_all[i] >= 0]
        if not keep:
            return
        dims = con.dim[:ncon].tolist()
        frames = con.frame[:ncon].tolist()
        ef = self.sim.constraint_forces()  # after `step`, `d.efc_force` is not yet solved
        N, gr = self._n, self._gripper
        grip_bit = 1 << gr
        bits_of = self._bits_of
        is_finger = self._is_finger_list
        side_of = self._finger_side
        ax: list[list[float]] = []  # each finger's joint axis in the world, and its displacement
        step: list[list[float]] = []
        if any(is_finger[geoms[i][0]] or is_finger[geoms[i][1]] for i in keep):
            ax = d.xaxis[list(self._finger_joints)].tolist()
            step = [[slid[k] * ax[k][j] for j in range(3)] for k in (0, 1)]
        forces = []
        # (finger side, the other geom's factor bits): the finger's net force on that body (world)
        by_finger: dict[tuple[int, int], list[float]] = {}
        for i in keep:
            g1, g2 = geoms[i]
            adr = adr_all[i]
            # Elliptic cones: the first efc rows of a contact are its normal and tangent forces, in the
            # contact frame (rows: normal from geom1 to geom2, tangent, tangent), acting on geom2.
            f0 = float(ef[adr])
            f1, f2 = (float(ef[adr + 1]), float(ef[adr + 2])) if dims[i] >= 3 else (0.0, 0.0)
            fr = frames[i]
            on_2 = [f0 * fr[k] + f1 * fr[3 + k] + f2 * fr[6 + k] for k in range(3)]  # world
            key = None
            if is_finger[g1] or is_finger[g2]:
                if is_finger[g1]:
                    key, on_other = (side_of[g1], mask[g2]), on_2
                else:
                    key, on_other = (side_of[g2], mask[g1]), [-on_2[0], -on_2[1], -on_2[2]]
                acc = by_finger.setdefault(key, [0.0, 0.0, 0.0])
                acc[0] += on_other[0]
                acc[1] += on_other[1]
                acc[2] += on_other[2]
            forces.append((g1, g2, on_2, key))
        # Per finger and body, from the finger's net force on it (single contacts of a multi-point
        # patch can point anywhere): `along` its slide axis; `squeezed`: against the axis it opens
        # along (opening = the sum of both joints), toward the other finger; `pushes`: the finger's own
        # slide goes into the body (it does work on it).
        along, pushes = set(), set()
        squeezed = [0, 0]  # per side: bits of the bodies it presses toward the other finger
        for key, fv in by_finger.items():
            side, other = key
            a_k, u = ax[side], step[side]
            on_axis = fv[0] * a_k[0] + fv[1] * a_k[1] + fv[2] * a_k[2]
            if abs(on_axis) > SQUEEZE_FRACTION * math.sqrt(fv[0] * fv[0] + fv[1] * fv[1] + fv[2] * fv[2]):
                along.add(key)
                if on_axis < 0.0:
                    squeezed[side] |= other & ~grip_bit
                if fv[0] * u[0] + fv[1] * u[1] + fv[2] * u[2] > 0.0:
                    pushes.add(key)
        # A squeeze: a finger slides into the body, or both fingers press it toward each other.
        held_between = squeezed[0] & squeezed[1]
        plus: dict[tuple[int, int], list[float]] = {}  # (c, p): summed force on c from p, geom2's side
        minus: dict[tuple[int, int], list[float]] = {}  # ... geom1's side
        touch = 0  # bits of the factors pressing on the fingers along their axis
        for g1, g2, on_2, key in forces:
            a, b = mask[g1], mask[g2]
            if key is not None:
                other = key[1]
                if key in along:  # it presses on a finger along the axis: it can set the opening
                    touch |= other
                if not (key in pushes or (key in along and other & held_between)):
                    a &= ~grip_bit
                    b &= ~grip_bit
            _accumulate(plus, bits_of[b], bits_of[a], on_2)
            _accumulate(minus, bits_of[a], bits_of[b], on_2)
        # force[c, p]: net force on factor c from factor p (geom2's side gets +on_2, geom1's side -on_2)
        min_force, edges = self._min_force_list, self._edges
        zero = (0.0, 0.0, 0.0)
        for c, p in plus.keys() | minus.keys():
            if c == p or not moved[c]:
                continue
            fp, fm = plus.get((c, p), zero), minus.get((c, p), zero)
            x, y, z = fp[0] - fm[0], fp[1] - fm[1], fp[2] - fm[2]
            if math.sqrt(x * x + y * y + z * z) > min_force[c]:
                edges[c, p] = True
        if moved[gr]:
            touch &= ~grip_bit
            for p in bits_of[touch & ((1 << N) - 1)]:
                edges[gr, p] = True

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
