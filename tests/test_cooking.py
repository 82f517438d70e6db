"""The cooking state machines: tables of every rule, the forbidden transitions, time, validation."""

import dataclasses
import math

import numpy as np
import pytest

from elden_kitchen.cooking import (
    CookingParams,
    Facts,
    KitchenState,
    MeatballStatus,
    heated_exposure,
    initial_state,
    transition,
)
from elden_kitchen.errors import ConfigError, EldenKitchenError

P = CookingParams()
RAW, COOKED, OVER = MeatballStatus.RAW, MeatballStatus.COOKED, MeatballStatus.OVERCOOKED

ALL_IN = Facts(pot_on_burner=True, butter_in_pot=True, meatball_in_pot=True)
HOT = KitchenState(switch_on=True, heat=1.0)
HOT_MELTED = KitchenState(switch_on=True, heat=1.0, butter_melt=1.0)


def run(state, facts, seconds, dt=0.002, params=P):
    for _ in range(round(seconds / dt)):
        state = transition(state, facts, dt, params)
    return state


def test_initial_state_is_off_cold_solid_raw():
    s = initial_state()
    assert (s.switch_on, s.stove_on, s.heat, s.butter_melt, s.meatball_cook) == (
        False,
        False,
        0.0,
        0.0,
        0.0,
    )
    assert s.meatball_status is RAW


# --- the switch: a latch with hysteresis; the stove is on iff the switch is on --------------------


@pytest.mark.parametrize(
    "was_on, past_on, past_off, is_on",
    [
        (False, False, False, False),  # between the angles: keeps off
        (True, False, False, True),  # between the angles: keeps on
        (False, True, False, True),
        (True, True, False, True),
        (False, False, True, False),
        (True, False, True, False),
    ],
)
def test_switch_latch(was_on, past_on, past_off, is_on):
    s = transition(
        KitchenState(switch_on=was_on),
        Facts(switch_past_on=past_on, switch_past_off=past_off),
        0.002,
        P,
    )
    assert s.switch_on is is_on
    assert s.stove_on is is_on


def test_hysteresis_holds_the_state_between_the_two_angles():
    angles = [0.0, 0.1, 0.149, 0.15, 0.1, 0.0, -0.1, -0.149, -0.15, -0.1, 0.0, 0.14, 0.35, -0.35]
    expected = [False, False, False, True, True, True, True, True, False, False, False, False, True]
    expected.append(False)
    s, got = initial_state(), []
    for a in angles:
        s = transition(s, Facts.from_switch_angle(a, P), 0.002, P)
        got.append(s.switch_on)
    assert got == expected


def test_switch_responds_in_the_same_step_not_one_late():
    s = transition(initial_state(), Facts(switch_past_on=True), 0.002, P)
    assert s.stove_on and s.heat > 0.0


# --- burner heat: first order toward 1 while on, toward 0 while off -------------------------------


@pytest.mark.parametrize(
    "switch_on, heat0, seconds, expected",
    [
        (True, 0.0, P.heat_up_time, 1 - math.exp(-1)),
        (True, 0.0, 3 * P.heat_up_time, 1 - math.exp(-3)),
        (True, 0.5, P.heat_up_time, 1 - 0.5 * math.exp(-1)),
        (True, 1.0, 10.0, 1.0),
        (False, 1.0, P.cool_down_time, math.exp(-1)),
        (False, 0.6, 2 * P.cool_down_time, 0.6 * math.exp(-2)),
        (False, 0.0, 10.0, 0.0),
    ],
)
def test_heat_follows_its_time_constants(switch_on, heat0, seconds, expected):
    s = run(KitchenState(switch_on=switch_on, heat=heat0), Facts(), seconds)
    assert s.heat == pytest.approx(expected, abs=1e-9)


# --- the forbidden transitions --------------------------------------------------------------------

_SOLID = dict(switch_on=True, heat=1.0, butter_melt=0.3)
_MELTED = dict(switch_on=True, heat=1.0, butter_melt=1.0, meatball_cook=0.3)


