"""Seeded, collision-free, reachable initial layouts of the kitchen, and applying one to a simulation.

A layout is pure data (positions on the counter and the pot's yaw); `sample_layout(seed)` is pure NumPy,
so the same seed gives the same layout bit for bit. Footprints are unions of discs in the counter plane,
checked pairwise with a clearance, including the footprint of the pot when it later stands on the burner.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from .errors import ConfigError
from .scene import COUNTER_TOP_Z, SceneIds, arm_home_qpos

# Footprint discs in each item's own frame: (x, y, radius) [m].
_FOOTPRINTS: dict[str, tuple[tuple[float, float, float], ...]] = {
    "stove": ((0.0, 0.0, 0.17),),  # 0.24 m square base: its half-diagonal
    "switch": ((0.0, 0.0, 0.06),),
    "pot": ((0.0, 0.0, 0.083), (0.11, 0.0, 0.02), (0.15, 0.0, 0.02)),  # body, then the handle
    "butter": ((0.0, 0.0, 0.022),),
    "meatball": ((0.0, 0.0, 0.02),),
}
# Heights of each item's body frame above the counter top [m] when resting.
_REST_Z = {"pot": 0.0, "butter": 0.015, "meatball": 0.02, "stove": 0.0, "switch": 0.0}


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


@dataclass(frozen=True)
class Layout:
    """Counter-plane positions [m] (x, y) and the pot's yaw [rad]; the switch starts off."""

    stove: tuple[float, float]
    switch: tuple[float, float]
    pot: tuple[float, float]
    pot_yaw: float
    butter: tuple[float, float]
    meatball: tuple[float, float]
    butter_yaw: float = 0.0
    seed: int | None = field(default=None, compare=False)

    def discs(self, item: str, at: tuple[float, float] | None = None, yaw: float | None = None) -> np.ndarray:
        """(k, 3) world-plane footprint discs of `item`, optionally at another position or yaw."""
        xy = np.asarray(getattr(self, item) if at is None else at)
        th = (self.pot_yaw if item == "pot" else 0.0) if yaw is None else yaw
        c, s = np.cos(th), np.sin(th)
        local = np.asarray(_FOOTPRINTS[item])
        rot = local[:, :2] @ np.array([[c, s], [-s, c]])
        return np.column_stack([rot + xy, local[:, 2]])


def _overlap(a: np.ndarray, b: np.ndarray, clearance: float) -> bool:
    d = np.linalg.norm(a[:, None, :2] - b[None, :, :2], axis=-1)
    return bool((d < a[:, None, 2] + b[None, :, 2] + clearance).any())


def _reachable(discs: np.ndarray, p: LayoutParams) -> bool:
    r = np.linalg.norm(discs[:, :2], axis=1)
    return bool((r <= p.reach).all() and (r >= p.min_reach).all())


def check_layout(layout: Layout, params: LayoutParams | None = None) -> list[str]:
    """Problems with a layout (empty when valid): overlaps, unreachable points, the pot's future place."""
    p = params or LayoutParams()
    problems = []
    items = ("stove", "switch", "pot", "butter", "meatball")
    fp = {k: layout.discs(k) for k in items}
    for i, a in enumerate(items):
        if not _reachable(fp[a][:1] if a == "stove" else fp[a], p):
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
    on_stove = layout.discs("pot", at=layout.stove)[:1]
    for b in ("switch", "butter", "meatball"):
        ring = on_stove.copy()
        ring[:, 2] += 0.07  # room for the handle at any yaw
        if _overlap(ring, fp[b], p.clearance):
            problems.append(f"{b} too close to the burner for the pot")
    return problems


_DRAWS = 12  # uniform draws per candidate layout, in sampling order (see `_candidates`)
_BLOCK = 256  # candidates drawn at once: the generator's stream is the same as one draw at a time


def _candidates(u: np.ndarray, p: LayoutParams) -> dict[str, np.ndarray]:
    """Candidate layouts from uniform draws u (k, 12) in [0, 1): stove, switch, pot xy, pot yaw, butter
    xy, meatball xy, butter yaw. `lo + (hi - lo) * u` is exactly what `Generator.uniform` computes."""
    (x0, x1), (y0, y1) = p.x_range, p.y_range

    def xy(i: int) -> np.ndarray:
        return np.stack([x0 + (x1 - x0) * u[:, i], y0 + (y1 - y0) * u[:, i + 1]], axis=1)

    return {
        "stove": xy(0),
        "switch": xy(2),
        "pot": xy(4),
        "pot_yaw": -np.pi + (np.pi - -np.pi) * u[:, 6],
        "butter": xy(7),
        "meatball": xy(9),
        "butter_yaw": -np.pi / 4 + (np.pi / 4 - -np.pi / 4) * u[:, 11],
    }


