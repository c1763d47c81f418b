"""The v2 forms of the language: each parses into its syntax node, prints back, and checks."""

from __future__ import annotations

import pytest
from hypothesis import given

from shieldlang.errors import SpecError
from shieldlang.lang import syntax as ast
from shieldlang.lang.parser import parse
from shieldlang.lang.printer import format_formula, format_preference_rule, format_region_expr, format_safety_rule
from shieldlang.lang.syntax import Direction as D
from tests.strategies import formula_trees, region_exprs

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
