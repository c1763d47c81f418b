"""Monitors against the trace semantics: every form's flags, position by position, equal the
reference's reading of the trace (tests/temporal_reference.py), and each friendly form's
monitor agrees with its `always` formula's."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldlang.lang import syntax as ast
from shieldlang.lang.syntax import Direction
from shieldlang.synthesis.monitors import (
    Letters,
    Monitor,
    as_formula,
    build_monitor,
    format_formula,
    join,
    ordinal,
    rule_bound,
    temporal_consequence,
    tracker,
)
from tests import temporal_reference as ref
from tests.strategies import label_traces, temporal_rules

LABELS = ("a", "b", "c")
ACTIONS = ("up", "right", "down", "left")


def _alphabet() -> tuple[Letters, dict[frozenset[str], int]]:
    """Letters over a fake world with one state per valuation of a, b, c."""
    states = [frozenset(lab for bit, lab in enumerate(LABELS) if code >> bit & 1) for code in range(8)]
    masks = {lab: np.array([lab in s for s in states]) for lab in LABELS}
    return Letters.of(masks, LABELS, 8, ACTIONS), {s: i for i, s in enumerate(states)}


LETTERS, STATE_OF = _alphabet()


def action_of(direction: object) -> int:
    assert isinstance(direction, Direction)
    return ACTIONS.index(direction.word)


def run(monitor: Monitor, trace: ref.Trace) -> list[int]:
    """The monitor's state after each position of the trace."""
    letter = LETTERS.letter
    states = [int(monitor.initial[letter[STATE_OF[trace[0][0]]]])]
    for labels, action in trace[1:]:
        assert action is not None
        states.append(int(monitor.update[states[-1], letter[STATE_OF[labels]], action]))
    return states


def flags(monitor: Monitor, trace: ref.Trace) -> list[bool]:
    return [bool(monitor.flag[m]) for m in run(monitor, trace)]


@settings(max_examples=300, deadline=None)
@given(temporal_rules(), label_traces())
def test_flags_follow_the_trace_semantics(rule: ast.TemporalRule, trace: ref.Trace) -> None:
    monitor = build_monitor(rule, 0, LETTERS)
    got = flags(monitor, trace)
    first = next((t for t, f in enumerate(got) if f), None)
    assert first == ref.first_violation(rule, trace, action_of)
    if not isinstance(rule, ast.ReachWithin):
        assert got == [ref.flags_at(rule, trace, t, action_of) for t in range(len(trace))]
    assert monitor.n_states <= rule_bound(rule)


@settings(max_examples=200, deadline=None)
@given(temporal_rules(formula_depth=2).filter(lambda r: not isinstance(r, ast.Always)), label_traces())
def test_friendly_forms_agree_with_their_formulas(rule: ast.TemporalRule, trace: ref.Trace) -> None:
    direct = flags(build_monitor(rule, 0, LETTERS), trace)
    through = flags(build_monitor(ast.Always(as_formula(rule)), 0, LETTERS), trace)
    if isinstance(rule, ast.ReachWithin):
        first = next((t for t, f in enumerate(direct) if f), None)
        assert first == next((t for t, f in enumerate(through) if f), None)
    else:
        assert direct == through


@settings(max_examples=100, deadline=None)
@given(st.lists(temporal_rules(formula_depth=2), min_size=1, max_size=3), label_traces())
def test_the_joint_monitor_reports_the_lowest_rule_broken(rules: list[ast.TemporalRule], trace: ref.Trace) -> None:
    parts = [build_monitor(rule, i, LETTERS) for i, rule in enumerate(rules)]
    joint = join([*parts, tracker("a", LETTERS)], LETTERS)
    letter = LETTERS.letter
    m = int(joint.initial[letter[STATE_OF[trace[0][0]]]])
    for t in range(len(trace)):
        if t:
            labels, action = trace[t]
            m = int(joint.update[m, letter[STATE_OF[labels]], action])
        broken = [
            i for i, rule in enumerate(rules) if ref.flags_at(rule, trace[: t + 1], t, action_of) and not isinstance(rule, ast.ReachWithin)
        ]
        if not any(isinstance(r, ast.ReachWithin) for r in rules):
            assert int(joint.violated[m]) == (min(broken) if broken else -1)
        assert bool(joint.visited("a")[m]) == any("a" in trace[u][0] for u in range(t + 1))


