"""The whole compiler: tables against the reference, meta, warnings, strict mode, `compile`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from shieldlang.errors import SpecError
from shieldlang.lang import syntax as ast
from shieldlang.synthesis.compiler import CompileResult, compile_tables, name_states
from shieldlang.tables.compiled import FORMAT
from tests import reference as ref
from tests.reference import grid_from_rows, make_spec, strategies

ROOT = Path(__file__).resolve().parent.parent
GRIDS, SAFETY_RULES, PREFERENCE_RULES = strategies()
SPECS = sorted((ROOT / "specs").glob("*.shield"))


def messages(result: CompileResult) -> list[str]:
    return [d.message for d in result.diagnostics]


@given(GRIDS, SAFETY_RULES, st.sampled_from([None, 1]), PREFERENCE_RULES)
def test_tables_match_reference(grid, safety, lookahead, preferences) -> None:  # type: ignore[no-untyped-def]
    spec = make_spec(grid, safety, lookahead, preferences)
    result = compile_tables(spec)
    tables = result.tables
    world = ref.grid_world(grid)
    want = ref.safety(world, safety, lookahead)
    preferred, chosen_by = ref.preferences(world, preferences, want.safe)
    assert tables.safe.tolist() == want.safe
    assert tables.winning.tolist() == want.winning
    assert tables.violation.tolist() == want.violation
    assert tables.violation_state.tolist() == want.violation_state
    assert tables.preferred.tolist() == preferred
    assert tables.preference_rule.tolist() == chosen_by
    assert tables.terminal.tolist() == world.terminal
    meta = tables.meta
    assert meta["format"] == FORMAT
    assert len(meta["safety_rules"]) == len(meta["consequences"]) == len(safety)
    assert len(meta["preference_rules"]) == len(meta["preference_phrases"]) == len(preferences)
    json.dumps(meta.to_json())  # JSON-able
    assert all(d.severity == "warning" for d in result.diagnostics)


def test_meta_of_the_paper_spec() -> None:
    grid = grid_from_rows([".....G", "..##..", "..#...", "....#.", "S....."])
    spec = make_spec(
        grid, (ast.NeverEnter("obstacle"), ast.NeverLeaveGrid()), None, (ast.PreferAvoiding(ast.Rotation.CLOCKWISE),), name="paper"
    )
    meta = compile_tables(spec).tables.meta
    assert meta["name"] == "paper"
    assert meta["spec_sha256"] == spec.sha256
    assert meta["world"] == {"kind": "grid", "rows": 5, "cols": 6}
    assert meta["actions"] == ["up", "right", "down", "left"]
    assert meta["lookahead"] is None
    assert meta["safety_rules"] == ["never enter obstacle", "never leave grid"]
    assert meta["consequences"] == ["enter an obstacle at {cell}", "leave the grid"]
    assert meta["winning_consequence"] == "lead to a place where an obstacle can no longer be avoided"
    assert meta["preference_rules"] == ["prefer avoiding obstacles clockwise"]
    assert meta["preference_phrases"] == ["avoiding obstacles clockwise"]
    assert set(meta["templates"]) == {"unsafe", "preferred", "blocked"}
    assert meta["start"] == [24]
    assert meta["cells"][0] == ".....G" and meta["cells"][4] == "S....."


def test_warns_about_a_start_in_a_trap() -> None:
    # The start's row is a one-way street (never go left) that ends in a dead end.
    grid = grid_from_rows(["S..", "###", "..G"])
    rules = (ast.NeverEnter("obstacle"), ast.NeverLeaveGrid(), ast.NeverGo(ast.Direction.LEFT, "free"))
    result = compile_tables(make_spec(grid, rules))
    text = "\n".join(messages(result))
    assert "the start (0, 0) is outside the winning region" in text
    assert "1 state reachable from the start has no safe action: (0, 2)" in text
    assert "no goal can be reached from the start by safe moves" in text


def test_warning_lists_are_capped() -> None:
    grid = grid_from_rows(["S" + "." * 20, "#" * 21, "G" + "." * 20])
    rules = (ast.NeverEnter("obstacle"), ast.NeverLeaveGrid(), ast.NeverGo(ast.Direction.LEFT, "free"))
    result = compile_tables(make_spec(grid, rules))
    assert any("and 12 more" in m for m in messages(result))
    assert name_states(result.world, np.arange(3)) == "(0, 0), (0, 1), (0, 2)"


def test_warns_about_preferences_that_never_apply_or_are_shadowed() -> None:
    grid = grid_from_rows(["S..", "...", "..G"])
    rules = (
        ast.PreferAvoiding(ast.Rotation.CLOCKWISE),
        ast.PreferDirection(ast.Direction.UP),
        ast.PreferDirection(ast.Direction.DOWN),
    )
    result = compile_tables(make_spec(grid, (ast.NeverLeaveGrid(),), None, rules))
    text = "\n".join(messages(result))
    assert "`prefer avoiding obstacles clockwise` never applies" in text
    assert "`prefer going south` is never used" in text
    assert "`prefer going north` chooses an unsafe action in 3 reachable states: (0, 0), (0, 1), (0, 2)" in text


def test_no_warnings_for_a_clean_spec() -> None:
    grid = grid_from_rows(["S.", ".G"])
    result = compile_tables(make_spec(grid, (ast.NeverLeaveGrid(),), None, (ast.PreferTowardsGoal(),)))
    assert result.diagnostics == []


def test_warnings_point_at_the_responsible_rule() -> None:
    text = '''shield "t"
world grid {
  map """
    S . #
    # # G
  """
}
safety {
  never enter obstacle
  never leave grid
  never go left in free
}
'''
    from shieldlang.lang import loading as frontend

    spec = frontend.loads(text, "t.shield")
    result = compile_tables(spec)
    stuck = [d for d in result.diagnostics if "no safe action" in d.message]
    assert stuck and stuck[0].line == 9 and stuck[0].filename == "t.shield"  # never enter obstacle
    assert "^" in stuck[0].format()
    goal = [d for d in result.diagnostics if "no goal" in d.message]
    assert goal and goal[0].line == 5  # the map row that holds the goal


def test_strict_compile_raises_spec_error() -> None:
    from shieldlang.runtime.build import compile

    grid = grid_from_rows(["S..", "###", "..G"])
    spec = make_spec(grid, (ast.NeverEnter("obstacle"), ast.NeverLeaveGrid()))
    with pytest.raises(SpecError) as error:
        compile(spec, strict=True)
    assert all(d.severity == "error" for d in error.value.diagnostics)
    shield = compile(spec, preferences=False, explanations=False, seed=3)
    assert shield.safe.shape == (9, 4)
    assert not shield.preferences and not shield.explanations


@pytest.mark.parametrize("path", SPECS, ids=[p.name for p in SPECS])
def test_every_example_spec_compiles(path: Path) -> None:
    from shieldlang.lang import loading as frontend

    spec = frontend.load(path)
    result = compile_tables(spec)
    tables = result.tables
    n = tables.n_states
    assert tables.safe.shape == (n, len(tables.meta["actions"]))
    assert tables.preferred.max() < tables.n_actions
    assert (tables.violation[tables.safe] == -1).all() and (tables.violation[~tables.safe] != -1).all()
    probabilistic = any(isinstance(r, ast.NeverEnter) and r.probability is not None for r in spec.safety_rules)
    if not probabilistic:  # a bound on risk lets safe moves slip out of the winning region
        world = result.world
        stays = (~(world.probability > 0) | tables.winning[world.next_state]).all(axis=2)
        moving = tables.winning & ~tables.terminal
        assert (tables.safe[moving] <= stays[moving]).all()


def test_compile_accepts_a_path() -> None:
    from shieldlang.runtime.build import compile

    shield = compile(ROOT / "specs" / "paper_clockwise.shield")
    assert shield.n_states == 30
    assert shield.meta["name"] == "paper-clockwise"


@given(st.integers(1, 12), st.integers(1, 3), st.integers(1, 3), st.data())
def test_forward_reachable_matches_a_plain_search(n: int, n_actions: int, k: int, data: st.DataObject) -> None:
    """The warnings' forward search (a sentinel state for slots that do not step) against a
    plain worklist over Python lists."""
    from shieldlang.worlds.graph import forward_reachable

    nxt = np.array(data.draw(st.lists(st.integers(0, n - 1), min_size=n * n_actions * k, max_size=n * n_actions * k)), dtype=np.int32)
    nxt = nxt.reshape(n, n_actions, k)
    step = np.array(data.draw(st.lists(st.booleans(), min_size=nxt.size, max_size=nxt.size))).reshape(nxt.shape)
    start = np.array(data.draw(st.lists(st.integers(0, n - 1), min_size=1, max_size=3)))
    seen = set(start.tolist())
    todo = list(seen)
    while todo:
        s = todo.pop()
        for a in range(n_actions):
            for j in range(k):
                t = int(nxt[s, a, j])
                if step[s, a, j] and t not in seen:
                    seen.add(t)
                    todo.append(t)
    assert forward_reachable(nxt, step, start).tolist() == [s in seen for s in range(n)]
