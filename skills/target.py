"""What skills act on: a top-down tool pose, and the object the hand holds."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .contact import GeomSet


@dataclass(frozen=True)
class Pose:
    """A top-down tool pose: position (3,) [m] and heading of the tool's x axis [rad]."""

    position: np.ndarray
    yaw: float

    def __post_init__(self) -> None:
        p = np.asarray(self.position, dtype=float).reshape(3)
        object.__setattr__(self, "position", p)
        object.__setattr__(self, "yaw", float(self.yaw))


@dataclass(frozen=True)
class Held:
    """An object in the hand: its body (whose frame MOVE_TO brings to the target) and its geoms."""

    body: int
    geoms: GeomSet
    name: str = ""
