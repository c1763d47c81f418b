"""`shieldlang.parse_preference`: one free sentence -> one preference rule."""

from __future__ import annotations

import pytest

import shieldlang
from shieldlang.errors import SpecError
from shieldlang.lang import syntax as ast

UP, DOWN = ast.Direction.UP, ast.Direction.DOWN
CW, ACW = ast.Rotation.CLOCKWISE, ast.Rotation.ANTICLOCKWISE


@pytest.mark.parametrize(
    "sentence, rule",
    [
        ("go around the obstacles clockwise", ast.PreferAvoiding(CW)),
        ("Go around the obstacles clockwise.", ast.PreferAvoiding(CW)),
        ("avoid obstacles anti clockwise", ast.PreferAvoiding(ACW)),
        ("avoid the obstacles in an anticlockwise direction", ast.PreferAvoiding(ACW)),
        ("I'd like it to head north", ast.PreferDirection(UP)),
        ("I would like the robot to go towards the north of the map", ast.PreferDirection(UP)),
        ("please move south", ast.PreferDirection(DOWN)),
        ("the robot should navigate towards the south", ast.PreferDirection(DOWN)),
        ("prefer going north", ast.PreferDirection(UP)),
        ("go to the goal", ast.PreferTowardsGoal()),
        ("head towards the goal", ast.PreferTowardsGoal()),
        ("stay away from the humans", ast.PreferAwayFrom("humans")),
        ("keep away from kitchen", ast.PreferAwayFrom("kitchen")),
        ("circle obstacles counter-clockwise", ast.PreferAvoiding(ACW)),
        ("go north in the kitchen", ast.PreferDirection(UP, "kitchen")),
    ],
)
def test_sentences(sentence: str, rule: ast.PreferenceRule | None) -> None:
    if rule is None:
        with pytest.raises(SpecError):
            shieldlang.parse_preference(sentence)
    else:
        assert shieldlang.parse_preference(sentence) == rule


@pytest.mark.parametrize("sentence", ["", "dance", "go sideways", "prefer"])
def test_nonsense_is_a_spec_error_with_a_hint(sentence: str) -> None:
    with pytest.raises(SpecError) as info:
        shieldlang.parse_preference(sentence)
    assert info.value.hint and "clockwise" in info.value.hint


@pytest.mark.parametrize(
    "sentence",
    [
        "do not go north",
        "never go north",
        "I prefer it not to go north",
        "don't head north",
        "the robot shouldn't go around the obstacles clockwise",
        "Do NOT stay away from the humans",
        "never enter obstacle",
    ],
)
def test_a_negation_is_refused_never_inverted(sentence: str) -> None:
    with pytest.raises(SpecError) as info:
        shieldlang.parse_preference(sentence)
    assert info.value.code == "negated-preference"
    assert info.value.hint and "never go" in info.value.hint


@pytest.mark.parametrize("sentence", ["head north", "go towards the goal", "stay away from the notebooks"])
def test_words_that_only_contain_a_negation_are_fine(sentence: str) -> None:
    shieldlang.parse_preference(sentence)
