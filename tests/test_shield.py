"""The runtime shield against an independent, plain-loop reference of docs/design.md's algorithm.

Random tables come from hypothesis; Q-values are drawn from a handful of integers so that
ties (where `>=` matters) are common. The random safe replacement cannot be predicted, so the
reference enumerates every replacement the shield may draw and the shield's decision must be
one of those outcomes; separate tests check that the draws are seeded and spread out.
"""

from __future__ import annotations

import json
from fractions import Fraction
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldlang.errors import DataError
from shieldlang.runtime.shield import EXPLANATION_KINDS, KINDS, Decision, Shield
from shieldlang.tables.compiled import CompiledTables
from tests.strategies import decision_cases, q_rows, random_tables

# ---------------------------------------------------------------- strategies


# ---------------------------------------------------------------- the reference


def reference(
    tables: CompiledTables,
    state: int,
    proposed: int,
    q: list[float] | None,
    replacement: int,
    preferences: bool = True,
    explanations: bool = True,
) -> tuple[int, str, int, int, str | None]:
    """(action, kind, rule, preferred, explanation_kind) of docs/design.md, for one replacement."""
    n_actions = tables.n_actions
    safe_row = [bool(tables.safe[state][a]) for a in range(n_actions)]
    safe_actions = [a for a in range(n_actions) if safe_row[a]]
    action = proposed
    if safe_actions and not safe_row[proposed]:
        action = replacement
    p = int(tables.preferred[state]) if preferences and q is not None else -1
    if p >= 0 and safe_row[p] and q is not None and q[p] >= q[action]:
        action = p
    if not safe_actions:
        kind = "no_safe_action"
    elif not safe_row[proposed]:
        kind = "unsafe"
    elif action != proposed:
        kind = "preferred"
    else:
        kind = "kept"
    if kind in ("unsafe", "no_safe_action"):
        rule = int(tables.violation[state][proposed])
    elif kind == "preferred":
        rule = int(tables.preference_rule[state])
    else:
        rule = -1
    explanation: str | None = None
    if explanations:
        if action != proposed:
            explanation = "unsafe" if not safe_row[proposed] else "preferred"
        elif p >= 0 and p != action and not safe_row[p]:
            explanation = "blocked"
    return action, kind, rule, p, explanation


def possible(tables: CompiledTables, state: int, proposed: int, q: list[float] | None, **switches: bool) -> set[tuple[Any, ...]]:
    replacements = [a for a in range(tables.n_actions) if tables.safe[state][a]] or [proposed]
    return {reference(tables, state, proposed, q, r, **switches) for r in replacements}


def outcome(d: Decision) -> tuple[Any, ...]:
    return d.action, d.kind, d.rule, d.preferred, d.explanation_kind


# ---------------------------------------------------------------- the algorithm


@given(decision_cases(), st.booleans(), st.booleans(), st.integers(0, 2**16))
def test_decide_matches_the_reference(case: tuple[CompiledTables, int, int, list[float]], prefs: bool, expl: bool, seed: int) -> None:
    tables, state, proposed, q = case
    shield = Shield(tables, preferences=prefs, explanations=expl, seed=seed)
    for q_values in (q, np.array(q)):
        d = shield.decide(state, proposed, q_values)
        assert outcome(d) in possible(tables, state, proposed, q, preferences=prefs, explanations=expl)
        assert d.state == state and d.proposed == proposed


@given(decision_cases(), st.integers(0, 2**16))
def test_decide_without_q_values_is_the_safety_part_only(case: tuple[CompiledTables, int, int, list[float]], seed: int) -> None:
    tables, state, proposed, _ = case
    d = Shield(tables, seed=seed).decide(state, proposed, None)
    assert outcome(d) in possible(tables, state, proposed, None)
    assert d.kind != "preferred" and d.preferred == -1 and d.explanation_kind in (None, "unsafe")


@given(decision_cases(), st.integers(0, 2**16))
def test_never_an_unsafe_action_while_a_safe_one_exists(case: tuple[CompiledTables, int, int, list[float]], seed: int) -> None:
    tables, state, proposed, q = case
    d = Shield(tables, seed=seed).decide(state, proposed, q)
    if tables.safe[state].any():
        assert tables.safe[state, d.action]
    else:
        assert d.action == proposed and d.kind == "no_safe_action"


