"""Time-parametrised Cartesian paths for a top-down tool: waypoints of (position, yaw).

A path is a list of legs run one after the other; the tool stops at the end of each. A leg is a
polyline whose segments each follow a minimum-jerk profile (zero velocity and acceleration at both
ends); consecutive segments overlap in time by `blend`, so the tool rounds a corner smoothly instead of
stopping at it or turning it at speed (a corner taken at speed is a jolt to the joints, and to what the
hand holds). Skills use one leg for "lift and traverse" and a separate, slower one for "lower", so the
final approach is straight down.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

# Peak speed and peak acceleration of the minimum-jerk profile over distance, for a unit duration.
_MIN_JERK_PEAK = 1.875
_MIN_JERK_ACCEL = 5.7735


def wrap_angle(a: float) -> float:
    """`a` wrapped into [-pi, pi) [rad]."""
    return float((a + np.pi) % (2 * np.pi) - np.pi)


@dataclass(frozen=True)
class Leg:
    """A polyline through `points` (k, 3) [m] with yaws (k,) [rad]; segment i runs from `starts[i]`
    for `durations[i]` [s]."""

    points: np.ndarray
    yaws: np.ndarray
    starts: np.ndarray
    durations: np.ndarray
    duration: float = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "duration", float((self.starts + self.durations).max()) if len(self.durations) else 0.0
        )
        # Plain floats for `sample`, which runs every control step.
        pts = np.asarray(self.points, dtype=float)
        segments = tuple(
            (
                float(t0),
                float(T),
                *(float(v) for v in pts[i + 1] - pts[i]),
                float(self.yaws[i + 1] - self.yaws[i]),
            )
            for i, (t0, T) in enumerate(zip(self.starts, self.durations))
        )
        object.__setattr__(self, "_segments", segments)
        object.__setattr__(self, "_origin", (*(float(v) for v in pts[0]), float(self.yaws[0])))

    @property
    def length(self) -> float:
        return float(np.linalg.norm(np.diff(self.points, axis=0), axis=1).sum())

    def sample(self, t: float) -> tuple[np.ndarray, float]:
        """(position (3,), yaw) at time t [s] from the leg's start."""
        x, y, z, yaw = self._origin  # type: ignore[attr-defined]
        for t0, T, dx, dy, dz, dyaw in self._segments:  # type: ignore[attr-defined]
            if T > 0:
                tau = (t - t0) / T
                s = (
                    0.0
                    if tau <= 0.0
                    else 1.0
                    if tau >= 1.0
                    else tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau))
                )
            else:
                s = float(t >= t0)
            x += s * dx
            y += s * dy
            z += s * dz
            yaw += s * dyaw
        return np.array((x, y, z)), yaw


def make_leg(
    points: Sequence[np.ndarray],
    yaws: Sequence[float],
    speed: float,
    yaw_speed: float,
    min_duration: float = 0.0,
    unwrap: bool = True,
    blend: float = 0.5,
    accel: float = np.inf,
) -> Leg:
    """A leg whose segments peak at `speed` [m/s], `accel` [m/s^2] and `yaw_speed` [rad/s] each; a
    segment starts when the previous one is `1 - blend` done (0: stop at every corner).

    With `unwrap` each yaw is unwrapped against the previous one, so the tool turns the short way;
    without, the yaws are taken as given (a turn of more than half a revolution is possible).
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    ys = [float(yaws[0])]
    for y in yaws[1:]:
        ys.append(ys[-1] + wrap_angle(float(y) - ys[-1]) if unwrap else float(y))
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    turn = np.abs(np.diff(ys))
    durations = np.maximum(
        _MIN_JERK_PEAK * np.maximum(seg / speed, turn / yaw_speed), np.sqrt(_MIN_JERK_ACCEL * seg / accel)
    )
    starts = np.zeros(len(durations))
    for i in range(1, len(durations)):
        starts[i] = starts[i - 1] + (1.0 - blend) * durations[i - 1]
    total = float((starts + durations).max()) if len(durations) else 0.0
    if total < min_duration:
        # Stretch (a zero-length leg is a pause of `min_duration`).
        if total > 0:
            scale = min_duration / total
            starts, durations = starts * scale, durations * scale
        else:
            durations = np.full(len(durations), min_duration)
    return Leg(pts, np.array(ys), starts, durations)


@dataclass(frozen=True)
class Path:
    """Legs run one after the other."""

    legs: tuple[Leg, ...]
    duration: float = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "duration", float(sum(leg.duration for leg in self.legs)))

    @property
    def end(self) -> tuple[np.ndarray, float]:
        last = self.legs[-1]
        return last.sample(last.duration)

    def sample(self, t: float) -> tuple[np.ndarray, float]:
        """(position, yaw) at time t [s] from the path's start; the end pose after the end."""
        for leg in self.legs:
            if t <= leg.duration:
                return leg.sample(t)
            t -= leg.duration
        return self.end
