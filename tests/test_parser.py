"""One test per canonical form of docs/language.md, and the synonyms the language promises."""

from __future__ import annotations

from pathlib import Path

import pytest

import shieldlang
from shieldlang.errors import SpecError
from shieldlang.lang import syntax as ast
from shieldlang.lang.loading import loads
from shieldlang.lang.parser import parse

GRID = 'world grid {\n  map """\n    S . K H\n    . # . G\n  """\n  legend K = kitchen\n  legend H = human\n}\n'


def safety_of(lines: str) -> tuple[ast.SafetyRule, ...]:
    spec = loads(GRID + "safety {\n" + lines + "\n}\n")
    assert spec.tree.safety is not None
    return spec.tree.safety.rules


def preference_of(line: str) -> ast.PreferenceRule:
    spec = loads(GRID + "preferences {\n  " + line + "\n}\n")
    assert spec.tree.preferences is not None
    (rule,) = spec.tree.preferences.rules
    return rule


# ------------------------------------------------------------------ world grid


def test_map_form() -> None:
    spec = loads(GRID)
    grid = spec.world
    assert (grid.rows, grid.cols, grid.start) == (2, 4, (0, 0))  # type: ignore[union-attr]
    assert grid.obstacles.tolist() == [[False] * 4, [False, True, False, False]]  # type: ignore[union-attr]
    assert grid.goals[1, 3] and grid.labels["kitchen"][0, 2] and grid.labels["human"][0, 3]  # type: ignore[union-attr]


def test_coordinate_form() -> None:
    spec = loads("world grid 5 by 6 {\n  start (4, 0)\n  goal (0, 5)\n  obstacle (1, 2), (1, 3), (2, 2)\n  label human (3, 3)\n}\n")
    grid = spec.world
    assert (grid.rows, grid.cols, grid.start) == (5, 6, (4, 0))  # type: ignore[union-attr]
    assert grid.obstacles.sum() == 3 and grid.labels["human"][3, 3]  # type: ignore[union-attr]


def test_map_ignores_spaces_indentation_and_blank_lines() -> None:
    a = loads('world grid {\n  map """\n\n      S.G\n\n   ...\n  """\n}')
    b = loads('world grid {\n  map """\n S . G\n . . .\n"""\n}')
    assert a.world.rows == b.world.rows == 2  # type: ignore[union-attr]
    assert (a.world.goals == b.world.goals).all()  # type: ignore[union-attr]


def test_regions() -> None:
    spec = loads(
        "world grid 4 by 4 {\n  start (0, 0)\n  goal (3, 3)\n  region hall rows 1..2 cols 0..3\n"
        "  region spot cells (0, 3), (3, 0)\n}\nsafety {\n  never enter hall\n  never enter spot\n}\n"
    )
    labels = spec.world.labels  # type: ignore[union-attr]
    assert labels["hall"].sum() == 8 and labels["spot"].sum() == 2


def test_rewards() -> None:
    spec = loads(GRID.replace("}\n", "  reward step -1\n  reward goal 10\n  reward obstacle -10\n  reward kitchen -2.5\n}\n"))
    assert spec.world.rewards == {"step": -1, "goal": 10, "obstacle": -10, "kitchen": -2.5}  # type: ignore[union-attr]


def test_default_rewards_and_name_from_file() -> None:
    spec = loads(GRID, "worlds/kitchen.shield")
    assert spec.world.rewards == {"step": -1.0, "goal": 10.0, "obstacle": -10.0}  # type: ignore[union-attr]
    assert spec.name == "kitchen"


def test_statements_may_be_separated_by_semicolons() -> None:
    spec = loads("world grid 1 by 3 { start (0, 0); goal (0, 2) }\nsafety { never leave grid; never enter obstacle }")
    assert len(spec.safety_rules) == 2


# ------------------------------------------------------------------ world gym (syntax only)


def test_gym_world_syntax() -> None:
    tree = parse(
        'world gym "FrozenLake-v1" {\n  option map_name "8x8"\n  option is_slippery true\n  option size 4\n'
        '  label hole = tile "H"\n  label cliff = reward below -50\n}\n'
    )
    world = tree.world
    assert isinstance(world, ast.GymWorld) and world.env_id == "FrozenLake-v1"
    assert world.items == (
        ast.GymOption("map_name", "8x8"),
        ast.GymOption("is_slippery", True),
        ast.GymOption("size", 4),
        ast.TileLabel("hole", "H"),
        ast.RewardBelowLabel("cliff", -50.0),
    )


# ------------------------------------------------------------------ safety


