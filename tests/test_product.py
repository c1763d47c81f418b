"""The product shield against a brute force over histories.

For random small grids and random rules over time, `tests/temporal_reference.ReferenceGame`
solves the safety game over histories with no monitor (each rule read off the trace), and
along random runs the product shield's winning flag and safe set at the run's product state
equal the brute force's at the run's history. Also: the product's structure (a world start is
its own product start, the map's `start`/`step` follow the transitions, terminal states loop)
and the size limits.
"""

from __future__ import annotations

import random

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shieldlang.errors import SpecError
from shieldlang.lang import syntax as ast
from shieldlang.lang.loading import loads
from shieldlang.lang.printer import format_safety_rule
from shieldlang.synthesis.compiler import compile_tables, world_model
from shieldlang.synthesis.product import build_product
from tests import temporal_reference as ref
from tests.strategies import mdps, temporal_rules

LABELS = ("red", "blue", "green")


@st.composite
def small_grids(draw: st.DrawFn) -> str:
    """A grid world block of at most 3 x 3 cells with regions red, blue, green (possibly overlapping)."""
    rows, cols = draw(st.integers(1, 3)), draw(st.integers(2, 3))
    cells = [(r, c) for r in range(rows) for c in range(cols)]
    start = draw(st.sampled_from(cells))
    rest = [c for c in cells if c != start]
    goal = draw(st.sampled_from(rest))
    obstacles = draw(st.lists(st.sampled_from([c for c in rest if c != goal]), max_size=1, unique=True)) if len(rest) > 1 else []
    lines = [f"world grid {rows} by {cols} {{", f"  start ({start[0]}, {start[1]})", f"  goal ({goal[0]}, {goal[1]})"]
    if obstacles:
        lines.append("  obstacle " + ", ".join(f"({r}, {c})" for r, c in obstacles))
    for label in LABELS:
        chosen = draw(st.lists(st.sampled_from(cells), min_size=1, max_size=3, unique=True))
        lines.append(f"  region {label} cells " + ", ".join(f"({r}, {c})" for r, c in chosen))
    lines.append("}")
    return "\n".join(lines)


def spec_text(world: str, rules: list[ast.SafetyRule], lookahead: bool = False) -> str:
    body = "\n".join(f"  {format_safety_rule(r)}" for r in rules)
    head = "  lookahead 1\n" if lookahead else ""
    return f'shield "t"\n\n{world}\n\nsafety {{\n{head}{body}\n}}\n'


def check_runs(text: str, seed: int, runs: int = 6, length: int = 12) -> None:
    spec = loads(text, "<t>")
    base = world_model(spec)
    result = compile_tables(spec)
    tables, pmap = result.tables, result.tables.product
    assert pmap is not None
    action_names = base.action_names

    def action_of(direction: object) -> int:
        assert isinstance(direction, ast.Direction)
        found = base.action_of(direction)
        assert found is not None
        return found

    labels = {name: np.asarray(base.state_labels[name]) for name in LABELS}

    def labels_of(s: int) -> frozenset[str]:
        return frozenset(name for name in LABELS if labels[name][s])

    nxt = np.asarray(base.next_state)[:, :, 0]
    terminal = np.asarray(base.terminal)
    rules = list(spec.temporal_rules)
    lookahead = spec.lookahead == 1
    game = ref.ReferenceGame(
        lambda s, a: int(nxt[s, a]), len(action_names), labels_of, lambda s: bool(terminal[s]), range(base.n_states), rules, action_of
    )
    rng = random.Random(seed)
    for _ in range(runs):
        s = rng.randrange(base.n_states)
        trace: list[ref.Position] = [(labels_of(s), None)]
        p = pmap.start(s)
        for _ in range(length):
            node = game.of(trace, s)
            assert int(pmap.world_state[p]) == s
            if game.bad[node]:
                # The shield's guarantee is about runs up to their first violation; after it the
                # monitors go on in their own documented way (monitors.py), not compared here.
                assert not tables.winning[p]
                break
            if terminal[s]:
                break
            safe = set(np.flatnonzero(tables.safe[p]).tolist())
            if lookahead:
                expected = {a for a, m in enumerate(game.moves[node]) if not game.bad[m]}
                assert bool(tables.winning[p]) == (not game.bad[node])
            else:
                expected = game.safe(node)
                assert bool(tables.winning[p]) == game.winning[node], (trace, s)
            assert safe == expected, (trace, s)
            a = rng.choice(sorted(safe)) if safe and rng.random() < 0.9 else rng.randrange(len(action_names))
            s = int(nxt[s, a])
            trace.append((labels_of(s), a))
            p = pmap.step(p, a, s)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(small_grids(), st.lists(temporal_rules(LABELS, max_bound=2, formula_depth=2), min_size=1, max_size=2), st.integers(0, 10**6))