@pytest.mark.parametrize(
    "state, facts, why",
    [
        (
            KitchenState(**_SOLID),
            Facts(pot_on_burner=True),
            "butter outside the pot never melts; a meatball outside it is never overcooked",
        ),
        (
            KitchenState(**_SOLID),
            Facts(butter_in_pot=True, meatball_in_pot=True),
            "a pot off the burner never heats its contents",
        ),
        (
            KitchenState(**_MELTED),
            Facts(butter_in_pot=True, meatball_in_pot=True),
            "a pot off the burner never cooks",
        ),
        (
            KitchenState(**{**_SOLID, "switch_on": False}),
            Facts(pot_on_burner=True, butter_in_pot=True, meatball_in_pot=True),
            "the stove off never melts or overcooks, even with the burner still hot",
        ),
        (
            KitchenState(**{**_MELTED, "switch_on": False}),
            ALL_IN,
            "the stove off never cooks, even with the burner still hot",
        ),
        (
            KitchenState(**{**_MELTED, "switch_on": True}),
            Facts(switch_past_off=True, pot_on_burner=True, meatball_in_pot=True),
            "switching off stops cooking in that very step",
        ),
        (
            KitchenState(**_MELTED),
            Facts(pot_on_burner=True, butter_in_pot=True),
            "a meatball outside the pot never cooks",
        ),
    ],
)
def test_forbidden_transitions(state, facts, why):
    after = run(state, facts, 5.0)
    assert after.butter_melt == state.butter_melt, why
    assert after.meatball_cook == state.meatball_cook, why
    assert after.meatball_status == state.meatball_status, why


def test_a_burner_below_min_heat_heats_nothing():
    # From cold, the heat needs tau * ln(1 / (1 - min_heat)) to reach min_heat.
    t_cross = P.heat_up_time * math.log(1 / (1 - P.min_heat))
    before = run(KitchenState(switch_on=True), ALL_IN, 0.9 * t_cross, dt=0.001)
    assert before.heat < P.min_heat
    assert (before.butter_melt, before.meatball_status) == (0.0, RAW)
    after = run(before, ALL_IN, 0.2 * t_cross, dt=0.001)
    assert after.butter_melt > 0.0 and after.meatball_status is OVER


# --- melting and cooking --------------------------------------------------------------------------


@pytest.mark.parametrize("heat", [1.0, 0.6])
def test_butter_in_a_heated_pot_melts_at_heat_over_melt_time(heat):
    f = Facts(pot_on_burner=True, butter_in_pot=True)
    dt = 1e-4  # short enough that the heat stays ~constant
    s = transition(KitchenState(switch_on=True, heat=heat), f, dt, P)
    assert s.butter_melt == pytest.approx(heat * dt / P.melt_time, rel=1e-3)


@pytest.mark.parametrize("dt", [0.002, 0.01, 0.05])
@pytest.mark.parametrize("melt_time", [5.0, 2.0])
def test_melts_after_exactly_melt_time_of_full_heat(dt, melt_time):
    params = dataclasses.replace(P, melt_time=melt_time)
    f = Facts(pot_on_burner=True, butter_in_pot=True)
    n = round(melt_time / dt)
    s = KitchenState(switch_on=True, heat=1.0)
    for _ in range(n - 1):
        s = transition(s, f, dt, params)
    assert s.butter_melt == pytest.approx(1 - dt / melt_time, abs=1e-9)
    assert not s.butter_melted
    s = transition(s, f, dt, params)
    assert s.butter_melt == 1.0 and s.butter_melted


@pytest.mark.parametrize("melt_time", [5.0, 8.0])
def test_melt_from_switch_on_lags_by_the_heat_up(melt_time):
    """From cold, once the heat has saturated, the melt ends tau*ln(1/(1-min_heat)) + (1-min_heat)*tau
    after melt_time."""
    params = dataclasses.replace(P, melt_time=melt_time)
    lag = P.heat_up_time * (math.log(1 / (1 - P.min_heat)) + (1 - P.min_heat))
    assert lag == pytest.approx(1.04, abs=0.01)  # the figure in CookingParams' docstring
    f = Facts(switch_past_on=True, pot_on_burner=True, butter_in_pot=True)
    dt, s, t = 0.001, initial_state(), 0.0
    while not s.butter_melted:
        s, t = transition(s, f, dt, params), t + dt
    assert t == pytest.approx(melt_time + lag, abs=0.02)  # exp(-t / tau) of the gap is left, < 1e-2


def test_default_melt_from_switch_on_takes_the_documented_time():
    f = Facts(switch_past_on=True, pot_on_burner=True, butter_in_pot=True)
    dt, s, t = 0.001, initial_state(), 0.0
    while not s.butter_melted:
        s, t = transition(s, f, dt, P), t + dt
    assert t == pytest.approx(2.56, abs=2 * dt)  # the figure in CookingParams' docstring


def test_a_meatball_in_a_heated_pot_cooks_once_the_butter_has_melted():
    s = run(HOT_MELTED, ALL_IN, P.cook_time / 2)
    assert s.meatball_cook == pytest.approx(0.5, abs=1e-9) and s.meatball_status is RAW
    s = run(s, ALL_IN, P.cook_time / 2)
    assert s.meatball_cook == 1.0 and s.meatball_status is COOKED


