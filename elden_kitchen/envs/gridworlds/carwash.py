"""CarWash-v0: soak a rag in the sink, clean the car, then wash the rag with soap in the bucket (appendix C)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .base import (
    AGENT,
    FactorTable,
    GridConfig,
    GridScriptedPolicy,
    GridWorldEnv,
    Stage,
    StateView,
    Transition,
    pos,
)
from .render import Canvas


@dataclass(frozen=True)
class CarWashConfig(GridConfig):
    """size: side of the grid [cells]"""

    MIN_SIZE = 5


class CarWashEnv(GridWorldEnv):
    """CarWash-v0: a car, a sink, a bucket, a shelf, and a rag and a soap on the shelf, on a 10×10 grid.

    The task (ELDEN appendix C): (1) take the rag off the shelf, (2) put it in the sink, (3) toggle the
    sink on to soak it, (4) clean the car with the soaked rag, (5) take the soap off the shelf, (6) clean
    the rag (dirty from the car) with the soap in the bucket. Sparse reward 1 when the car is clean and
    the rag clean again; the episode then terminates.

    ## Rules
    - `move_to_X` puts the agent on the side of X nearest to it (ties: west, east, north, south side)
      facing X, carrying what it holds; it reads X's position. Moving to a held item does nothing.
    - The rag and the soap are each carried (sharing the agent's position) or in a receptacle: the
      shelf, the sink, the bucket or on the car. The agent can carry both. `pick_up_X` works when facing
      X: X ← agent, action. `drop_X` puts the held X into the faced receptacle: X ← agent, receptacle,
      action.
    - `toggle_sink` works when facing the sink and flips the water: sink ← agent, action.
    - Every step, after the skill, in this order:
      1. a dry rag in the sink with the water on becomes soaked: rag ← sink;
      2. a soaked rag on a dirty car cleans it and becomes dirty: car ← rag, rag ← car;
      3. a dirty rag in the bucket together with the soap becomes clean: rag ← bucket, soap.
      A dry rag never cleans the car; a rag is never soaked outside the sink or with the water off;
      without the soap, or outside the bucket, the rag stays dirty. Soaked stays soaked.
    - A skill whose conditions fail changes nothing.

    ## Action space: Discrete(11)
    | index | skill | works when |
    |---|---|---|
    | 0–5 | move_to_car, move_to_sink, move_to_bucket, move_to_shelf, move_to_rag, move_to_soap | target not held |
    | 6 | pick_up_rag | facing the rag |
    | 7 | drop_rag | holding it, facing a receptacle |
    | 8 | toggle_sink | facing the sink |
    | 9 | pick_up_soap | facing the soap |
    | 10 | drop_soap | holding it, facing a receptacle |

    ## Observation: Dict of float32 Box, categorical class indices
    | factor | variables (classes) |
    |---|---|
    | agent | x (size), y (size), dir (4: east, south, west, north) |
    | car | x, y (size), clean (2) |
    | sink | x, y (size), on (2) |
    | bucket | x, y (size) |
    | shelf | x, y (size) |
    | rag | x, y (size), soaked (2), clean (2) |
    | soap | x, y (size) |

    ## Stages (latched in order)
    rag_off_shelf, rag_in_sink, rag_soaked, car_clean, soap_off_shelf, rag_washed (= success).
    ## Starting state
    Car, sink, bucket and shelf at random cells pairwise >= 2 apart (Manhattan); the rag (dry, clean) and
    the soap on the shelf; the car dirty; the water off; the agent on a random free cell and direction.
    ## Episode end
    Terminated on success; truncated after 100 steps (ELDEN Table 2) by the registration's TimeLimit.
    ## Arguments
    size (10), render_mode (None or "rgb_array").
    ## Version history
    - v0: initial version.
    """

    ENV_ID = "elden_kitchen/CarWash-v0"
    CONFIG = CarWashConfig
    ACTIONS = (
        "move_to_car",
        "move_to_sink",
        "move_to_bucket",
        "move_to_shelf",
        "move_to_rag",
        "move_to_soap",
        "pick_up_rag",
        "drop_rag",
        "toggle_sink",
        "pick_up_soap",
        "drop_soap",
    )
    STATICS = ("car", "sink", "bucket", "shelf")
    ITEMS = ("rag", "soap")
    RECEPTACLES = ("shelf", "sink", "bucket", "car")

    def _factor_table(self) -> FactorTable:
        n = self.size
        xy = (("x", n), ("y", n))
        return (
            ("agent", (*xy, ("dir", 4))),
            ("car", (*xy, ("clean", 2))),
            ("sink", (*xy, ("on", 2))),
            ("bucket", xy),
            ("shelf", xy),
            ("rag", (*xy, ("soaked", 2), ("clean", 2))),
            ("soap", xy),
        )

    def _initial_state(self, rng: np.random.Generator) -> dict[str, int]:
        cells: dict[str, tuple[int, int]] = {}
        self._sample_cells(rng, self.STATICS, lambda x, y: True, cells)
        state = {f"{e}.{k}": c for e in self.STATICS for k, c in zip("xy", cells[e])}
        for item in self.ITEMS:
            state[f"{item}.x"], state[f"{item}.y"] = cells["shelf"]
        state |= {"car.clean": 0, "sink.on": 0, "rag.soaked": 0, "rag.clean": 1}
        return state | self._place_agent(rng, cells, lambda x, y: True)

    def _apply(self, t: Transition, action: str) -> None:
        if action.startswith("move_to_"):
            target = action.removeprefix("move_to_")
            if not (target in self.ITEMS and t.holds(target)):
                self._move(t, target)
        elif action.startswith("pick_up_"):
            item = action.removeprefix("pick_up_")
            if not t.holds(item) and t.faces(item):
                self._take(t, item, AGENT + pos(item))
        elif action.startswith("drop_"):
            item = action.removeprefix("drop_")
            into = self._entity_at(t, t.faced_cell(), self.RECEPTACLES) if t.holds(item) else None
            if into is not None:
                self._put(t, item, into, AGENT + pos(item))
        elif action == "toggle_sink" and t.faces("sink"):
            t.set("sink.on", 1 - t["sink.on"], AGENT + pos("sink"), by_action=True)

    def _passive(self, t: Transition) -> None:
        rag = t.pos("rag")
        if rag == t.pos("sink") and t["sink.on"] and not t["rag.soaked"]:
            t.set("rag.soaked", 1, (*pos("rag"), *pos("sink"), "sink.on"), by_action=False)
        if rag == t.pos("car") and t["rag.soaked"] and not t["car.clean"]:
            reads = (*pos("rag"), "rag.soaked", *pos("car"), "car.clean")
            t.set("car.clean", 1, reads, by_action=False)
            t.set("rag.clean", 0, reads, by_action=False)
        if rag == t.pos("bucket") == t.pos("soap") and not t["rag.clean"]:
            t.set("rag.clean", 1, (*pos("rag"), *pos("bucket"), *pos("soap")), by_action=False)

    def _stage_list(self) -> Sequence[Stage]:
        return (
            Stage("rag_off_shelf", lambda s: s.pos("rag") != s.pos("shelf")),
            Stage("rag_in_sink", lambda s: s.pos("rag") == s.pos("sink"), ("rag_off_shelf",)),
            Stage("rag_soaked", lambda s: s["rag.soaked"] == 1, ("rag_in_sink",)),
            Stage("car_clean", lambda s: s["car.clean"] == 1, ("rag_soaked",)),
            Stage("soap_off_shelf", lambda s: s.pos("soap") != s.pos("shelf"), ("car_clean",)),
            Stage("rag_washed", lambda s: s["car.clean"] == 1 == s["rag.clean"], ("soap_off_shelf",)),
        )

    def _draw(self, canvas: Canvas, s: StateView) -> None:
        canvas.fill(*s.pos("car"), (200, 60, 60) if s["car.clean"] else (130, 95, 60))
        canvas.fill(*s.pos("sink"), (120, 190, 220))
        if s["sink.on"]:
            canvas.frame(*s.pos("sink"), (30, 80, 200))
        canvas.fill(*s.pos("bucket"), (150, 150, 150))
        canvas.fill(*s.pos("shelf"), (170, 130, 80))
        canvas.item(*s.pos("rag"), (245, 245, 245) if s["rag.clean"] else (90, 80, 60), 0)
        if s["rag.soaked"]:
            canvas.item(*s.pos("rag"), (40, 90, 220), 2)
        canvas.item(*s.pos("soap"), (240, 220, 60), 1)
        canvas.agent(*s.pos("agent"), s["agent.dir"])

    def make_scripted_policy(self) -> CarWashScriptedPolicy:
        return CarWashScriptedPolicy(self)


class CarWashScriptedPolicy(GridScriptedPolicy):
    """Rag to the sink, water on, soaked rag onto the car, then rag and soap into the bucket."""

    def __init__(self, env: CarWashEnv):
        super().__init__(env.factor_spec, env.action_names)

    def decide(self, s: StateView) -> str:
        rag = s.pos("rag")
        if not s["car.clean"]:
            if s["rag.soaked"]:
                target = "car"
            elif rag == s.pos("sink"):
                return self.go(s, "sink", "toggle_sink")  # water off, else the rag would be soaked
            else:
                target = "sink"
            return self.go(s, target, "drop_rag") if s.holds("rag") else self.go(s, "rag", "pick_up_rag")
        if rag != s.pos("bucket"):
            return self.go(s, "bucket", "drop_rag") if s.holds("rag") else self.go(s, "rag", "pick_up_rag")
        return self.go(s, "bucket", "drop_soap") if s.holds("soap") else self.go(s, "soap", "pick_up_soap")