@given(decision_cases())
def test_preferred_executed_exactly_when_safe_and_at_least_as_good(case: tuple[CompiledTables, int, int, list[float]]) -> None:
    tables, state, proposed, q = case
    d = Shield(tables, seed=0).decide(state, proposed, q)
    p = int(tables.preferred[state])
    if tables.safe[state, proposed]:  # no replacement: the "current choice" is the proposal
        should = p >= 0 and bool(tables.safe[state, p]) and q[p] >= q[proposed]
        assert (d.action == p) == (should or p == proposed)
        if not should:
            assert d.action == proposed
    elif p >= 0 and d.action != p:
        assert not tables.safe[state, p] or q[p] < q[d.action]


@given(decision_cases())
def test_explanation_exactly_when_due_fully_rendered(case: tuple[CompiledTables, int, int, list[float]]) -> None:
    tables, state, proposed, q = case
    d = Shield(tables, seed=0).decide(state, proposed, q)
    names = tables.meta["actions"]
    p = int(tables.preferred[state])
    due = d.action != proposed or (p >= 0 and p != d.action and not tables.safe[state, p])
    assert (d.explanation is not None) == due
    assert (d.explanation_kind is not None) == due
    if d.explanation is None:
        assert d.consequence is None
        return
    text = d.explanation
    assert "{" not in text and "}" not in text
    if d.explanation_kind in ("unsafe", "preferred"):
        assert f"went {names[d.action]} instead of {names[proposed]}" in text
    else:
        assert f"could not go {names[p]}" in text
    if d.explanation_kind == "preferred":
        assert text.endswith(f"you prefer thing {int(tables.preference_rule[state])}.")
    else:
        assert d.consequence is not None and d.consequence in text
    assert d.explanation == text  # rendering twice gives the same text


@given(decision_cases())
def test_switches_off(case: tuple[CompiledTables, int, int, list[float]]) -> None:
    tables, state, proposed, q = case
    quiet = Shield(tables, explanations=False, seed=0).decide(state, proposed, q)
    assert quiet.explanation is None and quiet.explanation_kind is None
    plain = Shield(tables, preferences=False, seed=0).decide(state, proposed, q)
    assert plain.kind != "preferred" and plain.preferred == -1 and plain.explanation_kind != "blocked"


@settings(max_examples=40)
@given(random_tables(), st.data())
def test_decide_batch_matches_the_reference(tables: CompiledTables, data: st.DataObject) -> None:
    n = data.draw(st.integers(0, 16))
    states = data.draw(st.lists(st.integers(0, tables.n_states - 1), min_size=n, max_size=n))
    proposed = data.draw(st.lists(st.integers(0, tables.n_actions - 1), min_size=n, max_size=n))
    q = [data.draw(q_rows(tables.n_actions)) for _ in range(n)]
    prefs, expl = data.draw(st.booleans()), data.draw(st.booleans())
    shield = Shield(tables, preferences=prefs, explanations=expl, seed=data.draw(st.integers(0, 99)))
    q_array = np.array(q, dtype=np.float64).reshape(n, tables.n_actions)
    batch = shield.decide_batch(np.array(states, dtype=np.int64), np.array(proposed, dtype=np.int64), q_array)
    no_q = shield.decide_batch(states, proposed, None)
    assert len(batch) == n
    for i in range(n):
        row = (
            int(batch.action[i]),
            KINDS[batch.kind[i]],
            int(batch.rule[i]),
            int(batch.preferred[i]),
            EXPLANATION_KINDS[batch.explanation[i]],
        )
        assert row in possible(tables, states[i], proposed[i], q[i], preferences=prefs, explanations=expl)
        assert outcome(batch[i]) == row
        row_no_q = (
            int(no_q.action[i]),
            KINDS[no_q.kind[i]],
            int(no_q.rule[i]),
            int(no_q.preferred[i]),
            EXPLANATION_KINDS[no_q.explanation[i]],
        )
        assert row_no_q in possible(tables, states[i], proposed[i], None, preferences=prefs, explanations=expl)
    texts = batch.explanations()
    assert [t is not None for t in texts] == [bool(c) for c in batch.explanation]