def _valid(c: dict[str, np.ndarray], p: LayoutParams) -> np.ndarray:
    """(k,) bool: `not check_layout(...)` for each candidate, the same arithmetic over a batch (a reset
    draws ~100 candidates; one check at a time cost tens of milliseconds)."""
    yaw = c["pot_yaw"]
    axis = np.stack([np.cos(yaw), np.sin(yaw)], axis=1)  # (k, 2)
    # Footprint discs of each item: (centres (k, j, 2), radii (j,)).
    fp: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for item in ("stove", "switch", "pot", "butter", "meatball"):
        local = np.asarray(_FOOTPRINTS[item])
        offset = local[:, 0][None, :, None] * (axis[:, None, :] if item == "pot" else np.array([1.0, 0.0]))
        fp[item] = (offset + c[item][:, None, :], local[:, 2])
    ok = np.ones(len(yaw), dtype=bool)

    def apart(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        d = a[0][:, :, None, :] - b[0][:, None, :, :]
        dist = np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1])  # (k, ja, jb)
        return ~(dist < a[1][:, None] + b[1][None, :] + p.clearance).any(axis=(1, 2))

    items = list(fp)
    for i, a in enumerate(items):
        centres = fp[a][0][:, :1] if a == "stove" else fp[a][0]
        r = np.sqrt(centres[..., 0] * centres[..., 0] + centres[..., 1] * centres[..., 1])
        ok &= ((r <= p.reach) & (r >= p.min_reach)).all(axis=1)
        for b in items[i + 1 :]:
            ok &= apart(fp[a], fp[b])
    pot = c["pot"]
    norm = np.maximum(np.sqrt(pot[:, 0] * pot[:, 0] + pot[:, 1] * pot[:, 1]), 1e-9)
    ok &= ~((pot[:, 0] / norm) * axis[:, 0] + (pot[:, 1] / norm) * axis[:, 1] < -0.2)
    ring = (c["stove"][:, None, :] + 0.0, np.array([_FOOTPRINTS["pot"][0][2] + 0.07]))
    for b in ("switch", "butter", "meatball"):
        ok &= apart(ring, fp[b])
    return ok


def sample_layout(seed: int, params: LayoutParams | None = None) -> Layout:
    """A valid random layout; the same seed and params give the same layout bit for bit.

    Rejection sampling: candidates are drawn until one passes `check_layout`."""
    p = params or LayoutParams()
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    tried = 0
    while tried < p.max_tries:
        k = min(_BLOCK, p.max_tries - tried)
        c = _candidates(rng.random((k, _DRAWS)), p)
        hits = np.flatnonzero(_valid(c, p))
        if len(hits):
            i = int(hits[0])
            layout = Layout(
                stove=(float(c["stove"][i, 0]), float(c["stove"][i, 1])),
                switch=(float(c["switch"][i, 0]), float(c["switch"][i, 1])),
                pot=(float(c["pot"][i, 0]), float(c["pot"][i, 1])),
                pot_yaw=float(c["pot_yaw"][i]),
                butter=(float(c["butter"][i, 0]), float(c["butter"][i, 1])),
                meatball=(float(c["meatball"][i, 0]), float(c["meatball"][i, 1])),
                butter_yaw=float(c["butter_yaw"][i]),
                seed=seed,
            )
            return layout
        tried += k
    raise ConfigError(
        f"no valid layout found in {p.max_tries} tries for seed {seed}; widen LayoutParams.x_range/y_range "
        "or lower clearance"
    )


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def apply_layout(model: mujoco.MjModel, data: mujoco.MjData, ids: SceneIds, layout: Layout) -> None:
    """Reset `data` to the layout: arm at `home`, gripper open, switch off, objects resting on the counter.

    Fixtures are moved through `model.body_pos` (they have no joints); this is part of the layout, done at
    reset only, never during an episode.
    """
    mujoco.mj_resetData(model, data)
    z = COUNTER_TOP_Z
    model.body_pos[ids.stove_body] = (*layout.stove, z)
    model.body_pos[ids.switch_body] = (*layout.switch, z)
    home = arm_home_qpos(model)
    data.qpos[ids.arm_qpos] = home[:7]
    data.qpos[ids.finger_qpos] = home[7:]
    data.ctrl[ids.arm_actuators] = home[:7]
    data.ctrl[ids.gripper_actuator] = home[7]
    lo = model.jnt_range[ids.switch_joint][0]
    data.qpos[ids.switch_qpos] = lo  # off: resting on its lower limit
    for name, qadr, yaw in (
        ("pot", ids.pot_qpos, layout.pot_yaw),
        ("butter", ids.butter_qpos, layout.butter_yaw),
        ("meatball", ids.meatball_qpos, 0.0),
    ):
        data.qpos[qadr : qadr + 3] = (*getattr(layout, name), z + _REST_Z[name] + 1e-4)
        data.qpos[qadr + 3 : qadr + 7] = _yaw_quat(yaw)
    mujoco.mj_forward(model, data)
