"""Monitors: the rules over time as small deterministic automata over letters.

docs/compiling.md, "Rules over time: the product". A run is `s0 a0 s1 a1 ...`; a monitor reads
one position at a time and its state after position `t` summarises the run `0..t` exactly as much
as its rule needs: a bit for "visited Y", a counter of entries, a countdown, the truth values of a
formula's temporal subformulas. It reads a world state only through its **letter**: world states
with the same valuation of the labels the monitors look at share a letter, so the tables are
`[M, L, A]` however large the world is.

    update  int32 [M, L, A]  the state after action `a` into a world state of letter `l`
    initial int32 [L]        the state at position 0, by the start's letter
    flag    bool  [M]        a position in this state breaks the rule (trackers: never)

Each rule's monitor is explored from its initial states (reachable states only); the monitors
of a spec are then joined into one (`join`), again over reachable combinations only, and that
joint table is what the product (`synthesis/product.py`) pairs with the world.

What a flag means, per form (the table of docs/language.md, "safety over time", at *every*
position, so the shield keeps guarding a rule that a run without the shield already broke):

- `never enter X before visiting Y`: in X, and no position `0..t` in Y;
- `never enter X after visiting Y`: in X, and some position `0..t-1` in Y;
- `never enter X more than N times`: an entry into X, with N entries before it;
- `never stay in X for more than K steps`: positions `t-K..t` all in X;
- `after visiting X, reach Y within K steps`: the oldest pending visit of X (no Y since) is K
  steps old and Y is not here; the monitor then starts over (it keeps only the oldest pending
  visit, which decides the first violation; tracking every later one would need 2^K states);
- `always F`: F is false here.

The friendly forms are built directly (they name their states in words); `as_formula` gives
each one's `always` form, and the tests hold the two to the same flags.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np

from shieldlang.errors import SpecError, diagnostic_at
from shieldlang.lang.spec import GridLayout, Spec
from shieldlang.lang.syntax import (
    Always,
    Direction,
    Formula,
    FormulaBinary,
    FormulaConst,
    FormulaDid,
    FormulaIn,
    FormulaNot,
    FormulaUnary,
    NeverEnterMoreThan,
    NeverEnterVisiting,
    NeverStayFor,
    ReachWithin,
    Span,
    TemporalRule,
)

#: The most states one monitor, or all of a spec's monitors together, may have. Checked before
#: the tables are built (a bound like `within 1000000 steps` is refused up front).
MAX_MONITOR_STATES = 262_144

#: The most entries `[M, L, A]` one monitor table may have (4 bytes each: 256 MB).
MAX_TABLE_ENTRIES = 64_000_000

#: How deeply an `always` formula may nest.
MAX_FORMULA_DEPTH = 64

TEMPORAL_KINDS = (NeverEnterVisiting, NeverEnterMoreThan, NeverStayFor, ReachWithin, Always)


def is_temporal(rule: object) -> bool:
    """Whether a safety rule needs a monitor."""
    return isinstance(rule, TEMPORAL_KINDS)


# ---------------------------------------------------------------- letters


@dataclass(frozen=True, eq=False)
class Letters:
    """The classes of world states the monitors tell apart.

    labels   the label names read, in column order
    letter   int32 [S]      each world state's letter
    bits     bool  [L, n]   each letter's valuation of the labels
    actions  the world's action names (what `did D` reads)
    """

    labels: tuple[str, ...]
    letter: np.ndarray
    bits: np.ndarray
    actions: tuple[str, ...]

    @property
    def n_letters(self) -> int:
        return int(self.bits.shape[0])

    @property
    def n_actions(self) -> int:
        return len(self.actions)

    def has(self, label: str) -> np.ndarray:
        """bool [L]: the letters that carry `label`."""
        return self.bits[:, self.labels.index(label)]

    @classmethod
    def of(cls, state_labels: Mapping[str, np.ndarray], names: Sequence[str], n_states: int, actions: Sequence[str]) -> Letters:
        """Letters of a world's states for the labels `names` (linear: a counting sort of codes)."""
        labels = tuple(dict.fromkeys(names))
        if not labels:
            return cls((), np.zeros(n_states, dtype=np.int32), np.zeros((1, 0), dtype=bool), tuple(actions))
        if len(labels) <= 20:
            code = np.zeros(n_states, dtype=np.int64)
            for bit, name in enumerate(labels):
                code |= np.asarray(state_labels[name], dtype=np.int64).reshape(-1) << bit
            present = np.bincount(code, minlength=1 << len(labels)) > 0
            codes = np.flatnonzero(present)
            rank = np.cumsum(present) - 1
            letter = rank[code].astype(np.int32)
            bits = ((codes[:, None] >> np.arange(len(labels))[None, :]) & 1).astype(bool)
            return cls(labels, letter, bits, tuple(actions))
        matrix = np.stack([np.asarray(state_labels[name], dtype=bool).reshape(-1) for name in labels], axis=1)
        bits, inverse = np.unique(matrix, axis=0, return_inverse=True)
        return cls(labels, inverse.reshape(-1).astype(np.int32), bits.astype(bool), tuple(actions))


# ---------------------------------------------------------------- monitors