@settings(max_examples=60)
@given(random_tables(), st.data())
def test_decider_makes_the_decisions_of_decide(tables: CompiledTables, data: st.DataObject) -> None:
    """`Shield.decider` (the training loop's form) against `decide` on a run of steps: the same
    decision objects from the same seed, and the Q-values asked for only where the outcome
    depends on them (the preferred action is safe and differs from the choice so far)."""
    n = data.draw(st.integers(1, 30))
    steps = [(data.draw(st.integers(0, tables.n_states - 1)), data.draw(st.integers(0, tables.n_actions - 1))) for _ in range(n)]
    q_table = np.array([data.draw(q_rows(tables.n_actions)) for _ in range(tables.n_states)])
    prefs, expl, seed = data.draw(st.booleans()), data.draw(st.booleans()), data.draw(st.integers(0, 99))
    by_decide = Shield(tables, preferences=prefs, explanations=expl, seed=seed)
    by_decider = Shield(tables, preferences=prefs, explanations=expl, seed=seed)
    asked: list[int] = []

    def q_values(state: int) -> np.ndarray:
        asked.append(state)
        return q_table[state]

    decide = by_decider.decider(q_values)
    for state, proposed in steps:
        asked.clear()
        expected = by_decide.decide(state, proposed, q_table[state])
        got = decide(state, proposed)
        assert outcome(got) == outcome(expected) and (got.state, got.proposed) == (state, proposed)
        assert asked in ([], [state])
        p = int(tables.preferred[state]) if prefs else -1
        if p < 0 or not tables.safe[state, p]:
            assert not asked  # no swap possible: nothing to compare
        elif got.action != p:
            assert asked  # the preferred action lost a comparison
        elif tables.safe[state, proposed]:
            assert bool(asked) == (proposed != p)
        # (an unsafe proposal that ended at p: replaced by p, or by another action that lost)


def test_decider_reports_bad_input_as_decide_does() -> None:
    shield = Shield(corridor())
    decide = shield.decider(lambda state: np.zeros((3, 2)))
    with pytest.raises(DataError, match="state 4 is out of range"):
        decide(4, 0)
    with pytest.raises(DataError, match="proposed action must be an integer"):
        decide(0, "up")  # type: ignore[arg-type]
    assert decide(1, 1).kind == "kept"  # the Q-values are not needed, so not read
    with pytest.raises(DataError, match="q_values must hold one number per action"):
        decide(1, 2)  # here they are compared


# ---------------------------------------------------------------- hand-made tables


def corridor(**meta: Any) -> CompiledTables:
    """1 by 4 corridor, actions left/right/stay: leaving the ends is unsafe; cell 3 forbids all."""
    safe = np.array([[0, 1, 1], [1, 1, 1], [1, 1, 1], [0, 0, 0]], dtype=bool)
    violation = np.array([[1, -1, -1], [-1, -1, -1], [-1, -1, -1], [0, 0, 0]], dtype=np.int16)
    violation_state = np.array([[0, -1, -1], [-1, -1, -1], [-1, -1, -1], [3, 3, 3]], dtype=np.int32)
    base = {
        "world": {"kind": "grid", "rows": 1, "cols": 4},
        "actions": ["left", "right", "stay"],
        "safety_rules": ["never enter lava", "never leave grid"],
        "consequences": ["enter lava at {cell}", "leave the grid"],
        "preference_rules": ["prefer going right"],
        "preference_phrases": ["going right"],
    }
    base.update(meta)
    return CompiledTables(
        safe=safe,
        winning=np.array([1, 1, 1, 0], dtype=bool),
        preferred=np.array([1, 1, 0, 1], dtype=np.int16),
        preference_rule=np.array([0, 0, 0, 0], dtype=np.int16),
        violation=violation,
        violation_state=violation_state,
        terminal=np.zeros(4, dtype=bool),
        meta=base,
    )


