"""The facts: booleans the physics measures and the cooking rules read (pure, no mujoco).

`physics.FactMeter` measures them from a simulation's contacts and geometry; `cooking.transition`
reads them. They sit between the two so that neither imports the other.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from .errors import ConfigError


class SwitchAngles(Protocol):
    """What the switch facts are measured against (`cooking.CookingParams` has both)."""

    @property
    def switch_on_angle(self) -> float: ...

    @property
    def switch_off_angle(self) -> float: ...


@dataclass(frozen=True)
class Facts:
    """Booleans measured from the physics at the current physics step.

    switch_past_on: the switch hinge angle is at or above `switch_on_angle`
    switch_past_off: the switch hinge angle is at or below `switch_off_angle`
    pot_on_burner: the pot rests on the burner
    butter_in_pot: the butter rests inside the pot's walls (touching the bottom or not)
    meatball_in_pot: the meatball rests inside the pot's walls
    """

    switch_past_on: bool = False
    switch_past_off: bool = False
    pot_on_burner: bool = False
    butter_in_pot: bool = False
    meatball_in_pot: bool = False

    def __post_init__(self) -> None:
        if self.switch_past_on and self.switch_past_off:
            raise ConfigError(
                "switch_past_on and switch_past_off are both True; the switch cannot be past both "
                "angles: measure them with Facts.from_switch_angle or check the two angles"
            )

    @classmethod
    def from_switch_angle(
        cls,
        switch_angle: float,
        params: SwitchAngles,
        *,
        pot_on_burner: bool = False,
        butter_in_pot: bool = False,
        meatball_in_pot: bool = False,
    ) -> Facts:
        """Facts from the switch hinge angle [rad] and the contact booleans."""
        return cls(
            switch_past_on=bool(switch_angle >= params.switch_on_angle),
            switch_past_off=bool(switch_angle <= params.switch_off_angle),
            pot_on_burner=bool(pot_on_burner),
            butter_in_pot=bool(butter_in_pot),
            meatball_in_pot=bool(meatball_in_pot),
        )


__all__ = ["Facts", "SwitchAngles"]
