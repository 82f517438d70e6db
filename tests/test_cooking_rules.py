"""The cooking rules' declared causes (`cooking.RULES`, `cooking.idle`) hold for `transition`.

Over a table of states x facts x time steps: changing any input that a rule does not declare it reads
leaves what the rule writes unchanged, and an idle state stays as it is. The ground truth's
state-machine rows are derived from the same declaration, so a rule that starts reading something new
fails here until its declaration (and with it the ground truth) says so.
"""

import dataclasses
import itertools

import pytest

from elden_kitchen.cooking import (
    FACT_FACTORS,
    RULES,
    STATE_FACTORS,
    WAKES,
    CookingParams,
    Facts,
    KitchenState,
    MeatballStatus,
    at_rest,
    idle,
    transition,
)
from elden_kitchen.errors import ConfigError

P = CookingParams()
VALUES = {
    "switch_on": (False, True),
    "heat": (0.0, 0.1, 0.3, 1.0),  # below and above min_heat
    "butter_melt": (0.0, 0.5, 1.0),
    "meatball_cook": (0.0, 0.5, 1.0),
    "meatball_status": tuple(MeatballStatus),
}
STATE_FIELDS = tuple(f.name for f in dataclasses.fields(KitchenState))
FACT_FIELDS = tuple(f.name for f in dataclasses.fields(Facts))
DTS = (0.004, 0.6)


def _valid(cls, **kw):
    try:
        return cls(**kw)
    except ConfigError:
        return None


STATES = [
    s
    for combo in itertools.product(*(VALUES[f] for f in STATE_FIELDS))
    if (s := _valid(KitchenState, **dict(zip(STATE_FIELDS, combo)))) is not None
]
FACTS = [
    f
    for combo in itertools.product((False, True), repeat=len(FACT_FIELDS))
    if (f := _valid(Facts, **dict(zip(FACT_FIELDS, combo)))) is not None
]


def _written(state, rule):
    return tuple(getattr(state, f) for f in rule.writes)


def test_the_rules_write_every_field_once_and_name_known_inputs():
    writes = [f for r in RULES for f in r.writes]
    assert sorted(writes) == sorted(STATE_FIELDS)
    assert set(STATE_FACTORS) == set(STATE_FIELDS) and set(FACT_FACTORS) == set(FACT_FIELDS)
    for r in RULES:
        assert set(r.reads_state) <= set(STATE_FIELDS) and set(r.reads_facts) <= set(FACT_FIELDS)
        assert len({STATE_FACTORS[f] for f in r.writes}) == 1, f"{r.name} writes one factor"
    assert set(WAKES) <= set(FACT_FIELDS)


@pytest.mark.parametrize("rule", RULES, ids=lambda r: r.name)
def test_a_rule_reads_nothing_it_does_not_declare(rule):
    """For every case, swapping an undeclared input for another valid value leaves the rule's output."""
    others_state = [f for f in STATE_FIELDS if f not in rule.reads_state]
    others_facts = [f for f in FACT_FIELDS if f not in rule.reads_facts]
    checked = 0
    for state, facts, dt in itertools.product(STATES, FACTS, DTS):
        out = _written(transition(state, facts, dt, P), rule)
        for name in others_state:
            for v in VALUES[name]:
                alt = _valid(KitchenState, **{**dataclasses.asdict(state), name: v})
                if alt is not None and alt != state:
                    got = _written(transition(alt, facts, dt, P), rule)
                    assert got == out, f"{rule.name}: {name}={v!r} changed {rule.writes} ({state}, {facts})"
                    checked += 1
        for name in others_facts:
            alt_f = _valid(Facts, **{**dataclasses.asdict(facts), name: not getattr(facts, name)})
            if alt_f is not None:
                got = _written(transition(state, alt_f, dt, P), rule)
                assert got == out, f"{rule.name}: {name} changed {rule.writes} ({state}, {facts})"
                checked += 1
    assert checked > 100 or not (others_state or others_facts)


def test_a_rule_that_reads_more_than_declared_is_caught():
    """The check above can fail: the melt rule without its `butter_in_pot` read is contradicted."""
    rule = next(r for r in RULES if "butter_melt" in r.writes)
    state, dt = KitchenState(switch_on=True, heat=1.0), 0.6
    inside = Facts(pot_on_burner=True, butter_in_pot=True)
    outside = Facts(pot_on_burner=True)
    assert "butter_in_pot" in rule.reads_facts
    assert _written(transition(state, inside, dt, P), rule) != _written(
        transition(state, outside, dt, P), rule
    )


@pytest.mark.parametrize("dt", (0.0, *DTS, 30.0))
def test_an_idle_state_stays_as_it_is(dt):
    n = 0
    for state, facts in itertools.product(STATES, FACTS):
        if idle(state, facts):
            assert transition(state, facts, dt, P) == state
            n += 1
        if at_rest(state) and not idle(state, facts):
            assert any(getattr(facts, f) for f in WAKES)
    assert n > 10


def test_the_ground_truth_rows_derive_from_the_declaration():
    rows = {r.name: (r.child, set(r.parents)) for r in RULES}
    assert rows == {
        "switch latch": ("stove", {"switch"}),
        "burner heat": ("stove", {"switch"}),
        "butter melts in the heated pot": ("butter", {"pot", "stove", "switch"}),
        "meatball cooks (melted butter) or overcooks": ("meatball", {"butter", "pot", "stove", "switch"}),
    }
