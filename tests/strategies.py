"""The hypothesis strategies of the project's tests, in one module.

First the syntax trees of the round-trip tests (not necessarily meaningful: the printer and parser
must round-trip anything the grammar can express), then, one section per test module that uses
them, the worlds, specs, MDPs, tables and mutations the other tests draw. The strategies the
project ships to its users live in `shieldlang.testing`."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium.envs.toy_text.frozen_lake import FrozenLakeEnv
from hypothesis import strategies as st

from shieldlang.lang import syntax as ast
from shieldlang.lang.loading import loads
from shieldlang.lang.parser import keyword_terminals
from shieldlang.lang.syntax import (
    NeverEnter,
    NeverTake,
)
from shieldlang.studio import grids
from shieldlang.synthesis.compiler import compile_tables
from shieldlang.tables.artifact import ARRAYS, CHECKSUM_KEY, members_checksum, save_tables, tables_checksum
from shieldlang.tables.compiled import CompiledTables
from shieldlang.testing import DIRECTION_WORDS, grid_maps, specs
from shieldlang.testing import safety_rules as rule_lines
from shieldlang.worlds.model import WorldModel
from tests.conftest import ROOT
from tests.test_artifact import paper_spec

KEYWORDS = set(keyword_terminals().values())

names = st.from_regex(r"[a-z_][a-z0-9_]{0,8}", fullmatch=True).filter(lambda n: n not in KEYWORDS)
label_words = st.one_of(names, st.sampled_from(["goal", "obstacle", "obstacles", "start", "step", "time"]))
#: Labels of `prefer going towards LABEL` other than `goal` (that one is `PreferTowardsGoal`).
towards_labels = label_words.filter(lambda n: n != "goal")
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

# v2 world items: region algebra, moves, slip, agents, `once` rewards.
region_exprs = st.recursive(
    st.builds(ast.RegionName, label_words),
    lambda inner: st.one_of(
        st.builds(ast.RegionNot, inner),
        st.builds(ast.RegionAnd, inner, inner),
        st.builds(ast.RegionOr, inner, inner),
    ),
    max_leaves=6,
)
region_algebras = st.builds(ast.RegionAlgebra, label_words, region_exprs)
grid_items_v2 = st.one_of(
    region_algebras,
    st.builds(ast.MovesDecl, small, st.booleans()),
    st.builds(ast.SlipDecl, numbers),
    st.builds(ast.AgentDecl, label_words, cell_refs, cell_lists),
    st.builds(ast.AgentDecl, label_words, cell_refs, st.none(), label_words),
    st.builds(ast.RewardDecl, st.one_of(label_words, st.just("step")), numbers, once=st.booleans()),
)
grid_items = st.one_of(grid_items, grid_items_v2)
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
    region_algebras,
)
gym_worlds = st.builds(ast.GymWorld, text, st.lists(gym_items, max_size=4).map(tuple))
minigrid_items = st.one_of(
    st.builds(ast.GymOption, names, option_values),
    st.builds(ast.ObjectLabel, label_words, st.sampled_from(["tile", "facing", "carrying"]), text),
    region_algebras,
)
minigrid_worlds = st.builds(ast.MinigridWorld, text, st.lists(minigrid_items, max_size=4).map(tuple))
prism_items = st.one_of(
    st.builds(ast.ConstantDecl, names, option_values),
    st.builds(ast.PrismLabel, label_words, text),
    region_algebras,
)
prism_worlds = st.builds(ast.PrismWorld, text, st.lists(prism_items, max_size=4).map(tuple))

directions = st.sampled_from(ast.Direction.cardinal())
#: Every direction word a rule may name: the eight moves (and `stay` where a move may be one).
all_directions = st.sampled_from([d for d in ast.Direction if d is not ast.Direction.STAY])
any_directions = st.sampled_from(list(ast.Direction))
scopes = st.one_of(st.none(), label_words)
visit_scopes = st.one_of(st.none(), st.builds(ast.VisitScope, label_words, st.booleans()))
#: Past-time formula trees of `always` (any labels), at most 8 atoms: the round-trip property's.
formula_trees = st.recursive(
    st.one_of(
        st.builds(ast.FormulaConst, st.booleans()),
        st.builds(ast.FormulaIn, label_words),
        st.builds(ast.FormulaDid, any_directions),
    ),
    lambda inner: st.one_of(
        st.builds(ast.FormulaNot, inner),
        st.builds(ast.FormulaUnary, st.sampled_from(["previously", "once", "historically"]), inner),
        st.builds(ast.FormulaUnary, st.sampled_from(["once", "historically"]), inner, small),
        st.builds(ast.FormulaBinary, st.sampled_from(["and", "or", "implies", "since"]), inner, inner),
    ),
    max_leaves=8,
)
safety_rules = st.one_of(
    st.builds(ast.NeverEnter, label_words, st.one_of(st.none(), numbers)),
    st.builds(ast.NeverLeaveGrid),
    st.builds(ast.NeverGo, all_directions, label_words),
    st.builds(ast.NeverComeWithin, small, label_words, walking=st.booleans()),
    st.builds(ast.NeverTake, label_words),
    st.builds(ast.NeverEnterGoing, label_words, any_directions, st.booleans()),
    st.builds(ast.NeverEnterVisiting, label_words, label_words, st.booleans()),
    st.builds(ast.NeverEnterMoreThan, label_words, small),
    st.builds(ast.NeverStayFor, label_words, small),
    st.builds(ast.ReachWithin, label_words, label_words, small),
    st.builds(ast.Always, formula_trees),
)
preference_rules = st.one_of(
    st.builds(ast.PreferDirection, all_directions, scopes, visit=visit_scopes),
    st.builds(ast.PreferAvoiding, st.sampled_from(list(ast.Rotation)), scopes, visit=visit_scopes),
    st.builds(ast.PreferTowardsGoal, scopes, visit=visit_scopes),
    st.builds(ast.PreferAwayFrom, label_words, scopes, visit=visit_scopes),
    st.builds(ast.PreferTowards, towards_labels, scopes, visit=visit_scopes),
)
templates = st.builds(ast.Template, st.sampled_from(list(ast.TemplateKind)), text)

spec_files = st.builds(
    ast.SpecFile,
    st.one_of(st.none(), text),
    st.one_of(grid_worlds, gym_worlds, minigrid_worlds, prism_worlds),
    st.one_of(st.none(), st.builds(ast.Safety, st.lists(safety_rules, max_size=5).map(tuple), st.one_of(st.none(), small))),
    st.one_of(st.none(), st.builds(ast.Preferences, st.lists(preference_rules, max_size=5).map(tuple))),
    st.one_of(st.none(), st.builds(ast.Explanations, st.lists(templates, max_size=4).map(tuple))),
)


# ---------------------------------------------------------------- from test_env.py

RULES = (
    "never enter obstacle",
    "never leave grid",
    "never come within 1 of human",
    "never go up in human",
    "never enter zone",
    "never go left in zone",
    "never come within 2 of goal",
)


@st.composite
def grid_specs(draw: st.DrawFn) -> tuple[str, list[list[str]], list[str], tuple[int, int, int, int]]:
    """(spec text, the map as rows of letters, the safety rules, the zone rectangle)."""
    rows = draw(st.integers(1, 4))
    cols = draw(st.integers(2, 5))
    cells = [[draw(st.sampled_from(".....#H")) for _ in range(cols)] for _ in range(rows)]
    positions = [(r, c) for r in range(rows) for c in range(cols)]
    start, goal = draw(st.lists(st.sampled_from(positions), min_size=2, max_size=2, unique=True))
    cells[start[0]][start[1]] = "S"
    cells[goal[0]][goal[1]] = "G"
    rules = draw(st.lists(st.sampled_from(RULES), unique=True, max_size=len(RULES)))
    r0 = draw(st.integers(0, rows - 1))
    r1 = draw(st.integers(r0, rows - 1))
    c0 = draw(st.integers(0, cols - 1))
    c1 = draw(st.integers(c0, cols - 1))
    lookahead = draw(st.booleans())
    lines = ['shield "random"', "world grid {", '  map """']
    lines += ["    " + " ".join(row) for row in cells]
    lines += ['  """', "  legend H = human", f"  region zone rows {r0}..{r1} cols {c0}..{c1}", "  reward human -3", "}"]
    if rules or lookahead:
        lines.append("safety {")
        if lookahead:
            lines.append("  lookahead 1")
        lines += [f"  {rule}" for rule in rules]
        lines.append("}")
    return "\n".join(lines) + "\n", cells, rules, (r0, r1, c0, c1)