@dataclass(frozen=True, eq=False)
class Monitor:
    """One deterministic monitor over a `Letters` alphabet (see the module docstring).

    rule    the safety rule it checks (its index in the safety block), None for a tracker
    tracks  for a tracker of visits: the label; `visited[m]` says whether it has been visited
    """

    update: np.ndarray
    initial: np.ndarray
    flag: np.ndarray
    names: tuple[str, ...]
    rule: int | None = None
    tracks: str | None = None
    visited: np.ndarray | None = None

    @property
    def n_states(self) -> int:
        return int(self.update.shape[0])


class MonitorSizeError(Exception):
    """A monitor would exceed a limit: turned into a SpecError at the rule that asked for it."""

    def __init__(self, needed: int, limit: int, what: str = "states") -> None:
        super().__init__(f"{needed} {what} > {limit}")
        self.needed = needed
        self.limit = limit
        self.what = what


#: A step function over integer state codes: (previous codes or None at position 0, letter
#: indices, actions) -> next codes, all int64 arrays of one shape.
StepFunction = Callable[[np.ndarray | None, np.ndarray, np.ndarray], np.ndarray]


#: Code spaces up to this many table entries are stepped whole, in one call (see `explore`).
FULL_TABLE_ENTRIES = 1 << 22


def explore(
    step: StepFunction, n_letters: int, n_actions: int, limit: int = MAX_MONITOR_STATES, space: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The reachable part of a monitor given by its step function on state codes.

    Returns `(codes, update, initial)`: the code of each state (in discovery order: the initial
    states first), `update [M, L, A]` and `initial [L]` over state numbers. `MonitorSizeError`
    past `limit` states.

    When every code below `space` is a state and the whole table is small, it is stepped in
    one call and searched with a few numpy calls per level (a counter of 100 000 steps is a
    chain of 100 000 levels); otherwise one numpy step per frontier (a whole frontier times
    every letter and action) with a Python dict over the states themselves.
    """
    letters = np.arange(n_letters, dtype=np.int64)
    first = np.asarray(step(None, letters, np.full(n_letters, -1, dtype=np.int64)), dtype=np.int64)
    if space is not None and space * n_letters * n_actions <= FULL_TABLE_ENTRIES:
        return _explore_whole(step, first, n_letters, n_actions, limit, space)
    number: dict[int, int] = {}
    order: list[int] = []

    def intern(values: np.ndarray) -> np.ndarray:
        unique, inverse = np.unique(values, return_inverse=True)
        ids = np.empty(unique.size, dtype=np.int64)
        for i, code in enumerate(unique.tolist()):
            found = number.get(code)
            if found is None:
                found = len(order)
                if found >= limit:
                    raise MonitorSizeError(found + 1, limit)
                number[code] = found
                order.append(code)
            ids[i] = found
        return ids[inverse.reshape(-1)].reshape(values.shape)

    initial = intern(first)
    rows: list[np.ndarray] = []
    done = 0
    grid_l = letters[None, :, None]
    grid_a = np.arange(n_actions, dtype=np.int64)[None, None, :]
    while done < len(order):
        frontier = np.asarray(order[done:], dtype=np.int64)
        done = len(order)
        if frontier.size * n_letters * n_actions > MAX_TABLE_ENTRIES:
            raise MonitorSizeError(frontier.size * n_letters * n_actions, MAX_TABLE_ENTRIES, "table entries")
        prev = np.broadcast_to(frontier[:, None, None], (frontier.size, n_letters, n_actions))
        nxt = step(prev.reshape(-1), np.broadcast_to(grid_l, prev.shape).reshape(-1), np.broadcast_to(grid_a, prev.shape).reshape(-1))
        rows.append(intern(np.asarray(nxt, dtype=np.int64).reshape(prev.shape)))
    update = np.concatenate(rows, axis=0) if rows else np.zeros((0, n_letters, n_actions), dtype=np.int64)
    return np.asarray(order, dtype=np.int64), update.astype(np.int32), initial.astype(np.int32)


def _explore_whole(
    step: StepFunction, first: np.ndarray, n_letters: int, n_actions: int, limit: int, space: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`explore` over a whole code space: the table of every code at once, then a breadth-first
    search over it from the initial codes."""
    shape = (space, n_letters, n_actions)
    prev = np.broadcast_to(np.arange(space, dtype=np.int64)[:, None, None], shape).reshape(-1)
    letter = np.broadcast_to(np.arange(n_letters, dtype=np.int64)[None, :, None], shape).reshape(-1)
    action = np.broadcast_to(np.arange(n_actions, dtype=np.int64)[None, None, :], shape).reshape(-1)
    table = np.asarray(step(prev, letter, action), dtype=np.int64).reshape(space, -1)
    seen = np.zeros(space, dtype=bool)
    frontier = np.unique(first)
    seen[frontier] = True
    found = [frontier]
    count = frontier.size
    while frontier.size:
        reached = table[frontier].reshape(-1)
        reached = np.unique(reached[~seen[reached]])
        seen[reached] = True
        count += reached.size
        if count > limit:
            raise MonitorSizeError(count, limit)
        found.append(reached)
        frontier = reached
    codes = np.concatenate(found)
    number = np.full(space, -1, dtype=np.int64)
    number[codes] = np.arange(codes.size)
    update = number[table[codes]].reshape(codes.size, n_letters, n_actions)
    return codes, update.astype(np.int32), number[first].astype(np.int32)


def _monitor(
    step: StepFunction,
    letters: Letters,
    flagged: Callable[[np.ndarray], np.ndarray],
    name: Callable[[int], str],
    rule: int | None,
    limit: int,
    tracks: str | None = None,
    visited: Callable[[np.ndarray], np.ndarray] | None = None,
    space: int | None = None,
) -> Monitor:
    codes, update, initial = explore(step, letters.n_letters, letters.n_actions, limit, space)
    return Monitor(
        update=update,
        initial=initial,
        flag=np.asarray(flagged(codes), dtype=bool),
        names=tuple(name(int(c)) for c in codes),
        rule=rule,
        tracks=tracks,
        visited=None if visited is None else np.asarray(visited(codes), dtype=bool),
    )


# ---------------------------------------------------------------- wording


def _phrase(label: str, regions: frozenset[str]) -> str:
    """ "the kitchen": a rule over time speaks of particular places (the doorway it counts, the
    charger it waits for), region or legend label alike."""
    return "the " + label.replace("_", " ").replace("-", " ")


def _bare(label: str, regions: frozenset[str]) -> str:
    """ "the kitchen" for a region, "kitchen" otherwise: monitor state names."""
    words = label.replace("_", " ").replace("-", " ")
    return f"the {words}" if label in regions else words


def ordinal(n: int) -> str:
    """1 -> "first", 3 -> "third", 12 -> "12th"."""
    words = ("zeroth", "first", "second", "third", "fourth", "fifth", "sixth", "seventh", "eighth", "ninth", "tenth")
    if 0 <= n < len(words):
        return words[n]
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"


def _steps(k: int) -> str:
    return "1 step" if k == 1 else f"{k} steps"


def _times(k: int) -> str:
    return "once" if k == 1 else "twice" if k == 2 else f"{k} times"


def temporal_consequence(rule: TemporalRule, regions: frozenset[str] = frozenset()) -> str:
    """The phrase after "would" for breaking a rule over time (it names the history)."""
    if isinstance(rule, NeverEnterVisiting):
        word = "after" if rule.after else "before"
        return f"enter {_phrase(rule.label, regions)} at {{cell}} {word} visiting {_phrase(rule.visited, regions)}"
    if isinstance(rule, NeverEnterMoreThan):
        return f"enter {_phrase(rule.label, regions)} at {{cell}} a {ordinal(rule.times + 1)} time (at most {rule.times})"
    if isinstance(rule, NeverStayFor):
        return f"stay in {_phrase(rule.label, regions)} for more than {_steps(rule.steps)}"
    if isinstance(rule, ReachWithin):
        return f"leave too little time to reach {_phrase(rule.target, regions)} within {_steps(rule.steps)}"
    if isinstance(rule, Always):
        return f"break `always {format_formula(rule.formula)}`"
    raise TypeError(f"not a rule over time: {rule!r}")


def temporal_hazard(rule: TemporalRule, regions: frozenset[str] = frozenset()) -> str:
    """The rule as a noun phrase, for "lead to a place where ... can no longer be avoided"."""
    if isinstance(rule, NeverEnterVisiting):
        word = "after" if rule.after else "before"
        return f"entering {_phrase(rule.label, regions)} {word} visiting {_phrase(rule.visited, regions)}"
    if isinstance(rule, NeverEnterMoreThan):
        return f"entering {_phrase(rule.label, regions)} a {ordinal(rule.times + 1)} time"
    if isinstance(rule, NeverStayFor):
        return f"staying in {_phrase(rule.label, regions)} for more than {_steps(rule.steps)}"
    if isinstance(rule, ReachWithin):
        return f"missing {_phrase(rule.target, regions)} within {_steps(rule.steps)} of {_phrase(rule.trigger, regions)}"
    if isinstance(rule, Always):
        return f"breaking `always {format_formula(rule.formula)}`"
    raise TypeError(f"not a rule over time: {rule!r}")


def format_formula(formula: Formula) -> str:
    """A formula as the language's printer writes it (canonical words and parentheses)."""
    from shieldlang.lang.printer import format_formula as canonical

    return canonical(formula)


# ---------------------------------------------------------------- the friendly forms


def _before(rule: NeverEnterVisiting, index: int, letters: Letters, regions: frozenset[str], limit: int) -> Monitor:
    # 0 not visited, 1 not visited and in X now (the flag), 2 visited (0..t).
    x, y = letters.has(rule.label), letters.has(rule.visited)

    def step(prev: np.ndarray | None, letter: np.ndarray, action: np.ndarray) -> np.ndarray:
        was = np.zeros(letter.shape, dtype=bool) if prev is None else prev == 2
        visited = was | y[letter]
        return np.where(visited, 2, np.where(x[letter], 1, 0))

    names = (
        f"{_bare(rule.visited, regions)} not visited yet",
        f"in {_bare(rule.label, regions)} before visiting {_bare(rule.visited, regions)}",
        f"{_bare(rule.visited, regions)} visited",
    )
    return _monitor(step, letters, lambda c: c == 1, lambda c: names[c], index, limit, space=3)


def _after(rule: NeverEnterVisiting, index: int, letters: Letters, regions: frozenset[str], limit: int) -> Monitor:
    # 0 not visited (0..t), 1 visited, 2 visited before and in X now (the flag).
    x, y = letters.has(rule.label), letters.has(rule.visited)

    def step(prev: np.ndarray | None, letter: np.ndarray, action: np.ndarray) -> np.ndarray:
        before = np.zeros(letter.shape, dtype=bool) if prev is None else prev >= 1
        return np.where(before & x[letter], 2, np.where(before | y[letter], 1, 0))

    names = (
        f"{_bare(rule.visited, regions)} not visited yet",
        f"{_bare(rule.visited, regions)} visited",
        f"in {_bare(rule.label, regions)} after visiting {_bare(rule.visited, regions)}",
    )
    return _monitor(step, letters, lambda c: c == 2, lambda c: names[c], index, limit, space=3)


def _more_than(rule: NeverEnterMoreThan, index: int, letters: Letters, regions: frozenset[str], limit: int) -> Monitor:
    # code = 4 * entries + 2 * flag + inside. Entries saturate at N: every entry from there on
    # is flagged, so a count past N would tell nothing more (and would add a state per cell).
    x, cap = letters.has(rule.label), rule.times

    def step(prev: np.ndarray | None, letter: np.ndarray, action: np.ndarray) -> np.ndarray:
        count = np.zeros(letter.shape, dtype=np.int64) if prev is None else prev // 4
        inside = np.zeros(letter.shape, dtype=bool) if prev is None else (prev % 2) == 1
        now = x[letter]
        entry = now & ~inside
        flag = entry & (count >= rule.times)
        count = np.minimum(count + entry, cap)
        return 4 * count + 2 * flag + now

    where = _bare(rule.label, regions)

    def name(code: int) -> str:
        count, flag, inside = code // 4, (code // 2) % 2, code % 2
        if flag:
            return f"entering {where} a {ordinal(rule.times + 1)} time (at most {rule.times})"
        text = f"{where} entered {_times(count)}"
        if count == 0:
            text = f"{where} not entered yet"
        return text + (", inside" if inside else "")

    return _monitor(step, letters, lambda c: (c // 2) % 2 == 1, name, index, limit, space=4 * (cap + 1))


def _stay(rule: NeverStayFor, index: int, letters: Letters, regions: frozenset[str], limit: int) -> Monitor:
    # code = consecutive positions in X up to t, capped at K + 1 (the flag).
    x, cap = letters.has(rule.label), rule.steps + 1

    def step(prev: np.ndarray | None, letter: np.ndarray, action: np.ndarray) -> np.ndarray:
        run = np.zeros(letter.shape, dtype=np.int64) if prev is None else prev
        return np.where(x[letter], np.minimum(run + 1, cap), 0)

    where = _bare(rule.label, regions)

    def name(code: int) -> str:
        if code == 0:
            return f"not in {where}"
        if code == cap:
            return f"in {where} for more than {_steps(rule.steps)}"
        if code == 1:
            return f"just entered {where}"
        return f"in {where} for {_steps(code - 1)}"

    return _monitor(step, letters, lambda c: c == cap, name, index, limit, space=cap + 1)


def _reach(rule: ReachWithin, index: int, letters: Letters, regions: frozenset[str], limit: int) -> Monitor:
    # 0 nothing pending; 1 + e the oldest pending visit of X is e < K steps old; K + 1 missed.
    x, y, k = letters.has(rule.trigger), letters.has(rule.target), rule.steps
    missed = k + 1

    def step(prev: np.ndarray | None, letter: np.ndarray, action: np.ndarray) -> np.ndarray:
        prev = np.zeros(letter.shape, dtype=np.int64) if prev is None else prev
        pending = (prev >= 1) & (prev < missed)
        # Code 1 + e is a pending visit e steps old: one step later it is e + 1 = prev old.
        aged = np.where(prev >= k, missed, prev + 1)
        fresh = np.where(x[letter], 1 if k > 0 else missed, 0)
        out = np.where(pending, aged, fresh)
        return np.where(y[letter], 0, out)

    target, trigger = _bare(rule.target, regions), _bare(rule.trigger, regions)

    def name(code: int) -> str:
        if code == 0:
            return f"no visit to {target} due"
        if code == missed:
            return f"{target} not reached within {_steps(k)} of {trigger}"
        return f"{target} due within {_steps(k - (code - 1))}"

    return _monitor(step, letters, lambda c: c == missed, name, index, limit, space=missed + 1)


def tracker(label: str, letters: Letters, regions: frozenset[str] = frozenset()) -> Monitor:
    """Whether `label` has been visited (some position `0..t`): for `until/after visiting`
    preferences and `once` rewards. 0 not yet, 1 visited."""
    y = letters.has(label)

    def step(prev: np.ndarray | None, letter: np.ndarray, action: np.ndarray) -> np.ndarray:
        was = np.zeros(letter.shape, dtype=bool) if prev is None else prev == 1
        return (was | y[letter]).astype(np.int64)

    names = (f"{_bare(label, regions)} not visited yet", f"{_bare(label, regions)} visited")
    return _monitor(step, letters, lambda c: np.zeros(c.shape, dtype=bool), lambda c: names[c], None, 2, label, lambda c: c == 1)


# ---------------------------------------------------------------- always FORMULA


@dataclass(frozen=True)
class _Node:
    kind: str  # const in did not and or implies since previously once historically
    children: tuple[int, ...] = ()
    value: bool = False
    label: str = ""
    action: int = -1
    within: int | None = None
    text: str = ""

    @property
    def temporal(self) -> bool:
        return self.kind in ("since", "previously", "once", "historically")

    @property
    def size(self) -> int:
        """How many values its stored state takes."""
        return 2 if self.within is None else self.within + 2


def formula_depth(formula: Formula) -> int:
    """How deeply a formula nests (without recursion: a hostile depth must not overflow)."""
    deepest, stack = 0, [(formula, 1)]
    while stack:
        node, depth = stack.pop()
        deepest = max(deepest, depth)
        if isinstance(node, (FormulaNot, FormulaUnary)):
            stack.append((node.operand, depth + 1))
        elif isinstance(node, FormulaBinary):
            stack.extend(((node.left, depth + 1), (node.right, depth + 1)))
    return deepest


def formula_labels(formula: Formula) -> list[tuple[str, Span]]:
    """The labels a formula reads, with where each is written."""
    found: list[tuple[str, Span]] = []
    stack: list[Formula] = [formula]
    while stack:
        node = stack.pop()
        if isinstance(node, FormulaIn):
            found.append((node.label, node.span))
        elif isinstance(node, (FormulaNot, FormulaUnary)):
            stack.append(node.operand)
        elif isinstance(node, FormulaBinary):
            stack.extend((node.right, node.left))
    return found[::-1]


def formula_actions(formula: Formula) -> list[tuple[Direction, Span]]:
    found: list[tuple[Direction, Span]] = []
    stack: list[Formula] = [formula]
    while stack:
        node = stack.pop()
        if isinstance(node, FormulaDid):
            found.append((node.direction, node.span))
        elif isinstance(node, (FormulaNot, FormulaUnary)):
            stack.append(node.operand)
        elif isinstance(node, FormulaBinary):
            stack.extend((node.right, node.left))
    return found


class _Compiled:
    """A formula flattened into nodes (children before parents, equal subformulas shared)."""

    def __init__(self, formula: Formula, action_of: Callable[[Direction], int]) -> None:
        self.nodes: list[_Node] = []
        self._seen: dict[Formula, int] = {}
        self.root = self._add(formula, action_of)
        self.temporal = [i for i, n in enumerate(self.nodes) if n.temporal]
        self.sizes = [self.nodes[i].size for i in self.temporal]

    def _add(self, formula: Formula, action_of: Callable[[Direction], int]) -> int:
        if formula in self._seen:
            return self._seen[formula]
        if isinstance(formula, FormulaConst):
            node = _Node("const", value=formula.value)
        elif isinstance(formula, FormulaIn):
            node = _Node("in", label=formula.label)
        elif isinstance(formula, FormulaDid):
            node = _Node("did", action=action_of(formula.direction))
        elif isinstance(formula, FormulaNot):
            node = _Node("not", (self._add(formula.operand, action_of),))
        elif isinstance(formula, FormulaBinary):
            node = _Node(formula.op, (self._add(formula.left, action_of), self._add(formula.right, action_of)))
        elif isinstance(formula, FormulaUnary):
            node = _Node(formula.op, (self._add(formula.operand, action_of),), within=formula.within)
        else:
            raise TypeError(f"not a formula: {formula!r}")
        node = _Node(node.kind, node.children, node.value, node.label, node.action, node.within, format_formula(formula))
        self.nodes.append(node)
        self._seen[formula] = len(self.nodes) - 1
        return len(self.nodes) - 1

    def evaluate(
        self, stored: list[np.ndarray] | None, bits: Callable[[str], np.ndarray], action: np.ndarray
    ) -> tuple[list[np.ndarray], np.ndarray]:
        """Every node's value at one position, from the stored states of the previous position
        (None at position 0); returns the new stored states and the root's value."""
        value: list[np.ndarray] = []
        new_store: dict[int, np.ndarray] = {}
        slot = {node: k for k, node in enumerate(self.temporal)}
        first = stored is None
        shape = action.shape
        for i, node in enumerate(self.nodes):
            kids = [value[c] for c in node.children]
            if node.kind == "const":
                v = np.full(shape, node.value, dtype=bool)
            elif node.kind == "in":
                v = bits(node.label)
            elif node.kind == "did":
                v = action == node.action
            elif node.kind == "not":
                v = ~kids[0]
            elif node.kind == "and":
                v = kids[0] & kids[1]
            elif node.kind == "or":
                v = kids[0] | kids[1]
            elif node.kind == "implies":
                v = ~kids[0] | kids[1]
            else:
                old = None if first else stored[slot[i]]  # type: ignore[index]
                if node.kind == "previously":
                    v = np.zeros(shape, dtype=bool) if old is None else old.astype(bool)
                    new_store[i] = kids[0].astype(np.int64)
                elif node.within is None:
                    if node.kind == "once":
                        v = kids[0] if old is None else kids[0] | (old == 1)
                    elif node.kind == "historically":
                        v = kids[0] if old is None else kids[0] & (old == 1)
                    else:  # since: G now, or F now and F since G before
                        v = kids[1] if old is None else kids[1] | (kids[0] & (old == 1))
                    new_store[i] = v.astype(np.int64)
                else:
                    cap = node.within + 1
                    # Positions since F was last true (once) or false (historically), capped.
                    event = kids[0] if node.kind == "once" else ~kids[0]
                    age = np.where(event, 0, cap if old is None else np.minimum(old + 1, cap))
                    v = age <= node.within if node.kind == "once" else age > node.within
                    new_store[i] = age
            value.append(np.asarray(np.broadcast_to(v, shape), dtype=bool))
        return [new_store[i] for i in self.temporal], value[self.root]

    def encode(self, store: list[np.ndarray], flag: np.ndarray) -> np.ndarray:
        code = flag.astype(np.int64)
        for part, size in zip(store, self.sizes):
            code = code * size + part
        return code

    def decode(self, code: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
        parts: list[np.ndarray] = []
        for size in reversed(self.sizes):
            parts.append(code % size)
            code = code // size
        return parts[::-1], code.astype(bool)

    def describe(self, code: int) -> str:
        parts, flag = self.decode(np.array([code], dtype=np.int64))
        words = []
        for k, node_index in enumerate(self.temporal):
            node = self.nodes[node_index]
            value = int(parts[k][0])
            if node.within is not None:
                event = "true" if node.kind == "once" else "false"
                seen = "never" if value > node.within else ("now" if value == 0 else f"{_steps(value)} ago")
                operand = self.nodes[node.children[0]].text
                words.append(f"`{operand}` last {event} {seen}")
            elif node.kind == "previously":
                operand = self.nodes[node.children[0]].text
                words.append(f"`{operand}` {'held' if value else 'did not hold'}")
            else:
                words.append(f"`{node.text}` {'holds' if value else 'does not hold'}")
        text = ", ".join(words) if words else "no history"
        return text + (" (rule broken here)" if bool(flag[0]) else "")


def _always(rule: Always, index: int, letters: Letters, action_of: Callable[[Direction], int], limit: int) -> Monitor:
    compiled = _Compiled(rule.formula, action_of)

    def bits_of(letter: np.ndarray) -> Callable[[str], np.ndarray]:
        return lambda label: letters.has(label)[letter]

    def step(prev: np.ndarray | None, letter: np.ndarray, action: np.ndarray) -> np.ndarray:
        stored = None if prev is None else compiled.decode(prev)[0]
        store, holds = compiled.evaluate(stored, bits_of(letter), action)
        return compiled.encode(store, ~holds)

    flag_unit = 1
    for size in compiled.sizes:
        flag_unit *= size
    return _monitor(step, letters, lambda c: c >= flag_unit, compiled.describe, index, limit, space=2 * flag_unit)


# ---------------------------------------------------------------- as formulas (for the tests)


def as_formula(rule: TemporalRule) -> Formula:
    """The `always` formula of a friendly form: its flags agree with the direct monitor's at
    every position (for `reach within`: up to and including the first violation)."""
    if isinstance(rule, Always):
        return rule.formula
    inside = FormulaIn
    if isinstance(rule, NeverEnterVisiting):
        if rule.after:
            return FormulaNot(
                FormulaBinary("and", inside(rule.label), FormulaUnary("previously", FormulaUnary("once", inside(rule.visited))))
            )
        return FormulaBinary("implies", inside(rule.label), FormulaUnary("once", inside(rule.visited)))
    if isinstance(rule, NeverEnterMoreThan):
        entry: Formula = FormulaBinary("and", inside(rule.label), FormulaNot(FormulaUnary("previously", inside(rule.label))))
        count: Formula = entry
        for _ in range(rule.times):
            count = FormulaBinary("and", entry, FormulaUnary("previously", FormulaUnary("once", count)))
        return FormulaNot(count)
    if isinstance(rule, NeverStayFor):
        stayed: Formula = FormulaUnary("historically", inside(rule.label), within=rule.steps)
        if rule.steps > 0:
            # t >= K: no position 0 among the last K - 1 positions before t.
            early = FormulaUnary("once", FormulaNot(FormulaUnary("previously", FormulaConst(True))), within=rule.steps - 1)
            stayed = FormulaBinary("and", stayed, FormulaNot(early))
        return FormulaNot(stayed)
    if isinstance(rule, ReachWithin):
        not_y: Formula = FormulaNot(inside(rule.target))
        pending: Formula = FormulaBinary("since", not_y, FormulaBinary("and", inside(rule.trigger), not_y))
        for _ in range(rule.steps):
            pending = FormulaUnary("previously", pending)
        overdue = FormulaBinary("and", pending, FormulaUnary("historically", not_y, within=rule.steps))
        return FormulaNot(overdue)
    raise TypeError(f"not a rule over time: {rule!r}")


# ---------------------------------------------------------------- building and joining


def rule_labels(rule: TemporalRule) -> list[tuple[str, Span]]:
    """The labels a rule over time reads, with their spans."""
    if isinstance(rule, NeverEnterVisiting):
        return [(rule.label, rule.label_span), (rule.visited, rule.visited_span)]
    if isinstance(rule, (NeverEnterMoreThan, NeverStayFor)):
        return [(rule.label, rule.label_span)]
    if isinstance(rule, ReachWithin):
        return [(rule.trigger, rule.trigger_span), (rule.target, rule.target_span)]
    return formula_labels(rule.formula)


def rule_bound(rule: TemporalRule) -> int:
    """An upper bound on a rule's monitor states, known before anything is built."""
    if isinstance(rule, NeverEnterVisiting):
        return 3
    if isinstance(rule, NeverEnterMoreThan):
        return 2 * rule.times + 4
    if isinstance(rule, NeverStayFor):
        return rule.steps + 2
    if isinstance(rule, ReachWithin):
        return rule.steps + 2
    total = 2
    for node in _temporal_nodes(rule.formula):
        within = getattr(node, "within", None)
        total *= 2 if within is None else within + 2
        if total > 1 << 62:
            return 1 << 62
    return total


def _temporal_nodes(formula: Formula) -> list[FormulaUnary | FormulaBinary]:
    found: dict[Formula, FormulaUnary | FormulaBinary] = {}
    stack: list[Formula] = [formula]
    while stack:
        node = stack.pop()
        if isinstance(node, FormulaUnary):
            found.setdefault(node, node)
            stack.append(node.operand)
        elif isinstance(node, FormulaBinary):
            if node.op == "since":
                found.setdefault(node, node)
            stack.extend((node.left, node.right))
        elif isinstance(node, FormulaNot):
            stack.append(node.operand)
    return list(found.values())


def build_monitor(
    rule: TemporalRule,
    index: int,
    letters: Letters,
    *,
    action_of: Callable[[Direction], int] | None = None,
    regions: frozenset[str] = frozenset(),
    limit: int = MAX_MONITOR_STATES,
) -> Monitor:
    """The monitor of one rule over time (`index`: its place in the safety block).
    `MonitorSizeError` when it would have more than `limit` states."""
    if isinstance(rule, NeverEnterVisiting):
        return (_after if rule.after else _before)(rule, index, letters, regions, limit)
    if isinstance(rule, NeverEnterMoreThan):
        return _more_than(rule, index, letters, regions, limit)
    if isinstance(rule, NeverStayFor):
        return _stay(rule, index, letters, regions, limit)
    if isinstance(rule, ReachWithin):
        return _reach(rule, index, letters, regions, limit)
    if isinstance(rule, Always):
        if action_of is None:
            actions = letters.actions

            def action_of(direction: Direction) -> int:
                from shieldlang.worlds.geometry import action_of as find

                found = find(direction, actions)
                if found is None:
                    raise KeyError(direction.word)
                return found

        return _always(rule, index, letters, action_of, limit)
    raise TypeError(f"not a rule over time: {rule!r}")


@dataclass(frozen=True, eq=False)
class JointMonitor:
    """All of a spec's monitors as one, over the reachable combinations of their states.

    update, initial   as for `Monitor`, over joint states 0..M-1
    violated int16 [M]  the lowest rule index whose flag is set, -1 none
    parts    int32 [M, n]  each component's state in each joint state
    names    one description per joint state
    """

    letters: Letters
    components: tuple[Monitor, ...]
    update: np.ndarray
    initial: np.ndarray
    violated: np.ndarray
    parts: np.ndarray
    names: tuple[str, ...]

    @property
    def n_states(self) -> int:
        return int(self.update.shape[0])

    def rule_flag(self, rule: int) -> np.ndarray:
        """bool [M]: joint states where `rule`'s monitor flags a violation (whatever the others)."""
        flag = np.zeros(self.n_states, dtype=bool)
        for k, part in enumerate(self.components):
            if part.rule == rule:
                flag |= part.flag[self.parts[:, k]]
        return flag

    def visited(self, label: str) -> np.ndarray:
        """bool [M]: joint states in which `label` has been visited (positions 0..t)."""
        for k, part in enumerate(self.components):
            if part.tracks == label and part.visited is not None:
                return part.visited[self.parts[:, k]]
        raise KeyError(label)


def join(components: Sequence[Monitor], letters: Letters, limit: int = MAX_MONITOR_STATES) -> JointMonitor:
    """The product of the monitors, explored from the joint initial states (reachable only)."""
    sizes = [c.n_states for c in components]
    radix = np.ones(len(sizes), dtype=np.int64)
    total = 1
    for k in range(len(sizes) - 1, -1, -1):
        radix[k] = total
        total *= sizes[k]
        if total > 1 << 62:
            raise MonitorSizeError(total, limit)

    def step(prev: np.ndarray | None, letter: np.ndarray, action: np.ndarray) -> np.ndarray:
        code = np.zeros(letter.shape, dtype=np.int64)
        for k, part in enumerate(components):
            if prev is None:
                state = part.initial[letter]
            else:
                state = part.update[(prev // radix[k]) % sizes[k], letter, np.maximum(action, 0)]
            code += state.astype(np.int64) * radix[k]
        return code

    codes, update, initial = explore(step, letters.n_letters, letters.n_actions, limit, space=total)
    parts = np.stack([(codes // radix[k]) % sizes[k] for k in range(len(sizes))], axis=1).astype(np.int32)
    if not components:
        parts = np.zeros((codes.size, 0), dtype=np.int32)
    violated = np.full(codes.size, -1, dtype=np.int16)
    ruled = sorted((c.rule, k) for k, c in enumerate(components) if c.rule is not None)
    for rule, k in reversed(ruled):
        violated[components[k].flag[parts[:, k]]] = rule
    names = tuple(", ".join(dict.fromkeys(components[k].names[parts[m, k]] for k in range(len(components)))) for m in range(codes.size))
    return JointMonitor(letters, tuple(components), update, initial, violated, parts, names)


# ---------------------------------------------------------------- from a spec


@dataclass(frozen=True)
class History:
    """What of a spec needs history: its rules over time (with their indices in the safety
    block), the labels whose visits preferences and `once` rewards ask about."""

    rules: tuple[tuple[int, TemporalRule], ...]
    tracked: tuple[str, ...]

    @property
    def empty(self) -> bool:
        return not self.rules and not self.tracked


def spec_history(spec: Spec) -> History:
    """The rules over time, `until/after visiting` labels and `once` reward labels of a spec."""
    rules = tuple((i, cast(TemporalRule, r)) for i, r in enumerate(spec.safety_rules) if is_temporal(r))
    tracked: list[str] = []
    for rule in spec.preference_rules:
        visit = getattr(rule, "visit", None)
        if visit is not None:
            tracked.append(visit.label)
    if isinstance(spec.world, GridLayout):
        tracked.extend(sorted(spec.world.once_rewards))
    return History(rules, tuple(dict.fromkeys(tracked)))


def spec_monitor(
    spec: Spec, state_labels: Mapping[str, np.ndarray], n_states: int, actions: Sequence[str], regions: frozenset[str] = frozenset()
) -> JointMonitor | None:
    """The joint monitor of a spec over a world with these labels; None when the spec needs no
    history. Raises SpecError, at the rule responsible, for an unknown label or action and for
    a monitor past the size limits (naming the size it would need)."""
    history = spec_history(spec)
    if history.empty:
        return None

    def error(span: Span, message: str, hint: str | None = None) -> SpecError:
        return SpecError(diagnostic_at(spec.source, spec.filename, span, message, hint))

    names: list[str] = []
    for _index, rule in history.rules:
        if isinstance(rule, Always) and formula_depth(rule.formula) > MAX_FORMULA_DEPTH:
            raise error(
                rule.span,
                f"this formula nests {formula_depth(rule.formula)} levels deep, more than {MAX_FORMULA_DEPTH}",
                "split it into several `always` rules",
            )
        for label, span in rule_labels(rule):
            if label not in state_labels:
                known = ", ".join(f"`{n}`" for n in sorted(state_labels))
                raise error(
                    span if span.line else rule.span, f"`{label}` is not a label of this world", f"labels: {known}" if known else None
                )
            names.append(label)
        bound = rule_bound(rule)
        if bound > MAX_MONITOR_STATES:
            raise error(
                rule.span,
                f"the monitor of this rule would need {_count(bound)} states, more than the limit of {MAX_MONITOR_STATES:,}",
                "use a smaller bound (fewer steps or times)"
                if not isinstance(rule, Always)
                else "use smaller `within` bounds, or split the formula",
            )
    for label in history.tracked:
        if label not in state_labels:
            raise SpecError(diagnostic_at(spec.source, spec.filename, spec.tree.span, f"`{label}` is not a label of this world"))
        names.append(label)
    letters = Letters.of(state_labels, names, n_states, actions)

    components: list[Monitor] = []
    for index, rule in history.rules:
        action_of = None
        if isinstance(rule, Always):
            for direction, span in formula_actions(rule.formula):
                from shieldlang.worlds.geometry import action_of as find

                if find(direction, tuple(actions)) is None:
                    raise error(
                        span if span.line else rule.span,
                        f"this world has no action called `{direction.word}`",
                        "its actions are " + ", ".join(f"`{a}`" for a in actions),
                    )
        try:
            components.append(build_monitor(rule, index, letters, action_of=action_of, regions=regions))
        except MonitorSizeError as too_big:
            raise error(
                rule.span,
                f"the monitor of this rule would need more than {too_big.limit:,} {too_big.what}",
                "use a smaller bound, or split the rule",
            ) from None
    for label in history.tracked:
        components.append(tracker(label, letters, regions))
    try:
        return join(components, letters)
    except MonitorSizeError as too_big:
        sizes = ", ".join(f"{c.n_states}" for c in components)
        first = history.rules[0][1].span if history.rules else spec.tree.span
        raise error(
            first,
            f"the monitors of this spec's rules over time together would need more than {too_big.limit:,} states (each alone: {sizes})",
            "use smaller bounds, or fewer rules over time",
        ) from None


def _count(n: int) -> str:
    return f"{n:,}" if n < 1 << 62 else "more than 4.6e18"
