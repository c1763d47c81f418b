"""The Storm cross-check: Storm reads the export and agrees with shieldlang's tables.

On every spec in specs/, on random grid specs drawn through the language, and on random MDPs
with qualitative and probabilistic rules (Storm's sound interval iteration against shieldlang's
Pmin). A tampered table or Pmin is reported with its cell. Skipped, loudly, only where stormpy
cannot be imported (`make test` installs it: the `test` extra has `stormpy`).
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldlang.cli.app import main
from shieldlang.interop import storm as storm_module
from shieldlang.interop.export import export_model, prism_bytes, properties_text, spec_model
from shieldlang.interop.storm import cross_check, cross_check_spec, stormpy_available
from shieldlang.lang.loading import load, loads
from shieldlang.lang.syntax import NeverEnter
from shieldlang.synthesis.safety import compile_safety
from shieldlang.testing import specs
from shieldlang.worlds.model import WorldModel
from tests.strategies import rule_worlds

SPECS = sorted(Path(__file__).resolve().parent.parent.joinpath("specs").glob("*.shield"))

needs_storm = pytest.mark.skipif(
    not stormpy_available(),
    reason="STORMPY IS NOT INSTALLED: the Storm cross-check is NOT tested here (pip install 'shieldlang[storm]')",
)


@needs_storm
@pytest.mark.parametrize("path", SPECS, ids=[p.stem for p in SPECS])
def test_storm_agrees_on_every_spec(path: Path) -> None:
    report = cross_check_spec(load(str(path)))
    assert report.ok, report.format()
    assert report.checks


@needs_storm
@settings(max_examples=200, deadline=None)
@given(specs())
def test_storm_agrees_on_random_grid_specs(spec: object) -> None:
    report = cross_check_spec(spec)
    assert report.ok, report.format()


def _check_world(world: WorldModel, rules: tuple[object, ...], lookahead: int | None) -> storm_module.StormReport:
    result = compile_safety(world, rules, lookahead)  # type: ignore[arg-type]
    return cross_check(world, rules, lookahead, safe=result.safe, winning=result.winning, pmin=result.pmin)  # type: ignore[arg-type]


@needs_storm
@settings(max_examples=200, deadline=None)
@given(rule_worlds())
def test_storm_agrees_on_random_mdps_with_probabilistic_rules(case: tuple[WorldModel, tuple[object, ...], int | None]) -> None:
    world, rules, lookahead = case
    report = _check_world(world, rules, lookahead)
    assert report.ok, report.format()


def _dense_world(rng: np.random.Generator) -> tuple[WorldModel, tuple[object, ...]]:
    """A random MDP with every action spread over three successors: Pmin is fractional in most
    states, where hypothesis's small worlds mostly give 0 or 1."""
    n, a, k = int(rng.integers(4, 13)), int(rng.integers(2, 4)), 3
    nxt = rng.integers(0, n, size=(n, a, k)).astype(np.int32)
    weights = rng.integers(1, 5, size=(n, a, k)).astype(np.float64)
    world = WorldModel(
        next_state=nxt,
        probability=weights / weights.sum(-1, keepdims=True),
        reward=np.zeros((n, a, k)),
        terminal=rng.random(n) < 0.15,
        start=np.array([0]),
        action_names=tuple(f"a{i}" for i in range(a)),
        state_labels={"hole": rng.random(n) < 0.2, "lava": rng.random(n) < 0.1},
    )
    rules: tuple[object, ...] = (NeverEnter("hole", probability=float(rng.choice([0.05, 0.2, 0.5]))),)
    if rng.random() < 0.5:
        rules = (NeverEnter("lava"), *rules)
    return world, rules


@needs_storm
def test_storm_agrees_on_dense_random_mdps() -> None:
    rng = np.random.default_rng(20)
    fractional = 0
    for _ in range(100):
        world, rules = _dense_world(rng)
        result = compile_safety(world, rules)  # type: ignore[arg-type]
        fractional += sum(int(((v > 1e-9) & (v < 1 - 1e-9)).sum()) for v in result.pmin.values())
        report = _check_world(world, rules, None)
        assert report.ok, report.format()
    assert fractional > 100  # the comparison saw many values strictly between 0 and 1


@needs_storm
def test_a_tampered_safe_table_is_reported_with_its_cell() -> None:
    spec = load(str(SPECS[0].parent / "paper_clockwise.shield"))
    from shieldlang.synthesis.compiler import compile_tables

    result = compile_tables(spec)
    safe = result.tables.safe.copy()
    state = 24  # (4, 0), the start: up is safe there
    assert safe[state, 0]
    safe[state, 0] = False
    report = cross_check(result.world, spec.safety_rules, None, safe=safe, winning=result.tables.winning, pmin={})
    assert not report.ok
    assert "safe action at (4, 0), action up: shieldlang says unsafe, Storm says safe" in report.format()