def test_the_product_shield_is_the_brute_force_over_histories(world: str, rules: list[ast.SafetyRule], seed: int) -> None:
    check_runs(spec_text(world, rules), seed)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(small_grids(), st.lists(temporal_rules(LABELS, max_bound=2, formula_depth=2), min_size=1, max_size=2), st.integers(0, 10**6))
def test_lookahead_one_on_the_product_is_one_step_safety_over_histories(world: str, rules: list[ast.SafetyRule], seed: int) -> None:
    check_runs(spec_text(world, rules, lookahead=True), seed)


KITCHEN = """shield "kitchen"

world grid {
  map \"\"\"
    S . . .
    . # K .
    C . . G
  \"\"\"
  legend K = kitchen
  legend C = charger
}

safety {
  never enter kitchen before visiting charger
}
"""


def test_world_states_are_their_own_product_starts() -> None:
    spec = loads(KITCHEN, "<k>")
    base = world_model(spec)
    product = build_product(spec, base)
    assert product is not None
    pmap = product.map
    assert np.array_equal(pmap.world_state[: base.n_states], np.arange(base.n_states))
    for s in range(base.n_states):
        assert pmap.start(s) == s
    # Every transition of the product is the world's, paired with the monitor's update.
    ws, ms = pmap.world_state, pmap.monitor_state
    nxt = product.world.next_state[:, :, 0]
    for p in range(pmap.n_states):
        for a in range(base.n_actions):
            if base.terminal[ws[p]]:
                assert nxt[p, a] == p
            else:
                assert nxt[p, a] == pmap.step(p, a, int(base.next_state[ws[p], a, 0]))
    assert np.array_equal(product.world.cells(), ws)
    assert product.world.n_states == len(set(zip(ws.tolist(), ms.tolist())))


def test_the_kitchen_waits_for_the_charger() -> None:
    result = compile_tables(loads(KITCHEN, "<k>"))
    tables, pmap = result.tables, result.tables.product
    assert pmap is not None
    # (0, 2): going down enters the kitchen; before the charger that is unsafe, after it safe.
    before = pmap.start(2)
    p = pmap.start(8)  # the charger at (2, 0)
    for a, cell in ((0, 4), (0, 0), (1, 1), (1, 2)):
        p = pmap.step(p, a, cell)
    assert not tables.safe[before, 2]
    assert tables.safe[p, 2]
    assert tables.meta.consequences[0] == "enter the kitchen at {cell} before visiting the charger"
    assert tables.violation[before, 2] == 0


def test_a_product_too_large_is_refused_naming_its_size() -> None:
    text = KITCHEN.replace("never enter kitchen before visiting charger", "never enter kitchen more than 1 time")
    full = compile_tables(loads(text, "<k>")).tables.n_states
    with pytest.raises(SpecError) as caught:
        compile_tables(loads(text, "<k>"), max_states=full - 1)
    message = str(caught.value)
    assert full > 12 and f"has {full} states, more than the limit of {full - 1}" in message and f"--max-states {full}" in message
    assert message.startswith("<k>:14:3: error:")


def test_an_index_too_large_is_refused_before_it_is_allocated() -> None:
    text = KITCHEN.replace("never enter kitchen before visiting charger", "never stay in kitchen for more than 60000 steps")
    with pytest.raises(SpecError) as caught:
        compile_tables(loads(text, "<k>"), max_states=20)
    message = str(caught.value)
    assert "would need an index of 720,024 pairs" in message and "--max-states 90003" in message


def test_monitors_too_large_together_are_refused_naming_the_rules() -> None:
    rules = "never stay in free for more than 600 steps\n  after visiting charger, reach kitchen within 600 steps"
    text = KITCHEN.replace("never enter kitchen before visiting charger", rules)
    with pytest.raises(SpecError) as caught:
        compile_tables(loads(text, "<k>"))
    message = str(caught.value)
    assert ":14:3: error: the monitors of this spec's rules over time together would need more than 262,144 states" in message
    assert "each alone: 602, 602" in message and "smaller bounds" in message


def test_a_formula_too_deep_is_refused() -> None:
    formula = "not " * 70 + "in kitchen"
    text = KITCHEN.replace("never enter kitchen before visiting charger", f"always {formula}")
    with pytest.raises(SpecError) as caught:
        compile_tables(loads(text, "<k>"))
    assert "nests 71 levels deep" in str(caught.value)