# ---------------------------------------------------------------- from test_experiment.py


@st.composite
def safety_only_specs(draw: st.DrawFn):  # type: ignore[no-untyped-def]
    return draw(specs(max_safety=3, max_preferences=0))


# ---------------------------------------------------------------- from test_fuzz.py

SEED_FILES = sorted((ROOT / "specs").glob("*.shield"))


SEEDS = [p.read_text() for p in SEED_FILES]


_PIECES = [
    '"', '"""', "{", "}", "(", ")", "\n", ";", "#", "..", "-", "1.5", "never", "prefer", "\x00", "é", "\t", "\r",
    "world grid {", "=", ",", "1e309", "9" * 400, "100000 by 100000", "\x1b[2J", "\u202e", "\ufeff", "{chosen}",
    "\\{", "{ chosen }", "legend", "map", "label x (0, 0)", "region r rows 0..9 cols 0..9", "with probability above",
]  # fmt: skip


def _mutate(draw: st.DrawFn, text: str) -> str:
    for _ in range(draw(st.integers(1, 4))):
        position = draw(st.integers(0, len(text)))
        action = draw(st.sampled_from(["delete", "insert", "duplicate", "swap"]))
        if action == "delete":
            end = min(len(text), position + draw(st.integers(1, 12)))
            text = text[:position] + text[end:]
        elif action == "insert":
            text = text[:position] + draw(st.sampled_from(_PIECES)) + text[position:]
        elif action == "duplicate":
            end = min(len(text), position + draw(st.integers(1, 40)))
            text = text[:end] + text[position:end] + text[end:]
        else:
            lines = text.split("\n")
            i, j = draw(st.integers(0, len(lines) - 1)), draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
            text = "\n".join(lines)
    return text


