"""The v2 forms of the language: each parses into its syntax node, prints back, and checks."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldlang.errors import Diagnostic, SpecError
from shieldlang.lang import syntax as ast
from shieldlang.lang.checker import formula_states_bound, monitor_states_bound
from shieldlang.lang.limits import MAX_TEMPORAL_BOUND
from shieldlang.lang.loading import loads
from shieldlang.lang.parser import parse
from shieldlang.lang.printer import format_formula, format_preference_rule, format_region_expr, format_safety_rule, format_spec
from shieldlang.lang.spec import AgentSpec, GridLayout
from shieldlang.lang.syntax import Direction as D
from tests.strategies import formula_trees, region_exprs
from tests.strategies import safety_rules as safety_rule_trees

MAP = 'world grid {\n  map """\n    S . . K\n    . # . C\n    . . . G\n  """\n  legend K = kitchen\n  legend C = charger\n'


def grid_items(lines: str) -> tuple[ast.GridItem, ...]:
    tree = parse(MAP + lines + "\n}\n")
    assert isinstance(tree.world, ast.GridWorld)
    return tree.world.items[3:]


def rules(lines: str) -> tuple[ast.SafetyRule, ...]:
    tree = parse(MAP + "}\nsafety {\n" + lines + "\n}\n")
    assert tree.safety is not None
    return tree.safety.rules


def rule(line: str) -> ast.SafetyRule:
    (only,) = rules(line)
    return only


def formula(text: str) -> ast.Formula:
    found = rule("always " + text)
    assert isinstance(found, ast.Always)
    return found.formula


def preference(line: str) -> ast.PreferenceRule:
    tree = parse(MAP + "}\npreferences {\n" + line + "\n}\n")
    assert tree.preferences is not None
    (only,) = tree.preferences.rules
    return only


# ------------------------------------------------------------------ parsing: grid items


def test_moves_stay_slip() -> None:
    assert grid_items("moves 8 with stay\nslip 0.1\nmoves 4") == (
        ast.MovesDecl(8, True),
        ast.SlipDecl(0.1),
        ast.MovesDecl(4, False),
    )


def test_agents() -> None:
    walks, wanders = grid_items("agent person starts (2, 0) walks (2, 0), (2, 1)\nagent dog starts (0, 1) wanders in the hallway")
    assert walks == ast.AgentDecl("person", ast.CellRef(2, 0), (ast.CellRef(2, 0), ast.CellRef(2, 1)))
    assert wanders == ast.AgentDecl("dog", ast.CellRef(0, 1), None, "hallway")


def test_reward_once() -> None:
    assert grid_items("reward charger 5 once\nreward step -2") == (
        ast.RewardDecl("charger", 5.0, once=True),
        ast.RewardDecl("step", -2.0),
    )


def test_region_algebra_precedence() -> None:
    (item,) = grid_items("region wet = kitchen or not charger and goal")
    N = ast.RegionName
    assert item == ast.RegionAlgebra("wet", ast.RegionOr(N("kitchen"), ast.RegionAnd(ast.RegionNot(N("charger")), N("goal"))))
    (grouped,) = grid_items("region wet = not (kitchen or charger)")
    assert grouped == ast.RegionAlgebra("wet", ast.RegionNot(ast.RegionOr(N("kitchen"), N("charger"))))


def test_region_algebra_in_a_gym_world() -> None:
    tree = parse('world gym "FrozenLake-v1" {\n  label hole = tile "H"\n  region safe = not hole\n}\n')
    assert isinstance(tree.world, ast.GymWorld)
    assert tree.world.items[1] == ast.RegionAlgebra("safe", ast.RegionNot(ast.RegionName("hole")))


# ------------------------------------------------------------------ parsing: worlds


def test_minigrid_world() -> None:
    tree = parse(
        'world minigrid "MiniGrid-LavaCrossingS9N1-v0" {\n  option seed 7\n  label lava = tile "lava"\n'
        '  label at_door = facing "door"\n  label has_key = carrying "key"\n  region bad = lava or at_door\n}\n'
    )
    assert tree.world == ast.MinigridWorld(
        "MiniGrid-LavaCrossingS9N1-v0",
        (
            ast.GymOption("seed", 7),
            ast.ObjectLabel("lava", "tile", "lava"),
            ast.ObjectLabel("at_door", "facing", "door"),
            ast.ObjectLabel("has_key", "carrying", "key"),
            ast.RegionAlgebra("bad", ast.RegionOr(ast.RegionName("lava"), ast.RegionName("at_door"))),
        ),
    )


