"""The compiler's preference diagnostics, as golden files, and `shieldlang check` showing them.

Each `tests/warnings/NAME.shield` has its expected warnings, formatted as the commands print
them, in `tests/warnings/NAME.expected`. After an intended change of wording, rewrite them with

    SHIELDLANG_REGOLD=1 .venv/bin/python -m pytest tests/test_warnings.py -p no:xdist
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings

from shieldlang.lang.loading import load, loads
from shieldlang.synthesis.compiler import compile_tables, preference_loops, world_model
from tests.conftest import ROOT, assert_no_traceback, run_shieldlang
from tests.strategies import warning_grids

FOLDER = ROOT / "tests" / "warnings"
CASES = sorted(FOLDER.glob("*.shield"))


def _formatted(path: Path) -> str:
    spec = load(path)
    text = "\n".join(d.format() for d in compile_tables(spec).diagnostics)
    return text.replace(str(path), f"tests/warnings/{path.name}") + "\n"


@pytest.mark.parametrize("path", CASES, ids=[p.stem for p in CASES])
def test_golden_warnings(path: Path) -> None:
    expected = path.with_suffix(".expected")
    got = _formatted(path)
    if os.environ.get("SHIELDLANG_REGOLD"):
        expected.write_text(got)
    assert got == expected.read_text()


def test_every_golden_case_warns() -> None:
    assert len(CASES) >= 4
    for path in CASES:
        assert "warning:" in path.with_suffix(".expected").read_text(), path


def test_a_loop_names_its_cells_and_both_rules_in_the_users_words() -> None:
    text = _formatted(FOLDER / "loop.shield")
    assert "(1, 1) -> (1, 2) -> (1, 1)" in text
    assert "`prefer going east in westside` and `prefer heading west`" in text  # as written, not canonical


def test_warnings_quote_the_users_own_text() -> None:
    text = _formatted(FOLDER / "shadowed.shield")
    assert "`prefer heading down` is never used" in text  # written `prefer   heading   down`
    assert "going south" not in text


def test_check_shows_compile_warnings_and_still_passes() -> None:
    result = run_shieldlang("check", str(FOLDER / "unreachable_goal.shield"), str(FOLDER / "loop.shield"))
    assert_no_traceback(result)
    assert result.returncode == 0
    assert "warning: no goal can be reached from the start by safe moves" in result.stderr
    assert "warning: preferred moves go round in a loop" in result.stderr
    assert "2 of 2 files ok" in result.stdout


def test_the_shipped_paper_map_warns_about_the_anticlockwise_pocket() -> None:
    """docs/paper.md: anticlockwise turns the robot west into the pocket between the obstacles."""
    text = "\n".join(d.message for d in compile_tables(load(ROOT / "specs" / "paper_anticlockwise.shield")).diagnostics)
    assert "loop that never reaches a goal: (2, 3) -> (2, 4) -> (2, 3)" in text
    clockwise = compile_tables(load(ROOT / "specs" / "paper_clockwise.shield")).diagnostics
    assert not any("loop" in d.message for d in clockwise)


# ------------------------------------------------------------------ loops against a naive walk


def _naive_loops(successor: list[int]) -> set[frozenset[int]]:
    """Every loop of two or more states of a graph with at most one edge per state (-1: none),
    found by walking from every state and remembering the path."""
    found: set[frozenset[int]] = set()
    for start in range(len(successor)):
        path: list[int] = []
        where: dict[int, int] = {}
        state = start
        while state >= 0 and state not in where:
            where[state] = len(path)
            path.append(state)
            state = successor[state]
        if state >= 0:
            cycle = path[where[state] :]
            if len(cycle) >= 2:
                found.add(frozenset(cycle))
    return found


def _ring(preferred: np.ndarray, cols: int, names: tuple[str, ...], box: tuple[int, int, int, int]) -> None:
    """Preferred moves clockwise around the border of `box` (a loop, unless a wall cuts it),
    so that long loops are common, not only the two-state ones random moves make."""
    r0, c0, r1, c1 = box
    action = {name: names.index(name) for name in ("up", "right", "down", "left")}
    for c in range(c0, c1):
        preferred[r0 * cols + c] = action["right"]
    for r in range(r0, r1):
        preferred[r * cols + c1] = action["down"]
    for c in range(c1, c0, -1):
        preferred[r1 * cols + c] = action["left"]
    for r in range(r1, r0, -1):
        preferred[r * cols + c0] = action["up"]


@settings(max_examples=200, deadline=None)
@given(warning_grids())
def test_preference_loops_match_a_naive_walk(case: tuple[str, int, tuple[int, int, int, int]]) -> None:
    text, seed, box = case
    spec = loads(text)
    world = world_model(spec)
    rng = np.random.default_rng(seed)
    preferred = rng.integers(-1, world.n_actions, size=world.n_states)
    safe = rng.random((world.n_states, world.n_actions)) < 0.8
    if seed % 2:
        _ring(preferred, spec.world.cols, tuple(str(a) for a in world.action_names), box)
        safe[:] = True
    shown, total = preference_loops(world, preferred, safe, shown=world.n_states)
    successor = [-1] * world.n_states
    for s in range(world.n_states):
        a = int(preferred[s])
        if a >= 0 and safe[s, a]:
            k = int(np.argmax(world.probability[s, a]))
            if world.probability[s, a, k] >= 1.0 and int(world.next_state[s, a, k]) != s:
                successor[s] = int(world.next_state[s, a, k])
    expected = _naive_loops(successor)
    assert total == len(expected)
    assert {frozenset(inside.tolist()) for _, inside in shown} == expected
    for walk, inside in shown:
        assert walk[0] == min(inside.tolist())
        assert all(successor[a] == b for a, b in zip(walk, walk[1:]))


def test_every_warning_carries_a_stable_code_that_the_docs_list() -> None:
    from shieldlang.synthesis.compiler import WARNING_CODES

    seen = set()
    for path in sorted(FOLDER.glob("*.shield")):
        for diagnostic in compile_tables(load(path)).diagnostics:
            assert diagnostic.code in WARNING_CODES, (path.name, diagnostic.code)
            seen.add(diagnostic.code)
    assert seen >= {"no-goal-reachable", "preference-shadowed", "preference-mostly-unsafe", "preference-loop"}
    page = (ROOT / "docs" / "compiling.md").read_text(encoding="utf-8")
    assert [code for code in WARNING_CODES if f"`{code}`" not in page] == []
