"""The kitchen's physics facts: what the simulation measures for the cooking, and the melted butter's
model surgery. Imports neither the cooking rules nor the task (DESIGN's order: physics facts, then
cooking, then task; `sim.KitchenSim` composes them).

Facts (all measured in the current `MjData`, from its last kinematics and collision pass):

- switch past its on / off angle: from the hinge angle;
- pot on the burner: the pot's bottom touches the burner geom, the pot is upright (tilt at most
  `POT_MAX_TILT`) and its centre is over the burner disc;
- butter / meatball in the pot: the object's centre lies inside the pot's wall cylinder and within its
  height band (floor top to rim), in the pot frame, touching the bottom or not; melted butter, welded to
  the pot, is in it.

`melt_into_puddle`: the melted butter's geom becomes a thin puddle on the pot's floor under the
butter's centre (model `geom_type/size/pos/quat/rbound/sameframe`), stops colliding
(`geom_contype/conaffinity` 0), and the inactive weld equality `WELD_NAME` (assets/kitchen/arena.xml)
is switched on with the current relative pose, so it follows the pot. The body itself is not moved.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import mujoco
import numpy as np

from .errors import ConfigError
from .facts import Facts, SwitchAngles
from .scene import Scene, SceneIds, resolve

POT_MAX_TILT = 0.26
"""Largest tilt of the pot's axis from the vertical at which it counts as resting on the burner [rad] (15 deg)."""
PUDDLE_RADIUS = 0.032
"""Radius of the melted-butter puddle [m]."""
PUDDLE_HALF_HEIGHT = 0.002
"""Half thickness of the melted-butter puddle [m]."""
WELD_NAME = "butter_melted"
"""The inactive weld equality (butter -> pot) that holds the melted butter in the pot."""


def _facts_table() -> dict[int, Facts]:
    """Every valid Facts by its 5-bit code, built once: measuring must not allocate per step."""
    table = {}
    for code in range(32):
        bits = [bool(code >> i & 1) for i in range(5)]
        if not (bits[0] and bits[1]):
            table[code] = Facts(*bits)
    return table


_FACTS = _facts_table()


def _in_pot(q: list[float], p: list[float], rot: list[float], r_in2: float, z_lo: float, z_hi: float) -> bool:
    """Whether point `q` lies inside the pot (at `p`, row-major rotation `rot`): walls and height band."""
    dx, dy, dz = q[0] - p[0], q[1] - p[1], q[2] - p[2]
    x = rot[0] * dx + rot[3] * dy + rot[6] * dz  # rot.T @ (q - p): scalar maths beats NumPy at this size
    y = rot[1] * dx + rot[4] * dy + rot[7] * dz
    z = rot[2] * dx + rot[5] * dy + rot[8] * dz
    return x * x + y * y < r_in2 and z_lo <= z <= z_hi


@dataclass(frozen=True)
class PotGeometry:
    """The pot's inside and the burner, read once from the model; lengths in the pot frame [m].

    inner_radius: radius of the cylinder inside the walls
    floor_z: height of the top of the pot's bottom above the pot frame's origin
    rim_z: height of the top of the walls above the pot frame's origin
    burner_radius: radius of the burner disc
    min_up: cosine of `POT_MAX_TILT`: the smallest z component of the pot's axis that counts as upright
    """

    inner_radius: float
    floor_z: float
    rim_z: float
    burner_radius: float
    min_up: float

    @classmethod
    def from_model(cls, model: mujoco.MjModel, scene: Scene) -> PotGeometry:
        ids = scene.ids
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        p, rot = data.xpos[ids.pot_body], data.xmat[ids.pot_body].reshape(3, 3)

        def local(g: int) -> tuple[np.ndarray, np.ndarray]:  # geom centre (3,), axes (3, 3) in the pot frame
            return rot.T @ (data.geom_xpos[g] - p), rot.T @ data.geom_xmat[g].reshape(3, 3)

        inner, rim = math.inf, -math.inf
        for g in ids.pot_wall_geoms:
            c, axes = local(g)
            size = model.geom_size[g]
            radial = np.array([c[0], c[1], 0.0]) / math.hypot(c[0], c[1])
            # Box support function: the wall's half extent along the radial direction and along z.
            inner = min(inner, math.hypot(c[0], c[1]) - float(np.abs(radial @ axes) @ size))
            rim = max(rim, c[2] + float(np.abs(axes[2]) @ size))
        c, _ = local(ids.pot_bottom_geom)
        floor = c[2] + float(model.geom_size[ids.pot_bottom_geom][1])  # cylinder: (radius, half height)
        return cls(
            inner_radius=float(inner),
            floor_z=float(floor),
            rim_z=float(rim),
            burner_radius=float(model.geom_size[ids.burner_geom][0]),
            min_up=math.cos(POT_MAX_TILT),
        )