def test_prism_world() -> None:
    tree = parse('world prism "models/robot.prism" {\n  constant N 3\n  label crash = "crashed"\n  label far = "x > 2"\n}\n')
    assert tree.world == ast.PrismWorld(
        "models/robot.prism",
        (ast.ConstantDecl("N", 3), ast.PrismLabel("crash", "crashed"), ast.PrismLabel("far", "x > 2")),
    )


def test_a_second_world_of_a_new_kind_is_refused() -> None:
    with pytest.raises(SpecError, match="second `world` block"):
        parse(MAP + '}\nworld prism "m.prism" { }\n')


# ------------------------------------------------------------------ parsing: directions


@pytest.mark.parametrize(
    "word, direction",
    [
        ("north-east", D.UP_RIGHT),
        ("up-right", D.UP_RIGHT),
        ("ne", D.UP_RIGHT),
        ("south-east", D.DOWN_RIGHT),
        ("down-right", D.DOWN_RIGHT),
        ("se", D.DOWN_RIGHT),
        ("south-west", D.DOWN_LEFT),
        ("down-left", D.DOWN_LEFT),
        ("sw", D.DOWN_LEFT),
        ("north-west", D.UP_LEFT),
        ("up-left", D.UP_LEFT),
        ("nw", D.UP_LEFT),
        ("north", D.UP),
        ("left", D.LEFT),
    ],
)
def test_direction_words(word: str, direction: D) -> None:
    assert rule(f"never go {word} in kitchen") == ast.NeverGo(direction, "kitchen")
    assert rule(f"never enter kitchen going {word}") == ast.NeverEnterGoing("kitchen", direction)
    assert preference(f"prefer going {word}") == ast.PreferDirection(direction)
    assert formula(f"did {word}") == ast.FormulaDid(direction)


def test_stay_is_a_direction_of_formulas_and_entries() -> None:
    assert formula("did stay") == ast.FormulaDid(D.STAY)
    # `stay` keeps its v1 meaning in preferences.
    assert preference("prefer staying away from kitchen") == ast.PreferAwayFrom("kitchen")
    assert preference("prefer to keep away from kitchen") == ast.PreferAwayFrom("kitchen")


# ------------------------------------------------------------------ parsing: safety


def test_entry_direction() -> None:
    assert rule("never enter kitchen going north") == ast.NeverEnterGoing("kitchen", D.UP)
    assert rule("never enter kitchen except going down") == ast.NeverEnterGoing("kitchen", D.DOWN, exception=True)
    assert rule("never enter the kitchen moving west") == ast.NeverEnterGoing("kitchen", D.LEFT)


def test_within_moves_is_walking_and_within_stays_manhattan() -> None:
    assert rule("never come within 2 moves of kitchen") == ast.NeverComeWithin(2, "kitchen", walking=True)
    assert rule("never come within 1 move of kitchen") == ast.NeverComeWithin(1, "kitchen", walking=True)
    assert rule("never come within 2 of kitchen") == ast.NeverComeWithin(2, "kitchen")


def test_rules_over_time() -> None:
    assert rules(
        "never enter kitchen before visiting charger\n"
        "never enter kitchen after visiting charger\n"
        "never enter kitchen more than 2 times\n"
        "never enter kitchen more than 1 time\n"
        "never stay in kitchen for more than 3 steps\n"
        "never stay in the kitchen for more than 1 step\n"
        "after visiting charger, reach goal within 10 steps\n"
        "after visiting the charger reach the goal within 1 step"
    ) == (
        ast.NeverEnterVisiting("kitchen", "charger"),
        ast.NeverEnterVisiting("kitchen", "charger", after=True),
        ast.NeverEnterMoreThan("kitchen", 2),
        ast.NeverEnterMoreThan("kitchen", 1),
        ast.NeverStayFor("kitchen", 3),
        ast.NeverStayFor("kitchen", 1),
        ast.ReachWithin("charger", "goal", 10),
        ast.ReachWithin("charger", "goal", 1),
    )


def test_v1_rules_keep_their_trees() -> None:
    assert rule("never enter kitchen") == ast.NeverEnter("kitchen")
    assert rule("never enter kitchen with probability above 0.1") == ast.NeverEnter("kitchen", 0.1)


# ------------------------------------------------------------------ parsing: formulas

IN = ast.FormulaIn
B = ast.FormulaBinary
U = ast.FormulaUnary