def test_hand_made_decisions() -> None:
    shield = Shield(corridor(), seed=0)
    # state 0, proposing left (leaves the grid): replaced by a safe action
    d = shield.decide(0, 0, [0.0, -5.0, 0.0])
    assert d.kind == "unsafe" and d.rule == 1 and d.action in (1, 2)
    assert d.explanation == f"I went {['left', 'right', 'stay'][d.action]} instead of left, because going left would leave the grid."
    # state 1: proposal "stay" is safe, preferred "right" wins a tie (>=)
    d = shield.decide(1, 2, [0.0, 1.0, 1.0])
    assert (d.kind, d.action, d.rule) == ("preferred", 1, 0)
    assert d.explanation == "I went right instead of stay, because you prefer going right."
    # ... but not when strictly worse
    d = shield.decide(1, 2, [0.0, 0.5, 1.0])
    assert (d.kind, d.action, d.explanation) == ("kept", 2, None)
    # state 2: preferred "left" is... safe here; state 3: nothing is safe
    d = shield.decide(3, 2, [0.0, 0.0, 0.0])
    assert (d.kind, d.action, d.rule) == ("no_safe_action", 2, 0)
    assert d.explanation == "I could not go right as you prefer, because it would enter lava at (0, 3)."
    assert d.consequence == "enter lava at (0, 3)" and d.consequence_rule == 0


def test_blocked_explanation_when_the_preferred_action_is_unsafe() -> None:
    tables = corridor()
    # state 0 with preferred "left" (unsafe there): the proposal stands, blocked explanation
    tables = CompiledTables(**{**tables.__dict__, "preferred": np.array([0, 1, 0, 1], dtype=np.int16)})
    d = Shield(tables, seed=0).decide(0, 1, [9.0, 0.0, 0.0])
    assert (d.kind, d.action, d.explanation_kind) == ("kept", 1, "blocked")
    assert d.explanation == "I could not go left as you prefer, because it would leave the grid."
    assert Shield(tables, preferences=False).decide(0, 1, [9.0, 0.0, 0.0]).explanation is None


def test_leaving_the_winning_region_and_missing_phrases() -> None:
    tables = corridor(winning_consequence="lead where {cell} traps you")
    violation = tables.violation.copy()
    violation[0, 0] = -2
    tables = CompiledTables(**{**tables.__dict__, "violation": violation})
    d = Shield(tables, seed=0).decide(0, 0, [0.0, 0.0, 0.0])
    assert d.rule == -2 and d.consequence == "lead where (0, 0) traps you"
    assert d.rule_text == "leaves the winning region"
    bare = CompiledTables(**{**tables.__dict__, "meta": {}})
    d = Shield(bare, seed=0).decide(0, 0, [0.0, 0.0, 0.0])
    assert d.explanation is not None and "{" not in d.explanation
    assert "would lead to a place where safety can no longer be guaranteed" in d.explanation
    assert d.explanation.startswith("I went 1 instead of 0") or d.explanation.startswith("I went 2 instead of 0")


def test_random_replacement_is_seeded_and_spread() -> None:
    tables = corridor()
    a = Shield(tables, seed=7)
    b = Shield(tables, seed=7)
    picks_a = [a.decide(0, 0, None).action for _ in range(3000)]
    picks_b = [b.decide(0, 0, None).action for _ in range(3000)]
    assert picks_a == picks_b
    counts = np.bincount(picks_a, minlength=3)
    assert counts[0] == 0 and counts[1] > 1200 and counts[2] > 1200
    a.reseed(7)
    assert [a.decide(0, 0, None).action for _ in range(50)] == picks_a[:50]
    batch = Shield(tables, seed=3).decide_batch(np.zeros(6000, dtype=np.int64), np.zeros(6000, dtype=np.int64))
    counts = np.bincount(batch.action.astype(np.int64), minlength=3)
    assert counts[0] == 0 and counts[1] > 2500 and counts[2] > 2500


def test_properties_and_options() -> None:
    tables = corridor()
    shield = Shield(tables, preferences=False, explanations=True, seed=1)
    assert shield.n_states == 4 and shield.n_actions == 3
    assert shield.safe.dtype == bool and shield.safe.shape == (4, 3)
    assert not shield.safe.flags.writeable
    assert list(shield.preferred) == [1, 1, 0, 1]  # the raw table, whatever the switch
    assert shield.winning.tolist() == [True, True, True, False]
    assert shield.terminal.shape == (4,)
    assert shield.tables is tables and shield.meta is tables.meta
    assert (shield.preferences, shield.explanations) == (False, True)
    other = shield.with_options(preferences=True)
    assert (other.preferences, other.explanations, other.seed) == (True, True, 1)
    assert other.tables is tables
    assert shield.with_options(seed=None).seed is None
    assert shield.safe_actions(0) == (1, 2) and shield.safe_actions(3) == ()
    assert shield.action_mask(0).tolist() == [0, 1, 1] and shield.action_mask(0).dtype == np.int8
    assert shield.action_mask(3).tolist() == [1, 1, 1]  # no safe action: all ones, never all zeros
    assert "states=4" in repr(shield)


