"""What a skill reports when it ends."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SkillResult:
    """The outcome of one skill.

    name: the skill that ran (e.g. "move_to", "grasp")
    success: whether it achieved its goal (an already-satisfied goal counts as success)
    reason: why it ended, in words ("reached", "blocked", "precondition: ...", "timeout", ...)
    sim_time: simulated time the skill took [s]
    control_steps: control steps run (IK steps plus held steps of a dwell)
    physics_steps: physics steps run
    """

    name: str
    success: bool
    reason: str
    sim_time: float
    control_steps: int
    physics_steps: int
