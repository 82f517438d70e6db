"""What the Kitchen task wants: named predicates computed once per step, for the env and the reward.

`evaluate(state, facts)` reads the cooking state and the physics facts and returns `Predicates`; the
reward, termination, `info["stages"]` and the normalized-stage metric read them and nothing else.

The task ladder (`TASKS`, Kitchen-v0's `task=` argument): nested goals on the same scene, each rung
the chain of stages up to its own (`task_success`), so a lower rung is a prefix of every higher one
and of the seed's full task, the default.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from .cooking import Facts, KitchenState, MeatballStatus
from .errors import ConfigError

STAGES: tuple[str, ...] = (
    "butter_in_pot",
    "pot_on_stove",
    "stove_on",
    "butter_melted",
    "meatball_in_pot",
    "meatball_cooked",
    "stove_off_after_cooking",
)
"""The task's stages in order; each a field of `Predicates`."""


@dataclass(frozen=True)
class Predicates:
    """The task's named booleans at one instant.

    butter_in_pot: the butter rests in the pot, or has melted (melted butter stays in the pot)
    pot_on_stove: the pot rests on the burner
    stove_on: the stove is on
    butter_melted: the butter has melted (permanent)
    meatball_in_pot: the meatball rests in the pot
    meatball_cooked: the meatball is cooked (permanent unless overcooked, which cannot follow)
    stove_off_after_cooking: the meatball is cooked and the stove is off
    success: the meatball is in the pot, cooked, and the stove is off
    failed: the meatball is overcooked (heated before the butter melted); the task is lost
    """

    butter_in_pot: bool
    pot_on_stove: bool
    stove_on: bool
    butter_melted: bool
    meatball_in_pot: bool
    meatball_cooked: bool
    stove_off_after_cooking: bool
    success: bool
    failed: bool

    def as_dict(self) -> dict[str, bool]:
        """Every predicate by name, in field order."""
        return asdict(self)

    def stages(self) -> dict[str, bool]:
        """Whether each stage is satisfied, in `STAGES` order (for `info["stages"]`).

        The first three stages (butter in pot, pot on stove, stove on) are satisfied while their
        predicate holds or once the butter has melted, which only happens after all three did
        (melted butter counts as in the pot); so the stove switched off after cooking, or the pot
        lifted off the burner after the melt, does not undo them. The later stages are their
        predicates: the meatball must be in the pot for stage 5. On success all are satisfied.
        """
        melted = self.butter_melted
        return {
            "butter_in_pot": self.butter_in_pot or melted,
            "pot_on_stove": self.pot_on_stove or melted,
            "stove_on": self.stove_on or melted,
            "butter_melted": melted,
            "meatball_in_pot": self.meatball_in_pot,
            "meatball_cooked": self.meatball_cooked,
            "stove_off_after_cooking": self.stove_off_after_cooking,
        }


def evaluate(state: KitchenState, facts: Facts) -> Predicates:
    """The predicates of the kitchen state and the facts measured at the same physics step."""
    butter_melted = state.butter_melted
    cooked = state.meatball_status == MeatballStatus.COOKED
    stove_off_after_cooking = cooked and not state.stove_on
    return Predicates(
        butter_in_pot=facts.butter_in_pot or butter_melted,
        pot_on_stove=facts.pot_on_burner,
        stove_on=state.stove_on,
        butter_melted=butter_melted,
        meatball_in_pot=facts.meatball_in_pot,
        meatball_cooked=cooked,
        stove_off_after_cooking=stove_off_after_cooking,
        success=facts.meatball_in_pot and stove_off_after_cooking,
        failed=state.meatball_status == MeatballStatus.OVERCOOKED,
    )


def stage_level(pred: Predicates) -> int:
    """The furthest stage (0-7) of the chain reached with all its prerequisites satisfied.

    Stage k counts when stages 1..k of `Predicates.stages` are all satisfied. Level 7 holds exactly
    when `success` does.
    """
    level = 0
    for ok in pred.stages().values():
        if not ok:
            break
        level += 1
    return level


def normalized_stage(pred: Predicates) -> float:
    """`stage_level` / 7, in [0, 1]; 1 exactly on success."""
    return stage_level(pred) / len(STAGES)


def sparse_reward(pred: Predicates) -> float:
    """1 on success, else 0 (the seed's sparse reward)."""
    return 1.0 if pred.success else 0.0


TASKS: tuple[str, ...] = (*STAGES[:-1], "full")
"""The task ladder, lowest rung first. Rung k (1-based) succeeds when stages 1..k of `STAGES` are
all satisfied (`stage_level >= k`); `full` is rung 7, the seed's task (`Predicates.success`)."""

TASK_GOALS: dict[str, str] = {
    "butter_in_pot": "the butter rests in the pot",
    "pot_on_stove": "the butter is in the pot and the pot rests on the burner",
    "stove_on": "the butter is in the pot, the pot on the burner, and the stove on",
    "butter_melted": "the butter has melted in the pot on the burning stove",
    "meatball_in_pot": "the butter has melted and the meatball rests in the pot",
    "meatball_cooked": "the butter has melted and the meatball, in the pot, is cooked",
    "full": "the meatball is in the pot, cooked, and the stove is off (the seed's task)",
}
"""Each rung's success predicate in words (the env docstring's table)."""


def check_task(task: str) -> str:
    """`task` if it names a rung; else a `ConfigError` that lists the valid ones."""
    if task not in TASKS:
        raise ConfigError(f"unknown task {task!r}; valid tasks, lowest rung first: {', '.join(TASKS)}")
    return task


def task_rung(task: str) -> int:
    """The rung's number, 1 (butter_in_pot) to 7 (full)."""
    return TASKS.index(check_task(task)) + 1


def task_success(pred: Predicates, task: str = "full") -> bool:
    """Whether `task`'s goal holds: every stage up to its rung is satisfied."""
    rung = task_rung(task)
    if rung == len(TASKS):
        return pred.success
    return stage_level(pred) >= rung


def reward_terms(pred: Predicates | None, task: str = "full") -> dict[str, float]:
    """The reward's named terms (`info["reward_terms"]`); the reward is their sum (`reward`).

    success: 1 when the rung's goal holds, else 0 (the seed's sparse reward). `pred` None: a step
    that ended in a physics error, which earns nothing."""
    return {"success": 1.0 if pred is not None and task_success(pred, task) else 0.0}


def reward(terms: dict[str, float]) -> float:
    """The reward: the sum of its named terms."""
    return float(sum(terms.values()))
