"""The skills layer's exceptions (generic: this layer never imports `elden_kitchen`).

A skill never raises for a physical outcome (a failed grasp, an unreachable target): it returns a failed
`SkillResult`. These are for programming and configuration mistakes, and for the IK layer below skills.
"""

from __future__ import annotations


class SkillsError(Exception):
    """Root of the errors the skills layer raises on purpose."""


class SkillConfigError(SkillsError, ValueError):
    """A skill parameter, arm spec or name is invalid; the message says which and how to fix it."""


class IKError(SkillsError, RuntimeError):
    """The IK problem had no solution (an infeasible QP or a non-finite result)."""
