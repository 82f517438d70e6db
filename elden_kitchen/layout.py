"""Seeded, collision-free, reachable initial layouts of the kitchen, and applying one to a simulation.

A layout is pure data (positions on the counter and the pot's yaw); `sample_layout(seed)` is pure NumPy,
so the same seed gives the same layout bit for bit. Footprints are unions of discs in the counter plane,
checked pairwise with a clearance, including the footprint of the pot when it later stands on the burner.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from .entities import ENTITIES, Entity, entity
from .errors import ConfigError, InvalidNameError
from .scene import COUNTER_TOP_Z, SceneIds, arm_home_qpos


@dataclass(frozen=True)
class LayoutParams:
    """Where things may be placed, in the arm-base frame on the counter (the base is at x = y = 0).

    x_range, y_range: the placement rectangle [m]
    reach: maximum horizontal distance from the arm base of any grasp point [m]
    min_reach: minimum horizontal distance from the base (keeps clear of the arm's own column) [m]
    clearance: gap kept between any two footprints [m]
    max_tries: rejection-sampling budget per layout
    """

    x_range: tuple[float, float] = (0.32, 0.68)
    y_range: tuple[float, float] = (-0.42, 0.42)
    reach: float = 0.72
    min_reach: float = 0.38
    clearance: float = 0.02
    max_tries: int = 2000

    def __post_init__(self) -> None:
        for n in ("x_range", "y_range"):
            lo, hi = getattr(self, n)
            if not lo < hi:
                raise ConfigError(f"LayoutParams.{n} must be (low, high) with low < high, got {(lo, hi)}")
        if not 0 < self.min_reach < self.reach:
            raise ConfigError(f"need 0 < min_reach < reach, got {self.min_reach}, {self.reach}")
        if self.clearance < 0 or self.max_tries < 1:
            raise ConfigError("clearance must be >= 0 and max_tries >= 1")


@dataclass(frozen=True, init=False)
class Layout:
    """Counter-plane positions (x, y) [m] of every entity, and the yaws [rad] of those that have one.

    Build it from the entities' names: `Layout(stove=(x, y), pot=(x, y), pot_yaw=0.3, ...)` (a yaw
    left out is 0), or from `positions` / `yaws` mappings. Read `layout.pot` (x, y), `layout.pot_yaw`,
    `layout.xy(name)`, `layout.yaw(name)`. Pure data: equal layouts compare equal; `seed` (the seed
    `sample_layout` drew it with, if any) does not take part.

    Version history: the fields were the five kitchen items (`stove`, ..., `butter_yaw`) until the
    entity table (issue 16); the keyword constructor and the attributes still read them.
    """

    positions: tuple[tuple[str, tuple[float, float]], ...]
    yaws: tuple[tuple[str, float], ...]
    seed: int | None = field(default=None, compare=False)

    def __init__(
        self,
        positions: Mapping[str, tuple[float, float]] | Iterable[tuple[str, tuple[float, float]]] = (),
        yaws: Mapping[str, float] | Iterable[tuple[str, float]] = (),
        seed: int | None = None,
        **named: Any,
    ):
        xy = dict(positions.items() if isinstance(positions, Mapping) else positions)
        yaw = dict(yaws.items() if isinstance(yaws, Mapping) else yaws)
        for k, v in named.items():
            if k.endswith("_yaw"):
                yaw[k[: -len("_yaw")]] = v
            else:
                xy[k] = v
        object.__setattr__(
            self, "positions", tuple(sorted((k, (float(v[0]), float(v[1]))) for k, v in xy.items()))
        )
        # A heading of 0 is the default: left out, so that Layout(..., butter_yaw=0.0) == Layout(...).
        object.__setattr__(
            self, "yaws", tuple(sorted((k, float(v)) for k, v in yaw.items() if float(v) != 0.0))
        )
        object.__setattr__(self, "seed", seed)

    def __setstate__(self, state: dict[str, Any]) -> None:
        if "positions" not in state:  # pickled before the entity table (a checkpoint's sim snapshot)
            seed = state.pop("seed", None)
            state = Layout(seed=seed, **state).__dict__
        self.__dict__.update(state)

    def xy(self, name: str) -> tuple[float, float]:
        """The (x, y) position of entity `name` [m]."""
        for k, v in self.positions:
            if k == name:
                return v
        raise InvalidNameError("entity in the layout", name, [k for k, _ in self.positions])

    def yaw(self, name: str) -> float:
        """The heading of entity `name` [rad]; 0 for one without."""
        for k, v in self.yaws:
            if k == name:
                return v
        return 0.0

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_") or name in ("positions", "yaws", "seed"):  # not set yet (unpickling)
            raise AttributeError(name)
        if name.endswith("_yaw"):
            return self.yaw(name[: -len("_yaw")])
        try:
            return self.xy(name)
        except InvalidNameError as e:
            raise AttributeError(str(e)) from None

    def discs(
        self,
        item: str,
        at: tuple[float, float] | None = None,
        yaw: float | None = None,
        entities: tuple[Entity, ...] = ENTITIES,
    ) -> np.ndarray:
        """(k, 3) world-plane footprint discs of `item` (a row of `entities`), optionally at another
        position or yaw. The footprint turns with the yaw of an entity whose layout draws one inline
        (the pot's handle); a small object's drawn yaw does not move its disc."""
        e = entity(item, entities)
        xy = np.asarray(self.xy(e.name) if at is None else at)
        th = (self.yaw(e.name) if e.yaw == "inline" else 0.0) if yaw is None else yaw
        c, s = np.cos(th), np.sin(th)
        local = np.asarray(e.footprint)
        rot = local[:, :2] @ np.array([[c, s], [-s, c]])
        return np.column_stack([rot + xy, local[:, 2]])


def _overlap(a: np.ndarray, b: np.ndarray, clearance: float) -> bool:
    d = np.linalg.norm(a[:, None, :2] - b[None, :, :2], axis=-1)
    return bool((d < a[:, None, 2] + b[None, :, 2] + clearance).any())


def _reachable(discs: np.ndarray, p: LayoutParams) -> bool:
    r = np.linalg.norm(discs[:, :2], axis=1)
    return bool((r <= p.reach).all() and (r >= p.min_reach).all())


def _small(entities: tuple[Entity, ...]) -> tuple[str, ...]:
    """Everything that must stay clear of the burner for the pot: all but the stove and the pot."""
    return tuple(e.name for e in entities if e.name not in ("stove", "pot"))


def check_layout(
    layout: Layout, params: LayoutParams | None = None, entities: tuple[Entity, ...] = ENTITIES
) -> list[str]:
    """Problems with a layout (empty when valid): overlaps, unreachable points, the pot's future place."""
    p = params or LayoutParams()
    problems = []
    items = tuple(e.name for e in entities)
    fp = {k: layout.discs(k, entities=entities) for k in items}
    for i, a in enumerate(items):
        if not _reachable(fp[a], p):
            problems.append(f"{a} out of reach")
        for b in items[i + 1 :]:
            if _overlap(fp[a], fp[b], p.clearance):
                problems.append(f"{a} overlaps {b}")
    # A handle pointing back at the arm's base makes the arm fold on itself to reach it.
    radial = np.asarray(layout.pot) / max(float(np.linalg.norm(layout.pot)), 1e-9)
    handle_dir = np.array([np.cos(layout.pot_yaw), np.sin(layout.pot_yaw)])
    if float(radial @ handle_dir) < -0.2:
        problems.append("pot handle faces the arm")
    # The pot will be set on the burner with any yaw the arm likes; keep that disc free of the small things.
    on_stove = layout.discs("pot", at=layout.stove, entities=entities)[:1]
    for b in _small(entities):
        ring = on_stove.copy()
        ring[:, 2] += 0.07  # room for the handle at any yaw
        if _overlap(ring, fp[b], p.clearance):
            problems.append(f"{b} too close to the burner for the pot")
    return problems


_BLOCK = 256  # candidates drawn at once: the generator's stream is the same as one draw at a time


def _draw_plan(entities: tuple[Entity, ...]) -> tuple[list[tuple[str, str, int]], int]:
    """Which uniform draw of a candidate sets what: (entity, "xy" or "yaw", column), and the count.

    In table order each entity draws x, y and, for an inline yaw, its yaw; then the "after" yaws. For
    the kitchen: stove xy, switch xy, pot xy, pot yaw, butter xy, meatball xy, butter yaw (12)."""
    plan, k = [], 0
    for e in entities:
        plan.append((e.name, "xy", k))
        k += 2
        if e.yaw == "inline":
            plan.append((e.name, "yaw", k))
            k += 1
    for e in entities:
        if e.yaw == "after":
            plan.append((e.name, "yaw", k))
            k += 1
    return plan, k


def _candidates(u: np.ndarray, p: LayoutParams, entities: tuple[Entity, ...]) -> dict[str, np.ndarray]:
    """Candidate layouts from uniform draws u (k, draws) in [0, 1) (`_draw_plan`): "name" (k, 2) and
    "name_yaw" (k,). `lo + (hi - lo) * u` is exactly what `Generator.uniform` computes."""
    (x0, x1), (y0, y1) = p.x_range, p.y_range
    ranges = {e.name: e.yaw_range for e in entities}
    out = {}
    for name, what, i in _draw_plan(entities)[0]:
        if what == "xy":
            out[name] = np.stack([x0 + (x1 - x0) * u[:, i], y0 + (y1 - y0) * u[:, i + 1]], axis=1)
        else:
            r = ranges[name]
            out[f"{name}_yaw"] = -r + (r - -r) * u[:, i]
    return out


def _valid(c: dict[str, np.ndarray], p: LayoutParams, entities: tuple[Entity, ...]) -> np.ndarray:
    """(k,) bool: `not check_layout(...)` for each candidate, the same arithmetic over a batch (a reset
    draws ~100 candidates; one check at a time cost tens of milliseconds)."""
    k = len(c["pot"])
    # Footprint discs of each item: (centres (k, j, 2), radii (j,)).
    fp: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for e in entities:
        local = np.asarray(e.footprint)
        if e.yaw == "inline":
            yaw = c[f"{e.name}_yaw"]
            axis = np.stack([np.cos(yaw), np.sin(yaw)], axis=1)  # (k, 2)
            offset = local[:, 0][None, :, None] * axis[:, None, :]
            if local[:, 1].any():
                offset = (
                    offset + local[:, 1][None, :, None] * np.stack([-axis[:, 1], axis[:, 0]], 1)[:, None, :]
                )
        else:
            offset = local[:, :2][None, :, :]  # (1, j, 2): broadcast over the candidates
        fp[e.name] = (offset + c[e.name][:, None, :], local[:, 2])
    ok = np.ones(k, dtype=bool)

    def apart(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        d = a[0][:, :, None, :] - b[0][:, None, :, :]
        dist = np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1])  # (k, ja, jb)
        return ~(dist < a[1][:, None] + b[1][None, :] + p.clearance).any(axis=(1, 2))

    items = list(fp)
    for i, a in enumerate(items):
        centres = fp[a][0]
        r = np.sqrt(centres[..., 0] * centres[..., 0] + centres[..., 1] * centres[..., 1])
        ok &= ((r <= p.reach) & (r >= p.min_reach)).all(axis=1)
        for b in items[i + 1 :]:
            ok &= apart(fp[a], fp[b])
    pot, yaw = c["pot"], c["pot_yaw"]
    norm = np.maximum(np.sqrt(pot[:, 0] * pot[:, 0] + pot[:, 1] * pot[:, 1]), 1e-9)
    ok &= ~((pot[:, 0] / norm) * np.cos(yaw) + (pot[:, 1] / norm) * np.sin(yaw) < -0.2)
    ring = (c["stove"][:, None, :] + 0.0, np.array([entity("pot", entities).footprint[0][2] + 0.07]))
    for b in _small(entities):
        ok &= apart(ring, fp[b])
    return ok


