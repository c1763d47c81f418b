"""Runs: `shield.start(world_state)`, `run.decide`, `run.step` over a product shield (built by
hand in tests/product_helpers.py) and over a shield without history (the same code path)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldlang.errors import DataError
from shieldlang.runtime.shield import Shield
from tests.product_helpers import build_product, cell, kitchen_spec, product_tables, world_tables


@pytest.fixture(scope="module")
def product_shield() -> Shield:
    tables, _, _ = product_tables()
    return Shield(tables, seed=0)


def test_a_run_without_history_is_the_world_state() -> None:
    shield = Shield(world_tables(), seed=0)
    run = shield.start(3)
    assert (run.state, run.world_state, run.monitor_state, run.monitor_name) == (3, 3, 0, None)
    assert run.step(1, 7) == 7 and run.state == 7 and run.steps == 1
    assert run.decide(0).state == 7


def test_start_pairs_the_world_state_with_its_initial_monitor(product_shield: Shield) -> None:
    spec = kitchen_spec()
    product = product_shield.product
    assert product is not None
    plain = product_shield.start(cell(spec, 0, 0))
    assert plain.monitor_state == 0 and plain.monitor_name == "charger not visited yet"
    on_charger = product_shield.start(cell(spec, 2, 0))
    assert on_charger.monitor_state == 1 and on_charger.world_state == cell(spec, 2, 0)
    assert product_shield.world_state(on_charger.state) == cell(spec, 2, 0)
    assert product_shield.monitor_state(on_charger.state) == 1


def test_visiting_the_charger_opens_the_kitchen(product_shield: Shield) -> None:
    spec = kitchen_spec()
    down = product_shield.action_names.index("down")
    right = product_shield.action_names.index("right")
    run = product_shield.start(cell(spec, 0, 2))
    assert not product_shield.safe[run.state, down]  # into the kitchen before the charger
    d = run.decide(down)
    assert d.kind == "unsafe" and d.explanation is not None
    assert "enter the kitchen at (1, 2) before visiting the charger" in d.explanation
    # by the left column to the charger, then back up and into the kitchen from above
    for action, target in (("left", (0, 1)), ("left", (0, 0)), ("down", (1, 0)), ("down", (2, 0))):
        run.step(product_shield.action_names.index(action), cell(spec, *target))
    assert run.monitor_name == "charger visited"
    for action, target in (("up", (1, 0)), ("up", (0, 0)), ("right", (0, 1)), ("right", (0, 2))):
        run.step(product_shield.action_names.index(action), cell(spec, *target))
    assert run.world_state == cell(spec, 0, 2) and run.steps == 8
    assert product_shield.safe[run.state, down]
    assert run.decide(down).kind in ("kept", "preferred")
    assert product_shield.safe[run.state, right]


def test_step_returns_what_the_product_map_says(product_shield: Shield) -> None:
    product = product_shield.product
    assert product is not None
    rng = np.random.default_rng(1)
    _, world, _ = product_tables()
    base = world_tables()
    del base
    for _ in range(50):
        w = int(rng.integers(product.n_world_states))
        run = product_shield.start(w)
        assert run.state == product.start(w)
        for _ in range(20):
            a = int(rng.integers(product_shield.n_actions))
            p = run.state
            nxt = int(world.next_state[p, a, 0])
            assert run.step(a, product.world_state[nxt].item()) == nxt == product.step(p, a, int(product.world_state[nxt]))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 3), max_size=30), st.integers(0, 11))
def test_a_run_agrees_with_a_direct_reading_of_the_rule(actions: list[int], start: int) -> None:
    """Monitor state 2 exactly when the kitchen was entered before any charger position."""
    tables, world, product = product_tables()
    shield = Shield(tables)
    spec = kitchen_spec()
    layout = spec.world
    kitchen = np.asarray(layout.labels["kitchen"]).reshape(-1)  # type: ignore[union-attr]
    charger = np.asarray(layout.labels["charger"]).reshape(-1)  # type: ignore[union-attr]
    from shieldlang.synthesis.compiler import world_model

    plain = world_model(spec)
    run = shield.start(start)
    trace = [start]
    for a in actions:
        if plain.terminal[trace[-1]]:
            break
        trace.append(int(plain.next_state[trace[-1], a, 0]))
        run.step(a, trace[-1])
    visited = False
    violated = False
    for s in trace:
        visited = visited or bool(charger[s])
        violated = violated or (bool(kitchen[s]) and not visited)
    expected = 2 if violated else (1 if visited else 0)
    assert run.monitor_state == expected


def test_bad_inputs_are_clear_errors(product_shield: Shield) -> None:
    run = product_shield.start(0)
    for bad in (True, 1.0, None, "1"):
        with pytest.raises(DataError, match="integer"):
            run.step(1, bad)  # type: ignore[arg-type]
        with pytest.raises(DataError, match="integer"):
            run.step(bad, 1)  # type: ignore[arg-type]
    with pytest.raises(DataError, match="out of range"):
        run.step(1, 12)
    with pytest.raises(DataError, match="out of range"):
        run.step(9, 1)
    with pytest.raises(DataError, match="out of range"):
        product_shield.start(-1)
    assert run.step(np.int64(1), np.int32(1)) == product_shield.product.start(1)  # type: ignore[union-attr]


def test_a_world_state_the_product_never_pairs_is_refused() -> None:
    """A pair the product does not hold (here: removed from the run's lists, as a product
    compiled for another world would lack it) is a DataError, not state -1."""
    tables, _, product = product_tables()
    shield = Shield(tables)
    spec = kitchen_spec()
    lists = shield._product_lists()
    assert lists is not None
    target = cell(spec, 0, 1)
    lists.index[target * lists.n_monitors + 0] = -1
    run = shield.start(cell(spec, 0, 2))
    with pytest.raises(DataError, match="cannot reach") as info:
        run.step(shield.action_names.index("left"), target)
    assert "(0, 1)" in info.value.message and "(0, 2)" in info.value.message
    assert run.world_state == cell(spec, 0, 2)  # the run is left where it was


def test_runs_decide_like_the_stateless_lookup(product_shield: Shield) -> None:
    q = np.array([0.0, 0.5, 0.2, 0.1])
    for w in range(product_shield.n_world_states):
        run = product_shield.start(w)
        for a in range(product_shield.n_actions):
            mine = run.decide(a, q)
            theirs = product_shield.decide(run.state, a, q)
            assert (mine.kind, mine.rule, mine.state) == (theirs.kind, theirs.rule, theirs.state)


def test_build_product_helper_reaches_every_world_state() -> None:
    from shieldlang.synthesis.compiler import world_model

    world = world_model(kitchen_spec())
    product, _ = build_product(world)
    assert set(product.world_state.tolist()) == set(range(world.n_states))
