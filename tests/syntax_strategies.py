"""Hypothesis strategies for arbitrary syntax trees (not necessarily meaningful: the printer and
parser must round-trip anything the grammar can express)."""

from __future__ import annotations

from hypothesis import strategies as st

from shieldlang.lang import syntax as ast
from shieldlang.lang.parser import keyword_terminals

KEYWORDS = set(keyword_terminals().values())

names = st.from_regex(r"[a-z_][a-z0-9_]{0,8}", fullmatch=True).filter(lambda n: n not in KEYWORDS)
label_words = st.one_of(names, st.sampled_from(["goal", "obstacle", "obstacles", "start"]))
small = st.integers(min_value=0, max_value=200)
numbers = st.one_of(
    st.integers(min_value=-(10**6), max_value=10**6).map(float),
    st.floats(allow_nan=False, allow_infinity=False, width=64),
)
text = st.text(st.characters(codec="utf-8", exclude_categories=["Cc", "Cs"]), max_size=40)

cell_refs = st.builds(ast.CellRef, small, small)
cell_lists = st.lists(cell_refs, min_size=1, max_size=4).map(tuple)
map_cell_char = st.characters(min_codepoint=33, max_codepoint=126).filter(lambda c: c != '"')
map_rows = st.builds(ast.MapRow, st.text(map_cell_char, min_size=1, max_size=8))

grid_items = st.one_of(
    st.builds(ast.MapLayout, st.lists(map_rows, min_size=1, max_size=5).map(tuple)),
    st.builds(ast.Legend, st.one_of(st.characters(min_codepoint=33, max_codepoint=126), st.just("a")), label_words),
    st.builds(ast.StartDecl, cell_refs),
    st.builds(ast.GoalDecl, cell_lists),
    st.builds(ast.ObstacleDecl, cell_lists),
    st.builds(ast.LabelDecl, label_words, cell_lists),
    st.builds(ast.RegionRect, label_words, st.tuples(small, small), st.tuples(small, small)),
    st.builds(ast.RegionCells, label_words, cell_lists),
    st.builds(ast.RewardDecl, st.one_of(label_words, st.just("step")), numbers),
)
grid_worlds = st.builds(
    ast.GridWorld,
    st.one_of(st.none(), st.tuples(small, small)),
    st.lists(grid_items, max_size=6).map(tuple),
)
option_values = st.one_of(
    text, st.integers(min_value=-1000, max_value=1000), st.booleans(), st.floats(allow_nan=False, allow_infinity=False)
)
gym_items = st.one_of(
    st.builds(ast.GymOption, names, option_values),
    st.builds(ast.TileLabel, label_words, text),
    st.builds(ast.RewardBelowLabel, label_words, numbers),
)
gym_worlds = st.builds(ast.GymWorld, text, st.lists(gym_items, max_size=4).map(tuple))

directions = st.sampled_from(list(ast.Direction))
scopes = st.one_of(st.none(), label_words)
safety_rules = st.one_of(
    st.builds(ast.NeverEnter, label_words, st.one_of(st.none(), numbers)),
    st.builds(ast.NeverLeaveGrid),
    st.builds(ast.NeverGo, directions, label_words),
    st.builds(ast.NeverComeWithin, small, label_words),
    st.builds(ast.NeverTake, label_words),
)
preference_rules = st.one_of(
    st.builds(ast.PreferDirection, directions, scopes),
    st.builds(ast.PreferAvoiding, st.sampled_from(list(ast.Rotation)), scopes),
    st.builds(ast.PreferTowardsGoal, scopes),
    st.builds(ast.PreferAwayFrom, label_words, scopes),
)
templates = st.builds(ast.Template, st.sampled_from(list(ast.TemplateKind)), text)

spec_files = st.builds(
    ast.SpecFile,
    st.one_of(st.none(), text),
    st.one_of(grid_worlds, gym_worlds),
    st.one_of(st.none(), st.builds(ast.Safety, st.lists(safety_rules, max_size=5).map(tuple), st.one_of(st.none(), small))),
    st.one_of(st.none(), st.builds(ast.Preferences, st.lists(preference_rules, max_size=5).map(tuple))),
    st.one_of(st.none(), st.builds(ast.Explanations, st.lists(templates, max_size=4).map(tuple))),
)