def sample_layout(
    seed: int, params: LayoutParams | None = None, entities: tuple[Entity, ...] = ENTITIES
) -> Layout:
    """A valid random layout of `entities`; the same seed and params give the same layout bit for bit.

    Rejection sampling: candidates are drawn until one passes `check_layout`."""
    p = params or LayoutParams()
    plan, draws = _draw_plan(entities)
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    tried = 0
    while tried < p.max_tries:
        k = min(_BLOCK, p.max_tries - tried)
        c = _candidates(rng.random((k, draws)), p, entities)
        hits = np.flatnonzero(_valid(c, p, entities))
        if len(hits):
            i = int(hits[0])
            return Layout(
                positions={n: (float(c[n][i, 0]), float(c[n][i, 1])) for n, what, _ in plan if what == "xy"},
                yaws={n: float(c[f"{n}_yaw"][i]) for n, what, _ in plan if what == "yaw"},
                seed=seed,
            )
        tried += k
    raise ConfigError(
        f"no valid layout found in {p.max_tries} tries for seed {seed}; widen LayoutParams.x_range/y_range "
        "or lower clearance"
    )


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def apply_layout(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    ids: SceneIds,
    layout: Layout,
    entities: tuple[Entity, ...] = ENTITIES,
) -> None:
    """Reset `data` to the layout: arm at `home`, gripper open, switch off, objects resting on the counter.

    Fixtures are moved through `model.body_pos` (they have no joints); this is part of the layout, done at
    reset only, never during an episode.
    """
    mujoco.mj_resetData(model, data)
    z = COUNTER_TOP_Z
    for e in entities:
        if not e.free:
            model.body_pos[ids.entity(e.name).body] = (*layout.xy(e.name), z)
    home = arm_home_qpos(model)
    data.qpos[ids.arm_qpos] = home[:7]
    data.qpos[ids.finger_qpos] = home[7:]
    data.ctrl[ids.arm_actuators] = home[:7]
    data.ctrl[ids.gripper_actuator] = home[7]
    lo = model.jnt_range[ids.switch_joint][0]
    data.qpos[ids.switch_qpos] = lo  # off: resting on its lower limit
    for e in entities:
        if e.free:
            qadr = ids.entity(e.name).qpos
            data.qpos[qadr : qadr + 3] = (*layout.xy(e.name), z + e.rest_z + 1e-4)
            data.qpos[qadr + 3 : qadr + 7] = _yaw_quat(layout.yaw(e.name))
    mujoco.mj_forward(model, data)