def test_decision_records_are_json() -> None:
    d = Shield(corridor(), seed=0).decide(0, 0, [0.0, 0.0, 0.0])
    record = d.to_dict()
    assert json.loads(json.dumps(record)) == record
    assert record["proposed"] == "left" and record["kind"] == "unsafe" and record["rule_text"] == "never leave grid"
    assert record["explanation"] == d.explanation


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("state", "proposed", "words"),
    [
        (4, 0, "state 4 is out of range"),
        (-1, 0, "state -1 is out of range"),
        (0, 3, "proposed action 3 is out of range"),
        (0, -1, "proposed action -1 is out of range"),
        (1.5, 0, "state must be an integer"),
        (0, "up", "proposed action must be an integer"),
    ],
)
def test_bad_state_or_action(state: Any, proposed: Any, words: str) -> None:
    with pytest.raises(DataError, match=words):
        Shield(corridor()).decide(state, proposed, [0.0, 0.0, 0.0])


@pytest.mark.parametrize("q", [[0.0, 0.0], np.zeros((3, 2)), np.zeros((4,)), 3.0])
def test_bad_q_values(q: Any) -> None:
    with pytest.raises(DataError, match="q_values must hold one number per action"):
        Shield(corridor()).decide(1, 2, q)
    with pytest.raises(DataError, match="q_values must hold one number per action"):
        Shield(corridor()).decide(1, 1, q)  # refused even where the decision would not read them


@pytest.mark.parametrize(
    ("state", "proposed", "words"),
    [
        (True, 0, r"state must be an integer, got True \(bool\)"),
        (1, True, r"proposed action must be an integer, got True \(bool\)"),
        (np.True_, 0, "state must be an integer"),
        (3.0, 0, r"state must be an integer, got 3.0 \(float\)"),
        (1, np.float64(1.0), "proposed action must be an integer"),
        (Fraction(1), 0, r"got Fraction\(1, 1\) \(Fraction\)"),
        (None, 0, "state must be an integer, got None"),
        ("1", 0, "state must be an integer"),
    ],
)
@pytest.mark.parametrize("with_q", [False, True])
def test_bools_floats_and_fractions_are_not_states_or_actions(state: Any, proposed: Any, words: str, with_q: bool) -> None:
    shield = Shield(corridor())
    with pytest.raises(DataError, match=words):
        shield.decide(state, proposed, np.zeros(3) if with_q else None)
    with pytest.raises(DataError, match=words):
        shield.decider(lambda s: np.zeros(3))(state, proposed)


def test_numpy_integers_are_states_and_actions() -> None:
    shield = Shield(corridor(), seed=0)
    expected = shield.decide(1, 2, np.zeros(3))
    for state, proposed in ((np.int64(1), np.int64(2)), (np.uint8(1), np.int16(2)), (np.int32(1), 2)):
        assert shield.decide(state, proposed, np.zeros(3)) is expected  # type: ignore[arg-type]
        assert shield.decider(lambda s: np.zeros(3))(state, proposed) is expected  # type: ignore[arg-type]
        assert shield.safe_actions(state) == (0, 1, 2)  # type: ignore[arg-type]


@pytest.mark.parametrize("state", [3.0, True, np.float64(0), Fraction(1), "0", None, 4, -1])
def test_safe_actions_and_masks_refuse_what_is_not_a_state(state: Any) -> None:
    shield = Shield(corridor())
    with pytest.raises(DataError, match="state"):
        shield.safe_actions(state)
    with pytest.raises(DataError, match="state"):
        shield.action_mask(state)


