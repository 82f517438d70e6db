"""A scripted oracle policy for the kitchen: the sim's state in, a skill index out.

It solves the task from any valid layout by reading what is true now (what the hand holds, where the
objects are, the cooking state) and choosing the next skill toward the first unmet goal:

1. butter in the pot, 2. pot on the burner, 3. stove on, then wait (repeated DROP with an empty hand)
until the butter has melted, 4. meatball in the pot, then wait until it is cooked, 5. stove off.

Because every decision is re-derived from the state, a failed skill is simply followed by the right
next one: a slipped grasp is retried, a dropped object is picked up again, a pot knocked off the
burner is put back. A GRASP that failed twice at the same place is preceded by a fresh MOVE_TO.
The meatball is never brought to the pot before the butter has melted (it would overcook).

Every rung of the task ladder (`elden_kitchen.task.TASKS`) is a prefix of this chain, so the same
decisions solve each rung; with `task=` the policy waits once that rung's goal holds.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .kitchen_skills import (
    DROP,
    GRASP,
    MOVE_TO_BUTTER,
    MOVE_TO_MEATBALL,
    MOVE_TO_POT,
    MOVE_TO_POT_HANDLE,
    MOVE_TO_STOVE,
    MOVE_TO_SWITCH,
    TOGGLE,
    KitchenSkills,
)
from .sim import KitchenSim
from .task import check_task, task_success

WAIT = DROP
"""The skill the policy waits with: DROP with an empty, open hand only dwells."""

_MOVE_TO = {"butter": MOVE_TO_BUTTER, "meatball": MOVE_TO_MEATBALL, "pot": MOVE_TO_POT_HANDLE}


class ScriptedPolicy:
    """The oracle for one `KitchenSim`. `policy(obs)` returns the next skill index (obs is ignored:
    the policy reads the simulation it was built on). Call `reset()` at the start of each episode."""

    def __init__(self, sim: KitchenSim, skills: KitchenSkills | None = None, task: str = "full"):
        self.sim = sim
        self.skills = skills if skills is not None else KitchenSkills(sim)
        self.task = check_task(task)
        self.reset()

    def reset(self) -> None:
        self._grasp_failures = 0
        self._last: int | None = None

    def __call__(self, obs: Any = None) -> int:
        last = self.skills.last_result
        if self._last == GRASP and last is not None:
            self._grasp_failures = 0 if last.success else self._grasp_failures + 1
        action = self._decide()
        self._last = action
        return action

    # -- decisions ----------------------------------------------------------------------------
    def _decide(self) -> int:
        sim, ks = self.sim, self.skills
        pred, state = sim.predicates, sim.cooking_state
        held = ks.held()
        if pred.success or pred.failed or task_success(pred, self.task):
            return WAIT
        if not state.butter_melted:
            if held == "meatball":
                return self._set_aside()
            if not sim.facts.butter_in_pot:
                return self._bring("butter", to_pot=True, held=held)
            if not pred.pot_on_stove:
                return self._bring("pot", to_pot=False, held=held)
            if held is not None:
                return self._release_here(held)
            if not state.stove_on:
                return self._switch()
            return WAIT
        if not pred.meatball_cooked:
            if not pred.pot_on_stove:
                return self._bring("pot", to_pot=False, held=held)
            if not pred.meatball_in_pot:
                return self._bring("meatball", to_pot=True, held=held)
            if held is not None:
                return self._release_here(held)
            if not state.stove_on:
                return self._switch()
            return WAIT
        if held is not None:
            return self._release_here(held)
        if state.stove_on:
            return self._switch()
        if not pred.meatball_in_pot:
            return self._bring("meatball", to_pot=True, held=held)
        return WAIT

    def _bring(self, obj: str, to_pot: bool, held: str | None) -> int:
        """Next skill to get `obj` into the pot (`to_pot`) or the pot onto the burner."""
        ks = self.skills
        if held == obj:
            over = ks.over_pot(obj) if to_pot else ks.pot_over_burner()
            return DROP if over else (MOVE_TO_POT if to_pot else MOVE_TO_STOVE)
        if held is not None:
            return self._release_here(held)
        tool, _ = ks.controller.tool_pose()
        grasp = ks.grasp_pose(obj)
        near = np.linalg.norm(tool - grasp.position) <= ks.controller.params.grasp_radius
        if near and self._grasp_failures < 2:
            return GRASP
        self._grasp_failures = 0
        return _MOVE_TO[obj]

    def _release_here(self, held: str) -> int:
        """Put down an object the current goal does not need: the pot goes to the burner, the rest
        is dropped where it is (over the pot only if it belongs there)."""
        if held == "pot":
            return DROP if self.skills.pot_over_burner() else MOVE_TO_STOVE
        return DROP

    def _set_aside(self) -> int:
        """Holding the meatball before the butter melted: put it down, away from the pot if it can."""
        if self.skills.over_pot("meatball", tolerance=0.12) and not self.sim.predicates.pot_on_stove:
            return MOVE_TO_STOVE
        return DROP

    def _switch(self) -> int:
        ks = self.skills
        site, _, _ = ks.switch_press()
        tool, _ = ks.controller.tool_pose()
        press = self.sim.data.site_xpos[site]
        near = np.linalg.norm(tool[:2] - press[:2]) <= ks.controller.params.toggle_radius
        return TOGGLE if near else MOVE_TO_SWITCH


__all__ = ["WAIT", "ScriptedPolicy"]