def test_formula_atoms() -> None:
    assert formula("true") == ast.FormulaConst(True)
    assert formula("false") == ast.FormulaConst(False)
    assert formula("in the kitchen") == IN("kitchen")
    assert formula("(in kitchen)") == IN("kitchen")


def test_formula_precedence() -> None:
    a, b, c = IN("p"), IN("q"), IN("r")
    assert formula("in p implies in q implies in r") == B("implies", a, B("implies", b, c))
    assert formula("in p or in q and in r") == B("or", a, B("and", b, c))
    assert formula("in p and in q or in r") == B("or", B("and", a, b), c)
    assert formula("in p and in q since in r") == B("and", a, B("since", b, c))
    assert formula("in p since in q since in r") == B("since", B("since", a, b), c)
    assert formula("not in p since in q") == B("since", ast.FormulaNot(a), b)
    assert formula("in p or in q implies in r") == B("implies", B("or", a, b), c)
    assert formula("(in p implies in q) implies in r") == B("implies", B("implies", a, b), c)
    assert formula("in p or in q or in r") == B("or", B("or", a, b), c)


def test_formula_unary_operators() -> None:
    a = IN("p")
    assert formula("once in p") == U("once", a)
    assert formula("once within 3 in p") == U("once", a, 3)
    assert formula("historically in p") == U("historically", a)
    assert formula("historically within 2 not in p") == U("historically", ast.FormulaNot(a), 2)
    assert formula("previously previously in p") == U("previously", U("previously", a))
    assert formula("not once in p and in q") == B("and", ast.FormulaNot(U("once", a)), IN("q"))


def test_the_example_of_the_reference() -> None:
    assert formula("in kitchen implies once in charger") == B("implies", IN("kitchen"), U("once", IN("charger")))


# ------------------------------------------------------------------ parsing: preferences


def test_towards_a_label_and_the_goal() -> None:
    assert preference("prefer going towards charger") == ast.PreferTowards("charger")
    assert preference("prefer going towards goal") == ast.PreferTowardsGoal()
    assert preference("prefer to head to the goal") == ast.PreferTowardsGoal()
    assert preference("prefer to navigate toward the charger in kitchen") == ast.PreferTowards("charger", "kitchen")


def test_visit_scopes() -> None:
    until = ast.VisitScope("charger")
    after = ast.VisitScope("charger", after=True)
    assert preference("prefer going towards charger until visiting charger") == ast.PreferTowards("charger", visit=until)
    assert preference("prefer going towards goal in kitchen after visiting charger") == ast.PreferTowardsGoal("kitchen", visit=after)
    assert preference("prefer going north until visiting the charger") == ast.PreferDirection(D.UP, visit=until)
    assert preference("prefer going north of the map in kitchen after visiting charger") == ast.PreferDirection(
        D.UP, "kitchen", visit=after
    )
    assert preference("prefer avoiding obstacles clockwise after visiting charger") == ast.PreferAvoiding(
        ast.Rotation.CLOCKWISE, visit=after
    )
    assert preference("prefer staying away from kitchen until visiting charger") == ast.PreferAwayFrom("kitchen", visit=until)


# ------------------------------------------------------------------ printing


@given(formula_trees)
def test_any_formula_prints_and_parses_back(tree: ast.Formula) -> None:
    text = format_formula(tree)
    assert formula(text) == tree, text


@given(region_exprs)
def test_any_region_expression_prints_and_parses_back(expr: ast.RegionExpr) -> None:
    text = format_region_expr(expr)
    (item,) = grid_items(f"region r = {text}")
    assert item == ast.RegionAlgebra("r", expr), text


@pytest.mark.parametrize(
    "line",
    [
        "never enter kitchen going north-east",
        "never enter kitchen except going south",
        "never come within 2 moves of kitchen",
        "never come within 1 move of kitchen",
        "never enter kitchen before visiting charger",
        "never enter kitchen after visiting charger",
        "never enter kitchen more than 1 time",
        "never enter kitchen more than 3 times",
        "never stay in kitchen for more than 1 step",
        "never stay in kitchen for more than 4 steps",
        "after visiting charger, reach goal within 5 steps",
        "always in kitchen implies once in charger",
        "always (in kitchen implies in charger) implies did stay",
        "always not (in kitchen or in charger) since once within 3 did north",
    ],
)
def test_canonical_safety_text_is_a_fixed_point(line: str) -> None:
    assert format_safety_rule(rule(line)) == line


