"""The kitchen's cooking semantics: pure state machines advanced by simulated time (no mujoco).

The physics measures a few booleans (`Facts`) every physics step or at a fixed sub-rate;
`transition` turns the previous `KitchenState`, those facts and the elapsed simulated time into the
next state. The rules are the seed's:

- the switch is a latch with hysteresis: past its on angle it turns on, past its off angle it turns
  off, in between it keeps its state; the stove is on iff the switch is on;
- the burner heat rises toward 1 while the stove is on and falls toward 0 while it is off (first
  order, time constants `heat_up_time` and `cool_down_time`);
- the pot is **heated** while the stove is on, the pot rests on the burner and the burner heat is at
  least `min_heat`; heat reaches the pot only then (the pot has no thermal mass of its own, and a
  switched-off stove never cooks, even while the burner still glows);
- butter in a heated pot melts at rate heat / `melt_time`; a meatball in a heated pot cooks at rate
  heat / `cook_time` if the butter has melted, and becomes overcooked, permanently, if it has not;
- progress saturates at 1 and never goes back: melted butter stays melted, overcooked never
  recovers.

Within a step the facts are held constant and the heat follows its exact exponential, so melt and
cook progress are integrated exactly: one step of 2·dt gives the same state as two steps of dt (up
to rounding). A slow skill therefore heats longer, whatever the physics or control rate.
"""

from __future__ import annotations

import enum
import math
import operator
from dataclasses import dataclass, field

from .errors import ConfigError
from .facts import Facts

# Progress within this of 1 counts as complete, so that melt_time / dt steps of full heat melt the
# butter exactly despite floating-point summation.
PROGRESS_EPS = 1e-9


class MeatballStatus(enum.IntEnum):
    """The meatball's categorical status (its class index in the observation)."""

    RAW = 0
    COOKED = 1
    OVERCOOKED = 2


@dataclass(frozen=True)
class CookingParams:
    """Timings and thresholds of the cooking state machines.

    Default timings, and why. The scripted solution is 16 skills (butter -> pot 4, pot -> burner 4,
    switch on 2, meatball -> pot 4, switch off 2) of ~0.5-2.5 s simulated each (MOVE_TO ~1-1.5 s, a
    carry ~2 s), and a waiting skill (DROP with an empty hand) is a dwell of 0.24 s. Like the
    original's, it waits for the melt before it fetches the meatball, then waits for the cook. With
    heat_up_time 1 s and min_heat 0.25 the butter has melted 2.56 s after the switch turns on (melt_time
    plus the heat-up lag, which tends to 1.04 s once the heat saturates): ~9 dwells after the toggle
    skill ends. The meatball lands at full heat; 2.4 s of cook_time
    leave ~8 dwells. That is 16 + 17 = 33 skills of a 100-skill episode (the original: about 30-35;
    measured: 33 on layouts 0-9). A policy that fetches the meatball while the butter melts (~5 s for
    the move, grasp, carry and drop) needs about 18.

    melt_time: seconds of full heat (heat 1) that melt the butter from 0 to 1 [s]
    cook_time: seconds of full heat that cook the meatball from 0 to 1 [s]
    heat_up_time: time constant of the burner heat rising toward 1 while the stove is on [s]
        (heat reaches 0.63 after one time constant, 0.95 after three)
    cool_down_time: time constant of the burner heat falling toward 0 while the stove is off [s];
        it decides only the glow and how warm the burner is when switched on again
    min_heat: burner heat at or above which the pot counts as heated [1], in (0, 1)
    switch_on_angle: switch hinge angle at or above which the switch turns on [rad]
    switch_off_angle: switch hinge angle at or below which the switch turns off [rad]; below the on
        angle, and the range between the two holds the switch's state (hysteresis). The hinge spans
        about [-0.35, 0.35] rad, off at negative angles.
    """

    melt_time: float = field(default=1.6, metadata={"help": "seconds of full heat to melt the butter"})
    cook_time: float = field(default=2.4, metadata={"help": "seconds of full heat to cook the meatball"})
    heat_up_time: float = field(default=1.0, metadata={"help": "burner heat-up time constant [s]"})
    cool_down_time: float = field(default=3.0, metadata={"help": "burner cool-down time constant [s]"})
    min_heat: float = field(default=0.25, metadata={"help": "burner heat that counts as heated [1]"})
    switch_on_angle: float = field(default=0.15, metadata={"help": "switch angle that turns on [rad]"})
    switch_off_angle: float = field(default=-0.15, metadata={"help": "switch angle that turns off [rad]"})

    def __post_init__(self) -> None:
        for name in ("melt_time", "cook_time", "heat_up_time", "cool_down_time"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"{name} must be a finite time > 0 [s], got {value}; e.g. 5.0")
        if not (math.isfinite(self.min_heat) and 0 < self.min_heat < 1):
            raise ConfigError(
                f"min_heat must lie in (0, 1), got {self.min_heat}; the heat only approaches 1, "
                "so a threshold of 1 or more would never be reached (e.g. 0.25)"
            )
        for name in ("switch_on_angle", "switch_off_angle"):
            value = getattr(self, name)
            if not (math.isfinite(value) and abs(value) <= math.pi):
                raise ConfigError(f"{name} must be a finite angle in [-pi, pi] [rad], got {value}")
        if not self.switch_off_angle < self.switch_on_angle:
            raise ConfigError(
                f"switch_off_angle ({self.switch_off_angle}) must be below switch_on_angle "
                f"({self.switch_on_angle}) for the hysteresis; e.g. off -0.15, on 0.15 rad"
            )


