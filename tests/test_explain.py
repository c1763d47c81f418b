"""Explanations: templates, every placeholder of docs/language.md, consequences and fallbacks."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from shieldlang.errors import DataError
from shieldlang.runtime.explain import (
    DEFAULT_TEMPLATES,
    PLACEHOLDERS,
    Explainer,
    compile_template,
    render_template,
)
from shieldlang.tables.compiled import CompiledTables
from shieldlang.tables.render import FALLBACK_CONSEQUENCE


def tables(meta: dict[str, Any], n_states: int = 6, n_actions: int = 4) -> CompiledTables:
    violation = np.full((n_states, n_actions), -1, dtype=np.int16)
    violation[1, 1] = 0
    violation[1, 2] = 1
    violation[1, 3] = -2
    violation[2, 0] = 7  # no such rule
    violation_state = np.full((n_states, n_actions), -1, dtype=np.int32)
    violation_state[1, 1] = 5
    violation_state[1, 3] = 4
    return CompiledTables(
        safe=np.ones((n_states, n_actions), dtype=bool),
        winning=np.ones(n_states, dtype=bool),
        preferred=np.array([1] + [-1] * (n_states - 1), dtype=np.int16),
        preference_rule=np.array([0] + [-1] * (n_states - 1), dtype=np.int16),
        violation=violation,
        violation_state=violation_state,
        terminal=np.zeros(n_states, dtype=bool),
        meta=meta,
    )


GRID_META: dict[str, Any] = {
    "world": {"kind": "grid", "rows": 2, "cols": 3},
    "actions": ["up", "right", "down", "left"],
    "consequences": ["enter an obstacle at {cell}", "leave the grid"],
    "winning_consequence": "lead to a trap near {cell}",
    "preference_phrases": ["going around things clockwise"],
    "templates": {"unsafe": "u {chosen} {proposed} {consequence}"},
}


def test_every_placeholder_renders_in_a_grid() -> None:
    explainer = Explainer(tables(GRID_META))
    values = explainer.values("unsafe", 1, 0, 1, -1)
    assert set(values) == set(PLACEHOLDERS)
    assert values["chosen"] == "up" and values["proposed"] == "right"
    assert values["consequence"] == "enter an obstacle at (1, 2)"  # violation_state 5 = (1, 2)
    assert (values["state"], values["row"], values["col"]) == ("(0, 1)", "0", "1")
    every = " ".join("{" + p + "}" for p in PLACEHOLDERS)
    text = render_template(every, explainer.values("blocked", 0, 2, 2, 1))
    assert "{" not in text and "}" not in text
    assert text.split()[:3] == ["down", "down", "right"]


def test_consequences_and_their_fallbacks() -> None:
    explainer = Explainer(tables(GRID_META))
    assert explainer.consequence(1, 1) == "enter an obstacle at (1, 2)"
    assert explainer.consequence(1, 2) == "leave the grid"
    assert explainer.consequence(1, 3) == "lead to a trap near (1, 1)"  # -2: winning_consequence
    assert explainer.consequence(2, 0) == FALLBACK_CONSEQUENCE  # a rule index with no phrase
    assert explainer.consequence_rule(1, 3) == -2


def test_default_templates_and_a_world_without_rows() -> None:
    meta = {"world": {"kind": "gym", "id": "X-v0", "options": {}}, "actions": ["a", "b", "c", "d"]}
    explainer = Explainer(tables(meta))
    assert explainer.templates == dict(DEFAULT_TEMPLATES)
    values = explainer.values("preferred", 4, 1, 0, 1)
    assert (values["state"], values["row"], values["col"]) == ("state 4", "4", "0")
    assert values["preference"] == "going b"  # no phrases in meta: the preferred action's name
    assert explainer.render("preferred", 4, 1, 0, 1) == "I went b instead of a, because you prefer going b."
    gym_with_shape = {**meta, "world": {"kind": "gym", "id": "X-v0", "rows": 2, "cols": 3}}
    assert Explainer(tables(gym_with_shape)).state_name(4) == "(1, 1)"


def test_no_action_names_means_numbers() -> None:
    explainer = Explainer(tables({}))
    assert explainer.action_names == ("0", "1", "2", "3")
    assert explainer.render("unsafe", 1, 0, 2, -1).startswith("I went 0 instead of 2")


def test_preference_phrases_from_rules_when_phrases_are_missing() -> None:
    explainer = Explainer(tables({"preference_rules": ["prefer going north"]}))
    assert explainer.preference(0, 1) == "going north"


def test_literal_braces() -> None:
    assert render_template("{{x}} {chosen}}}", {"chosen": "up"}) == "{x} up}"


@pytest.mark.parametrize(
    ("template", "code"),
    [
        ("I went {where}", "template-unknown-placeholder"),
        ("I went {chosen", "template-unclosed-brace"),
        ("I went chosen}", "template-stray-brace"),
        ("I went \\{chosen\\}", "template-backslash-brace"),
        ("I went { chosen }", "template-unknown-placeholder"),
    ],
)
def test_bad_templates(template: str, code: str) -> None:
    # The codes are the checker's own: one template parser (shieldlang.lang.templates), one verdict.
    with pytest.raises(DataError) as info:
        compile_template(template)
    assert info.value.code == code


def test_bad_template_meta() -> None:
    with pytest.raises(DataError, match="unknown kind 'praise'"):
        Explainer(tables({"templates": {"praise": "well done"}}))
    with pytest.raises(DataError, match="must be a string"):
        Explainer(tables({"templates": {"unsafe": 3}}))
    with pytest.raises(DataError, match="names 2 actions"):
        Explainer(tables({"actions": ["a", "b"]}))
    with pytest.raises(DataError, match="no explanation kind"):
        Explainer(tables({})).render("happy", 0, 0, 0, 0)


@given(
    st.lists(
        st.one_of(
            st.sampled_from(["{" + p + "}" for p in PLACEHOLDERS]),
            st.text(alphabet=st.characters(blacklist_characters="{}"), max_size=8),
            st.sampled_from(["{{", "}}"]),
        ),
        max_size=12,
    )
)
def test_any_valid_template_renders_completely(pieces: list[str]) -> None:
    template = "".join(pieces)
    explainer = Explainer(tables({**GRID_META, "templates": {"unsafe": template}}))
    text = explainer.render("unsafe", 1, 0, 1, 0)
    expected = template
    for name, value in explainer.values("unsafe", 1, 0, 1, 0).items():
        expected = expected.replace("{" + name + "}", value)
    # literal braces are the only braces that may remain
    assert text.count("{") == template.count("{{") and text.count("}") == template.count("}}")
    if "{{" not in template and "}}" not in template:
        assert text == expected