@pytest.mark.parametrize(
    "line",
    [
        "prefer going towards charger",
        "prefer going towards goal in kitchen until visiting charger",
        "prefer going north-west after visiting charger",
        "prefer staying away from kitchen in charger after visiting goal",
    ],
)
def test_canonical_preference_text_is_a_fixed_point(line: str) -> None:
    assert format_preference_rule(preference(line)) == line


# ------------------------------------------------------------------ checking


def layout_of(lines: str, rest: str = "") -> GridLayout:
    spec = loads(MAP + lines + "\n}\n" + rest)
    assert isinstance(spec.world, GridLayout)
    return spec.world


def codes_of(text: str) -> list[str]:
    with pytest.raises(SpecError) as info:
        loads(text)
    return list(info.value.codes)


def test_v1_grids_keep_their_defaults() -> None:
    layout = layout_of("")
    assert (layout.moves, layout.stay, layout.slip, layout.agents, layout.once_rewards) == (4, False, 0.0, (), frozenset())
    assert layout.directions == D.cardinal()


def test_motion_fills_the_layout() -> None:
    layout = layout_of("moves 8 with stay\nslip 0.25")
    assert (layout.moves, layout.stay, layout.slip) == (8, True, 0.25)
    assert layout.directions == (*D.moves(8), D.STAY)


def test_once_rewards() -> None:
    layout = layout_of("reward charger 5 once\nreward kitchen -2")
    assert layout.once_rewards == frozenset({"charger"})
    assert layout.rewards["charger"] == 5.0 and layout.rewards["kitchen"] == -2.0


def test_a_route_is_turned_to_begin_at_the_start() -> None:
    layout = layout_of("agent person starts (2, 1) walks (2, 0), (2, 1), (2, 2), (2, 1)")
    (person,) = layout.agents
    assert person == AgentSpec("person", (2, 1), route=((2, 1), (2, 2), (2, 1), (2, 0)))


def test_a_route_may_pause_and_a_single_cell_stands_still() -> None:
    layout = layout_of("agent p starts (2, 0) walks (2, 0), (2, 0), (2, 1)\nagent q starts (0, 1) walks (0, 1)")
    assert [agent.route for agent in layout.agents] == [((2, 0), (2, 0), (2, 1)), ((0, 1),)]


def test_a_wanderer_gets_its_region_mask() -> None:
    layout = layout_of("region hall rows 2..2 cols 0..3\nagent dog starts (2, 1) wanders in the hall")
    (dog,) = layout.agents
    assert dog.route is None and dog.region_label == "hall" and dog.region is not None
    assert dog.region.tolist() == layout.labels["hall"].tolist()


def test_agent_names_are_labels_of_rules_and_transitions() -> None:
    spec = loads(
        MAP + "agent person starts (2, 0) walks (2, 0), (2, 1)\n}\n"
        "safety {\n  never enter the person\n  never come within 1 moves of persons\n  always not in person\n}\n"
    )
    assert [getattr(rule, "label", None) for rule in spec.safety_rules[:2]] == ["person", "person"]
    assert "person" not in spec.world.labels  # type: ignore[union-attr]  # where it is depends on the step


def test_region_algebra_masks() -> None:
    layout = layout_of("region hall rows 2..2 cols 0..3\nregion wet = kitchens or charger\nregion dry = hall and not (wet or goal)")
    labels = layout.labels
    assert labels["wet"].tolist() == (labels["kitchen"] | labels["charger"]).tolist()
    assert labels["dry"].tolist() == (labels["hall"] & ~(labels["wet"] | labels["goal"])).tolist()


def test_a_region_may_use_one_defined_after_it() -> None:
    layout = layout_of("region r = q or kitchen\nregion q = charger")
    assert layout.labels["r"].tolist() == (layout.labels["kitchen"] | layout.labels["charger"]).tolist()


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_region_algebra_agrees_with_a_cell_by_cell_reading(data: st.DataObject) -> None:
    names = st.sampled_from(["kitchen", "charger", "goal", "obstacle", "free", "start"])
    expr = data.draw(
        st.recursive(
            st.builds(ast.RegionName, names),
            lambda inner: st.one_of(
                st.builds(ast.RegionNot, inner), st.builds(ast.RegionAnd, inner, inner), st.builds(ast.RegionOr, inner, inner)
            ),
            max_leaves=6,
        )
    )
    layout = layout_of(f"region r = {format_region_expr(expr)}")

    def holds(e: ast.RegionExpr, cell: tuple[int, int]) -> bool:
        if isinstance(e, ast.RegionName):
            return bool(layout.labels[e.name][cell])
        if isinstance(e, ast.RegionNot):
            return not holds(e.operand, cell)
        if isinstance(e, ast.RegionAnd):
            return holds(e.left, cell) and holds(e.right, cell)
        return holds(e.left, cell) or holds(e.right, cell)

    expected = [[holds(expr, (r, c)) for c in range(layout.cols)] for r in range(layout.rows)]
    assert layout.labels["r"].tolist() == expected


