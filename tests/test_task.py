"""Task predicates, stages and the normalized stage: tables, and the chain through `transition`."""

import dataclasses
import itertools

import pytest

from elden_kitchen.cooking import CookingParams, Facts, KitchenState, MeatballStatus, transition
from elden_kitchen.task import (
    STAGES,
    Predicates,
    evaluate,
    normalized_stage,
    sparse_reward,
    stage_level,
)

RAW, COOKED, OVER = MeatballStatus.RAW, MeatballStatus.COOKED, MeatballStatus.OVERCOOKED
COLD = KitchenState()
ON = KitchenState(switch_on=True, heat=1.0)
MELTED_ON = KitchenState(switch_on=True, heat=1.0, butter_melt=1.0)
MELTED_OFF = KitchenState(heat=0.5, butter_melt=1.0)
COOKED_ON = KitchenState(True, 1.0, butter_melt=1.0, meatball_cook=1.0, meatball_status=COOKED)
COOKED_OFF = dataclasses.replace(COOKED_ON, switch_on=False)
OVER_ON = KitchenState(switch_on=True, heat=1.0, butter_melt=0.3, meatball_status=OVER)

NONE = Facts()
B = Facts(butter_in_pot=True)
BP = Facts(butter_in_pot=True, pot_on_burner=True)
P_ONLY = Facts(pot_on_burner=True)
BPM = Facts(butter_in_pot=True, pot_on_burner=True, meatball_in_pot=True)
PM = Facts(pot_on_burner=True, meatball_in_pot=True)
M = Facts(meatball_in_pot=True)


def test_stages_are_the_predicate_fields_in_chain_order():
    fields = [f.name for f in dataclasses.fields(Predicates)]
    assert STAGES == (
        "butter_in_pot",
        "pot_on_stove",
        "stove_on",
        "butter_melted",
        "meatball_in_pot",
        "meatball_cooked",
        "stove_off_after_cooking",
    )
    assert set(STAGES) <= set(fields)
    assert fields[-2:] == ["success", "failed"]


# (state, facts) -> the predicates that are True; every other one is False
@pytest.mark.parametrize(
    "state, facts, true",
    [
        (COLD, NONE, set()),
        (COLD, B, {"butter_in_pot"}),
        (COLD, BP, {"butter_in_pot", "pot_on_stove"}),
        (ON, BP, {"butter_in_pot", "pot_on_stove", "stove_on"}),
        (MELTED_ON, P_ONLY, {"butter_in_pot", "pot_on_stove", "stove_on", "butter_melted"}),
        (
            MELTED_ON,
            PM,
            {"butter_in_pot", "pot_on_stove", "stove_on", "butter_melted", "meatball_in_pot"},
        ),
        (
            COOKED_ON,
            PM,
            {
                "butter_in_pot",
                "pot_on_stove",
                "stove_on",
                "butter_melted",
                "meatball_in_pot",
                "meatball_cooked",
            },
        ),
        (
            COOKED_OFF,
            PM,
            {
                "butter_in_pot",
                "pot_on_stove",
                "butter_melted",
                "meatball_in_pot",
                "meatball_cooked",
                "stove_off_after_cooking",
                "success",
            },
        ),
        (
            COOKED_OFF,
            NONE,  # the meatball taken out of the pot after cooking: no success
            {"butter_in_pot", "butter_melted", "meatball_cooked", "stove_off_after_cooking"},
        ),
        (MELTED_OFF, M, {"butter_in_pot", "butter_melted", "meatball_in_pot"}),
        (OVER_ON, BPM, {"butter_in_pot", "pot_on_stove", "stove_on", "meatball_in_pot", "failed"}),
        (ON, M, {"stove_on", "meatball_in_pot"}),
    ],
)
def test_predicates_table(state, facts, true):
    pred = evaluate(state, facts)
    assert {k for k, v in pred.as_dict().items() if v} == true


