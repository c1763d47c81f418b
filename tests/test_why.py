"""`shield.why`: verdicts, witnesses and their faithfulness (docs/explanations.md)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import shieldlang
from shieldlang.errors import DataError
from shieldlang.lang.loading import load, loads
from shieldlang.runtime.faithful import Unfaithful, check_why
from shieldlang.runtime.why import Why
from shieldlang.synthesis.compiler import compile_tables
from shieldlang.testing import specs
from tests.strategies import trap_specs

ROOT = Path(__file__).resolve().parent.parent
SPECS = sorted((ROOT / "specs").glob("*.shield"))

LANE = """shield "lane"

world grid {
  map \"\"\"
    S . . . .
    . . . . .
    . # . # .
    . # . # .
    . # # # G
  \"\"\"
  region lane cells (1, 2), (2, 2), (3, 2)
}

safety {
  never enter obstacle
  never leave grid
  never go north in lane
}

preferences {
  prefer avoiding obstacles clockwise
}
"""


def every_answer(spec):  # type: ignore[no-untyped-def]
    result = compile_tables(spec)
    shield = shieldlang.Shield(result.tables)
    for state in range(shield.n_states):
        for action in range(shield.n_actions):
            yield shield.why(state, action), result


def test_a_move_into_a_trap_names_the_witness() -> None:
    shield = shieldlang.compile(loads(LANE, "lane.shield"))
    assert shield.forced_in is not None
    assert shield.forced_in.reshape(5, 5)[1:4, 2].tolist() == [-1, 2, 1]
    why = shield.why(7, 2)  # (1, 2), down into the one-way part of the lane
    assert why.verdict == "unsafe"
    assert why.path == (7, 12, 17, 17) and why.actions == (2, 2, 0)
    assert why.rule == 2 and why.rule_text == "never go north in lane"
    assert why.text == (
        "going down is unsafe: it would lead to (2, 2), from where every way on would, within 2 moves, "
        "go up in the lane (for example: down to (3, 2), then up at (3, 2))"
    )
    assert len(why.actions) == 1 + int(shield.forced_in[why.path[1]])


def test_verdicts_of_one_state() -> None:
    shield = shieldlang.compile(loads(LANE, "lane.shield"))
    up, right, down, left = (shield.why(6, a) for a in range(4))  # (1, 1), north of an obstacle
    assert shield.why(0, 0).path == (0, 0) and shield.why(0, 0).text == "going up is unsafe: it would leave the grid"
    assert right.verdict == "preferred" and right.rule == 0 and right.rule_text == "prefer avoiding obstacles clockwise"
    assert right.text == "going right is preferred: avoiding obstacles clockwise, circling the obstacle at (2, 1)"
    assert down.verdict == "unsafe" and down.path == (6, 11) and down.rule == 0
    assert down.text == "going down is unsafe: it would enter an obstacle at (2, 1)"
    assert up.verdict == left.verdict == "safe" and up.path == (6,) and up.actions == ()
    q = np.zeros(4)
    q[0] = 1.0
    assert (
        shield.why(6, 0, q).text == "going up is safe and kept: its Q-value 1 beats the preferred right's 0 (avoiding obstacles clockwise)"
    )
    q[:] = 0
    assert shield.why(6, 0, q).text == (
        "going up is safe, but the shield would go right instead (avoiding obstacles clockwise): its Q-value 0 is at least up's 0"
    )
    assert "whenever its Q-value is at least up's" in up.text
    # the decision agrees with the answer
    assert shield.decide(6, 0, q).action == 1


def test_why_refuses_bad_input() -> None:
    shield = shieldlang.compile(loads(LANE, "lane.shield"))
    with pytest.raises(DataError, match="out of range"):
        shield.why(0, 4)
    with pytest.raises(DataError, match="out of range"):
        shield.why(25, 0)
    with pytest.raises(DataError, match="one number per action"):
        shield.why(0, 0, [1.0])
    with pytest.raises(DataError, match="integer"):
        shield.why(0, True)


@pytest.mark.parametrize("path", SPECS, ids=lambda p: p.stem)
def test_every_answer_of_every_spec_is_faithful(path: Path) -> None:
    spec = load(path)
    for why, result in every_answer(spec):
        check_why(why, result.tables, result.world, spec.safety_rules)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(specs(), st.data())
def test_random_specs_answer_faithfully(spec, data) -> None:  # type: ignore[no-untyped-def]
    result = compile_tables(spec)
    shield = shieldlang.Shield(result.tables)
    state = data.draw(st.integers(0, shield.n_states - 1))
    for action in range(shield.n_actions):
        check_why(shield.why(state, action), result.tables, result.world, spec.safety_rules)
    for why, _ in every_answer(spec):
        check_why(why, result.tables, result.world, spec.safety_rules)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(trap_specs())
def test_forced_runs_answer_faithfully(spec) -> None:  # type: ignore[no-untyped-def]
    for why, result in every_answer(spec):
        check_why(why, result.tables, result.world, spec.safety_rules)


def test_a_wrong_explanation_is_caught() -> None:
    spec = loads(LANE, "lane.shield")
    result = compile_tables(spec)
    shield = shieldlang.Shield(result.tables)
    why = shield.why(7, 2)
    lies: list[Why] = [
        dataclasses.replace(why, path=why.path[:-1], actions=why.actions[:-1]),  # stops before the violation
        dataclasses.replace(why, path=(7, 8, 17, 17)),  # teleports
        dataclasses.replace(why, rule=0),  # names the wrong rule
        dataclasses.replace(why, verdict="blocked"),  # right is preferred there, not down
        dataclasses.replace(shield.why(0, 1), verdict="unsafe"),
    ]
    for lie in lies:
        with pytest.raises(Unfaithful):
            check_why(lie, result.tables, result.world, spec.safety_rules)
    check_why(why, result.tables, result.world, spec.safety_rules)


def test_an_artifact_without_witnesses_still_loads_and_explains(tmp_path: Path) -> None:
    result = compile_tables(loads(LANE, "lane.shield"))
    old = dataclasses.replace(result.tables, forced_in=None, witness_action=None, witness_next=None)
    shieldlang.Shield(old).save(tmp_path / "old.npz")
    loaded = shieldlang.Shield.load(tmp_path / "old.npz")
    assert loaded.forced_in is None and not loaded.tables.has_witnesses
    why = loaded.why(7, 2)
    assert why.verdict == "unsafe" and why.path == (7, 12) and why.rule == -2
    assert why.text == "going down is unsafe: it would lead to (2, 2), from where an obstacle can no longer be avoided"
    # the checksum of an artifact written before the witness arrays is what it always was
    again = shieldlang.Shield.load(tmp_path / "old.npz", spec=loads(LANE, "lane.shield"))
    assert again.why(7, 2) == why
    shieldlang.Shield(result.tables).save(tmp_path / "new.npz")
    assert shieldlang.Shield.load(tmp_path / "new.npz").why(7, 2).path == (7, 12, 17, 17)


class _ShortWitnessShield(shieldlang.Shield):
    """A test double whose explanations stop one move before the violation."""

    def why(self, state, action, q_values=None):  # type: ignore[no-untyped-def]
        answer = super().why(state, action, q_values)
        if len(answer.actions) > 1:
            return dataclasses.replace(answer, path=answer.path[:-1], actions=answer.actions[:-1])
        return answer


def test_verify_reports_an_unfaithful_explanation() -> None:
    from shieldlang.testing import verify

    spec = loads(LANE, "lane.shield")
    assert verify(spec, examples=30).ok
    report = verify(spec, shield=_ShortWitnessShield(compile_tables(spec).tables), examples=30)
    failed = [r for r in report.results if not r.ok]
    assert [r.name for r in failed] == ["explanations"]
    assert "the last move is not one `never go north in lane` forbids" in (failed[0].message or "")


def test_taxi_explains_itself_in_words() -> None:
    pytest.importorskip("gymnasium")
    shield = shieldlang.compile(load(ROOT / "specs" / "taxi.shield"))
    why = shield.why(314, 5)  # dropoff
    assert why.text == (
        "dropping off the passenger is unsafe: it would risk an illegal transition at row 3, column 0, passenger at B, destination Y"
    )
    decision = shield.decide(314, 5)
    assert decision.explanation is not None
    assert "dropping off the passenger would risk" in decision.explanation and "state 314" not in decision.explanation
    assert "going dropoff" not in decision.explanation