def test_labels_of_rules_over_time_resolve_with_plurals() -> None:
    spec = loads(
        MAP + "}\nsafety {\n  never enter kitchens before visiting the chargers\n"
        "  after visiting kitchens reach goals within 3 steps\n  always in kitchens implies once in chargers\n}\n"
    )
    before, reach, always = spec.safety_rules
    assert before == ast.NeverEnterVisiting("kitchen", "charger")
    assert reach == ast.ReachWithin("kitchen", "goal", 3)
    assert always == ast.Always(ast.FormulaBinary("implies", IN("kitchen"), U("once", IN("charger"))))
    assert spec.temporal_rules == (before, reach, always)


def test_preference_labels_resolve_and_towards_goals_is_the_goal_rule() -> None:
    spec = loads(
        MAP + "}\npreferences {\n  prefer going towards chargers until visiting kitchens\n"
        "  prefer going towards the goals after visiting charger\n}\n"
    )
    towards, goal = spec.preference_rules
    assert towards == ast.PreferTowards("charger", visit=ast.VisitScope("kitchen"))
    assert goal == ast.PreferTowardsGoal(visit=ast.VisitScope("charger", after=True))


def test_directions_must_be_moves_of_the_grid() -> None:
    rules = "safety {\n  never go north-east in kitchen\n  always did stay implies true\n}\n"
    assert codes_of(MAP + "}\n" + rules) == ["direction-not-in-world", "direction-not-in-world"]
    assert codes_of(MAP + "moves 8\n}\n" + rules) == ["direction-not-in-world"]
    loads(MAP + "moves 8 with stay\n}\n" + rules)


def test_bounds_at_the_limit_check() -> None:
    loads(MAP + f"}}\nsafety {{\n  never stay in kitchen for more than {MAX_TEMPORAL_BOUND} steps\n}}\n")
    too_many = MAP + f"}}\nsafety {{\n  never stay in kitchen for more than {MAX_TEMPORAL_BOUND + 1} steps\n}}\n"
    assert codes_of(too_many) == ["temporal-bound-too-large"]


def test_monitor_bounds_are_products() -> None:
    rule = formula("once within 3 in kitchen since previously in charger")
    assert formula_states_bound(rule) == 5 * 2 * 2
    assert monitor_states_bound(ast.NeverEnterMoreThan("k", 2)) == 8


def test_regions_of_a_gym_world_resolve_over_its_labels() -> None:
    spec = loads(
        'world gym "FrozenLake-v1" {\n  label hole = tile "H"\n  label goal = tile "G"\n  region bad = holes or not goal\n}\n'
        "safety {\n  never enter bad\n}\n"
    )
    assert isinstance(spec.world, ast.GymWorld)
    region = spec.world.items[-1]
    assert region == ast.RegionAlgebra("bad", ast.RegionOr(ast.RegionName("hole"), ast.RegionNot(ast.RegionName("goal"))))
    assert codes_of('world gym "FrozenLake-v1" {\n  label hole = tile "H"\n  region bad = hol\n}\n') == ["unknown-label"]


def test_a_minigrid_world_is_checked_by_its_own_module(monkeypatch: pytest.MonkeyPatch) -> None:
    import types

    seen = []

    def check_minigrid_world(
        world: ast.MinigridWorld, source: str, filename: str, *, allow_import: bool = False, max_states: int | None = None
    ) -> tuple[frozenset[str], list[Diagnostic]]:
        seen.append((world.env_id, filename))
        return frozenset({"lava", "goal"}), []

    module = types.ModuleType("shieldlang.lang.minigrid_check")
    module.check_minigrid_world = check_minigrid_world  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "shieldlang.lang.minigrid_check", module)
    spec = loads('world minigrid "X-v0" {\n  label lava = tile "lava"\n}\nsafety {\n  never enter lava\n}\n', "m.shield")
    assert seen == [("X-v0", "m.shield")] and spec.safety_rules == (ast.NeverEnter("lava"),)
    assert codes_of('world minigrid "X-v0" { }\nsafety {\n  never enter lavva\n}\n') == ["unknown-label"]