@st.composite
def mutated_specs(draw: st.DrawFn) -> str:
    return _mutate(draw, draw(st.sampled_from(SEEDS)))


@st.composite
def mutated_bytes(draw: st.DrawFn) -> bytes:
    data = bytearray(draw(st.sampled_from(SEEDS)).encode("utf-8"))
    for _ in range(draw(st.integers(1, 6))):
        position = draw(st.integers(0, len(data)))
        action = draw(st.sampled_from(["flip", "insert", "truncate", "prefix", "encode"]))
        if action == "flip" and position < len(data):
            data[position] ^= 1 << draw(st.integers(0, 7))
        elif action == "insert":
            data[position:position] = draw(st.binary(min_size=1, max_size=8))
        elif action == "truncate":
            del data[position:]
        elif action == "prefix":
            data[0:0] = draw(st.sampled_from([b"\xef\xbb\xbf", b"\xff\xfe", b"PK\x03\x04", b"\x00", b"\xfe\xff"]))
        else:
            data = bytearray(
                bytes(data).decode("utf-8", "replace").encode(draw(st.sampled_from(["utf-16", "latin-1", "utf-8"])), "replace")
            )
    return bytes(data)


# ---------------------------------------------------------------- from test_fuzz_artifact.py

#: The budget the fuzzed reader runs under: a bomb that got through would exceed it.
MAX_BYTES = 1 << 20


def _members(tables: Any) -> dict[str, bytes]:
    buffer = io.BytesIO()
    path = Path("/tmp") / f"shieldlang-fuzz-{id(buffer)}.npz"
    save_tables(tables, path)
    try:
        with zipfile.ZipFile(path) as archive:
            return {info.filename: archive.read(info) for info in archive.infolist()}
    finally:
        path.unlink()


GOOD = _members(compile_tables(paper_spec()).tables)

#: The same kind of artifact in `shieldlang/2` (every array as it is): the reader still hardens it.
with zipfile.ZipFile(ROOT / "tests" / "fixtures" / "paper_v2.npz") as _archive:
    GOOD_PLAIN = {info.filename: _archive.read(info) for info in _archive.infolist()}


def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, array, allow_pickle=True)
    return buffer.getvalue()


def _encoded(members: dict[str, bytes]) -> bool:
    """A `shieldlang/3` artifact: its meta is UTF-8 bytes (older ones hold a string)."""
    return bool(np.load(io.BytesIO(members["meta.npy"])).dtype == np.uint8)


def _meta_of(members: dict[str, bytes]) -> dict[str, Any]:
    meta = np.load(io.BytesIO(members["meta.npy"]))
    return json.loads(meta.tobytes() if meta.dtype == np.uint8 else str(meta))


def _arrays_of(members: dict[str, bytes]) -> dict[str, np.ndarray]:
    return {name: np.load(io.BytesIO(members[name + ".npy"]), allow_pickle=False) for name in ARRAYS}


def _meta_npy(members: dict[str, bytes], text: str) -> bytes:
    if _encoded(members):
        return _npy(np.frombuffer(text.encode("utf-8", "surrogatepass"), dtype=np.uint8))
    return _npy(np.array(text))


def _with_meta(members: dict[str, bytes], meta: dict[str, Any], *, recompute: bool) -> dict[str, bytes]:
    if recompute:
        try:
            if _encoded(members):
                stored = {n.removesuffix(".npy"): np.load(io.BytesIO(d), allow_pickle=False) for n, d in members.items() if n != "meta.npy"}
                meta[CHECKSUM_KEY] = members_checksum(stored, meta)
            else:
                meta[CHECKSUM_KEY] = tables_checksum(_arrays_of(members), meta)
        except (ValueError, TypeError, RecursionError):
            pass
    out = dict(members)
    out["meta.npy"] = _meta_npy(members, json.dumps(meta))
    return out


JSON = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats(allow_nan=False) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=12,
)


META_KEYS = st.sampled_from(sorted(_meta_of(GOOD)) + ["world.rows", "world.kind", "templates.unsafe", "surprise", "sizes.S", "sizes.A"])


DTYPES = st.sampled_from(["bool", "int8", "int16", "int32", "int64", "float64", "<U3", ">i2", "complex64", "object"])