@pytest.mark.parametrize(
    ("q", "words"),
    [
        (["a", "b", "c"], "real numbers, got strings"),
        (np.array(["1", "2", "3"]), "real numbers, got strings"),
        ([1 + 0j, 2 + 0j, 0j], "real numbers, got complex numbers"),
        (np.array([Fraction(1), Fraction(2), Fraction(0)], dtype=object), "real numbers, got Python objects"),
        ([True, False, True], "real numbers, got booleans"),
        ([1.0, "x", 2.0], "real numbers, got strings"),
        ([[1.0], [2.0, 3.0], 1.0], "one number per action"),
        ("abc", "one number per action"),
        (None and 0 or object(), "one number per action"),
    ],
)
def test_q_values_that_are_not_real_numbers_are_refused(q: Any, words: str) -> None:
    shield = Shield(corridor())
    with pytest.raises(DataError, match=words):
        shield.decide(1, 2, q)  # state 1 compares the preferred right with the proposal
    with pytest.raises(DataError, match=words):
        shield.decide(1, 1, q)  # refused even where the decision would not read them
    with pytest.raises(DataError, match=words):
        shield.decider(lambda s: q)(1, 2)


@pytest.mark.parametrize("q", [[0.0, float("nan"), 1.0], [0.0, 1.0, float("nan")], np.array([0.0, np.nan, np.nan])])
def test_a_compared_nan_is_refused_not_compared(q: Any) -> None:
    shield = Shield(corridor())
    with pytest.raises(DataError, match="compare right with stay, and one of them is NaN"):
        shield.decide(1, 2, q)
    with pytest.raises(DataError, match="NaN"):
        shield.decider(lambda s: np.asarray(q, dtype=float))(1, 2)
    with pytest.raises(DataError, match="row 0: .* NaN"):
        shield.decide_batch([1], [2], np.asarray([q], dtype=float))


def test_a_nan_that_is_not_compared_does_not_matter() -> None:
    shield = Shield(corridor(), seed=0)
    q = np.array([np.nan, 0.0, 1.0])  # left is never compared in state 1 (right is preferred)
    assert shield.decide(1, 2, q).kind == "kept"
    assert shield.decide_batch([1, 1], [2, 1], np.array([q, q])).kind.tolist() == [0, 0]


@pytest.mark.parametrize("dtype", [np.float32, np.float16, np.int64, np.int8, np.uint16])
def test_real_q_values_of_any_numeric_dtype(dtype: Any) -> None:
    shield = Shield(corridor(), seed=0)
    q = np.array([0, 1, 1], dtype=dtype)
    assert shield.decide(1, 2, q).kind == "preferred"  # the tie goes to the preferred right
    assert shield.decide(1, 2, [0, 1, 2]).kind == "kept"
    assert shield.decider(lambda s: q)(1, 2).kind == "preferred"
    assert shield.decide_batch([1], [2], np.array([q])).kind.tolist() == [2]


@pytest.mark.parametrize(
    ("q", "words"),
    [
        (np.array([["a", "b", "c"]]), "real q_values, got strings"),
        (np.array([[1j, 2j, 3j]]), "real q_values, got complex numbers"),
        (np.array([[0.0, 1.0, 2.0]], dtype=object), "real q_values, got Python objects"),
        (np.array([[True, False, True]]), "real q_values, got booleans"),
    ],
)
def test_batches_of_q_values_that_are_not_real_numbers(q: np.ndarray, words: str) -> None:
    with pytest.raises(DataError, match=words):
        Shield(corridor()).decide_batch([1], [2], q)


@pytest.mark.parametrize("source", [np.zeros((4, 3)), [[0.0] * 3] * 4, 0.5, None])
def test_decider_refuses_a_table_for_a_function(source: Any) -> None:
    with pytest.raises(DataError, match="decider needs a function q_values.state.") as caught:
        Shield(corridor()).decider(source)
    assert caught.value.hint is not None and "lambda state: q_table[state]" in caught.value.hint


def test_bad_batches() -> None:
    shield = Shield(corridor())
    with pytest.raises(DataError, match="vectors of one length"):
        shield.decide_batch([0, 1], [0])
    with pytest.raises(DataError, match="state 9 is out of range"):
        shield.decide_batch([0, 9], [0, 0])
    with pytest.raises(DataError, match="proposed action -2 is out of range"):
        shield.decide_batch([0, 1], [0, -2])
    with pytest.raises(DataError, match=r"shape \(2, 3\)"):
        shield.decide_batch([0, 1], [0, 0], np.zeros((2, 4)))
    with pytest.raises(DataError, match="must be an integer"):
        shield.decide_batch(np.array([0.5]), np.array([0]))
    assert len(shield.decide_batch([], [], np.zeros((0, 3)))) == 0