@pytest.mark.parametrize(
    "butter_melt, butter_in_pot",
    [(0.0, True), (0.0, False), (0.5, True), (0.999, True), (1.0 - 1e-6, True)],
)
def test_a_meatball_heated_before_the_butter_melted_is_overcooked(butter_melt, butter_in_pot):
    s = KitchenState(switch_on=True, heat=1.0, butter_melt=butter_melt)
    f = Facts(pot_on_burner=True, butter_in_pot=butter_in_pot, meatball_in_pot=True)
    after = transition(s, f, 0.002, P)
    assert after.meatball_status is OVER
    assert after.meatball_cook == 0.0


@pytest.mark.parametrize(
    "state, facts",
    [
        (
            KitchenState(switch_on=True, heat=1.0, butter_melt=0.99),
            Facts(pot_on_burner=True, butter_in_pot=True),
        ),
        (KitchenState(switch_on=True, heat=1.0, butter_melt=1.0, meatball_cook=0.99), ALL_IN),
    ],
)
def test_progress_saturates_at_1(state, facts):
    after = transition(state, facts, 100.0, P)
    assert after.butter_melt == 1.0
    assert after.meatball_cook == (1.0 if facts.meatball_in_pot else 0.0)
    assert run(after, facts, 5.0) == after


_ANY_FACTS = [
    Facts(),
    ALL_IN,
    Facts(switch_past_on=True, pot_on_burner=True, butter_in_pot=True, meatball_in_pot=True),
    Facts(switch_past_off=True, meatball_in_pot=True),
    Facts(switch_past_on=True, butter_in_pot=True),
]


@pytest.mark.parametrize("facts", _ANY_FACTS)
@pytest.mark.parametrize(
    "state",
    [
        KitchenState(switch_on=True, heat=1.0, butter_melt=0.4, meatball_status=OVER),
        KitchenState(switch_on=True, heat=1.0, butter_melt=1.0, meatball_status=OVER),
        KitchenState(butter_melt=1.0, meatball_cook=0.5, meatball_status=OVER),
    ],
)
def test_overcooked_never_recovers(state, facts):
    after = run(state, facts, 3.0, dt=0.01)
    assert after.meatball_status is OVER
    assert after.meatball_cook == state.meatball_cook


@pytest.mark.parametrize("facts", _ANY_FACTS)
def test_melted_butter_stays_melted_and_a_cooked_meatball_stays_cooked(facts):
    s = KitchenState(True, heat=1.0, butter_melt=1.0, meatball_cook=1.0, meatball_status=COOKED)
    after = run(s, facts, 3.0, dt=0.01)
    assert after.butter_melt == 1.0
    assert (after.meatball_cook, after.meatball_status) == (1.0, COOKED)


# --- time is simulated time -----------------------------------------------------------------------


@pytest.mark.parametrize(
    "state, facts",
    [
        (initial_state(), Facts(switch_past_on=True, pot_on_burner=True, butter_in_pot=True)),
        (KitchenState(switch_on=True, heat=0.1), Facts(pot_on_burner=True, butter_in_pot=True)),
        (KitchenState(switch_on=True, heat=0.7, butter_melt=1.0), ALL_IN),
        (KitchenState(heat=0.9, butter_melt=0.2), Facts(pot_on_burner=True, butter_in_pot=True)),
    ],
)
@pytest.mark.parametrize("n", [2, 7, 250])
def test_one_long_step_equals_many_short_ones(state, facts, n):
    total = 2.0
    one = transition(state, facts, total, P)
    many = run(state, facts, total, dt=total / n)
    for name in ("heat", "butter_melt", "meatball_cook"):
        assert getattr(many, name) == pytest.approx(getattr(one, name), abs=1e-9), name
    assert (many.switch_on, many.meatball_status) == (one.switch_on, one.meatball_status)


def test_a_slower_skill_heats_longer():
    f = Facts(pot_on_burner=True, butter_in_pot=True)
    params = dataclasses.replace(P, melt_time=5.0)  # neither step melts it through
    fast = transition(HOT, f, 1.0, params)
    slow = transition(HOT, f, 2.0, params)
    assert slow.butter_melt == pytest.approx(2 * fast.butter_melt)


def test_zero_dt_changes_only_the_switch():
    s = KitchenState(switch_on=False, heat=0.5, butter_melt=0.5)
    after = transition(s, Facts(switch_past_on=True, pot_on_burner=True, butter_in_pot=True), 0.0, P)
    assert after == dataclasses.replace(s, switch_on=True)


@pytest.mark.parametrize(
    "heat, dt, expected",
    [
        (1.0, 2.0, 2.0),
        (0.0, 0.1, 0.0),  # never reaches min_heat within the step
        (0.0, 50.0, 50.0 - 1.0 * (math.log(1 / 0.75) + 0.75)),
    ],
)
def test_heated_exposure(heat, dt, expected):
    assert heated_exposure(heat, True, dt, P) == pytest.approx(expected, abs=1e-9)
    assert heated_exposure(heat, False, dt, P) == 0.0


