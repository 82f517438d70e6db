"""Contact queries on a simulation's `MjData`: which geoms touch, and whether the pads hold an object."""

from __future__ import annotations

from collections.abc import Iterable

import mujoco
import numpy as np


class GeomSet:
    """A set of geoms as a lookup table, for fast contact queries."""

    def __init__(self, model: mujoco.MjModel, geoms: Iterable[int]):
        self.ids = tuple(sorted({int(g) for g in geoms}))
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
    g1, g2 = pairs[:, 0], pairs[:, 1]
    return bool(((a.mask[g1] & b.mask[g2]) | (a.mask[g2] & b.mask[g1])).any())


def _other_hits(pairs: np.ndarray, a: GeomSet, exclude: GeomSet) -> tuple[np.ndarray, np.ndarray]:
    """Per contact: (geom 1 is in `a` and geom 2 outside `a` and `exclude`, the same the other way)."""
    g1, g2 = pairs[:, 0], pairs[:, 1]
    other1 = ~a.mask[g1] & ~exclude.mask[g1]
    other2 = ~a.mask[g2] & ~exclude.mask[g2]
    return a.mask[g1] & other2, a.mask[g2] & other1


def touching_other(pairs: np.ndarray, a: GeomSet, exclude: GeomSet) -> bool:
    """Whether any geom of `a` touches a geom outside `a` and outside `exclude`."""
    first, second = _other_hits(pairs, a, exclude)
    return bool((first | second).any())


def others_touched(pairs: np.ndarray, a: GeomSet, exclude: GeomSet) -> list[int]:
    """The geoms outside `a` and `exclude` that a geom of `a` touches (sorted ids)."""
    first, second = _other_hits(pairs, a, exclude)
    hits = np.concatenate([pairs[first, 1], pairs[second, 0]])
    return sorted({int(g) for g in hits})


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
