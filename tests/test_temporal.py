"""Rules over time compiled end to end: one small world per form, preferences with history,
`once` rewards, probabilistic rules on the product, specs without history unchanged, and the
command line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shieldlang.lang.loading import load, loads
from shieldlang.synthesis.compiler import compile_tables, world_model
from shieldlang.synthesis.monitors import spec_history
from shieldlang.synthesis.preferences import compile_preferences
from shieldlang.synthesis.product import build_product
from shieldlang.synthesis.safety import compile_safety
from shieldlang.tables.compiled import LEAVES_WINNING
from tests.conftest import ROOT, assert_no_traceback, run_shieldlang

UP, RIGHT, DOWN, LEFT = 0, 1, 2, 3


def grid(rows: list[str], legend: dict[str, str], safety: list[str], preferences: list[str] = (), extra: list[str] = ()) -> str:  # type: ignore[assignment]
    lines = ['shield "t"', "", "world grid {", '  map """', *("    " + " ".join(r) for r in rows), '  """']
    lines += [f"  legend {k} = {v}" for k, v in legend.items()] + [f"  {e}" for e in extra] + ["}", "", "safety {"]
    lines += [f"  {r}" for r in safety] + ["}"]
    if preferences:
        lines += ["", "preferences {", *(f"  {p}" for p in preferences), "}"]
    return "\n".join(lines) + "\n"


def walk(pmap, cells: list[int], actions: list[int]) -> int:  # type: ignore[no-untyped-def]
    """The product state after a run through `cells` (world states) by `actions`."""
    p = pmap.start(cells[0])
    for action, cell in zip(actions, cells[1:]):
        p = pmap.step(p, action, cell)
    return p


def test_never_enter_after_visiting() -> None:
    text = grid(["SKCG"], {"K": "kitchen", "C": "charger"}, ["never enter kitchen after visiting charger"])
    result = compile_tables(loads(text, "<t>"))
    tables, pmap = result.tables, result.tables.product
    assert pmap is not None
    assert tables.safe[pmap.start(0), RIGHT]  # into the kitchen, the charger not yet visited
    at_charger = walk(pmap, [0, 1, 2], [RIGHT, RIGHT])
    assert not tables.safe[at_charger, LEFT]
    assert tables.violation[at_charger, LEFT] == 0
    assert tables.meta.consequences == ("enter the kitchen at {cell} after visiting the charger",)


def test_never_enter_more_than_counts_entries() -> None:
    text = grid(["SD.G"], {"D": "doorway"}, ["never enter doorway more than 1 time"])
    tables = compile_tables(loads(text, "<t>")).tables
    pmap = tables.product
    assert pmap is not None
    assert tables.safe[pmap.start(0), RIGHT]
    back = walk(pmap, [0, 1, 0], [RIGHT, LEFT])
    assert tables.winning[back]  # it can stay put by bumping
    assert not tables.safe[back, RIGHT] and tables.violation[back, RIGHT] == 0
    assert tables.meta.consequences == ("enter the doorway at {cell} a second time (at most 1)",)
    inside = walk(pmap, [0, 1], [RIGHT])
    assert tables.safe[inside, UP]  # a bump keeps it inside: no new entry


def test_never_stay_for_more_than() -> None:
    text = grid(["SWG"], {"W": "wet"}, ["never stay in wet for more than 1 step"])
    tables = compile_tables(loads(text, "<t>")).tables
    pmap = tables.product
    assert pmap is not None
    entered = walk(pmap, [0, 1], [RIGHT])
    assert not tables.safe[entered, UP]  # a bump: a second position on the wet floor
    assert tables.safe[entered, RIGHT] and tables.safe[entered, LEFT]
    assert tables.meta.consequences == ("stay in the wet for more than 1 step",)


@pytest.mark.parametrize(("steps", "safe"), [(2, False), (3, True)])
def test_reach_within_needs_the_time_to_get_there(steps: int, safe: bool) -> None:
    text = grid(["SP..D", "....G"], {"P": "parcel", "D": "dock"}, [f"after visiting parcel, reach dock within {steps} steps"])
    tables = compile_tables(loads(text, "<t>")).tables
    pmap = tables.product
    assert pmap is not None
    start = pmap.start(0)
    assert bool(tables.safe[start, RIGHT]) is safe
    if not safe:
        assert tables.violation[start, RIGHT] == LEAVES_WINNING
        assert "missing the dock within 2 steps of the parcel" in tables.meta.winning_consequence  # type: ignore[operator]


def test_a_deadline_past_the_end_of_the_run_does_not_count() -> None:
    # The goal ends the run one step after the parcel; the dock is out of reach, yet the run is fine.
    text = grid(["SPG.D"], {"P": "parcel", "D": "dock"}, ["after visiting parcel, reach dock within 3 steps"])
    tables = compile_tables(loads(text, "<t>")).tables
    pmap = tables.product
    assert pmap is not None
    at_parcel = walk(pmap, [0, 1], [RIGHT])
    assert tables.winning[at_parcel]
    # Bumps and the goal end in time; back left, the goal would come exactly at the deadline.
    assert np.flatnonzero(tables.safe[at_parcel]).tolist() == [UP, RIGHT, DOWN]


def test_always_reads_the_moves() -> None:
    text = grid(["S..", "...", "..G"], {}, ["always not (did north and previously did south)"])
    tables = compile_tables(loads(text, "<t>")).tables
    pmap = tables.product
    assert pmap is not None
    went_down = walk(pmap, [0, 3], [DOWN])
    assert not tables.safe[went_down, UP]
    assert tables.safe[pmap.start(3), UP]
    assert tables.meta.consequences == ("break `always not (did north and previously did south)`",)


def test_a_start_that_breaks_a_rule_is_a_warning() -> None:
    text = grid(["SC.G"], {"C": "charger"}, ["never enter kitchen before visiting charger"], extra=["region kitchen cells (0, 0)"])
    result = compile_tables(loads(text, "<t>"))
    assert [d.code for d in result.diagnostics] == ["outside-winning"]
    assert "the start (0, 0) is outside the winning region" in result.diagnostics[0].message


def test_preferences_until_and_after_visiting() -> None:
    text = grid(
        ["C.S.G"],
        {"C": "charger"},
        ["never leave grid"],
        ["prefer going towards charger until visiting charger", "prefer going right after visiting charger"],
    )
    result = compile_tables(loads(text, "<t>"))
    tables, pmap = result.tables, result.tables.product
    assert pmap is not None
    start = pmap.start(2)
    assert tables.preferred[start] == LEFT and tables.preference_rule[start] == 0
    charged = walk(pmap, [2, 1, 0, 1], [LEFT, LEFT, RIGHT])
    assert tables.preferred[charged] == RIGHT and tables.preference_rule[charged] == 1
    assert tables.preferred[walk(pmap, [2, 1, 0], [LEFT, LEFT])] == RIGHT  # at the charger: visited


def test_towards_goal_fetches_what_the_rules_require_first() -> None:
    text = grid(
        ["S.K.G", "C####"],
        {"K": "kitchen", "C": "charger"},
        ["never enter kitchen before visiting charger", "never enter obstacle"],
        ["prefer going towards goal"],
    )
    tables = compile_tables(loads(text, "<t>")).tables
    pmap = tables.product
    assert pmap is not None
    assert tables.preferred[pmap.start(0)] == DOWN  # the charger first: the only safe way to the goal
    charged = walk(pmap, [0, 5, 0], [DOWN, UP])
    assert tables.preferred[charged] == RIGHT


def test_towards_a_label_without_history_is_a_shortest_safe_path() -> None:
    text = grid(["S.#C", "....", "G..."], {"C": "charger"}, ["never enter obstacle"], ["prefer going towards charger"])
    result = compile_tables(loads(text, "<t>"))
    assert result.tables.product is None
    preferred = result.tables.preferred
    assert preferred[0] in (RIGHT, DOWN) and preferred[1] == DOWN and preferred[7] == UP and preferred[3] == -1


def test_a_once_reward_is_paid_on_the_first_entry_only() -> None:
    text = grid(["SC.G"], {"C": "charger"}, ["never leave grid"], extra=["reward step -1", "reward charger 5 once"])
    spec = loads(text, "<t>")
    product = build_product(spec, world_model(spec))
    assert product is not None
    reward, pmap = product.world.reward, product.map
    first = pmap.start(0)
    assert reward[first, RIGHT, 0] == 4.0  # -1 for the step, +5 the first time
    again = walk(pmap, [0, 1, 2], [RIGHT, RIGHT])
    assert reward[again, LEFT, 0] == -1.0
    assert world_model(spec).reward[2, LEFT, 0] == 4.0  # the world alone would pay every time


def test_history_that_only_tracks_visits_keeps_the_world_shield() -> None:
    # A slippery grid, a probabilistic rule, and a `once` reward: the product's tables are the
    # world's, read at each product state's cell.
    text = grid(
        ["S..#", "...G", "#..."],
        {},
        ["never enter obstacle with probability above 0.2", "never leave grid"],
        ["prefer going towards goal until visiting goal"],
        extra=["slip 0.2", "region mat cells (1, 1)", "reward mat 3 once"],
    )
    spec = loads(text, "<t>")
    with_history = compile_tables(spec).tables
    world = world_model(spec)
    plain = compile_safety(world, spec.safety_rules, spec.lookahead)
    pmap = with_history.product
    assert pmap is not None and with_history.n_states > world.n_states
    ws = pmap.world_state
    assert np.array_equal(with_history.safe, plain.safe[ws])
    assert np.array_equal(with_history.winning, plain.winning[ws])


SPECS = sorted((ROOT / "specs").glob("*.shield"))


@pytest.mark.parametrize("path", SPECS, ids=[p.name for p in SPECS])
def test_specs_without_history_compile_to_the_same_tables(path: Path) -> None:
    spec = load(str(path))
    result = compile_tables(spec)
    if not spec_history(spec).empty:
        assert result.tables.product is not None and result.product is not None
        assert result.tables.n_states == result.product.n_states
        return
    assert result.tables.product is None and result.product is None
    world = world_model(spec)
    safety = compile_safety(world, spec.safety_rules, spec.lookahead, source=spec.source, filename=spec.filename)
    prefs = compile_preferences(world, spec.preference_rules, safety.safe, source=spec.source, filename=spec.filename)
    tables = result.tables
    for name, expected in (
        ("safe", safety.safe),
        ("winning", safety.winning),
        ("violation", safety.violation),
        ("violation_state", safety.violation_state),
        ("preferred", prefs.preferred),
        ("preference_rule", prefs.preference_rule),
    ):
        got = getattr(tables, name)
        assert got.dtype == expected.dtype and got.tobytes() == expected.tobytes(), name
    assert build_product(spec, world) is None


def test_the_three_example_specs_compile_without_warnings() -> None:
    for name in ("household_charger", "doorway_count", "parcel_dock"):
        result = compile_tables(load(str(ROOT / "specs" / f"{name}.shield")))
        assert result.diagnostics == [], name
        start = int(result.world.start[0])
        assert result.tables.winning[start], name


def test_compile_on_the_command_line(tmp_path: Path) -> None:
    out = tmp_path / "parcel.npz"
    result = run_shieldlang("compile", str(ROOT / "specs" / "parcel_dock.shield"), "-o", str(out))
    assert result.returncode == 0, result.stderr
    assert out.exists() and "states" in result.stdout


def test_a_product_over_the_limit_on_the_command_line(tmp_path: Path) -> None:
    result = run_shieldlang("compile", str(ROOT / "specs" / "parcel_dock.shield"), "-o", str(tmp_path / "x.npz"), "--max-states", "1000")
    assert_no_traceback(result)
    assert result.returncode != 0
    assert "parcel_dock.shield:26:3: error:" in result.stderr  # the first rule over time
    assert "has 1,682 states, more than the limit of 1,000" in result.stderr and "--max-states 1682" in result.stderr


def test_nodes_on_cycles_of_a_functional_graph() -> None:
    from shieldlang.synthesis.compiler import _on_cycles

    rng = np.random.default_rng(7)
    for _ in range(200):
        n = int(rng.integers(1, 80))
        successor = rng.integers(0, n, n)
        jump = successor.copy()
        for _ in range(n.bit_length() + 1):
            jump = jump[jump]
        expected = np.zeros(n, dtype=bool)
        expected[jump] = True  # pointer doubling: after n steps every walk is on its cycle
        assert np.array_equal(_on_cycles(successor), expected)