@st.composite
def mutations(draw: st.DrawFn) -> tuple[str, dict[str, bytes] | bytes]:
    kind = draw(st.sampled_from(["truncate", "flip", "array", "object", "lying header", "bomb", "meta", "deep meta", "drop"]))
    members = dict(draw(st.sampled_from([GOOD, GOOD_PLAIN])))
    name = draw(st.sampled_from(sorted(members)))
    if kind == "truncate":
        return kind, zip_artifact(members)[: draw(st.integers(0, len(zip_artifact(members)) - 1))]
    if kind == "flip":
        data = bytearray(zip_artifact(members))
        for _ in range(draw(st.integers(1, 8))):
            data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
        return kind, bytes(data)
    if kind == "array":
        shape = tuple(draw(st.lists(st.integers(0, 40), max_size=3)))
        members[name] = _npy(np.zeros(shape, dtype=draw(DTYPES)))
        return kind, members
    if kind == "object":
        members[name] = _npy(np.array([{"x": 1}, None], dtype=object))
        return kind, members
    if kind == "lying header":
        buffer = io.BytesIO()
        shape = tuple(draw(st.lists(st.integers(0, 2**31), min_size=1, max_size=3)))
        np.lib.format.write_array_header_1_0(buffer, {"descr": "|b1", "fortran_order": False, "shape": shape})
        members[name] = buffer.getvalue() + b"\x00" * draw(st.integers(0, 256))
        return kind, members
    if kind == "bomb":
        # zeros that deflate to almost nothing, and declare more than the budget
        members[name] = members[name] + b"\x00" * draw(st.integers(MAX_BYTES, 4 * MAX_BYTES))
        return kind, members
    if kind == "drop":
        del members[name]
        return kind, members
    meta = _meta_of(members)
    if kind == "deep meta":
        depth = draw(st.integers(10, 200_000))
        members["meta.npy"] = _meta_npy(members, '{"format": "shieldlang/3", "x": ' + "[" * depth + "]" * depth + "}")
        return kind, members
    key = draw(META_KEYS)
    value = draw(JSON)
    if "." in key:
        outer, inner = key.split(".")
        if isinstance(meta.get(outer), dict):
            meta[outer][inner] = value
    else:
        meta[key] = value
    return kind, _with_meta(members, meta, recompute=draw(st.booleans()))