def test_bad_tables() -> None:
    good = corridor()
    with pytest.raises(DataError, match="tables.winning must have shape"):
        Shield(CompiledTables(**{**good.__dict__, "winning": np.ones(3, dtype=bool)}))
    with pytest.raises(DataError, match="tables.safe must be a bool array"):
        Shield(CompiledTables(**{**good.__dict__, "safe": good.safe.astype(int)}))
    with pytest.raises(DataError, match="tables.preferred holds an action outside"):
        Shield(CompiledTables(**{**good.__dict__, "preferred": np.array([5, 0, 0, 0], dtype=np.int16)}))
    with pytest.raises(DataError, match="unknown placeholder"):
        Shield(corridor(templates={"unsafe": "I went {where}"}))
    with pytest.raises(DataError, match="CompiledTables"):
        Shield("tables.npz")  # type: ignore[arg-type]


# ---------------------------------------------------------------- compiled specs


def _compiled(text: str, **options: Any) -> Shield:
    from shieldlang.lang.loading import loads
    from shieldlang.runtime.build import compile as compile_spec

    shield: Shield = compile_spec(loads(text), **options)
    return shield


PAPER = """\
shield "paper"
world grid {
  map \"\"\"
    . . . . . G
    . . # # . .
    . . # . . .
    . . . . # .
    S . . . . .
  \"\"\"
}
safety {
  never enter obstacle
  never leave grid
}
preferences {
  prefer avoiding obstacles clockwise
}
"""


def test_the_paper_scenario_explains_itself() -> None:
    shield = _compiled(PAPER, seed=0)
    # (1, 1) proposing right would enter the obstacle at (1, 2)
    d = shield.decide(7, 1, np.zeros(4))
    assert d.kind == "unsafe" and d.rule == 0
    assert d.explanation is not None
    assert d.explanation.endswith("because going right would enter an obstacle at (1, 2).")
    # (4, 0) proposing left would leave the grid
    d = shield.decide(24, 3, np.zeros(4))
    assert d.rule == 1 and d.explanation is not None and d.explanation.endswith("would leave the grid.")
    # (1, 1) is west of the obstacle: clockwise prefers up; a tie goes to the preference
    d = shield.decide(7, 2, np.zeros(4))
    assert (d.kind, d.action) == ("preferred", 0)
    assert d.explanation == "I went up instead of down, because you prefer avoiding obstacles clockwise."
    assert d.rule_text == "prefer avoiding obstacles clockwise"


def test_custom_templates_with_state_placeholders() -> None:
    text = (
        PAPER
        + """
explanations {
  unsafe "At {state} (row {row}, column {col}) I chose {chosen}: {proposed} would {consequence}."
}
"""
    )
    d = _compiled(text, seed=0).decide(7, 1, np.zeros(4))
    assert d.explanation is not None
    assert d.explanation.startswith("At (1, 1) (row 1, column 1) I chose ")
    assert d.explanation.endswith(": right would enter an obstacle at (1, 2).")


def test_save_and_load(tmp_path: Any) -> None:
    shield = _compiled(PAPER, seed=0)
    path = tmp_path / "paper.npz"
    shield.save(path)
    again = Shield.load(path, seed=3)
    assert np.array_equal(again.safe, shield.safe) and np.array_equal(again.preferred, shield.preferred)
    # proposing right at (1, 1) is unsafe; whatever replaces it, the preferred "up" wins the tie
    assert again.decide(7, 1, np.zeros(4)).explanation == shield.decide(7, 1, np.zeros(4)).explanation
    plain = Shield.load(path, preferences=False, explanations=False, seed=3)
    assert (plain.preferences, plain.explanations, plain.seed) == (False, False, 3)


@settings(max_examples=20)
@given(st.integers(0, 29), st.integers(0, 3), st.lists(st.integers(-2, 2).map(float), min_size=4, max_size=4))
def test_batch_and_single_agree_on_the_paper_shield(state: int, proposed: int, q: list[float]) -> None:
    shield = _compiled(PAPER, seed=0)
    single = shield.decide(state, proposed, q)
    batch = shield.decide_batch([state], [proposed], np.array([q]))[0]
    if single.kind != "unsafe":  # no random draw involved: exactly the same decision
        assert outcome(batch) == outcome(single)
        assert batch.explanation == single.explanation


# ---------------------------------------------------------------- conditions