@dataclass(frozen=True)
class KitchenState:
    """The kitchen's semantic state.

    switch_on: the switch latch (see `CookingParams.switch_on_angle`)
    heat: burner heat [1], 0 cold, 1 full
    butter_melt: butter melt progress [1], 1 = melted
    meatball_cook: meatball cook progress [1], 1 = cooked
    meatball_status: raw, cooked (cook progress 1) or overcooked (heated before the butter melted)
    """

    switch_on: bool = False
    heat: float = 0.0
    butter_melt: float = 0.0
    meatball_cook: float = 0.0
    meatball_status: MeatballStatus = MeatballStatus.RAW

    def __post_init__(self) -> None:
        for name in ("heat", "butter_melt", "meatball_cook"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:  # also rejects NaN
                raise ConfigError(f"{name} must lie in [0, 1], got {value}")
        status = MeatballStatus(self.meatball_status)
        object.__setattr__(self, "meatball_status", status)
        if status == MeatballStatus.COOKED and self.meatball_cook < 1.0:
            raise ConfigError(
                f"a cooked meatball has meatball_cook 1, got {self.meatball_cook}; "
                "set the status to RAW or the progress to 1"
            )
        if status == MeatballStatus.RAW and self.meatball_cook >= 1.0:
            raise ConfigError(
                "meatball_cook 1 means cooked: set meatball_status to COOKED or lower the progress"
            )
        if self.meatball_cook > 0.0 and self.butter_melt < 1.0:
            raise ConfigError(
                f"meatball_cook {self.meatball_cook} > 0 needs melted butter (butter_melt 1), got "
                f"butter_melt {self.butter_melt}: a meatball cooks only after the butter has melted"
            )

    @property
    def stove_on(self) -> bool:
        """The stove is on iff the switch is on (the seed's rule)."""
        return self.switch_on

    @property
    def butter_melted(self) -> bool:
        return self.butter_melt >= 1.0

    @property
    def meatball_cooked(self) -> bool:
        return self.meatball_status == MeatballStatus.COOKED

    @property
    def meatball_overcooked(self) -> bool:
        return self.meatball_status == MeatballStatus.OVERCOOKED


# ---------------------------------------------------------------------------- what each rule reads
STATE_FACTORS: dict[str, str] = {
    "switch_on": "stove",  # the stove is on iff the switch latch is
    "heat": "stove",
    "butter_melt": "butter",
    "meatball_cook": "meatball",
    "meatball_status": "meatball",
}
"""The factor each `KitchenState` field belongs to (the observation's variable)."""
FACT_FACTORS: dict[str, tuple[str, ...]] = {
    "switch_past_on": ("switch",),
    "switch_past_off": ("switch",),
    "pot_on_burner": ("pot", "stove"),
    "butter_in_pot": ("butter", "pot"),
    "meatball_in_pot": ("meatball", "pot"),
}
"""The factors whose state each `Facts` boolean is measured from."""


@dataclass(frozen=True)
class Rule:
    """One rule of `transition`: the state fields it writes and everything it reads to write them.

    name: what the rule is
    writes: the `KitchenState` fields it sets (all of one factor)
    reads_state: the fields of the previous state it reads
    reads_facts: the facts it reads, directly or through the latch's new state (every heated rule
        reads the switch through `switch_on`)

    The declaration is checked against `transition` by tests/test_cooking_rules.py: changing an input
    outside a rule's reads never changes what the rule writes. The ground truth's state-machine rows
    (`dependencies.DependencyTracker`) are derived from it: when a rule's fields change, its factor
    depends on the factors of what it reads (`parents`).
    """

    name: str
    writes: tuple[str, ...]
    reads_state: tuple[str, ...]
    reads_facts: tuple[str, ...]

    @property
    def child(self) -> str:
        """The factor the rule writes."""
        return STATE_FACTORS[self.writes[0]]

    @property
    def parents(self) -> tuple[str, ...]:
        """The factors of what the rule reads, in `FACTORS` order of first mention, without its own."""
        out: list[str] = []
        for f in [STATE_FACTORS[s] for s in self.reads_state] + [
            x for fact in self.reads_facts for x in FACT_FACTORS[fact]
        ]:
            if f != self.child and f not in out:
                out.append(f)
        return tuple(out)


_SWITCH = ("switch_past_on", "switch_past_off")
RULES: tuple[Rule, ...] = (
    Rule("switch latch", ("switch_on",), ("switch_on",), _SWITCH),
    Rule("burner heat", ("heat",), ("heat", "switch_on"), _SWITCH),
    Rule(
        "butter melts in the heated pot",
        ("butter_melt",),
        ("heat", "switch_on", "butter_melt"),
        (*_SWITCH, "pot_on_burner", "butter_in_pot"),
    ),
    Rule(
        "meatball cooks (melted butter) or overcooks",
        ("meatball_cook", "meatball_status"),
        ("heat", "switch_on", "butter_melt", "meatball_cook", "meatball_status"),
        (*_SWITCH, "pot_on_burner", "meatball_in_pot"),
    ),
)
"""Every rule of `transition`, with what it reads (see `Rule`)."""

WAKES: tuple[str, ...] = ("switch_past_on",)
"""The facts that can wake a state at rest (`at_rest`): only switching on starts anything."""


def at_rest(state: KitchenState) -> bool:
    """Cold and off: no rule changes this state, whatever the time step, unless a fact of `WAKES` holds
    (the early part of every episode; the simulation then skips `transition`)."""
    return state.heat == 0.0 and not state.switch_on


_wakes = operator.attrgetter(*WAKES)  # one fact's value, or a tuple of them


def idle(state: KitchenState, facts: Facts) -> bool:
    """`transition(state, facts, dt)` returns `state` unchanged for every dt (tested)."""
    if not (state.heat == 0.0 and not state.switch_on):  # at_rest, inlined: every 5 physics steps
        return False
    woken = _wakes(facts)
    return not (any(woken) if len(WAKES) > 1 else woken)


def initial_state() -> KitchenState:
    """Switch off, burner cold, butter solid, meatball raw."""
    return KitchenState()


def _heat_after(heat: float, target: float, dt: float, tau: float) -> float:
    return target + (heat - target) * math.exp(-dt / tau)


def heated_exposure(heat: float, stove_on: bool, dt: float, params: CookingParams) -> float:
    """Integral of the heat over the heated part of a step of `dt` seconds [s at full heat].

    `heat` is the burner heat at the start of the step. The pot is heated only while the stove is on
    and the heat is at least `min_heat`; a step that starts below the threshold is heated from the
    moment the rising heat crosses it. This is the pot-on-burner value; off the burner it is 0.
    """
    if not stove_on or dt <= 0.0:
        return 0.0
    tau, thr = params.heat_up_time, params.min_heat
    gap = 1.0 - heat  # heat(t) = 1 - gap * exp(-t / tau)
    t_start = 0.0
    if heat < thr:
        t_start = tau * math.log(gap / (1.0 - thr))
        if t_start >= dt:
            return 0.0
    return (dt - t_start) - gap * tau * (math.exp(-t_start / tau) - math.exp(-dt / tau))


def _advance(progress: float, exposure: float, duration: float) -> float:
    progress += exposure / duration
    return 1.0 if progress >= 1.0 - PROGRESS_EPS else progress


def transition(state: KitchenState, facts: Facts, dt: float, params: CookingParams) -> KitchenState:
    """The kitchen state after `dt` seconds of simulated time [s] with `facts` held constant.

    The facts are those measured at the current physics step, so the switch latch responds in the
    same step, never one late. The stove's new state drives the heat over the step.
    """
    if not (math.isfinite(dt) and dt >= 0.0):
        raise ConfigError(f"dt must be a finite simulated time step >= 0 [s], got {dt}")
    switch_on = state.switch_on
    if facts.switch_past_on:
        switch_on = True
    elif facts.switch_past_off:
        switch_on = False

    if switch_on:
        heat = _heat_after(state.heat, 1.0, dt, params.heat_up_time)
    else:
        heat = _heat_after(state.heat, 0.0, dt, params.cool_down_time)
    heat = min(max(heat, 0.0), 1.0)

    exposure = heated_exposure(state.heat, switch_on, dt, params) if facts.pot_on_burner else 0.0
    butter_melt, cook, status = state.butter_melt, state.meatball_cook, state.meatball_status
    if exposure > 0.0:
        butter_was_melted = butter_melt >= 1.0
        if facts.butter_in_pot and not butter_was_melted:
            butter_melt = _advance(butter_melt, exposure, params.melt_time)
        if facts.meatball_in_pot and status != MeatballStatus.OVERCOOKED:
            # Decided on the butter at the start of the step: the meatball was in the heated pot for
            # part of the step before the butter finished melting.
            if not butter_was_melted:
                status = MeatballStatus.OVERCOOKED
            else:
                cook = _advance(cook, exposure, params.cook_time)
                if cook >= 1.0:
                    status = MeatballStatus.COOKED
    return unchecked_state(switch_on, heat, butter_melt, cook, status)


_new, _set = object.__new__, object.__setattr__


def unchecked_state(
    switch_on: bool, heat: float, butter_melt: float, meatball_cook: float, status: MeatballStatus
) -> KitchenState:
    """A KitchenState built without validation. `transition` runs every physics step, and its rules
    keep every invariant that `KitchenState.__post_init__` checks (tested against it); counterfactual
    interventions use it to reach states outside those invariants (a melt below 1 under a cooking
    meatball), where the rules are defined too. Not for user input: build a `KitchenState`."""
    s = _new(KitchenState)
    _set(s, "switch_on", switch_on)
    _set(s, "heat", heat)
    _set(s, "butter_melt", butter_melt)
    _set(s, "meatball_cook", meatball_cook)
    _set(s, "meatball_status", status)
    return s