def test_safety_forms() -> None:
    rules = safety_of(
        "  never enter obstacle\n  never leave grid\n  never go north in kitchen\n"
        "  never come within 1 of human\n  never enter human with probability above 0.1"
    )
    assert rules == (
        ast.NeverEnter("obstacle"),
        ast.NeverLeaveGrid(),
        ast.NeverGo(ast.Direction.UP, "kitchen"),
        ast.NeverComeWithin(1, "human"),
        ast.NeverEnter("human", 0.1),
    )


def test_lookahead() -> None:
    spec = loads(GRID + "safety {\n  lookahead 1\n  never enter obstacle\n}\n")
    assert spec.lookahead == 1


@pytest.mark.parametrize("bad", ["  lookahead 2\n  never enter obstacle", "  never enter obstacle\n  lookahead 1"])
def test_lookahead_errors(bad: str) -> None:
    with pytest.raises(SpecError, match="lookahead"):
        loads(GRID + "safety {\n" + bad + "\n}\n")


def test_never_take_in_a_gym_world_resolves_a_transition_label() -> None:
    tree = parse('world gym "CliffWalking-v1" {\n  label cliff = reward below -50\n}\nsafety {\n  never take cliff\n}\n')
    assert tree.safety is not None and tree.safety.rules == (ast.NeverTake("cliff"),)


@pytest.mark.parametrize(
    "written, meant",
    [
        ("never enter an obstacle", ast.NeverEnter("obstacle")),
        ("never enter obstacles", ast.NeverEnter("obstacle")),
        ("never enter the kitchen", ast.NeverEnter("kitchen")),
        ("never leave the grid", ast.NeverLeaveGrid()),
        ("never move up in the kitchen", ast.NeverGo(ast.Direction.UP, "kitchen")),
        ("never head west in kitchen", ast.NeverGo(ast.Direction.LEFT, "kitchen")),
        ("never come within 2 of a human", ast.NeverComeWithin(2, "human")),
        ("never come within 2 of humans", ast.NeverComeWithin(2, "human")),
        ("never come within 0 from the human", ast.NeverComeWithin(0, "human")),
    ],
)
def test_safety_synonyms(written: str, meant: ast.SafetyRule) -> None:
    assert safety_of("  " + written) == (meant,)


# ------------------------------------------------------------------ preferences

NORTH = ast.PreferDirection(ast.Direction.UP)
CLOCKWISE = ast.PreferAvoiding(ast.Rotation.CLOCKWISE)
ANTICLOCKWISE = ast.PreferAvoiding(ast.Rotation.ANTICLOCKWISE)


@pytest.mark.parametrize(
    "written, meant",
    [
        ("prefer going north", NORTH),
        ("prefer going up", NORTH),
        ("prefer go north", NORTH),
        ("prefer moving north", NORTH),
        ("prefer heading north", NORTH),
        ("prefer navigating north", NORTH),
        ("prefer going towards the north", NORTH),
        ("prefer going to the north", NORTH),
        ("prefer going north of the map", NORTH),
        ("prefer navigating towards the north of the map", NORTH),
        ("prefer to go north", NORTH),
        ("prefer going south", ast.PreferDirection(ast.Direction.DOWN)),
        ("prefer going east", ast.PreferDirection(ast.Direction.RIGHT)),
        ("prefer going left", ast.PreferDirection(ast.Direction.LEFT)),
        ("prefer avoiding obstacles clockwise", CLOCKWISE),
        ("prefer going around obstacles clockwise", CLOCKWISE),
        ("prefer going around the obstacles clockwise", CLOCKWISE),
        ("prefer avoiding the obstacles in a clockwise direction", CLOCKWISE),
        ("prefer circling obstacles clockwise", CLOCKWISE),
        ("prefer avoiding obstacles anticlockwise", ANTICLOCKWISE),
        ("prefer avoiding obstacles anti-clockwise", ANTICLOCKWISE),
        ("prefer avoiding obstacles counterclockwise", ANTICLOCKWISE),
        ("prefer avoiding obstacles counter-clockwise", ANTICLOCKWISE),
        ("prefer moving around obstacles anticlockwise", ANTICLOCKWISE),
        ("prefer going towards goal", ast.PreferTowardsGoal()),
        ("prefer going towards the goal", ast.PreferTowardsGoal()),
        ("prefer heading to the goal", ast.PreferTowardsGoal()),
        ("prefer navigating toward the goal", ast.PreferTowardsGoal()),
        ("prefer staying away from human", ast.PreferAwayFrom("human")),
        ("prefer staying away from the humans", ast.PreferAwayFrom("human")),
        ("prefer keeping away from human", ast.PreferAwayFrom("human")),
        ("prefer going north in kitchen", ast.PreferDirection(ast.Direction.UP, "kitchen")),
        ("prefer avoiding obstacles clockwise in the kitchen", ast.PreferAvoiding(ast.Rotation.CLOCKWISE, "kitchen")),
        ("prefer going towards goal in kitchen", ast.PreferTowardsGoal("kitchen")),
        ("prefer staying away from human in kitchen", ast.PreferAwayFrom("human", "kitchen")),
    ],
)
def test_preference_forms_and_synonyms(written: str, meant: ast.PreferenceRule) -> None:
    assert preference_of(written) == meant