@needs_storm
def test_a_tampered_winning_region_and_pmin_are_reported() -> None:
    spec = load(str(SPECS[0].parent / "frozenlake_8x8_slippery.shield"))
    from shieldlang.synthesis.compiler import compile_tables

    result = compile_tables(spec)
    assert result.safety is not None
    pmin = {index: values.copy() for index, values in result.safety.pmin.items()}
    pmin[0][0] += 1e-3
    report = cross_check(result.world, spec.safety_rules, None, safe=result.tables.safe, winning=result.tables.winning, pmin=pmin)
    assert "Pmin of rule 1 at (0, 0): shieldlang says" in report.format()
    qualitative_spec = load(str(SPECS[0].parent / "household.shield"))
    qualitative = compile_tables(qualitative_spec)
    winning = qualitative.tables.winning.copy()
    winning[0] = not winning[0]
    report = cross_check(qualitative.world, qualitative_spec.safety_rules, None, safe=qualitative.tables.safe, winning=winning, pmin={})
    assert "winning region at (0, 0)" in report.format()


@needs_storm
def test_the_prism_export_gives_storm_the_same_values() -> None:
    """PRISM's states come in Storm's own order: matched by their (row, col) valuation."""
    import stormpy

    spec = load(str(SPECS[0].parent / "frozenlake_8x8_slippery.shield"))
    model = spec_model(spec)
    program_path = Path(tempfile.mkdtemp()) / "lake.prism"
    program_path.write_bytes(prism_bytes(model))
    program = stormpy.parse_prism_program(str(program_path))
    properties = stormpy.parse_properties(properties_text(model), program)
    built = stormpy.build_model(program, options=stormpy.BuilderOptions(build_full=True))
    values = np.asarray(stormpy.model_checking(built, properties[1].get_raw_formula(), only_initial_states=False).get_value_vector())
    by_cell = {}
    for state in range(built.nr_states):
        valuation = json.loads(str(built.state_valuations.to_json(state)))
        by_cell[valuation["row"] * 8 + valuation["col"]] = values[state]
    from shieldlang.synthesis.compiler import compile_tables

    result = compile_tables(spec)
    assert result.safety is not None
    ours = result.safety.pmin[0]
    assert by_cell, "Storm built no state"
    for cell, value in by_cell.items():
        # Storm's default engine here (value iteration, 1e-6), not the cross-check's sound one.
        assert abs(value - ours[cell]) < 1e-6, (cell, value, ours[cell])


@needs_storm
def test_the_prism_export_of_a_grid_with_sinks_builds_in_storm() -> None:
    import stormpy

    model = spec_model(load(str(SPECS[0].parent / "household.shield")))
    path = Path(tempfile.mkdtemp()) / "household.prism"
    path.write_bytes(prism_bytes(model))
    program = stormpy.parse_prism_program(str(path))
    built = stormpy.build_model(program, options=stormpy.BuilderOptions(build_full=True))
    assert list(built.labeling.get_states("deadlock")) == []  # every state has a command
    assert "forbidden" in built.labeling.get_labels() and "human" in built.labeling.get_labels()
    prop = stormpy.parse_properties(properties_text(model), program)[0]
    values = np.asarray(stormpy.model_checking(built, prop.get_raw_formula(), only_initial_states=False).get_value_vector())
    from shieldlang.synthesis.compiler import compile_tables

    winning = compile_tables(load(str(SPECS[0].parent / "household.shield"))).tables.winning
    seen = 0
    for state in range(built.nr_states):
        valuation = json.loads(str(built.state_valuations.to_json(state)))
        if valuation["sink"] == 0:
            seen += 1
            assert (values[state] == 0) == winning[valuation["row"] * 8 + valuation["col"]], valuation
    assert seen > 10