def _quat_conj_mul(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """q1^-1 * q2 (wxyz): the rotation of frame 2 in frame 1."""
    inv, out = np.empty(4), np.empty(4)
    mujoco.mju_negQuat(inv, q1)
    mujoco.mju_mulQuat(out, inv, q2)
    return out


@dataclass
class Views:
    """Persistent NumPy views into one MjData (they stay valid for its lifetime)."""

    data: mujoco.MjData
    qpos: np.ndarray = field(init=False)
    xpos: np.ndarray = field(init=False)
    xmat: np.ndarray = field(init=False)
    site_xpos: np.ndarray = field(init=False)
    eq_active: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        d = self.data
        self.qpos, self.xpos, self.xmat = d.qpos, d.xpos, d.xmat
        self.site_xpos, self.eq_active = d.site_xpos, d.eq_active


class FactConstants(NamedTuple):
    """What `FactMeter.measure` reads per call, resolved once (unpacked as a tuple: no lookups)."""

    switch_qpos: int  # qpos address of the switch hinge
    pot_body: int
    weld: int  # the melted butter's weld equality
    on_angle: float  # switch hinge angle at or above which it is past on [rad]
    off_angle: float  # ... at or below which it is past off [rad]
    min_up: float  # cos(POT_MAX_TILT): the least z component of an upright pot's axis
    burner_r2: float  # squared burner radius [m^2]
    inner_r2: float  # squared inner radius of the pot's walls [m^2]
    floor_z: float  # pot floor top in the pot frame [m]
    rim_z: float  # pot rim in the pot frame [m]


@dataclass(frozen=True)
class Weld:
    """The melted butter's weld equality (butter -> pot), resolved and checked once."""

    id: int
    butter_body: int
    pot_body: int

    @classmethod
    def from_model(cls, model: mujoco.MjModel, ids: SceneIds) -> Weld:
        w = resolve(model, "equality", WELD_NAME)
        weld = cls(w, int(model.eq_obj1id[w]), int(model.eq_obj2id[w]))
        if weld.butter_body != int(model.geom_bodyid[ids.butter_geom]):
            raise ConfigError(
                f"equality {WELD_NAME!r} must weld the butter geom's body (body1) to the pot (body2); "
                "check assets/kitchen/arena.xml"
            )
        return weld


class FactMeter:
    """Measures the `Facts` of one model (plain data: ids and numbers, no views, so it copies and
    pickles with the simulation that owns it)."""

    def __init__(self, ids: SceneIds, geometry: PotGeometry, weld: Weld, angles: SwitchAngles):
        g = geometry
        self.consts = FactConstants(
            ids.switch_qpos,
            ids.pot_body,
            weld.id,
            angles.switch_on_angle,
            angles.switch_off_angle,
            g.min_up,
            g.burner_radius**2,
            g.inner_radius**2,
            g.floor_z,
            g.rim_z,
        )
        self.contact_pairs = ([ids.pot_bottom_geom, ids.burner_geom], [ids.burner_geom, ids.pot_bottom_geom])
        bodies = (ids.pot_body, ids.butter_body, ids.meatball_body)
        self.obj_slice = slice(min(bodies), max(bodies) + 1)
        self.obj_rows = tuple(b - min(bodies) for b in bodies)
        self.site_rows = (ids.pot_center_site, ids.burner_site)

    def measure(self, v: Views) -> Facts:
        """The facts at the state of `v.data`, from its last kinematics and collision pass."""
        sw, pot, weld, on_angle, off_angle, min_up, burner_r2, r_in2, z_lo, z_hi = self.consts
        angle = float(v.qpos[sw])
        rows = v.xpos[self.obj_slice].tolist()  # a basic slice: cheaper than picking rows
        p, b, mb = rows[self.obj_rows[0]], rows[self.obj_rows[1]], rows[self.obj_rows[2]]
        rot = v.xmat[pot].tolist()  # row-major 3x3

        on_burner = False
        if rot[8] >= min_up:  # upright
            c, s = v.site_xpos[self.site_rows[0]].tolist(), v.site_xpos[self.site_rows[1]].tolist()
            if (c[0] - s[0]) ** 2 + (c[1] - s[1]) ** 2 <= burner_r2:
                contacts = v.data.contact.geom.tolist()
                pair, rev = self.contact_pairs
                on_burner = pair in contacts or rev in contacts

        butter = bool(v.eq_active[weld]) or _in_pot(b, p, rot, r_in2, z_lo, z_hi)
        meatball = _in_pot(mb, p, rot, r_in2, z_lo, z_hi)
        code = (angle >= on_angle) | (angle <= off_angle) << 1 | on_burner << 2 | butter << 3 | meatball << 4
        return _FACTS[code]


def melt_into_puddle(
    model: mujoco.MjModel, data: mujoco.MjData, ids: SceneIds, g: PotGeometry, weld: Weld
) -> None:
    """Reshape the butter geom into a puddle on the pot floor, stop its collisions, weld it to the pot."""
    m, d = model, data
    geom, bb, pb = ids.butter_geom, weld.butter_body, weld.pot_body
    p_b, q_b, r_b = d.xpos[bb].copy(), d.xquat[bb].copy(), d.xmat[bb].reshape(3, 3).copy()
    pot = ids.pot_body
    p_p, q_p, r_p = d.xpos[pot].copy(), d.xquat[pot].copy(), d.xmat[pot].reshape(3, 3).copy()

    c = r_p.T @ (p_b - p_p)  # butter centre in the pot frame
    r = math.hypot(c[0], c[1])
    r_max = max(g.inner_radius - PUDDLE_RADIUS - 0.002, 0.0)
    if r > r_max:
        c[:2] *= r_max / r
    c[2] = g.floor_z + PUDDLE_HALF_HEIGHT + 0.0005  # just above the floor: no z-fighting
    centre = p_p + r_p @ c
    m.geom_type[geom] = int(mujoco.mjtGeom.mjGEOM_ELLIPSOID)
    m.geom_size[geom] = (PUDDLE_RADIUS, 0.85 * PUDDLE_RADIUS, PUDDLE_HALF_HEIGHT)
    m.geom_rbound[geom] = PUDDLE_RADIUS
    m.geom_pos[geom] = r_b.T @ (centre - p_b)
    m.geom_quat[geom] = _quat_conj_mul(q_b, q_p)  # lies flat on the pot floor
    # Kinematics would otherwise keep placing the geom at the body frame, ignoring the offset.
    m.geom_sameframe[geom] = int(mujoco.mjtSameFrame.mjSAMEFRAME_NONE)
    m.geom_contype[geom] = 0
    m.geom_conaffinity[geom] = 0

    # Weld data: anchor (3), pose of body2 (pot) in body1 (butter): position (3), quaternion (4).
    pw, qw = d.xpos[pb], d.xquat[pb]
    m.eq_data[weld.id, 0:3] = 0.0
    m.eq_data[weld.id, 3:6] = r_b.T @ (pw - p_b)
    m.eq_data[weld.id, 6:10] = _quat_conj_mul(q_b, qw)
    d.eq_active[weld.id] = 1


__all__ = [
    "POT_MAX_TILT",
    "PUDDLE_HALF_HEIGHT",
    "PUDDLE_RADIUS",
    "WELD_NAME",
    "FactConstants",
    "FactMeter",
    "PotGeometry",
    "Views",
    "Weld",
    "melt_into_puddle",
]