def test_preferences_keep_their_order() -> None:
    spec = loads(GRID + "preferences {\n  prefer going north\n  prefer avoiding obstacles clockwise\n}\n")
    assert spec.preference_rules == (NORTH, CLOCKWISE)


def test_unknown_scope_is_an_error() -> None:
    with pytest.raises(SpecError, match="unknown label `garden`"):
        preference_of("prefer going north in garden")


# ------------------------------------------------------------------ explanations


def test_templates_override_defaults() -> None:
    spec = loads(GRID + 'explanations {\n  unsafe "No: {consequence} at {row}, {col} ({state})."\n}\n')
    assert spec.templates[ast.TemplateKind.UNSAFE] == "No: {consequence} at {row}, {col} ({state})."
    assert "{preference}" in spec.templates[ast.TemplateKind.PREFERRED]


def test_every_placeholder_is_accepted_and_braces_can_be_escaped() -> None:
    placeholders = " ".join("{" + p + "}" for p in ("chosen", "proposed", "preferred", "consequence", "preference", "state", "row", "col"))
    loads(GRID + f'explanations {{\n  blocked "{placeholders} {{{{literal}}}} \\"quoted\\""\n}}\n')


def test_a_stray_closing_brace_is_an_error() -> None:
    with pytest.raises(SpecError, match="no `\\{`"):
        loads(GRID + 'explanations {\n  unsafe "oops }"\n}\n')


def test_blocks_in_any_order_and_header_optional() -> None:
    spec = loads("safety {\n  never enter obstacle\n}\n" + GRID + 'shield "late"\n')
    assert spec.name == "late" and spec.safety_rules == (ast.NeverEnter("obstacle"),)


def test_duplicate_block_is_an_error() -> None:
    with pytest.raises(SpecError, match="second `safety` block"):
        loads(GRID + "safety {\n}\nsafety {\n}\n")


def test_comments_everywhere() -> None:
    spec = loads('# head\n\n# more\nworld grid { # after brace\n  # inside\n  map """\n S # G\n  """ # after map\n}\n# tail')
    assert spec.world.obstacles.sum() == 1  # type: ignore[union-attr]


def test_the_built_in_scenario_loads() -> None:
    from shieldlang.lang.loading import load_builtin

    spec = load_builtin()
    assert spec.name == "paper" and spec.is_grid
    with pytest.raises(shieldlang.DataError, match="no built-in scenario"):
        load_builtin("nope")


# ---- issue 12: what hostile and new users broke


@pytest.mark.parametrize(
    "number",
    ["1" + "0" * 309, "1e309", "-1e309", "9" * 5000, "1" + "0" * 400 + ".5"],
    ids=["309-zeros", "1e309", "-1e309", "5000-digits", "401-digits"],
)
def test_numbers_too_large_are_positioned_errors(number: str) -> None:
    text = f'world grid {{\n  map """\n  S . G\n  """\n  reward step {number}\n}}\n'
    with pytest.raises(SpecError) as info:
        loads(text)
    assert info.value.code == "number-too-large"
    assert (info.value.line, info.value.column) == (5, 15)


def test_a_whole_number_with_thousands_of_digits_is_a_clean_error() -> None:
    with pytest.raises(SpecError) as info:
        loads("world grid " + "9" * 5000 + " by 2 { start (0, 0); goal (0, 1) }\n")
    assert info.value.code == "number-too-large" and info.value.column == 12


@pytest.mark.parametrize("size", ["100000 by 100000", "20000 by 20000", "2001 by 2000"])
def test_a_huge_grid_is_refused_before_any_allocation(size: str) -> None:
    import tracemalloc

    tracemalloc.start()
    try:
        with pytest.raises(SpecError) as info:
            loads(f"world grid {size} {{ start (0, 0); goal (1, 1) }}\n")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert info.value.code == "grid-too-large" and "--max-states" in (info.value.hint or "")
    assert peak < 5_000_000


def test_max_states_raises_the_limit() -> None:
    text = "world grid 3 by 3 { start (0, 0); goal (2, 2) }\n"
    with pytest.raises(SpecError, match="limit of 8"):
        loads(text, max_states=8)
    assert loads(text, max_states=9).world.n_states == 9  # type: ignore[union-attr]