def test_random_walks_keep_the_invariants():
    rng = np.random.default_rng(0)
    s = initial_state()
    for _ in range(3000):
        past = rng.integers(3)
        f = Facts(
            switch_past_on=bool(past == 1),
            switch_past_off=bool(past == 2),
            pot_on_burner=bool(rng.random() < 0.8),
            butter_in_pot=bool(rng.random() < 0.7),
            meatball_in_pot=bool(rng.random() < 0.3),
        )
        after = transition(s, f, float(rng.choice([0.002, 0.05, 0.5])), P)
        assert after.butter_melt >= s.butter_melt and after.meatball_cook >= s.meatball_cook
        assert 0.0 <= after.heat <= 1.0
        if s.butter_melted:
            assert after.butter_melted
        if s.meatball_status is not RAW:
            assert after.meatball_status is s.meatball_status
        s = after


# --- validation -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"melt_time": 0.0}, r"melt_time must be a finite time > 0 \[s\], got 0.0"),
        ({"cook_time": -1.0}, r"cook_time must be a finite time > 0 \[s\], got -1.0"),
        ({"heat_up_time": math.inf}, r"heat_up_time must be a finite time > 0 \[s\], got inf"),
        ({"cool_down_time": math.nan}, r"cool_down_time must be a finite time > 0"),
        ({"min_heat": 1.0}, r"min_heat must lie in \(0, 1\), got 1.0; the heat only approaches 1"),
        ({"min_heat": 0.0}, r"min_heat must lie in \(0, 1\), got 0.0"),
        ({"switch_on_angle": 4.0}, r"switch_on_angle must be a finite angle in \[-pi, pi\]"),
        (
            {"switch_on_angle": -0.2},
            r"switch_off_angle \(-0.15\) must be below switch_on_angle \(-0.2\)",
        ),
        (
            {"switch_on_angle": 0.1, "switch_off_angle": 0.1},
            r"switch_off_angle \(0.1\) must be below switch_on_angle \(0.1\) for the hysteresis",
        ),
    ],
)
def test_params_validation_messages(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        CookingParams(**kwargs)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"heat": 1.5}, r"heat must lie in \[0, 1\], got 1.5"),
        ({"butter_melt": -0.1}, r"butter_melt must lie in \[0, 1\], got -0.1"),
        ({"meatball_cook": math.nan}, r"meatball_cook must lie in \[0, 1\], got nan"),
        (
            {"butter_melt": 1.0, "meatball_cook": 0.5, "meatball_status": COOKED},
            r"a cooked meatball has meatball_cook 1, got 0.5",
        ),
        (
            {"butter_melt": 1.0, "meatball_cook": 1.0},
            r"meatball_cook 1 means cooked: set meatball_status to COOKED",
        ),
        (
            {"butter_melt": 0.5, "meatball_cook": 0.2},
            r"meatball_cook 0.2 > 0 needs melted butter \(butter_melt 1\), got butter_melt 0.5",
        ),
        ({"meatball_status": 3}, r"3 is not a valid MeatballStatus"),
    ],
)
def test_state_validation_messages(kwargs, match):
    with pytest.raises(ValueError, match=match):
        KitchenState(**kwargs)


def test_state_accepts_a_status_index():
    assert KitchenState(meatball_status=2).meatball_status is OVER


def test_facts_cannot_be_past_both_angles():
    with pytest.raises(ConfigError, match="switch_past_on and switch_past_off are both True"):
        Facts(switch_past_on=True, switch_past_off=True)


@pytest.mark.parametrize("dt", [-0.001, math.nan, math.inf])
def test_dt_validation(dt):
    with pytest.raises(EldenKitchenError, match=r"dt must be a finite simulated time step >= 0 \[s\]"):
        transition(initial_state(), Facts(), dt, P)


def test_params_are_frozen_and_fields_have_help():
    with pytest.raises(dataclasses.FrozenInstanceError):
        P.melt_time = 1.0  # type: ignore[misc]
    assert all(f.metadata.get("help") for f in dataclasses.fields(CookingParams))


def test_transition_results_pass_full_validation():
    """`transition` builds states without re-validating them (hot path); they must still be valid."""
    import itertools

    rng = np.random.default_rng(0)
    params = CookingParams()
    state = initial_state()
    combos = list(itertools.product([False, True], repeat=5))
    for _ in range(3000):
        on, off, pot, butter, ball = combos[rng.integers(len(combos))]
        facts = Facts(
            switch_past_on=on and not off,
            switch_past_off=off,
            pot_on_burner=pot,
            butter_in_pot=butter,
            meatball_in_pot=ball,
        )
        state = transition(state, facts, float(rng.choice([0.0, 0.004, 0.02, 0.5])), params)
        assert dataclasses.replace(state) == state  # replace() re-runs __post_init__
        assert isinstance(state.meatball_status, MeatballStatus)
