"""Contact queries on a simulation's `MjData`: which geoms touch, and whether the pads hold an object.

The queries run every control step on a dozen contacts: they loop over the pairs as Python ints and
test set membership, which costs less than NumPy's per-call overhead at that size.
"""

from __future__ import annotations

from collections.abc import Iterable

import mujoco
import numpy as np


class GeomSet:
    """A set of geoms as a lookup table, for fast contact queries."""

    def __init__(self, model: mujoco.MjModel, geoms: Iterable[int]):
        self.ids = tuple(sorted({int(g) for g in geoms}))
        self.members = frozenset(self.ids)
        self.mask = np.zeros(model.ngeom, dtype=bool)
        self.mask[list(self.ids)] = True

    def __len__(self) -> int:
        return len(self.ids)


def contact_pairs(data: mujoco.MjData) -> np.ndarray:
    """(ncon, 2) geom ids of the active contacts (penetrating or within margin)."""
    n = data.ncon
    if n == 0:
        return np.zeros((0, 2), dtype=int)
    pairs = data.contact.geom[:n]
    return pairs[data.contact.dist[:n] <= 0.0]


def touching(pairs: np.ndarray, a: GeomSet, b: GeomSet) -> bool:
    """Whether any geom of `a` touches any geom of `b`."""
    ia, ib = a.members, b.members
    for g1, g2 in pairs.tolist():
        if (g1 in ia and g2 in ib) or (g2 in ia and g1 in ib):
            return True
    return False


def touched_by(pairs: np.ndarray, a: GeomSet) -> set[int]:
    """The geoms that a geom of `a` touches (geoms of `a` included, where two of them touch)."""
    ia = a.members
    out = set()
    for g1, g2 in pairs.tolist():
        if g1 in ia:
            out.add(g2)
        if g2 in ia:
            out.add(g1)
    return out


def others_touched(pairs: np.ndarray, a: GeomSet, exclude: GeomSet) -> list[int]:
    """The geoms outside `a` and `exclude` that a geom of `a` touches (sorted ids)."""
    ia, ex = a.members, exclude.members
    hits = set()
    for g1, g2 in pairs.tolist():
        if g1 in ia and g2 not in ia and g2 not in ex:
            hits.add(g2)
        if g2 in ia and g1 not in ia and g1 not in ex:
            hits.add(g1)
    return sorted(hits)


def touching_other(pairs: np.ndarray, a: GeomSet, exclude: GeomSet) -> bool:
    """Whether any geom of `a` touches a geom outside `a` and outside `exclude`."""
    return bool(others_touched(pairs, a, exclude))


def pads_touching(pairs: np.ndarray, pads: tuple[GeomSet, GeomSet], obj: GeomSet) -> tuple[bool, bool]:
    """(left pad touches `obj`, right pad touches `obj`)."""
    return touching(pairs, pads[0], obj), touching(pairs, pads[1], obj)


def lowest_point(model: mujoco.MjModel, data: mujoco.MjData, geoms: Iterable[int]) -> float:
    """Lowest world z of the geoms' bounding boxes [m]."""
    z = np.inf
    for g in geoms:
        center, half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
        R = data.geom_xmat[g].reshape(3, 3)
        zc = data.geom_xpos[g, 2] + R[2] @ center
        z = min(z, zc - np.abs(R[2]) @ half)
    return float(z)