def test_a_huge_map_is_refused_by_its_size_too() -> None:
    with pytest.raises(SpecError) as info:
        loads('world grid {\n  map """\n  S . . .\n  . . . G\n  """\n}\n', max_states=7)
    assert info.value.code == "grid-too-large" and info.value.line == 2


@pytest.mark.parametrize(
    ("template", "code"),
    [
        ('"I went \\{chosen\\}"', "template-backslash-brace"),
        ('"I went { chosen }"', "template-unknown-placeholder"),
        ('"I went {chosen"', "template-unclosed-brace"),
        ('"I went chosen}"', "template-stray-brace"),
    ],
)
def test_templates_one_verdict_for_checker_and_runtime(template: str, code: str) -> None:
    from shieldlang.errors import DataError
    from shieldlang.lang.parser import unquote
    from shieldlang.runtime.explain import compile_template

    with pytest.raises(SpecError) as info:
        loads(GRID + f"explanations {{\n  unsafe {template}\n}}\n")
    assert info.value.code == code
    with pytest.raises(DataError) as runtime:
        compile_template(unquote(template), "unsafe")
    assert runtime.value.code == code


def test_a_template_error_points_inside_the_string_past_escapes() -> None:
    with pytest.raises(SpecError) as info:
        loads(GRID + 'explanations {\n  unsafe "a \\"q\\" {nope}"\n}\n')
    line = GRID.count("\n") + 2
    assert (info.value.line, info.value.column) == (line, 19)


def test_the_expected_list_is_never_cut() -> None:
    with pytest.raises(SpecError) as info:
        loads('world grid {\n  """\n  S . G\n  """\n}\n')
    assert "..." not in info.value.message and "`map`" in info.value.message and "`start`" in info.value.message


def test_a_keyword_out_of_place_gets_no_misspelling_hint() -> None:
    with pytest.raises(SpecError) as info:
        loads(GRID + "safety {\n  never take cliff with probability above 0.1\n}\n")
    assert "within" not in (info.value.hint or "") and "never enter" in (info.value.hint or "")


def test_messages_use_the_right_article_and_do_not_repeat() -> None:
    with pytest.raises(SpecError) as info:
        loads('world grid {\n  map """\n  . . G\n  """\n  start (0, 2)\n}\n')
    assert info.value.message == "the start (0, 2) is on a goal"
    with pytest.raises(SpecError) as outside:
        loads('world grid {\n  map """\n  S . .\n  """\n  goal (4, 4)\n}\n')
    assert outside.value.codes == ("cell-outside-grid",)


def test_a_comment_inside_a_map_blames_its_own_row() -> None:
    with pytest.raises(SpecError) as info:
        loads('world grid {\n  map """\n  S . .  # top\n  . # .\n  . . G\n  """\n}\n')
    assert [d.line for d in info.value.diagnostics] == [3] and "not a comment" in (info.value.hint or "")


def test_check_goes_on_after_a_bad_file(tmp_path: Path, shieldlang_cli) -> None:  # type: ignore[no-untyped-def]
    good = tmp_path / "b.shield"
    good.write_text("world grid 1 by 2 { start (0, 0); goal (0, 1) }\n")
    result = shieldlang_cli("check", "n" * 5000, "/dev/zero", str(good))
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert f"{good}: ok" in result.stdout and "1 of 3 files ok" in result.stdout


def test_the_syntax_tree_carries_the_spans_errors_point_at() -> None:
    tree = parse(
        'world grid {\n  legend H = human\n  map """\n  S H G\n  """\n  reward human -5\n}\nsafety {\n  never enter the human\n}\n'
    )
    legend = tree.world.items[0]
    assert isinstance(legend, ast.Legend) and (legend.letter_span.column, legend.label_span.column) == (10, 14)
    reward = tree.world.items[2]
    assert isinstance(reward, ast.RewardDecl) and reward.target_span.column == 10
    rule = tree.safety.rules[0]  # type: ignore[union-attr]
    assert isinstance(rule, ast.NeverEnter) and (rule.label_span.line, rule.label_span.column) == (9, 19)
    row = tree.world.items[1].rows[0]  # type: ignore[union-attr]
    assert row.cell_span(1).column == 5


@pytest.mark.parametrize("command", ["check", "compile", "run", "show", "verify", "experiment"])
def test_every_command_that_loads_a_spec_takes_max_states(command: str, tmp_path: Path, shieldlang_cli) -> None:  # type: ignore[no-untyped-def]
    spec = tmp_path / "small.shield"
    spec.write_text("world grid 3 by 3 { start (0, 0); goal (2, 2) }\n")
    result = shieldlang_cli(command, "--max-states", "8", str(spec))
    assert result.returncode == 1 and "Traceback" not in result.stderr, result.stderr
    assert "more than the limit of 8" in result.stderr and "--max-states 9" in result.stderr