def zip_artifact(members: dict[str, bytes]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return buffer.getvalue()


# ---------------------------------------------------------------- from test_graph.py


@st.composite
def worlds(draw: st.DrawFn, max_states: int = 9, max_actions: int = 3, max_slots: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Successors `[S, A, K]`, a step mask over them, and a target set."""
    n = draw(st.integers(1, max_states))
    a = draw(st.integers(1, max_actions))
    k = draw(st.integers(1, max_slots))
    nxt = np.array(draw(st.lists(st.integers(0, n - 1), min_size=n * a * k, max_size=n * a * k)), dtype=np.int32).reshape(n, a, k)
    step = np.array(draw(st.lists(st.booleans(), min_size=n * a * k, max_size=n * a * k))).reshape(n, a, k)
    targets = np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)))
    return nxt, step, targets


# ---------------------------------------------------------------- from test_gym_world.py


@st.composite
def frozen_lakes(draw: st.DrawFn) -> FrozenLakeEnv:
    """A FrozenLake on a random map (any letters of S, F, H, G; exactly one S), maybe slippery."""
    rows, cols = draw(st.integers(1, 5)), draw(st.integers(2, 5))
    letters = draw(st.lists(st.sampled_from("FFFHG"), min_size=rows * cols, max_size=rows * cols))
    letters[draw(st.integers(0, rows * cols - 1))] = "S"
    desc = ["".join(letters[r * cols : (r + 1) * cols]) for r in range(rows)]
    rate = draw(st.sampled_from([1 / 3, 0.5, 0.8, 1.0]))
    return FrozenLakeEnv(desc=desc, is_slippery=draw(st.booleans()), success_rate=rate)


# ---------------------------------------------------------------- from test_probabilistic.py


@st.composite
def mdps(draw: st.DrawFn, max_states: int = 6, max_actions: int = 3, max_slots: int = 3) -> tuple[WorldModel, np.ndarray, np.ndarray]:
    """A random world model, a bad set and an allowed table.

    Probabilities are integer weights 0..4 normalised: the reference's exact solves then meet
    value iteration's 1e-10 without near-1 self-loops that no table in practice has.
    Unused slots follow the world-model convention: probability 0, pointing back at s.
    """
    n = draw(st.integers(1, max_states))
    a = draw(st.integers(1, max_actions))
    k = draw(st.integers(1, max_slots))
    nxt = np.array(draw(st.lists(st.integers(0, n - 1), min_size=n * a * k, max_size=n * a * k)), dtype=np.int32).reshape(n, a, k)
    weights = np.array(draw(st.lists(st.integers(0, 4), min_size=n * a * k, max_size=n * a * k)), dtype=np.float64).reshape(n, a, k)
    weights[..., 0] = np.where(weights.sum(-1) == 0, 1.0, weights[..., 0])
    prob = weights / weights.sum(-1, keepdims=True)
    here = np.broadcast_to(np.arange(n, dtype=np.int32)[:, None, None], nxt.shape)
    nxt = np.where(prob > 0, nxt, here).astype(np.int32)
    terminal = np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)))
    bad = np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)))
    allowed = np.array(draw(st.lists(st.sampled_from([True, True, True, False]), min_size=n * a, max_size=n * a))).reshape(n, a)
    world = WorldModel(
        next_state=nxt,
        probability=prob,
        reward=np.zeros_like(prob),
        terminal=terminal,
        start=np.array([0]),
        action_names=tuple(f"a{i}" for i in range(a)),
    )
    return world, bad, allowed


# ---------------------------------------------------------------- from test_safety.py


@st.composite
def safety_mdps(draw):  # type: ignore[no-untyped-def]
    n = draw(st.integers(1, 7))
    n_actions = draw(st.integers(1, 3))
    k = draw(st.integers(1, 3))
    next_state = np.array(draw(st.lists(st.integers(0, n - 1), min_size=n * n_actions * k, max_size=n * n_actions * k)))
    next_state = next_state.reshape(n, n_actions, k).astype(np.int32)
    weights = np.array(draw(st.lists(st.integers(0, 3), min_size=n * n_actions * k, max_size=n * n_actions * k)))
    weights = weights.reshape(n, n_actions, k).astype(float)
    weights[:, :, 0] += weights.sum(axis=2) == 0
    probability = weights / weights.sum(axis=2, keepdims=True)
    next_state = np.where(probability > 0, next_state, np.arange(n)[:, None, None]).astype(np.int32)
    terminal = np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)))
    labels = {name: np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n))) for name in ("hole", "zone")}
    cliff = np.array(draw(st.lists(st.booleans(), min_size=n * n_actions * k, max_size=n * n_actions * k)))
    cliff = cliff.reshape(n, n_actions, k) & (probability > 0)
    world = WorldModel(
        next_state=next_state,
        probability=probability,
        reward=np.zeros_like(probability),
        terminal=terminal,
        start=np.array([0]),
        action_names=("up", "right", "down")[:n_actions],
        state_labels=labels,
        transition_labels={"cliff": cliff},
        bump=np.zeros((n, n_actions), dtype=bool),
    )
    return world


# ---------------------------------------------------------------- from test_shield.py

ACTIONS = ("up", "right", "down", "left", "stay", "jump")


@st.composite
def random_tables(draw: st.DrawFn, max_states: int = 12, max_actions: int = 6) -> CompiledTables:
    """Arbitrary, mutually consistent-in-shape tables (no safety logic assumed)."""
    n_states = draw(st.integers(1, max_states))
    n_actions = draw(st.integers(1, max_actions))
    n_rules = draw(st.integers(1, 3))
    n_prefs = draw(st.integers(1, 3))
    flat = st.lists(st.booleans(), min_size=n_states * n_actions, max_size=n_states * n_actions)
    safe = np.array(draw(flat), dtype=bool).reshape(n_states, n_actions)
    preferred = np.array(draw(st.lists(st.integers(-1, n_actions - 1), min_size=n_states, max_size=n_states)), dtype=np.int16)
    preference_rule = np.where(
        preferred >= 0,
        np.array(draw(st.lists(st.integers(0, n_prefs - 1), min_size=n_states, max_size=n_states))),
        -1,
    ).astype(np.int16)
    violation = np.array(
        draw(st.lists(st.integers(-2, n_rules - 1), min_size=n_states * n_actions, max_size=n_states * n_actions)),
        dtype=np.int16,
    ).reshape(n_states, n_actions)
    violation_state = np.array(
        draw(st.lists(st.integers(-1, n_states - 1), min_size=n_states * n_actions, max_size=n_states * n_actions)),
        dtype=np.int32,
    ).reshape(n_states, n_actions)
    grid = draw(st.booleans())
    world: dict[str, Any]
    if grid:
        cols = draw(st.sampled_from([d for d in range(1, n_states + 1) if n_states % d == 0]))
        world = {"kind": "grid", "rows": n_states // cols, "cols": cols}
    else:
        world = {"kind": "gym", "id": "Test-v0", "options": {}}
    meta = {
        "format": "shieldlang/1",
        "name": "random",
        "world": world,
        "actions": list(ACTIONS[:n_actions]),
        "safety_rules": [f"never rule {i}" for i in range(n_rules)],
        "consequences": [f"break rule {i} at {{cell}}" if i % 2 == 0 else f"break rule {i}" for i in range(n_rules)],
        "winning_consequence": "lead to a place where rules can no longer be kept",
        "preference_rules": [f"prefer thing {i}" for i in range(n_prefs)],
        "preference_phrases": [f"thing {i}" for i in range(n_prefs)],
        "templates": {
            "unsafe": "I went {chosen} instead of {proposed}, because going {proposed} would {consequence}.",
            "preferred": "I went {chosen} instead of {proposed}, because you prefer {preference}.",
            "blocked": "I could not go {preferred} as you prefer, because it would {consequence}.",
        },
    }
    return CompiledTables(
        safe=safe,
        winning=np.array(draw(st.lists(st.booleans(), min_size=n_states, max_size=n_states)), dtype=bool),
        preferred=preferred,
        preference_rule=preference_rule,
        violation=violation,
        violation_state=violation_state,
        terminal=np.array(draw(st.lists(st.booleans(), min_size=n_states, max_size=n_states)), dtype=bool),
        meta=meta,
    )


def q_rows(n_actions: int) -> st.SearchStrategy[list[float]]:
    """Q-values with many ties (small integers), sometimes arbitrary floats."""
    small = st.lists(st.integers(-2, 2).map(float), min_size=n_actions, max_size=n_actions)
    wide = st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=n_actions, max_size=n_actions)
    return st.one_of(small, wide)


@st.composite
def decision_cases(draw: st.DrawFn) -> tuple[CompiledTables, int, int, list[float]]:
    tables = draw(random_tables())
    state = draw(st.integers(0, tables.n_states - 1))
    proposed = draw(st.integers(0, tables.n_actions - 1))
    q = draw(q_rows(tables.n_actions))
    return tables, state, proposed, q


# ---------------------------------------------------------------- from test_storm.py


@st.composite
def rule_worlds(draw: st.DrawFn) -> tuple[WorldModel, tuple[object, ...], int | None]:
    """A random MDP (S <= 8, A <= 3, K <= 3) with labels `hole`, `lava` and a transition label
    `slip`, and a safety block over them: qualitative, probabilistic, or both."""
    n = draw(st.integers(1, 8))
    a = draw(st.integers(1, 3))
    k = draw(st.integers(1, 3))
    size = n * a * k
    nxt = np.array(draw(st.lists(st.integers(0, n - 1), min_size=size, max_size=size)), dtype=np.int32).reshape(n, a, k)
    # Weights are mostly positive and labels rare, so that many states have a Pmin strictly
    # between 0 and 1 (hypothesis would otherwise favour worlds where every value is 0 or 1).
    weights = np.array(draw(st.lists(st.sampled_from([1, 2, 3, 0, 4]), min_size=size, max_size=size)), dtype=np.float64).reshape(n, a, k)
    weights[..., 0] = np.where(weights.sum(-1) == 0, 1.0, weights[..., 0])
    prob = weights / weights.sum(-1, keepdims=True)
    here = np.broadcast_to(np.arange(n, dtype=np.int32)[:, None, None], nxt.shape)
    nxt = np.where(prob > 0, nxt, here).astype(np.int32)

    def flags() -> np.ndarray:
        return np.array(draw(st.lists(st.sampled_from([False, False, True]), min_size=n, max_size=n)))

    terminal, hole, lava = flags(), flags(), flags()
    slip = np.array(draw(st.lists(st.sampled_from([False, False, False, True]), min_size=size, max_size=size))).reshape(n, a, k)
    world = WorldModel(
        next_state=nxt,
        probability=prob,
        reward=np.zeros_like(prob),
        terminal=terminal,
        start=np.array([0]),
        action_names=tuple(f"a{i}" for i in range(a)),
        state_labels={"hole": hole, "lava": lava},
        transition_labels={"slip": slip},
    )
    pool = [
        NeverEnter("lava"),
        NeverTake("slip"),
        NeverEnter("hole", probability=draw(st.sampled_from([0.0, 0.1, 0.25, 0.5, 0.9]))),
        NeverEnter("lava", probability=draw(st.sampled_from([0.05, 0.3]))),
    ]
    rules = tuple(draw(st.lists(st.sampled_from(pool), min_size=1, max_size=3, unique=True)))
    lookahead = draw(st.sampled_from([None, None, 1]))
    return world, rules, lookahead


# ---------------------------------------------------------------- from test_studio.py


@st.composite
def drawings(draw: st.DrawFn) -> dict[str, object]:
    rows, cols = draw(st.integers(2, 8)), draw(st.integers(2, 8))
    cells = [(r, c) for r in range(rows) for c in range(cols)]
    start, goal = draw(st.lists(st.sampled_from(cells), min_size=2, max_size=2, unique=True))
    obstacles = draw(st.lists(st.sampled_from(cells), max_size=len(cells)))
    preference = draw(st.sampled_from([*grids.PAPER_PREFERENCES, "head east", "go towards the goal"]))
    return {
        "rows": rows,
        "cols": cols,
        "start": list(start),
        "goal": list(goal),
        "obstacles": [list(c) for c in obstacles],
        "preference": preference,
    }


# ---------------------------------------------------------------- from test_warnings.py


@st.composite
def warning_grids(draw: st.DrawFn) -> tuple[str, int]:
    rows, cols = draw(st.integers(2, 6)), draw(st.integers(2, 6))
    cells = [[draw(st.sampled_from(".....#")) for _ in range(cols)] for _ in range(rows)]
    cells[0][0], cells[rows - 1][cols - 1] = "S", "G"
    body = "\n".join("    " + " ".join(row) for row in cells)
    text = f'world grid {{\n  map """\n{body}\n  """\n}}\nsafety {{\n  never enter obstacle\n  never leave grid\n}}\n'
    r0, r1 = sorted((draw(st.integers(0, rows - 1)), draw(st.integers(0, rows - 1))))
    c0, c1 = sorted((draw(st.integers(0, cols - 1)), draw(st.integers(0, cols - 1))))
    return text, draw(st.integers(0, 2**32 - 1)), (r0, c0, r1, c1)


# ---------------------------------------------------------------- from test_why.py


@st.composite
def trap_specs(draw):  # type: ignore[no-untyped-def]
    """Specs with one-way floors (`never go D in free`, in one or two directions, with
    `never leave grid`): dead ends, so long forced runs are common."""
    world = draw(grid_maps(max_side=6, obstacle_probability=0.15))
    directions = draw(st.lists(st.sampled_from(DIRECTION_WORDS), min_size=1, max_size=2, unique=True))
    extra = draw(st.lists(rule_lines(), max_size=2, unique=True))
    rules = ["never enter obstacle", "never leave grid", *(f"never go {d} in free" for d in directions), *extra]
    return loads(world + "\nsafety {\n" + "".join(f"  {r}\n" for r in dict.fromkeys(rules)) + "}\n", "<hypothesis>")


# ---------------------------------------------------------------- from test_why_forced.py


@st.composite
def games(draw):  # type: ignore[no-untyped-def]
    n = draw(st.integers(1, 14))
    n_actions = draw(st.integers(1, 3))
    k = draw(st.integers(1, 2))
    size = n * n_actions * k
    next_state = np.array(draw(st.lists(st.integers(0, n - 1), min_size=size, max_size=size)), dtype=np.int32).reshape(n, n_actions, k)
    possible = np.array(draw(st.lists(st.booleans(), min_size=size, max_size=size))).reshape(n, n_actions, k)
    possible[:, :, 0] = True
    terminal = np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n))) & (np.arange(n) % 5 == 0)
    bad = np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)))
    forbidden = np.array(draw(st.lists(st.booleans(), min_size=n * n_actions, max_size=n * n_actions))).reshape(n, n_actions)
    return next_state, possible, terminal, bad, forbidden


# ---------------------------------------------------------------- worlds with moving agents (test_agents_world)


@st.composite
def agent_layouts(draw: st.DrawFn, max_side: int = 4):  # type: ignore[no-untyped-def]
    """A small grid (moves 4 or 8, maybe `with stay`, maybe a slip) with one or two agents:
    a walker on a closed route (out along a random walk and back) and/or a wanderer in a
    random rectangle, and rules about them (for `tests.agents_reference`)."""
    from shieldlang.lang.spec import AgentSpec, GridLayout
    from tests.agents_reference import Rule

    rows = draw(st.integers(2, max_side))
    cols = draw(st.integers(2, max_side))
    obstacles = np.array(draw(st.lists(st.booleans(), min_size=rows * cols, max_size=rows * cols)), dtype=bool).reshape(rows, cols)
    obstacles &= np.array(draw(st.lists(st.booleans(), min_size=rows * cols, max_size=rows * cols)), dtype=bool).reshape(rows, cols)
    free = [divmod(int(i), cols) for i in np.flatnonzero(~obstacles.reshape(-1))]
    if len(free) < 3:
        obstacles[:] = False
        free = [divmod(i, cols) for i in range(rows * cols)]
    start = draw(st.sampled_from(free))
    goals = np.zeros((rows, cols), dtype=bool)
    if len(free) > 3 and draw(st.booleans()):
        goal = draw(st.sampled_from([f for f in free if f != start]))
        goals[goal] = True
    agents = []
    others = [f for f in free if f != start and not goals[f]]
    if draw(st.booleans()):
        first = draw(st.sampled_from(others))
        walk = [first]
        for _ in range(draw(st.integers(1, 4))):
            r, c = walk[-1]
            steps = [(r + dr, c + dc) for dr, dc in ((-1, 0), (0, 1), (1, 0), (0, -1))]
            steps = [s for s in steps if 0 <= s[0] < rows and 0 <= s[1] < cols and not obstacles[s]]
            if not steps:
                break
            walk.append(draw(st.sampled_from(steps)))
        route = tuple(walk + walk[-2:0:-1]) if len(walk) > 1 else (first,)
        agents.append(AgentSpec("walker", first, route=route))
    if not agents or draw(st.booleans()):
        home = draw(st.sampled_from(others))
        r0, c0 = home
        r1 = draw(st.integers(r0, rows - 1))
        c1 = draw(st.integers(c0, cols - 1))
        region = np.zeros((rows, cols), dtype=bool)
        region[r0 : r1 + 1, c0 : c1 + 1] = True
        agents.append(AgentSpec("wanderer", home, region=region, region_label="area"))
    names = [a.name for a in agents]
    rules = [Rule("obstacle")]
    if names:
        for name in names:
            kind = draw(st.sampled_from(["enter", "within", "walking", "none"]))
            if kind != "none":
                rules.append(Rule(kind, name, draw(st.integers(0, 2)) if kind != "enter" else 0))
    if draw(st.booleans()):
        rules.append(Rule("grid"))
    layout = GridLayout(
        rows=rows,
        cols=cols,
        start=start,
        obstacles=obstacles,
        goals=goals,
        labels={"obstacle": obstacles, "goal": goals},
        rewards={},
        moves=draw(st.sampled_from([4, 8])),
        stay=draw(st.booleans()),
        slip=draw(st.sampled_from([0.0, 0.0, 0.2])),
        agents=tuple(agents),
    )
    return layout, rules


# ---------------------------------------------------------------- tests/test_grid_v2.py


@st.composite
def v2_grids(draw: st.DrawFn, max_side: int = 6):  # type: ignore[no-untyped-def]
    """(RefGrid, moves, stay, slip): a small random grid and the v2 options of its world."""
    from tests.reference import strategies as reference_strategies

    grid = draw(reference_strategies()[0].filter(lambda g: g.rows <= max_side and g.cols <= max_side))
    moves = draw(st.sampled_from((4, 8)))
    stay = draw(st.booleans())
    slip = draw(st.sampled_from((0.0, 0.0, 0.1, 0.5, 1.0)))
    return grid, moves, stay, slip


@st.composite
def v2_safety_rules(draw: st.DrawFn, moves: int, stay: bool):  # type: ignore[no-untyped-def]
    """Safety rules of a v2 grid: v1's forms, entry directions and walking distances, with
    directions the world has."""
    directions = st.sampled_from(ast.Direction.moves(moves, stay))
    state_labels = st.sampled_from(("obstacle", "human", "kitchen", "zone", "goal"))
    free_labels = st.sampled_from(("human", "kitchen", "zone", "free", "start"))
    rule = st.one_of(
        st.builds(ast.NeverEnter, state_labels),
        st.just(ast.NeverLeaveGrid()),
        st.builds(ast.NeverGo, directions, free_labels),
        st.builds(ast.NeverComeWithin, st.integers(0, 2), st.sampled_from(("human", "kitchen", "obstacle"))),
        st.builds(ast.NeverComeWithin, st.integers(0, 3), st.sampled_from(("human", "kitchen", "obstacle")), walking=st.just(True)),
        st.builds(ast.NeverEnterGoing, st.sampled_from(("zone", "kitchen", "goal")), directions, st.booleans()),
    )
    return tuple(draw(st.lists(rule, max_size=4)))


# ---------------------------------------------------------------- rules over time (v2)


@st.composite
def formulas(draw: st.DrawFn, labels: tuple[str, ...] = ("a", "b", "c"), depth: int = 4, max_within: int = 3):  # type: ignore[no-untyped-def]
    """A random past-time formula of `always` over `labels` and the four cardinal moves."""
    leaves = st.one_of(
        st.builds(ast.FormulaIn, st.sampled_from(labels)),
        st.builds(ast.FormulaDid, st.sampled_from(ast.Direction.cardinal())),
        st.builds(ast.FormulaConst, st.booleans()),
    )
    if depth <= 0:
        return draw(leaves)
    inner = formulas(labels, depth - 1, max_within)
    kind = draw(st.sampled_from(("leaf", "leaf", "not", "binary", "binary", "unary", "unary")))
    if kind == "leaf":
        return draw(leaves)
    if kind == "not":
        return ast.FormulaNot(draw(inner))
    if kind == "binary":
        op = draw(st.sampled_from(("and", "or", "implies", "since")))
        return ast.FormulaBinary(op, draw(inner), draw(inner))
    op = draw(st.sampled_from(("previously", "once", "historically")))
    within = None if op == "previously" else draw(st.one_of(st.none(), st.integers(0, max_within)))
    return ast.FormulaUnary(op, draw(inner), within)


@st.composite
def temporal_rules(draw: st.DrawFn, labels: tuple[str, ...] = ("a", "b", "c"), max_bound: int = 3, formula_depth: int = 3):  # type: ignore[no-untyped-def]
    """One random rule over time, every form of the language's table."""
    label = st.sampled_from(labels)
    kind = draw(st.sampled_from(("before", "after", "more", "stay", "reach", "always")))
    if kind in ("before", "after"):
        return ast.NeverEnterVisiting(draw(label), draw(label), after=kind == "after")
    if kind == "more":
        return ast.NeverEnterMoreThan(draw(label), draw(st.integers(0, max_bound)))
    if kind == "stay":
        return ast.NeverStayFor(draw(label), draw(st.integers(0, max_bound)))
    if kind == "reach":
        return ast.ReachWithin(draw(label), draw(label), draw(st.integers(0, max_bound)))
    return ast.Always(draw(formulas(labels, formula_depth, max_bound)))


@st.composite
def label_traces(draw: st.DrawFn, labels: tuple[str, ...] = ("a", "b", "c"), max_length: int = 14):  # type: ignore[no-untyped-def]
    """A trace of positions: the labels of each position's state and the move into it."""
    length = draw(st.integers(1, max_length))
    sets = st.frozensets(st.sampled_from(labels))
    first = (draw(sets), None)
    rest = [(draw(sets), draw(st.integers(0, 3))) for _ in range(length - 1)]
    return [first, *rest]
