"""The visible cooking state: colours of the burner, the butter and the meatball (pure, no mujoco).

Colours are RGBA in [0, 1], float32 like MuJoCo's `geom_rgba`; emission is a material's scalar
`mat_emission` [1]. The physics side writes them into the model; the renderer and rerun show them.
"""

from __future__ import annotations

import numpy as np

from .cooking import MeatballStatus

BURNER_COLD = (0.16, 0.16, 0.17, 1.0)
BURNER_HOT = (1.0, 0.22, 0.04, 1.0)
BURNER_MAX_EMISSION = 0.9
BUTTER_SOLID = (0.98, 0.88, 0.42, 1.0)
# A melted puddle is still drawn, translucent, so a frame shows that it stayed in the pot.
BUTTER_MELTED = (0.95, 0.72, 0.22, 0.45)
MEATBALL_RAW = (0.88, 0.48, 0.52, 1.0)
MEATBALL_COOKED = (0.45, 0.26, 0.12, 1.0)
MEATBALL_CHARRED = (0.07, 0.05, 0.04, 1.0)


def _lerp(a: tuple[float, ...], b: tuple[float, ...], t: float) -> np.ndarray:
    t = min(max(float(t), 0.0), 1.0)
    return ((1.0 - t) * np.asarray(a, np.float64) + t * np.asarray(b, np.float64)).astype(np.float32)


def burner_rgba(heat: float) -> np.ndarray:
    """(4,) burner colour: dark when cold, orange-red at full heat [1]."""
    return _lerp(BURNER_COLD, BURNER_HOT, heat)


def burner_emission(heat: float) -> float:
    """Burner material emission [1]: proportional to the heat, 0 when cold."""
    return BURNER_MAX_EMISSION * min(max(float(heat), 0.0), 1.0)


def butter_rgba(melt: float) -> np.ndarray:
    """(4,) butter colour: opaque pale yellow when solid, fading to a translucent golden puddle."""
    return _lerp(BUTTER_SOLID, BUTTER_MELTED, melt)


def meatball_rgba(cook: float, status: MeatballStatus | int) -> np.ndarray:
    """(4,) meatball colour: raw pink browning with cook progress [1]; charred when overcooked."""
    if MeatballStatus(status) == MeatballStatus.OVERCOOKED:
        return np.asarray(MEATBALL_CHARRED, np.float32)
    return _lerp(MEATBALL_RAW, MEATBALL_COOKED, cook)