@pytest.mark.parametrize(
    ("rule", "states"),
    [
        (ast.NeverEnterVisiting("a", "b"), 3),
        (ast.NeverEnterVisiting("a", "b", after=True), 3),
        (ast.NeverEnterMoreThan("a", 2), 6),
        (ast.NeverStayFor("a", 3), 5),
        (ast.ReachWithin("a", "b", 20), 22),
    ],
)
def test_friendly_monitors_are_small(rule: ast.TemporalRule, states: int) -> None:
    assert build_monitor(rule, 0, LETTERS).n_states == states


def test_the_counter_counts_entries_not_positions() -> None:
    rule = ast.NeverEnterMoreThan("a", 1)
    monitor = build_monitor(rule, 0, LETTERS)
    a, none = frozenset({"a"}), frozenset[str]()
    # In a for three positions is one entry; out and back in is the second: the violation.
    trace = [(a, None), (a, 0), (a, 0), (none, 0), (a, 0)]
    assert flags(monitor, trace) == [False, False, False, False, True]
    assert monitor.names[run(monitor, trace)[-1]] == "entering a a second time (at most 1)"


def test_a_deadline_counts_from_every_visit_and_resets_on_the_target() -> None:
    monitor = build_monitor(ast.ReachWithin("a", "b", 2), 0, LETTERS)
    a, b, none = frozenset({"a"}), frozenset({"b"}), frozenset[str]()
    assert flags(monitor, [(a, None), (none, 0), (none, 0)]) == [False, False, True]
    assert flags(monitor, [(a, None), (none, 0), (b, 0), (none, 0), (none, 0)]) == [False] * 5
    # A visit to the target at the trigger itself discharges it at once.
    assert flags(monitor, [(a | b, None), (none, 0), (none, 0)]) == [False] * 3


def test_did_reads_the_move_into_the_position() -> None:
    rule = ast.Always(ast.FormulaNot(ast.FormulaDid(Direction.DOWN)))
    monitor = build_monitor(rule, 0, LETTERS)
    none = frozenset[str]()
    assert flags(monitor, [(none, None), (none, 0), (none, 2)]) == [False, False, True]


def test_consequences_name_the_history() -> None:
    regions = frozenset({"kitchen", "doorway", "dock", "wet_floor", "charger"})
    assert (
        temporal_consequence(ast.NeverEnterVisiting("kitchen", "charger"), regions)
        == "enter the kitchen at {cell} before visiting the charger"
    )
    assert temporal_consequence(ast.NeverEnterMoreThan("doorway", 2), regions) == "enter the doorway at {cell} a third time (at most 2)"
    assert temporal_consequence(ast.ReachWithin("parcel", "dock", 20), regions) == "leave too little time to reach the dock within 20 steps"
    assert temporal_consequence(ast.NeverStayFor("wet_floor", 3), regions) == "stay in the wet floor for more than 3 steps"
    assert ordinal(12) == "12th" and ordinal(21) == "21st" and ordinal(3) == "third"


def test_formulas_print_with_the_parentheses_they_need() -> None:
    f = ast.FormulaBinary(
        "and", ast.FormulaBinary("or", ast.FormulaIn("a"), ast.FormulaIn("b")), ast.FormulaUnary("once", ast.FormulaIn("c"), 3)
    )
    assert format_formula(f) == "(in a or in b) and once within 3 in c"
    g = ast.FormulaBinary("implies", ast.FormulaBinary("implies", ast.FormulaIn("a"), ast.FormulaIn("b")), ast.FormulaIn("c"))
    assert format_formula(g) == "(in a implies in b) implies in c"