def test_a_world_whose_checker_is_missing_is_a_clean_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "shieldlang.lang.prism_check", None)  # import raises ImportError
    with pytest.raises(SpecError) as info:
        loads('world prism "m.prism" {\n  label bad = "crash"\n}\n')
    assert "not available" in str(info.value)


# ------------------------------------------------------------------ the command line


V2_SPEC = """\
world grid {
  map \"\"\"
    S . . K
    . # . C
    . . . G
  \"\"\"
  legend K = kitchen
  legend C = charger
  moves 8 with stay
  agent person starts (2, 0) walks (2, 0), (2, 1)
  reward charger 5 once
  region wet = kitchen or charger
}

safety {
  never enter obstacle
  never enter kitchen before visiting charger
  never come within 1 moves of person
  always did stay implies not in wet
}

preferences {
  prefer going towards charger until visiting charger
  prefer going towards goal
}
"""


def test_check_and_fmt_on_a_v2_spec(shieldlang_cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "v2.shield"
    path.write_text(V2_SPEC.replace("within 1 moves", "within 1 move").replace("    S", "        S", 1))
    result = shieldlang_cli("fmt", str(path))
    assert result.returncode == 0, result.stderr
    assert result.stdout == V2_SPEC.replace("1 moves", "1 move")
    result = shieldlang_cli("check", str(path))
    assert result.returncode == 0, result.stderr
    assert "ok (grid 3 by 4 (8 moves, stay, 1 agent), 4 safety rules, 2 preferences)" in result.stdout
    bad = tmp_path / "bad.shield"
    bad.write_text(V2_SPEC.replace("moves 8 with stay", "moves 6").replace("(2, 1)\n", "(2, 2)\n"))
    result = shieldlang_cli("check", str(bad))
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert "not 6" in result.stderr and "cannot step from (2, 0) to (2, 2)" in result.stderr


def test_a_gym_world_model_has_the_masks_of_its_regions() -> None:
    from shieldlang.worlds.gym import gym_world_model

    spec = loads('world gym "FrozenLake-v1" {\n  label hole = tile "H"\n  label goal = tile "G"\n  region bad = holes or not goal\n}\n')
    labels = gym_world_model(spec).state_labels
    assert labels["bad"].tolist() == (labels["hole"] | ~labels["goal"]).tolist()


# ------------------------------------------------------------------ fuzzing the v2 forms

_V2_PIECES = [
    "always ", "not ", "once within 3 ", "since ", "implies ", "(", ")", "in kitchen ", "did stay ", "did ne ",
    "agent p starts (0, 0) walks (0, 1)\n", "region r = not (kitchen or r)\n", "moves 8\n", "slip 1\n",
    "reward charger 1 once\n", "until visiting ", "after visiting kitchen, reach goal within 999999 steps\n",
    "never enter kitchen going stay\n", "north-east", "-", "(" * 150, "not " * 150,
]  # fmt: skip


@st.composite
def mutated_v2_specs(draw: st.DrawFn) -> str:
    text = V2_SPEC
    for _ in range(draw(st.integers(1, 4))):
        position = draw(st.integers(0, len(text)))
        if draw(st.booleans()):
            text = text[:position] + draw(st.sampled_from(_V2_PIECES)) + text[position:]
        else:
            text = text[:position] + text[position + draw(st.integers(1, 15)) :]
    return text


@settings(max_examples=300, deadline=None)
@given(mutated_v2_specs())
def test_mutated_v2_specs_load_or_raise_our_errors(text: str) -> None:
    try:
        spec = loads(text, "fuzz.shield", max_states=40_000)
    except SpecError as error:
        assert error.codes and all(d.line >= 1 for d in error.diagnostics)
        return
    tree = spec.tree
    assert parse(format_spec(parse(text))) == parse(text)
    assert tree is not None


@given(safety_rule_trees)
def test_the_checker_bounds_monitors_as_the_compiler_does(rule: ast.SafetyRule) -> None:
    from shieldlang.synthesis.monitors import rule_bound

    if isinstance(rule, ast.TemporalRule.__args__):  # type: ignore[attr-defined]
        assert monitor_states_bound(rule) == rule_bound(rule)