# (state, facts) -> stage level; normalized stage = level / 7
@pytest.mark.parametrize(
    "state, facts, level, why",
    [
        (COLD, NONE, 0, "nothing done"),
        (COLD, B, 1, "butter in pot"),
        (COLD, BP, 2, "pot on stove"),
        (ON, BP, 3, "stove on"),
        (MELTED_ON, BP, 4, "butter melted"),
        (MELTED_ON, NONE, 4, "melted butter counts as in pot; the pot lifted off after the melt"),
        (MELTED_OFF, M, 5, "meatball in pot; the stove off after the melt does not undo stage 3"),
        (COOKED_ON, PM, 6, "meatball cooked"),
        (COOKED_OFF, PM, 7, "stove off after cooking: success"),
        (COOKED_OFF, NONE, 4, "the meatball taken out after cooking"),
        (COLD, P_ONLY, 0, "pot on stove without butter: its prerequisite is missing"),
        (ON, P_ONLY, 0, "stove on with an empty pot"),
        (ON, Facts(butter_in_pot=True, meatball_in_pot=True), 1, "pot not on the stove"),
        (ON, BPM, 3, "meatball in before the butter melted: stage 4 missing"),
        (OVER_ON, BPM, 3, "overcooked"),
        (COLD, M, 0, "meatball in the pot first"),
    ],
)
def test_stage_level_table(state, facts, level, why):
    pred = evaluate(state, facts)
    assert stage_level(pred) == level, why
    assert normalized_stage(pred) == pytest.approx(level / 7)


def _valid_states():
    for switch_on, heat, melt, (cook, status) in itertools.product(
        (False, True),
        (0.0, 1.0),
        (0.0, 0.5, 1.0),
        ((0.0, RAW), (0.5, RAW), (1.0, COOKED), (0.0, OVER), (0.5, OVER)),
    ):
        if cook > 0 and melt < 1:
            continue
        yield KitchenState(switch_on, heat, melt, cook, status)


def _all_facts():
    for past, pot, butter, meatball in itertools.product(range(3), *[(False, True)] * 3):
        yield Facts(past == 1, past == 2, pot, butter, meatball)


def test_normalized_stage_is_1_exactly_on_success_and_reward_reads_success():
    seen = set()
    for state, facts in itertools.product(_valid_states(), _all_facts()):
        pred = evaluate(state, facts)
        stage = normalized_stage(pred)
        assert 0.0 <= stage <= 1.0
        assert (stage == 1.0) == pred.success
        assert sparse_reward(pred) == (1.0 if pred.success else 0.0)
        assert not (pred.success and pred.failed)
        seen.add(pred.success)
    assert seen == {False, True}


def test_stages_dict_is_ordered_and_as_dict_has_every_predicate():
    pred = evaluate(COOKED_OFF, PM)
    assert list(pred.stages()) == list(STAGES)
    assert all(pred.stages().values())
    assert list(pred.as_dict()) == [f.name for f in dataclasses.fields(Predicates)]


def test_predicates_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        evaluate(COLD, NONE).success = True  # type: ignore[misc]


def _chain(order_ok: bool):
    """The task solved step by step through `transition`; returns the stage levels over time."""
    params, dt = CookingParams(), 0.01
    state, levels = KitchenState(), []

    def hold(facts, seconds):
        nonlocal state
        for _ in range(round(seconds / dt)):
            state = transition(state, facts, dt, params)
            levels.append(stage_level(evaluate(state, dataclasses.replace(facts, switch_past_on=False))))

    hold(B, 1.0)
    hold(BP, 1.0)
    on = dataclasses.replace(BP, switch_past_on=True)
    if order_ok:
        hold(on, params.melt_time + 1.5)
        hold(dataclasses.replace(on, meatball_in_pot=True), params.cook_time + 0.5)
    else:
        hold(dataclasses.replace(on, meatball_in_pot=True), params.melt_time + params.cook_time + 2)
    hold(Facts(switch_past_off=True, pot_on_burner=True, butter_in_pot=True, meatball_in_pot=True), 1)
    return state, levels


def test_the_chain_in_order_reaches_success_through_every_stage():
    state, levels = _chain(order_ok=True)
    assert sorted(set(levels)) == list(range(1, 8))
    assert levels == sorted(levels)  # never goes back along the way
    pred = evaluate(state, Facts(pot_on_burner=True, butter_in_pot=True, meatball_in_pot=True))
    assert pred.success and not pred.failed and sparse_reward(pred) == 1.0


def test_the_meatball_before_the_melt_fails_for_good():
    state, levels = _chain(order_ok=False)
    pred = evaluate(state, Facts(pot_on_burner=True, butter_in_pot=True, meatball_in_pot=True))
    assert pred.failed and not pred.success and state.meatball_status is OVER
    assert max(levels) == 5  # butter melts, meatball in pot, but never cooked
