"""Thawing-v0: open the fridge, take the frozen fish out, thaw it in the sink (ELDEN appendix C)."""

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
class ThawingConfig(GridConfig):
    """size: side of the grid [cells]
    thaw_steps: steps the fish must spend in the sink to thaw [steps]; fish.thaw has thaw_steps + 1 classes
    """

    thaw_steps: int = 3

    MIN_SIZE = 4

    def __post_init__(self) -> None:
        super().__post_init__()
        self._check_int("thaw_steps", 1, 19, "steps")


class ThawingEnv(GridWorldEnv):
    """Thawing-v0: a fridge, a frozen fish inside it and a sink on a 10×10 grid.

    The task (ELDEN appendix C): (1) open the fridge, (2) take the fish out, (3) put it in the sink and
    let it thaw. Sparse reward 1 when the fish is thawed; the episode then terminates.

    ## Rules
    - Skills act on what the agent faces (the cell in front of it). `move_to_X` puts the agent on the
      side of X nearest to it (ties: west, east, north, south side) facing X, carrying the fish if held;
      it reads X's position (and the agent's own). Moving to the fish while holding it does nothing.
    - The fish is always in the fridge, in the sink or in the agent's hands (then it shares the agent's
      position). `pick_up_fish` works when the agent faces the fish and, if it is in the fridge, the door
      is open: fish ← agent, action (+ fridge when taken from the fridge). `drop_fish` puts the held fish
      into the faced fridge (door open) or sink: fish ← agent, that receptacle, action.
    - `open_fridge` / `close_fridge` work when facing the fridge: fridge ← agent, action.
    - Every step, after the skill: a fish in the sink thaws by one level (`thaw` += 1 up to thaw_steps):
      fish ← sink. It never thaws in the fridge or in the agent's hands, and never refreezes.
    - A skill whose conditions fail changes nothing (its only edges are the world's own rules').

    ## Action space: Discrete(7)
    | index | skill | works when |
    |---|---|---|
    | 0 | move_to_fridge | always |
    | 1 | move_to_fish | the fish is not held |
    | 2 | move_to_sink | always |
    | 3 | pick_up_fish | facing the fish, not held; the fridge open if it is inside |
    | 4 | drop_fish | holding it, facing the sink or the open fridge |
    | 5 | open_fridge | facing the fridge, door closed |
    | 6 | close_fridge | facing the fridge, door open |

    ## Observation: Dict of float32 Box, categorical class indices
    | factor | variables (classes) |
    |---|---|
    | agent | x (size), y (size), dir (4: east, south, west, north) |
    | fridge | x (size), y (size), open (2) |
    | fish | x (size), y (size), thaw (thaw_steps + 1; 0 frozen, thaw_steps thawed) |
    | sink | x (size), y (size) |

    ## Stages (latched in order): fridge_open, fish_out (of the fridge), fish_thawed (= success)
    ## Starting state
    Fridge and sink at random cells at least 2 apart (Manhattan), door closed, the fish frozen inside;
    the agent on a random free cell facing a random direction.
    ## Episode end
    Terminated on success; truncated after 20 steps (ELDEN Table 2) by the registration's TimeLimit.
    ## Arguments
    size (10), thaw_steps (3), render_mode (None or "rgb_array").
    ## Version history
    - v0: initial version.
    """

    ENV_ID = "elden_kitchen/Thawing-v0"
    CONFIG = ThawingConfig
    ACTIONS = (
        "move_to_fridge",
        "move_to_fish",
        "move_to_sink",
        "pick_up_fish",
        "drop_fish",
        "open_fridge",
        "close_fridge",
    )
    STATICS = ("fridge", "sink")
    ITEMS = ("fish",)
    RECEPTACLES = ("fridge", "sink")

    config: ThawingConfig

    def _factor_table(self) -> FactorTable:
        n = self.size
        return (
            ("agent", (("x", n), ("y", n), ("dir", 4))),
            ("fridge", (("x", n), ("y", n), ("open", 2))),
            ("fish", (("x", n), ("y", n), ("thaw", self.config.thaw_steps + 1))),
            ("sink", (("x", n), ("y", n))),
        )

    def _initial_state(self, rng: np.random.Generator) -> dict[str, int]:
        cells: dict[str, tuple[int, int]] = {}
        self._sample_cells(rng, self.STATICS, lambda x, y: True, cells)
        (fx, fy), (sx, sy) = cells["fridge"], cells["sink"]
        return {
            "fridge.x": fx, "fridge.y": fy, "fridge.open": 0,
            "fish.x": fx, "fish.y": fy, "fish.thaw": 0,
            "sink.x": sx, "sink.y": sy,
            **self._place_agent(rng, cells, lambda x, y: True),
        }  # fmt: skip

    def _apply(self, t: Transition, action: str) -> None:
        if action.startswith("move_to_"):
            target = action.removeprefix("move_to_")
            if not (target == "fish" and t.holds("fish")):
                self._move(t, target)
        elif action == "pick_up_fish":
            if t.holds("fish") or not t.faces("fish"):
                return
            reads: tuple[str, ...] = AGENT + pos("fish")
            if t.pos("fish") == t.pos("fridge"):
                if not t["fridge.open"]:
                    return
                reads += (*pos("fridge"), "fridge.open")
            self._take(t, "fish", reads)
        elif action == "drop_fish":
            if not t.holds("fish"):
                return
            into = self._entity_at(t, t.faced_cell(), self.RECEPTACLES)
            if into is None or (into == "fridge" and not t["fridge.open"]):
                return
            self._put(t, "fish", into, AGENT + pos("fish") + (("fridge.open",) if into == "fridge" else ()))
        elif action in ("open_fridge", "close_fridge") and t.faces("fridge"):
            t.set("fridge.open", int(action == "open_fridge"), AGENT + pos("fridge"), by_action=True)

    def _passive(self, t: Transition) -> None:
        if t.pos("fish") == t.pos("sink") and t["fish.thaw"] < self.config.thaw_steps:
            t.set("fish.thaw", t["fish.thaw"] + 1, pos("fish") + pos("sink"), by_action=False)

    def _stage_list(self) -> Sequence[Stage]:
        thawed = self.config.thaw_steps
        return (
            Stage("fridge_open", lambda s: s["fridge.open"] == 1),
            Stage("fish_out", lambda s: s.pos("fish") != s.pos("fridge"), ("fridge_open",)),
            Stage("fish_thawed", lambda s: s["fish.thaw"] == thawed, ("fish_out",)),
        )

    def _draw(self, canvas: Canvas, s: StateView) -> None:
        canvas.fill(*s.pos("fridge"), (235, 240, 245) if s["fridge.open"] else (150, 160, 175))
        canvas.fill(*s.pos("sink"), (120, 190, 220))
        frac = s["fish.thaw"] / self.config.thaw_steps
        canvas.item(*s.pos("fish"), (int(70 + 180 * frac), int(110 + 20 * frac), int(230 - 130 * frac)), 3)
        canvas.agent(*s.pos("agent"), s["agent.dir"])

    def make_scripted_policy(self) -> ThawingScriptedPolicy:
        return ThawingScriptedPolicy(self)


class ThawingScriptedPolicy(GridScriptedPolicy):
    """Open the fridge, take the fish, drop it in the sink, wait there until it thaws."""

    def __init__(self, env: ThawingEnv):
        super().__init__(env.factor_spec, env.action_names)

    def decide(self, s: StateView) -> str:
        if s.pos("fish") == s.pos("sink"):
            return "move_to_sink"  # already there: a no-op while the fish thaws
        if s.holds("fish"):
            return self.go(s, "sink", "drop_fish")
        if s.pos("fish") == s.pos("fridge") and not s["fridge.open"]:
            return self.go(s, "fridge", "open_fridge")
        return self.go(s, "fish", "pick_up_fish")
