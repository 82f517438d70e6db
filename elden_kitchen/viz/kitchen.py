"""The kitchen's series and state timelines in a rerun recording (what `elden-kitchen record` shows).

Series: melt, cook and heat in [0, 1]; timelines: the stove (off/on), the butter (solid/melting/
melted) and the meatball (raw/cooked/overcooked), in the colours the scene draws them in
(`elden_kitchen.appearance`); labels over the objects in the 3D view.

    recorder = SceneRecorder(env.unwrapped.model, stream)
    declare_kitchen(recorder)
    ... each control step: log_kitchen(recorder, env.unwrapped.sim.cooking_state)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..appearance import (
    BURNER_COLD,
    BURNER_HOT,
    BUTTER_MELTED,
    BUTTER_SOLID,
    MEATBALL_CHARRED,
    MEATBALL_COOKED,
    MEATBALL_RAW,
    butter_rgba,
)
from ..cooking import KitchenState

if TYPE_CHECKING:
    from .recording import SceneRecorder

# Series colours, RGBA in [0, 1]: far apart in hue from each other and from recording.py's reward
# (white) and normalized stage (blue).
SERIES: dict[str, tuple[float, float, float, float]] = {
    "heat": (1.0, 0.35, 0.1, 1.0),  # orange-red
    "melt": (1.0, 0.85, 0.25, 1.0),  # butter yellow
    "cook": (0.8, 0.45, 1.0, 1.0),  # violet
}


def _opaque(rgba: tuple[float, ...] | np.ndarray) -> tuple[float, float, float, float]:
    r, g, b, _ = (float(x) for x in rgba)
    return (r, g, b, 1.0)  # a timeline's band is drawn opaque, whatever the geom's alpha


STATES: dict[str, tuple[tuple[str, ...], tuple[tuple[float, float, float, float], ...]]] = {
    "stove": (("off", "on"), (_opaque(BURNER_COLD), _opaque(BURNER_HOT))),
    "butter": (
        ("solid", "melting", "melted"),
        (_opaque(BUTTER_SOLID), _opaque(butter_rgba(0.5)), _opaque(BUTTER_MELTED)),
    ),
    "meatball": (
        ("raw", "cooked", "overcooked"),
        (_opaque(MEATBALL_RAW), _opaque(MEATBALL_COOKED), _opaque(MEATBALL_CHARRED)),
    ),
}
"""Each timeline's values and their colours: the scene's own (`elden_kitchen.appearance`)."""

LABELS: dict[str, tuple[str, float]] = {
    "butter": ("butter/butter", 0.04),
    "meatball": ("meatball/meatball", 0.045),
    "pot": ("pot/pot", 0.12),
    "stove": ("stove/stove", 0.07),
    "switch": ("switch/switch", 0.07),
}
"""Objects named in the 3D view: (the body carrying their geoms, label height above it [m])."""


def declare_kitchen(recorder: SceneRecorder) -> None:
    """Declare the kitchen's timelines and series and label its objects."""
    for name, (values, colors) in STATES.items():
        recorder.declare_state(name, values, colors)
    for name, color in SERIES.items():
        recorder.declare_series(name, color)
    for text, (body, height) in LABELS.items():
        recorder.label_body(body, text, (0.0, 0.0, height))


def log_kitchen(recorder: SceneRecorder, st: KitchenState) -> None:
    """Log one control step of the cooking state: the three series and the three timelines."""
    recorder.log_scalars({"melt": st.butter_melt, "cook": st.meatball_cook, "heat": st.heat})
    recorder.log_state("stove", "on" if st.stove_on else "off")
    recorder.log_state(
        "butter", "melted" if st.butter_melted else ("melting" if st.butter_melt > 0 else "solid")
    )
    recorder.log_state("meatball", ("raw", "cooked", "overcooked")[int(st.meatball_status)])


__all__ = ["LABELS", "SERIES", "STATES", "declare_kitchen", "log_kitchen"]