@needs_storm
@settings(max_examples=15, deadline=None)
@given(specs())
def test_the_grouped_prism_export_of_random_specs_is_the_same_mdp(spec: object) -> None:
    """The PRISM file groups pairs into commands over runs of states: Storm builds from it
    exactly the DRN export's transitions, state by state (matched by valuation)."""
    import stormpy

    model = spec_model(spec)  # type: ignore[arg-type]
    path = Path(tempfile.mkdtemp()) / "random.prism"
    path.write_bytes(prism_bytes(model))
    built = stormpy.build_model(stormpy.parse_prism_program(str(path)), options=stormpy.BuilderOptions(build_full=True))
    # PRISM and Storm build the states reachable from `init`; the DRN file holds every state.
    assert built.nr_states <= model.n_states
    assert model.shape is not None
    cols = model.shape[1]

    def ours(valuation: dict[str, int]) -> int:
        if valuation.get("sink", 0):
            return model.n_world + valuation["sink"] - 1
        return valuation["row"] * cols + valuation["col"]

    number = [ours(json.loads(str(built.state_valuations.to_json(s)))) for s in range(built.nr_states)]
    matrix = built.transition_matrix
    for s in range(built.nr_states):
        mine = number[s]
        choices = {}
        for row in range(matrix.get_row_group_start(s), matrix.get_row_group_end(s)):
            label = next(iter(built.choice_labeling.get_labels_of_choice(row)))
            choices[label] = {number[e.column]: float(e.value) for e in matrix.get_row(row)}
        for a in np.flatnonzero(model.available[mine]):
            name = model.action_names[a] if mine < model.n_world else "absorb"
            want: dict[int, float] = {}
            for t, p in zip(model.next_state[mine, a], model.probability[mine, a]):
                if p > 0:
                    want[int(t)] = want.get(int(t), 0.0) + float(p)
            got = choices[name.replace("-", "_")]
            assert got.keys() == want.keys() and all(abs(got[t] - want[t]) < 1e-12 for t in got), (mine, name)