def plain_product(world, joint):  # type: ignore[no-untyped-def]
    """The product by a plain worklist over pairs (s, m), from every world state with its
    initial monitor: {(s, m): [(action, slot, probability, (s', m'))]} (terminal pairs: none)."""
    from collections import deque

    letter = joint.letters.letter
    pairs: dict[tuple[int, int], list[tuple[int, int, float, tuple[int, int]]]] = {}
    work = deque((s, int(joint.initial[letter[s]])) for s in range(world.n_states))
    while work:
        pair = work.popleft()
        if pair in pairs:
            continue
        s, m = pair
        moves: list[tuple[int, int, float, tuple[int, int]]] = []
        pairs[pair] = moves
        if world.terminal[s]:
            continue
        for a in range(world.n_actions):
            for k in range(world.n_successors):
                p = float(world.probability[s, a, k])
                if p > 0:
                    t = int(world.next_state[s, a, k])
                    nxt = (t, int(joint.update[m, letter[t], a]))
                    moves.append((a, k, p, nxt))
                    work.append(nxt)
    return pairs


@settings(max_examples=80, deadline=None)
@given(
    mdps(max_states=6, max_actions=3, max_slots=3),
    st.lists(temporal_rules(("a", "b"), max_bound=2, formula_depth=2), min_size=1, max_size=2),
    st.data(),
)
def test_the_product_is_the_plain_worklist_product(mdp, rules, data) -> None:  # type: ignore[no-untyped-def]
    import dataclasses

    from shieldlang.synthesis.monitors import Letters, build_monitor, join, tracker
    from shieldlang.synthesis.product import product_world

    world, _, _ = mdp
    masks = {name: np.array(data.draw(st.lists(st.booleans(), min_size=world.n_states, max_size=world.n_states))) for name in ("a", "b")}
    world = dataclasses.replace(world, state_labels=masks)
    letters = Letters.of(masks, ("a", "b"), world.n_states, world.action_names)
    cardinal = list(ast.Direction.cardinal())
    parts = [build_monitor(r, i, letters, action_of=lambda d: cardinal.index(d) % world.n_actions) for i, r in enumerate(rules)]
    joint = join([*parts, tracker("b", letters)], letters)
    product = product_world(world, joint)
    pmap, pworld = product.map, product.world
    expected = plain_product(world, joint)
    got = {(int(pmap.world_state[p]), int(pmap.monitor_state[p])): p for p in range(pmap.n_states)}
    assert set(got) == set(expected)
    assert len(got) == pmap.n_states
    for pair, p in got.items():
        assert pmap.index[pair] == p
        assert bool(pworld.terminal[p]) == bool(world.terminal[pair[0]])
        assert int(pworld.cells()[p]) == pair[0]
        if world.terminal[pair[0]]:
            assert (pworld.next_state[p] == p).all()
        for a, k, prob, nxt in expected[pair]:
            assert pworld.next_state[p, a, k] == got[nxt]
            assert pworld.probability[p, a, k] == prob
        assert bool(pmap.violated[pair[1]] >= 0) == any(part.flag[joint.parts[pair[1], i]] for i, part in enumerate(parts))
    for s in range(world.n_states):
        assert pmap.start(s) == s


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    small_grids(),
    st.lists(temporal_rules(LABELS, max_bound=2, formula_depth=2), min_size=1, max_size=2),
    st.sampled_from(LABELS + ("goal",)),
)
def test_towards_is_a_first_move_of_a_shortest_safe_path_in_the_product(world: str, rules: list[ast.SafetyRule], target: str) -> None:
    from collections import deque

    preference = "prefer going towards goal" if target == "goal" else f"prefer going towards {target} until visiting {target}"
    text = spec_text(world, rules) + f"\npreferences {{\n  {preference}\n}}\n"
    result = compile_tables(loads(text, "<t>"))
    tables, pworld, product = result.tables, result.world, result.product
    assert product is not None
    goal = np.asarray(pworld.state_labels[target], dtype=bool)
    # Shortest safe paths by a plain backward search over the product's certain moves.
    n = pworld.n_states
    distance: list[int | None] = [None] * n
    queue = deque(int(p) for p in np.flatnonzero(goal))
    for p in queue:
        distance[p] = 0
    preds: list[list[int]] = [[] for _ in range(n)]
    for p in range(n):
        if pworld.terminal[p]:
            continue
        for a in np.flatnonzero(tables.safe[p]):
            q = int(pworld.next_state[p, a, 0])
            if q != p:
                preds[q].append(p)
    while queue:
        q = queue.popleft()
        here = distance[q]
        assert here is not None
        for p in preds[q]:
            if distance[p] is None:
                distance[p] = here + 1
                queue.append(p)
    visited = product.visited(target) if target != "goal" else np.zeros(n, dtype=bool)
    for p in range(n):
        if pworld.terminal[p] or visited[p] or goal[p]:
            continue
        options = [(distance[int(pworld.next_state[p, a, 0])], a) for a in np.flatnonzero(tables.safe[p])]
        options = [(d, a) for d, a in options if d is not None]
        expected = min(options)[1] if options else -1
        assert tables.preferred[p] == expected, (p, options)
