"""Minecraft2D-v0: craft a bridge over the river and a stone pickaxe to collect the gem (appendix G)."""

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

MATERIALS = ("wood", "grass", "stone", "rope", "bridge", "stick")
TOOLS = ("wood_pickaxe", "stone_pickaxe")
# tool -> materials it consumes (one unit each)
RECIPES: dict[str, tuple[str, ...]] = {
    "rope": ("grass",),
    "bridge": ("wood", "rope"),
    "stick": ("wood",),
    "wood_pickaxe": ("wood", "stick"),
    "stone_pickaxe": ("stone", "stick"),
}
# entity -> (inventory entry it yields on `use`, tool it needs or None)
SOURCES: dict[str, tuple[str, str | None]] = {
    "tree": ("wood", None),
    "grass": ("grass", None),
    "stone": ("stone", "wood_pickaxe"),
}


@dataclass(frozen=True)
class Minecraft2DConfig(GridConfig):
    """size: side of the grid [cells]
    material_cap: most units of each material the inventory holds [units]; materials have cap + 1 classes
    """

    material_cap: int = 4

    MIN_SIZE = 8

    def __post_init__(self) -> None:
        super().__post_init__()
        self._check_int("material_cap", 1, 9, "units")


class Minecraft2DEnv(GridWorldEnv):
    """Minecraft2D-v0: a crafting table, a tree, grass, stone, a river and a gem across it, 10×10 grid.

    The task (ELDEN appendix G, after Andreas et al.): reach the gem across the river by collecting grass
    and crafting a rope, collecting wood and crafting a bridge with the rope, and building the bridge on
    the river; collect the gem with a stone pickaxe, crafted from a stick and a stone, where the stone
    needs a wood pickaxe, crafted from wood and a stick, and sticks from wood. Sparse reward 1 when the
    gem is collected; the episode then terminates.

    ## Rules
    - The river fills column `river.x`; `river.(x, y)` is the one crossing cell where a bridge can be
      built. The gem is east of the river, everything else (and the agent at the start) west of it.
    - `move_to_X` puts the agent on the side of X nearest to it (ties: west, east, north, south side)
      facing X: agent ← X, action. The river is approached from the west of its crossing cell. Moving to
      the gem needs the bridge built (agent ← gem, river, action) and the gem still there; coming back
      needs no check (the bridge stays).
    - `use` acts on the faced entity: tree → +1 wood, grass → +1 grass (inventory ← agent, tree/grass,
      action); stone → +1 stone if holding a wood pickaxe (inventory ← agent, stone, action); river
      crossing → builds the bridge if holding one and none is built (river ← agent, inventory, action;
      inventory ← agent, river, action); gem → collects it with a stone pickaxe (gem ← agent, inventory,
      action). Materials stop at material_cap.
    - `craft_T` works only when facing the crafting table and holding one unit of each ingredient, and
      the inventory has room for T: inventory ← agent, crafting_table, action. Recipes: rope ← grass;
      bridge ← wood + rope; stick ← wood; wood_pickaxe ← wood + stick; stone_pickaxe ← stone + stick.
      Pickaxes are tools: kept, never consumed, at most one of each.
    - A skill whose conditions fail changes nothing. There are no passive rules.

    ## Action space: Discrete(12)
    | index | skill |
    |---|---|
    | 0–5 | move_to_crafting_table, move_to_tree, move_to_grass, move_to_stone, move_to_river, move_to_gem |
    | 6 | use (collect, or apply what is held to the faced entity) |
    | 7–11 | craft_rope, craft_bridge, craft_stick, craft_wood_pickaxe, craft_stone_pickaxe |

    ## Observation: Dict of float32 Box, categorical class indices
    | factor | variables (classes) |
    |---|---|
    | agent | x (size), y (size), dir (4: east, south, west, north) |
    | inventory | wood, grass, stone, rope, bridge, stick (material_cap + 1 each), wood_pickaxe, stone_pickaxe (2 each) |
    | crafting_table, tree, grass, stone | x, y (size) |
    | river | x, y (size; the crossing cell), bridged (2) |
    | gem | x, y (size), collected (2) |

    ## Stages (each latched when first reached; the recipes order them)
    collect_grass, craft_rope, collect_wood, craft_bridge, build_bridge, craft_stick, craft_wood_pickaxe,
    collect_stone, craft_stone_pickaxe, collect_gem (= success).
    ## Starting state
    River column x in [size/2, size - 3], crossing row random. Crafting table, tree, grass and stone at
    random cells with x <= river.x - 2, the gem with x >= river.x + 2, all pairwise >= 2 apart
    (Manhattan). Empty inventory, no bridge; the agent on a random free cell west of the river.
    ## Episode end
    Terminated on success; truncated after 100 steps by the registration's TimeLimit (the appendix gives
    no length: 100 matches CarWash and is 3.7x the scripted solution's 27 steps).
    ## Arguments
    size (10), material_cap (4), render_mode (None or "rgb_array").
    ## Version history
    - v0: initial version.
    """

    ENV_ID = "elden_kitchen/Minecraft2D-v0"
    CONFIG = Minecraft2DConfig
    ENTITIES = ("crafting_table", "tree", "grass", "stone", "river", "gem")
    ACTIONS = (*(f"move_to_{e}" for e in ENTITIES), "use", *(f"craft_{t}" for t in RECIPES))
    STATICS = ENTITIES

    config: Minecraft2DConfig

    def _factor_table(self) -> FactorTable:
        n, cap = self.size, self.config.material_cap
        xy = (("x", n), ("y", n))
        inventory = tuple((m, cap + 1) for m in MATERIALS) + tuple((t, 2) for t in TOOLS)
        return (
            ("agent", (*xy, ("dir", 4))),
            ("inventory", inventory),
            ("crafting_table", xy),
            ("tree", xy),
            ("grass", xy),
            ("stone", xy),
            ("river", (*xy, ("bridged", 2))),
            ("gem", (*xy, ("collected", 2))),
        )

    def _initial_state(self, rng: np.random.Generator) -> dict[str, int]:
        rx = int(rng.integers(self.size // 2, self.size - 2))
        cells = {"river": (rx, int(rng.integers(self.size)))}
        self._sample_cells(rng, self.ENTITIES[:4], lambda x, y: x <= rx - 2, cells)
        self._sample_cells(rng, ("gem",), lambda x, y: x >= rx + 2, cells)
        state = {f"{e}.{k}": c for e in self.ENTITIES for k, c in zip("xy", cells[e])}
        state |= {f"inventory.{i}": 0 for i in MATERIALS + TOOLS}
        state |= {"river.bridged": 0, "gem.collected": 0}
        return state | self._place_agent(rng, cells, lambda x, y: x < rx)

    def layout_errors(self, s: StateView) -> list[str]:
        errors = super().layout_errors(s)
        rx = s["river.x"]
        errors += [f"{e} at {s.pos(e)} must have x <= river.x - 2 = {rx - 2}" for e in self.ENTITIES[:4]
                   if s[f"{e}.x"] > rx - 2]  # fmt: skip
        if s["gem.x"] < rx + 2:
            errors.append(f"gem at {s.pos('gem')} must have x >= river.x + 2 = {rx + 2}")
        if s["agent.x"] == rx or (s["agent.x"] > rx and not s["river.bridged"]):
            errors.append(f"agent at {s.pos('agent')} is in the river or across it without a bridge")
        for m in MATERIALS:
            if s[f"inventory.{m}"] > self.config.material_cap:
                errors.append(f"inventory.{m} exceeds material_cap {self.config.material_cap}")
        return errors

    def _approach_cells(self, t: StateView, target: str) -> list[tuple[int, int, int]]:
        if target == "river":
            return [(t["river.x"] - 1, t["river.y"], 0)]
        return super()._approach_cells(t, target)

    def _apply(self, t: Transition, action: str) -> None:
        if action.startswith("move_to_"):
            target = action.removeprefix("move_to_")
            if target != "gem":
                self._move(t, target)
            elif t["river.bridged"] and not t["gem.collected"]:
                self._move(t, "gem", ("river.bridged", "gem.collected"))
        elif action == "use":
            self._use(t)
        elif t.faces("crafting_table"):
            self._craft(t, action.removeprefix("craft_"))

    def _use(self, t: Transition) -> None:
        target = self._entity_at(t, t.faced_cell(), self.ENTITIES)
        if target is None:
            return
        reads: tuple[str, ...] = AGENT + pos(target)
        if target in SOURCES:
            gain, tool = SOURCES[target]
            if tool is not None:
                if not t[f"inventory.{tool}"]:
                    return
                reads += (f"inventory.{tool}",)
            if t[f"inventory.{gain}"] < self.config.material_cap:
                t.set(f"inventory.{gain}", t[f"inventory.{gain}"] + 1, reads, by_action=True)
        elif target == "river":
            if not t["river.bridged"] and t["inventory.bridge"]:
                reads += ("river.bridged", "inventory.bridge")
                t.set("river.bridged", 1, reads, by_action=True)
                t.set("inventory.bridge", t["inventory.bridge"] - 1, reads, by_action=True)
        elif target == "gem":
            if not t["gem.collected"] and t["inventory.stone_pickaxe"]:
                t.set(
                    "gem.collected", 1, (*reads, "gem.collected", "inventory.stone_pickaxe"), by_action=True
                )

    def _craft(self, t: Transition, product: str) -> None:
        ingredients = RECIPES[product]
        cap = 1 if product in TOOLS else self.config.material_cap
        out = f"inventory.{product}"
        if t[out] >= cap or not all(t[f"inventory.{i}"] for i in ingredients):
            return
        reads = AGENT + pos("crafting_table") + tuple(f"inventory.{i}" for i in ingredients) + (out,)
        for i in ingredients:
            t.set(f"inventory.{i}", t[f"inventory.{i}"] - 1, reads, by_action=True)
        t.set(out, t[out] + 1, reads, by_action=True)

    def _stage_list(self) -> Sequence[Stage]:
        def has(item: str):
            return lambda s: s[f"inventory.{item}"] >= 1

        return (
            Stage("collect_grass", has("grass")),
            Stage("craft_rope", has("rope")),
            Stage("collect_wood", has("wood")),
            Stage("craft_bridge", has("bridge")),
            Stage("build_bridge", lambda s: s["river.bridged"] == 1),
            Stage("craft_stick", has("stick")),
            Stage("craft_wood_pickaxe", has("wood_pickaxe")),
            Stage("collect_stone", has("stone")),
            Stage("craft_stone_pickaxe", has("stone_pickaxe")),
            Stage("collect_gem", lambda s: s["gem.collected"] == 1),
        )

    def _draw(self, canvas: Canvas, s: StateView) -> None:
        rx, ry = s.pos("river")
        for y in range(self.size):
            canvas.fill(rx, y, (60, 120, 210), inset=0)
        canvas.fill(rx, ry, (215, 180, 120) if s["river.bridged"] else (90, 150, 225), inset=0)
        canvas.fill(*s.pos("crafting_table"), (140, 90, 40))
        canvas.fill(*s.pos("tree"), (30, 110, 40))
        canvas.fill(*s.pos("grass"), (130, 200, 90))
        canvas.fill(*s.pos("stone"), (125, 125, 130))
        if not s["gem.collected"]:
            canvas.fill(*s.pos("gem"), (200, 50, 200), inset=4)
        canvas.agent(*s.pos("agent"), s["agent.dir"])

    def make_scripted_policy(self) -> Minecraft2DScriptedPolicy:
        return Minecraft2DScriptedPolicy(self)


class Minecraft2DScriptedPolicy(GridScriptedPolicy):
    """Bridge first (grass → rope, wood + rope → bridge, build it), then the pickaxes, then the gem."""

    def __init__(self, env: Minecraft2DEnv):
        super().__init__(env.factor_spec, env.action_names)

    def decide(self, s: StateView) -> str:
        def has(item: str) -> bool:
            return s[f"inventory.{item}"] >= 1

        table, wood = "crafting_table", ("tree", "use")
        if not s["river.bridged"]:
            if has("bridge"):
                return self.go(s, "river", "use")
            if has("rope"):
                return self.go(s, table, "craft_bridge") if has("wood") else self.go(s, *wood)
            return self.go(s, table, "craft_rope") if has("grass") else self.go(s, "grass", "use")
        if has("stone_pickaxe"):
            return self.go(s, "gem", "use")
        if has("wood_pickaxe"):
            if not has("stone"):
                return self.go(s, "stone", "use")
            product = "stone_pickaxe"
        else:
            product = "wood_pickaxe"
        partner = "stone" if product == "stone_pickaxe" else "wood"
        if has("stick") and has(partner):
            return self.go(s, table, f"craft_{product}")
        if has("stick"):
            return self.go(s, *wood)  # partner is wood here: stone was handled above
        return self.go(s, table, "craft_stick") if has("wood") else self.go(s, *wood)