@needs_storm
def test_verify_storm_command(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["verify", str(SPECS[0].parent / "frozenlake_4x4.shield"), "--storm", "--examples", "20"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "storm: `frozenlake-4x4`: Storm agrees" in out and "winning region: agrees on all 16 states" in out


def test_verify_storm_without_stormpy_says_how_to_install_it(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(storm_module, "stormpy_available", lambda: False)
    code = main(["verify", str(SPECS[0].parent / "paper_clockwise.shield"), "--storm"])
    err = capsys.readouterr().err
    assert code == 2
    assert "--storm: error: the Storm cross-check needs stormpy" in err
    assert "hint: install it with `pip install 'shieldlang[storm]'`" in err


def test_export_model_of_a_random_world_is_consistent() -> None:
    """Without Storm: the product sends exactly the pairs outside the qualitative shield to sinks."""
    world = WorldModel(
        next_state=np.array([[[1], [0]], [[1], [1]]], dtype=np.int32),
        probability=np.ones((2, 2, 1)),
        reward=np.zeros((2, 2, 1)),
        terminal=np.array([False, False]),
        start=np.array([0]),
        action_names=("go", "stay"),
        state_labels={"hole": np.array([False, True])},
    )
    model = export_model(world, (NeverEnter("hole", probability=0.5),))
    assert model.sinks == ()  # no qualitative rule: the qualitative shield allows everything
    model = export_model(world, (NeverEnter("hole"), NeverEnter("hole", probability=0.5)))
    assert model.sinks == ("unsafe",)
    assert model.next_state[0, 0, 0] == model.sink("unsafe") and model.next_state[0, 1, 0] == 0


@needs_storm
def test_verify_storm_checks_the_artifact_it_is_given(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec_path = str(SPECS[0].parent / "paper_clockwise.shield")
    artifact = tmp_path / "clockwise.npz"
    assert main(["compile", spec_path, "-o", str(artifact), "-q"]) == 0
    code = main(["verify", spec_path, "--artifact", str(artifact), "--storm", "--examples", "10"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "Storm agrees" in out
    # The tables of another world are refused with a message, not compared.
    from shieldlang.runtime.shield import Shield

    other = Shield.load(str(artifact)).tables
    with pytest.raises(storm_module.DataError, match="state-action pairs"):
        cross_check_spec(load(str(SPECS[0].parent / "frozenlake_4x4.shield")), tables=other)


# ---------------------------------------------------------------- v2 worlds: history, moves, slips


@st.composite
def _v2_spec_texts(draw: st.DrawFn) -> str:
    """A small map with labels dock, bay, zone, maybe 8 moves, stay and a slip, maybe a person
    wandering, and rules of every kind: over time (a product with monitors), entry directions,
    walking distances, probabilities, the person."""
    from shieldlang.lang.printer import format_safety_rule
    from tests.strategies import temporal_rules

    rows, cols = draw(st.integers(2, 4)), draw(st.integers(2, 5))
    cells = draw(st.lists(st.sampled_from(list("....#ABC")), min_size=rows * cols, max_size=rows * cols))
    start, goal = draw(st.sampled_from([(0, rows * cols - 1), (rows * cols - 1, 0), (0, 1)]))
    cells[start], cells[goal] = "S", "G"
    grid = "\n".join("    " + " ".join(cells[r * cols : (r + 1) * cols]) for r in range(rows))
    options = draw(st.sampled_from(["", "  moves 8\n", "  moves 4 with stay\n", "  slip 0.2\n", "  moves 8 with stay\n  slip 0.1\n"]))
    rules = [
        format_safety_rule(r)
        for r in draw(st.lists(temporal_rules(("dock", "bay", "zone"), max_bound=2, formula_depth=2), min_size=1, max_size=2))
    ]
    rules += draw(
        st.lists(
            st.sampled_from(
                [
                    "never enter obstacle",
                    "never leave grid",
                    "never enter dock going north",
                    "never come within 1 moves of bay",
                    "never enter zone with probability above 0.3",
                ]
            ),
            max_size=2,
            unique=True,
        )
    )
    free = [i for i, c in enumerate(cells) if c == "."]
    if free and draw(st.booleans()):  # a person wandering on the free floor (a game: agents)
        r, c = divmod(draw(st.sampled_from(free)), cols)
        options += f"  agent person starts ({r}, {c}) wanders in free\n"
        rules.append(draw(st.sampled_from(["never enter person", "never come within 1 of person"])))
    body = "\n".join(f"  {r}" for r in rules)
    return (
        f'world grid {{\n  map """\n{grid}\n  """\n  legend A = dock\n  legend B = bay\n  legend C = zone\n{options}}}\n'
        f"safety {{\n{body}\n}}\n"
    )


@needs_storm
@settings(max_examples=200, deadline=None)
@given(_v2_spec_texts())
def test_storm_agrees_on_random_specs_with_history_and_v2_moves(text: str) -> None:
    """The product of a random grid with the monitors of random rules over time (with 8 moves,
    stay, slips, entry directions, walking distances, a probabilistic rule): Storm's winning
    region, safe actions and Pmin are shieldlang's, state by state."""
    from shieldlang.errors import SpecError
    from shieldlang.lang.loading import loads

    try:
        spec = loads(text, "<hypothesis>")
    except SpecError:
        return  # a rule the map cannot support (a label it lacks): nothing to compare
    report = cross_check_spec(spec)
    assert report.ok, report.format() + "\n" + text


@needs_storm
def test_a_label_of_more_than_ten_thousand_runs_parses_in_storm(monkeypatch: pytest.MonkeyPatch) -> None:
    """Storm's expression parser nests one level per `|` and stops at depth 10 000: a map whose
    obstacles make 11 025 runs (every other cell of every other row) must still be read. The
    start is walled in, so that Storm builds two states rather than evaluating the label in
    44 100 of them."""
    import stormpy

    side = 210
    rows = ["".join("#" if (r % 2 == 0 and c % 2 == 0) else "." for c in range(side)) for r in range(side)]
    rows[-1] = "S#" + rows[-1][2:-1] + "G"  # row side - 2 holds an obstacle above the start already
    text = (
        'shield "runs"\n\nworld grid {\n  map """\n'
        + "\n".join("    " + row for row in rows)
        + '\n  """\n}\n\nsafety {\n  never enter obstacle\n}\n'
    )
    model = spec_model(loads(text))
    path = Path(tempfile.mkdtemp()) / "runs.prism"
    path.write_bytes(prism_bytes(model))
    line = next(line for line in path.read_text().splitlines() if line.startswith('label "obstacle"'))
    runs = line.count(" | ") + 1
    assert runs == sum(row.count("#") for row in rows)  # no two obstacles side by side: a run each
    depth = deepest = 0
    for character in line:
        depth += {"(": 1, ")": -1}.get(character, 0)
        deepest = max(deepest, depth)
        assert depth >= 0
    assert depth == 0 and deepest <= 4  # the groups, the group of groups, a run's own parentheses
    program = stormpy.parse_prism_program(str(path))
    built = stormpy.build_model(program, options=stormpy.BuilderOptions(build_full=True))
    assert built.nr_states < 5 and "obstacle" in built.labeling.get_labels()
    # Written flat, as it was, Storm refuses the same label.
    from shieldlang.interop import export

    monkeypatch.setattr(export, "DISJUNCTION_GROUP", 10**9)
    path.write_bytes(prism_bytes(model))
    with pytest.raises(Exception, match="stack depth"):
        stormpy.build_model(stormpy.parse_prism_program(str(path)), options=stormpy.BuilderOptions(build_full=True))