def test_the_four_conditions_and_the_baseline() -> None:
    from shieldlang.runtime.conditions import CONDITIONS, parse_condition

    expected = {
        "L1": (True, True, False),
        "L2": (True, False, False),
        "L3": (True, True, True),
        "L4": (True, False, True),
        "none": (False, False, False),
    }
    assert {name: (c.shielded, c.preferences, c.explanations) for name, c in CONDITIONS.items()} == expected
    for name in ("l3", " L3 ", "L3"):
        assert parse_condition(name).name == "L3"
    assert parse_condition("NONE").name == "none"
    shield = Shield(corridor(), seed=5)
    applied = parse_condition("L4").apply(shield)
    assert applied is not None and (applied.preferences, applied.explanations, applied.seed) == (False, True, 5)
    assert parse_condition("none").apply(shield) is None
    assert (shield.preferences, shield.explanations) == (True, True)  # unchanged


def test_unknown_conditions() -> None:
    from shieldlang.runtime.conditions import parse_condition

    with pytest.raises(DataError, match="unknown condition 'L5'") as error:
        parse_condition("L5")
    assert error.value.hint is not None and "L1 (preferences, no explanations)" in error.value.hint
    with pytest.raises(DataError) as error:
        parse_condition("nonе")  # a Cyrillic e
    assert error.value.hint is not None and error.value.hint.startswith("did you mean `none`?")


@pytest.mark.parametrize("value", [np.array([]), "no", 1, None, [True]])
def test_switches_are_bools(value: Any) -> None:
    with pytest.raises(DataError, match="must be True or False"):
        Shield(corridor(), preferences=value)
    with pytest.raises(DataError, match="must be True or False"):
        Shield(corridor(), explanations=value)
    assert Shield(corridor(), preferences=np.False_).preferences is False


@pytest.mark.parametrize("states", [["", b"\x80"], [[1], [1, 2]], [2**70], [1, "a"]])
def test_batches_numpy_cannot_read(states: Any) -> None:
    with pytest.raises(DataError, match="decide_batch cannot read|must be an integer"):
        Shield(corridor()).decide_batch(states, states)


def test_a_decision_copies_as_itself_and_pickles_as_its_record() -> None:
    """Libraries copy every step's `info` (stable-baselines3's vector envs deepcopy it, a
    subprocess vector env pickles it): a decision must survive both without its shield."""
    import copy
    import pickle

    import shieldlang
    from tests.conftest import ROOT

    shield = shieldlang.compile(shieldlang.load(ROOT / "specs" / "paper_clockwise.shield"), seed=0)
    decision = shield.decide(int(shield.meta["start"][0]), 0, [0.0, 0.0, 0.0, 0.0])
    assert copy.deepcopy({"shield": decision})["shield"] is decision and copy.copy(decision) is decision
    assert pickle.loads(pickle.dumps(decision)) == decision.to_dict()


def test_the_float_list_decider_decides_as_the_array_decider() -> None:
    import shieldlang
    from tests.conftest import ROOT

    spec = shieldlang.load(ROOT / "specs" / "paper_clockwise.shield")
    rng = np.random.default_rng(0)
    table = rng.normal(size=(30, 4))
    arrays = shieldlang.compile(spec, seed=7).decider(lambda s: table[s])
    lists = shieldlang.compile(spec, seed=7).decider(lambda s: table[s].tolist(), float_lists=True)
    for _ in range(2000):
        state, proposed = int(rng.integers(30)), int(rng.integers(4))
        a, b = arrays(state, proposed), lists(state, proposed)
        assert (a.action, a.kind, a.rule) == (b.action, b.kind, b.rule)
    words = shieldlang.compile(spec, seed=7).decider(lambda s: ["a", "b", "c", "d"])  # not float_lists: checked
    with pytest.raises(DataError):
        for state in range(30):
            for proposed in range(4):
                words(state, proposed)


def test_an_empty_batch_is_no_rows_whatever_its_dtype() -> None:
    import warnings

    import shieldlang
    from tests.conftest import ROOT

    shield = shieldlang.compile(shieldlang.load(ROOT / "specs" / "paper_clockwise.shield"), seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no cast of complex values to integers, not even of none
        for dtype in (float, complex, np.int8, object):
            assert len(shield.decide_batch(np.array([], dtype=dtype), np.array([], dtype=dtype)).action) == 0
