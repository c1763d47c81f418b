"""The compiler: a checked Spec to the tables of docs/design.md, and to a runtime Shield.

    spec -> world model (grid_world / gym_world) -> safety (safety.py)
         -> preferences (preferences.py) -> CompiledTables + warnings

Warnings (`Diagnostic`, severity "warning") point at the rule responsible: reachable states with
no safe action, a start outside the winning region, goals that cannot be reached safely,
preferences that never apply or are always shadowed, preferred actions that are unsafe.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from shieldlang.errors import Diagnostic, SpecError, diagnostic_at
from shieldlang.lang.printer import format_preference_rule, format_safety_rule, preference_phrase
from shieldlang.lang.spec import BUILTIN_LABELS, GridLayout, Spec
from shieldlang.lang.syntax import NO_SPAN, GridWorld, GymWorld, NeverLeaveGrid, PrismWorld, RegionAlgebra, RegionCells, RegionRect, Span
from shieldlang.synthesis.preferences import PreferenceResult, compile_preferences, eligible_states
from shieldlang.synthesis.safety import SafetyResult, compile_safety
from shieldlang.tables.artifact import spec_blocks
from shieldlang.tables.compiled import FORMAT, CompiledTables, Meta
from shieldlang.worlds.graph import BLOCK, all_possible, forward_reachable, possible_slots, row_any
from shieldlang.worlds.model import WorldModel

if TYPE_CHECKING:
    from shieldlang.synthesis.product import Product

#: How many cells a warning names before "and N more".
#: The stable code of every compile warning (docs/compiling.md lists them; tests key on them).
WARNING_CODES: dict[str, str] = {
    "no-safe-action": "states reachable from the start have no safe action",
    "outside-winning": "the start, or states reachable from it, are outside the winning region",
    "no-goal-reachable": "no goal can be reached from the start by safe moves",
    "goal-unreachable": "some goals cannot be reached from the start by safe moves",
    "preference-never-applies": "a preference yields no action anywhere",
    "preference-shadowed": "an earlier preference decides every state where this one applies",
    "preference-mostly-unsafe": "a preference is unsafe in most reachable states where it decides",
    "preference-unsafe": "a preference chooses an unsafe move in some reachable states",
    "preference-loop": "preferred moves go round in a loop that never reaches a goal",
}

NAMED_CELLS = 8


@dataclass(frozen=True, eq=False)
class CompileResult:
    """The tables, the world they were compiled over, and the compiler's warnings."""

    tables: CompiledTables
    world: WorldModel
    diagnostics: list[Diagnostic] = field(default_factory=list)
    safety: SafetyResult | None = None
    preferences: PreferenceResult | None = None
    #: A spec with history: the product (`world` is then `product.world`, the world itself
    #: `product.base`); None otherwise.
    product: Product | None = None


def world_model(spec: Spec) -> WorldModel:
    """The world model of a spec: built from its grid, or from its gym environment's table.

    The one place that asks which kind of world a spec has: everything after it reads the
    model (its geometry, distances, goals, description), never the spec's world node.
    """
    if isinstance(spec.world, GridLayout):
        from shieldlang.worlds.grid import grid_world_model

        return grid_world_model(spec.world, region_names(spec), max_states=spec.max_states)
    if isinstance(spec.world, GymWorld):
        from shieldlang.worlds.gym import gym_world_model

        return gym_world_model(spec)
    if isinstance(spec.world, PrismWorld):
        from shieldlang.worlds.prism import prism_world_model

        return prism_world_model(spec)
    from shieldlang.lang.syntax import MinigridWorld

    if isinstance(spec.world, MinigridWorld):
        from shieldlang.worlds.minigrid import minigrid_world_model

        return minigrid_world_model(spec)
    raise TypeError(f"not a world: {spec.world!r}")


def compile_tables(spec: Spec, *, max_states: int | None = None, world: WorldModel | None = None) -> CompileResult:
    """Compile a checked spec into `CompiledTables`, with warnings about what it means.

    A spec with history (rules over time, `until/after visiting`, `once` rewards) is compiled
    over the product of its world and monitors (`synthesis/product.py`): the tables are over
    product states and carry the `ProductMap`; `max_states` bounds the product's states
    (default: the limit the spec was loaded with). Any other spec compiles as it always has.
    `world` is the spec's world model when the caller has built it already (the layout a
    MiniGrid env was just reset to: `ShieldWrapper(env, spec)`)."""
    base = world_model(spec) if world is None else world
    from shieldlang.synthesis.product import build_product

    product = build_product(spec, base, max_states=max_states)
    if product is not None:
        return _compile_product(spec, product)
    world = base
    safety = compile_safety(world, spec.safety_rules, spec.lookahead, source=spec.source, filename=spec.filename)
    prefs = compile_preferences(world, spec.preference_rules, safety.safe, source=spec.source, filename=spec.filename)
    return _result(spec, world, world, safety, prefs)


def _result(
    spec: Spec, world: WorldModel, described: WorldModel, safety: SafetyResult, prefs: PreferenceResult, product: Product | None = None
) -> CompileResult:
    """The tables of a compile over `world` (the product world for a spec with history), their
    meta from `described` (the world itself, not the product), and the warnings."""
    tables = CompiledTables(
        safe=safety.safe,
        winning=safety.winning,
        preferred=prefs.preferred,
        preference_rule=prefs.preference_rule,
        violation=safety.violation,
        violation_state=safety.violation_state,
        terminal=np.asarray(world.terminal, dtype=bool).copy(),
        meta=build_meta(spec, described, safety),
        forced_in=safety.forced_in,
        witness_action=safety.witness_action,
        witness_next=safety.witness_next,
        product=None if product is None else product.map,
    )
    diagnostics = _Warnings(spec, world, safety, prefs).all()
    return CompileResult(tables=tables, world=world, diagnostics=diagnostics, safety=safety, preferences=prefs, product=product)


def _compile_product(spec: Spec, product: Product) -> CompileResult:
    """The tables of a spec with history: safety and preferences over the product world."""
    from shieldlang.synthesis.preferences import compile_product_preferences

    world = product.world
    safety = compile_safety(
        world,
        spec.safety_rules,
        spec.lookahead,
        regions=product.base.regions,
        source=spec.source,
        filename=spec.filename,
        history=product.rules,
    )
    prefs = compile_product_preferences(product, spec.preference_rules, safety.safe, source=spec.source, filename=spec.filename)
    return _result(spec, world, product.base, safety, prefs, product)


def strict_error(diagnostics: Sequence[Diagnostic]) -> SpecError:
    """The warnings as errors, for `--strict`."""
    return SpecError(
        [dataclasses.replace(d, severity="error", hint=d.hint or "--strict treats compiler warnings as errors") for d in diagnostics]
    )


# ---------------------------------------------------------------- meta


def region_names(spec: Spec) -> frozenset[str]:
    tree_world = spec.tree.world
    if isinstance(tree_world, GridWorld):
        return frozenset(item.name for item in tree_world.items if isinstance(item, (RegionRect, RegionCells, RegionAlgebra)))
    return frozenset()


def build_meta(spec: Spec, world: WorldModel, safety: SafetyResult) -> Meta:
    """The `meta` of tables.py: the spec's rules and phrases, the world's own description
    (`world.description`, and `world.display`: what `show` draws), and the start."""
    meta: dict[str, Any] = {
        "format": FORMAT,
        "name": spec.name,
        "spec_sha256": spec.sha256,
        "world": dict(world.description),
        "actions": [str(a) for a in world.action_names],
        "lookahead": spec.lookahead,
        "safety_rules": [_safety_text(r) for r in spec.safety_rules],
        "consequences": list(safety.consequences),
        "winning_consequence": safety.winning_consequence,
        "preference_rules": [_preference_text(r) for r in spec.preference_rules],
        "preference_phrases": [_preference_words(r) for r in spec.preference_rules],
        "templates": {kind.value: text for kind, text in spec.templates.items()},
        "start": [int(s) for s in np.asarray(world.start).reshape(-1)],
        "spec_blocks": spec_blocks(spec),
    }
    meta.update(world.display)
    _drawing_meta(world, meta)
    return Meta.from_json(meta)


def _drawing_meta(world: WorldModel, meta: dict[str, Any]) -> None:
    """What `show` draws besides the tables, for worlds whose display does not give it: the
    cells of a world with rows (a FrozenLake map), its labels by name (a hole is a `hole`),
    and the named regions of a grid."""
    states = {name: np.flatnonzero(np.asarray(mask, dtype=bool).reshape(-1)) for name, mask in world.state_labels.items()}
    if world.cell_of is not None:  # states more than a cell: what is drawn are the cells
        states = {name: np.unique(world.cells()[found]) for name, found in states.items()}
    if world.shape is not None and "cells" not in meta:
        rows, cols = world.shape
        kinds = np.full(rows * cols, ord("."), dtype=np.uint8)
        kinds[states.get("goal", [])] = ord("G")
        kinds[states.get("obstacle", [])] = ord("#")
        kinds[np.asarray(world.start).reshape(-1)] = ord("S")
        meta["cells"] = [row.tobytes().decode("ascii") for row in kinds.reshape(rows, cols)]
    if "labels" not in meta:
        meta["labels"] = {
            name: found.tolist()
            for name, found in states.items()
            if name not in BUILTIN_LABELS and name not in world.regions and found.size
        }
    meta["regions"] = {name: states[name].tolist() for name in sorted(world.regions) if name in states and states[name].size}


def _safety_text(rule: Any) -> str:
    return format_safety_rule(rule)


def _preference_text(rule: Any) -> str:
    return format_preference_rule(rule)


def _preference_words(rule: Any) -> str:
    return preference_phrase(rule)


# ---------------------------------------------------------------- warnings


def name_states(world: WorldModel, states: np.ndarray, limit: int = NAMED_CELLS) -> str:
    """ "(0, 1), (2, 3) and 5 more": a capped list of places."""
    states = np.asarray(states).reshape(-1)
    if world.cell_of is not None and world.shape is not None:
        # States more than a cell (monitors, agents): name each cell once, in order.
        cells = world.cells()[states]
        states = states[np.sort(np.unique(cells, return_index=True)[1])]
    names = [world.state_name(int(s)) for s in states[:limit]]
    text = ", ".join(names)
    if states.size > limit:
        text += f" and {states.size - limit} more"
    return text


def reachable(world: WorldModel, allowed: np.ndarray, start: np.ndarray | None = None) -> np.ndarray:
    """bool [S]: states reachable from the starts taking only `allowed` pairs (forward BFS,
    one numpy step per level, each state expanded once); terminal states are not left."""
    moves = np.asarray(allowed, dtype=bool) & ~np.asarray(world.terminal, dtype=bool)[:, None]
    return _reachable_by(world, moves, start)


def _reachable_by(world: WorldModel, moves: np.ndarray, start: np.ndarray | None = None) -> np.ndarray:
    """`reachable` through the pairs `moves` (bool [S, A], terminal states' already left out)."""
    possible = possible_slots(world.probability)
    # Every slot possible (a grid without slip): the pairs' mask is the slots' (no [S, A, K] mask).
    step = moves[:, :, None] if not any(possible.strides) else moves[:, :, None] & possible
    return forward_reachable(world.next_state, step, world.start if start is None else start)


#: Loops of preferred moves named one warning each, before "... and N more".
MAX_LOOPS_SHOWN = 3


def user_text(spec: Spec, rule: Any) -> str:
    """The rule as the user wrote it (its source text, whitespace collapsed), so a warning
    quotes their words; the canonical form when the rule has no position."""
    span = rule.span
    lines = spec.source.splitlines()
    if span == NO_SPAN or not 1 <= span.line <= span.end_line <= len(lines):
        return _preference_text(rule)
    if span.line == span.end_line:
        text = lines[span.line - 1][span.column - 1 : span.end_column - 1]
    else:
        parts = [
            lines[span.line - 1][span.column - 1 :],
            *lines[span.line : span.end_line - 1],
            lines[span.end_line - 1][: span.end_column - 1],
        ]
        text = " ".join(parts)
    return " ".join(text.split()) or _preference_text(rule)


def preference_loops(
    world: WorldModel, preferred: np.ndarray, safe: np.ndarray, shown: int = MAX_LOOPS_SHOWN
) -> tuple[list[tuple[list[int], np.ndarray]], int]:
    """Loops of the preferred-move graph: each state's safe preferred action, where it leads
    to one certain successor, is an edge; a loop of two or more states is a path the shield
    would follow for ever while Q-values tie. Returns, for the first `shown` loops (ordered by
    their lowest state), the walk from that state (at most NAMED_CELLS + 1 states) and every
    member; and how many loops there are.

    numpy over the functional graph (each state has at most one edge; a state without one, or
    whose edge stays put, leads to a sink `S`), built one action at a time over [S] arrays
    (no [S, A, K] gathers, int32 where the states fit): the states on loops by peeling off the
    others (`_on_cycles`, linear), then each loop labelled by pointer doubling over its members
    only; no Python loop per state, so a 1000 x 1000 grid stays cheap (networkx would build a
    Python object per edge, seconds there)."""
    preferred = np.asarray(preferred)
    safe = np.asarray(safe, dtype=bool)
    next_state = np.asarray(world.next_state)
    probability = np.asarray(world.probability)
    n_states = world.n_states
    sink = n_states
    index_type = np.int32 if n_states < np.iinfo(np.int32).max else np.int64
    successor = np.full(n_states + 1, sink, dtype=index_type)
    if world.n_successors == 1:
        edges = _single_successors(next_state, probability, preferred, safe, successor)
    else:
        edges = _likeliest_successors(next_state, probability, preferred, safe, successor)
    if edges < 2:
        return [], 0
    on_loop = _on_cycles(successor)
    on_loop[sink] = False
    members = np.flatnonzero(on_loop)
    del on_loop
    # Staying put is no loop: a state whose edge stays put is a cycle of its own, which changes
    # no other state's (the states leading into it are on no cycle either way).
    members = members[successor[members] != members]
    if members.size == 0:
        return [], 0
    # Label each loop by its lowest member: the minimum over 2^k steps, doubling k, over the
    # members only (a member's successor is a member). Once a doubling changes no label, every
    # label is its loop's minimum already (the windows of 2^k steps that start 2^k apart cover
    # the loop and all have the same minimum), so short loops stop after a few rounds.
    place = np.zeros(n_states + 1, dtype=index_type)
    place[members] = np.arange(members.size, dtype=index_type)
    step = place[successor[members]]
    del place
    label = members.copy()
    for _ in range(int(members.size).bit_length()):
        lower = np.minimum(label, label[step])
        if np.array_equal(lower, label):
            break
        label = lower
        step = step[step]
    firsts = members[label == members]  # each loop's lowest member, ascending
    loops: list[tuple[list[int], np.ndarray]] = []
    for first in firsts[:shown].tolist():
        inside = members[label == first]
        walk = [int(first)]
        while len(walk) <= min(inside.size, NAMED_CELLS):
            walk.append(int(successor[walk[-1]]))
        loops.append((walk, inside))
    return loops, int(firsts.size)


def _single_successors(
    next_state: np.ndarray, probability: np.ndarray, preferred: np.ndarray, safe: np.ndarray, successor: np.ndarray
) -> int:
    """Worlds with one slot per pair: each state's edge (its preferred move, when safe and
    certain) written into `successor`, block by block through the flat pair index `s * A + a`;
    how many edges. (A pass per action would read every column of `safe` strided, 3x slower.)"""
    n_states, n_actions, _ = next_state.shape
    targets, safe_flat = next_state.reshape(-1), np.asarray(safe, dtype=bool).reshape(-1)
    certain = all_possible(possible_slots(probability))
    chances = None if certain else np.ascontiguousarray(probability[:, :, 0]).reshape(-1)
    edges = 0
    for low in range(0, n_states, BLOCK):
        wanted = preferred[low : low + BLOCK]
        pair = np.arange(low * n_actions, (low + wanted.size) * n_actions, n_actions, dtype=np.intp)
        pair += wanted
        np.maximum(pair, 0, out=pair)  # a state without a preference reads some pair; `chosen` drops it
        chosen = wanted >= 0
        chosen &= safe_flat.take(pair)
        if chances is not None:
            chosen &= chances.take(pair) >= 1.0
        edges += int(np.count_nonzero(chosen))
        np.copyto(successor[low : low + wanted.size], targets.take(pair), where=chosen, casting="unsafe")
    return edges


def _likeliest_successors(
    next_state: np.ndarray, probability: np.ndarray, preferred: np.ndarray, safe: np.ndarray, successor: np.ndarray
) -> int:
    """`_single_successors` for worlds with several slots: a pass per action, the edge where
    one slot is certain."""
    edges = 0
    for action in range(next_state.shape[1]):
        chosen = preferred == action
        chosen &= safe[:, action]
        outcomes = probability[:, action, :]
        chosen &= outcomes.max(axis=1) >= 1.0
        target = np.take_along_axis(next_state[:, action, :], outcomes.argmax(axis=1)[:, None], axis=1)[:, 0]
        edges += int(np.count_nonzero(chosen))
        np.copyto(successor[: next_state.shape[0]], target, where=chosen, casting="unsafe")
    return edges


def _on_cycles(successor: np.ndarray) -> np.ndarray:
    """bool [n]: the nodes of a functional graph (one edge per node) that lie on a cycle. The
    others are peeled off, a whole frontier of nodes nothing points at any more per step: linear
    in the nodes (pointer doubling, log2(n) gathers of the whole graph, cost seconds on a
    product of millions of states), a step per node of the longest tail."""
    n = successor.size
    count_type = np.int32 if n < np.iinfo(np.int32).max else np.int64
    one = count_type(1)  # the counts' own dtype: numpy's fast path of `add.at` (a Python 1 is 20x slower)
    indegree = np.zeros(n, dtype=count_type)
    np.add.at(indegree, successor, one)  # no bincount: its intp output is 8 bytes per node
    alive = np.ones(n, dtype=bool)
    # A large frontier (the first: every node nothing points at) is a mask, a small one the
    # nodes' indices (no 8-byte index per node of a large one).
    dead: np.ndarray | None = indegree == 0
    frontier = np.empty(0, dtype=np.int64)
    while True:
        if dead is not None:  # a mask: removed block by block, no index array of the whole frontier
            alive &= ~dead
            for low in range(0, n, BLOCK):
                np.subtract.at(indegree, successor[low : low + BLOCK][dead[low : low + BLOCK]], one)
            dead = alive & (indegree == 0)  # every live node left without an incoming edge
            count = int(np.count_nonzero(dead))
            if count == 0:
                break
            if count <= n // 64:
                frontier, dead = np.flatnonzero(dead), None
            continue
        if frontier.size == 0:
            break
        alive[frontier] = False
        reached = successor[frontier]
        np.subtract.at(indegree, reached, one)
        if reached.size > n // 64:
            dead = alive & (indegree == 0)
            continue
        frontier = reached[(indegree[reached] == 0) & alive[reached]]
        if frontier.size > 1:
            # A node reached twice is listed twice: keep one. The counts of nodes leaving now
            # are read no more (only live nodes are), so they hold the stamps of the dedupe.
            stamp = -1 - np.arange(frontier.size, dtype=count_type)
            indegree[frontier] = stamp
            frontier = frontier[indegree[frontier] == stamp]
    return alive


class _Warnings:
    """Everything the compiler warns about, each at the span of the rule responsible."""

    def __init__(self, spec: Spec, world: WorldModel, safety: SafetyResult, prefs: PreferenceResult) -> None:
        self.spec = spec
        self.world = world
        self.safety = safety
        self.prefs = prefs
        self.diagnostics: list[Diagnostic] = []
        self.loops: tuple[list[tuple[list[int], np.ndarray]], int] | None = None

    def all(self) -> list[Diagnostic]:
        # The loops first, while no other search's arrays are alive (its peak is the warnings'
        # highest, 130 MB at 10 million states); their warnings still come where they did.
        self.loops = preference_loops(self.world, self.prefs.preferred, self.safety.safe) if self.spec.preference_rules else None
        safe = self.safety.safe
        has_safe = row_any(safe)
        # Under the shield: safe moves where there are any, any move where there is none
        # (built in place: one [S, A] array, 40 MB at 10 million states), terminal states left
        # out; a column at a time, since numpy's ops against an [S, 1] broadcast run an inner
        # loop of A elements per state (twice as slow).
        moving = ~np.asarray(self.world.terminal, dtype=bool)
        stuck_moving = moving & ~has_safe
        moves = np.empty_like(safe)
        for action in range(safe.shape[1]):
            np.logical_and(safe[:, action], moving, out=moves[:, action])
            moves[:, action] |= stuck_moving
        del moving, stuck_moving
        under_shield = _reachable_by(self.world, moves)
        del moves
        self._no_safe_action(under_shield, has_safe)
        self._outside_winning(under_shield)
        # Where every reachable moving state has a safe action, "safe moves only" reaches the same.
        stuck = (under_shield & ~has_safe & ~self.world.terminal).any()
        self._goals_unreachable(None if stuck else under_shield)
        self._preferences(has_safe & under_shield)
        return sorted(self.diagnostics, key=lambda d: d.sort_key)

    def warn(self, code: str, span: Span, message: str, hint: str | None = None) -> None:
        assert code in WARNING_CODES, code
        self.diagnostics.append(diagnostic_at(self.spec.source, self.spec.filename, span, message, hint, severity="warning", code=code))

    def _fallback_span(self) -> Span:
        if self.spec.tree.safety is not None:
            return self.spec.tree.safety.span
        return self.spec.tree.world.span

    def _responsible(self, states: np.ndarray) -> Span:
        """The span of the first safety rule that the pairs of `states` break."""
        rows = self.safety.violation[states]
        broken = rows[rows >= 0]
        rules = self.spec.safety_rules
        if broken.size and int(broken.min()) < len(rules):
            return rules[int(broken.min())].span
        return self._fallback_span()

    def _no_safe_action(self, under_shield: np.ndarray, has_safe: np.ndarray) -> None:
        stuck = np.flatnonzero(under_shield & ~has_safe & ~self.world.terminal)
        if stuck.size == 0:
            return
        count = "1 state" if stuck.size == 1 else f"{stuck.size} states"
        verb = "has" if stuck.size == 1 else "have"
        self.warn(
            "no-safe-action",
            self._responsible(stuck),
            f"{count} reachable from the start {verb} no safe action: {name_states(self.world, stuck)}",
            "the shield can only let the proposal through there; check the rules around these cells",
        )

    def _outside_winning(self, under_shield: np.ndarray) -> None:
        outside = np.flatnonzero(under_shield & ~self.safety.winning & ~self.world.terminal)
        if outside.size == 0:
            return
        starts = np.asarray(self.world.start).reshape(-1)
        lost = starts[~self.safety.winning[starts]]
        if lost.size:
            message = (
                f"the start {name_states(self.world, lost)} is outside the winning region: "
                "from there no way of moving keeps every safety rule for ever"
            )
            others = np.setdiff1d(outside, lost)
            if others.size:
                message += f"; also reachable outside it: {name_states(self.world, others)}"
        else:
            message = (
                f"{outside.size} reachable state{'s' if outside.size != 1 else ''} outside the winning region: "
                f"{name_states(self.world, outside)}"
            )
        if lost.size == 0 and any(getattr(r, "probability", None) is not None for r in self.spec.safety_rules):
            hint = (
                "a probabilistic rule bounds the risk of each move, so a safe move can still slip "
                "into a state where no move meets the bound"
            )
        else:
            hint = _slippery_edge_hint(self.spec) or "move the start, or clear a way out of the trap"
        self.warn("outside-winning", self._responsible(outside), message, hint)

    def _goals_unreachable(self, reached: np.ndarray | None) -> None:
        goal = self.world.state_labels.get("goal")
        if goal is None or not np.asarray(goal).any():
            return
        goals = np.flatnonzero(goal)
        if reached is None:
            reached = reachable(self.world, self.safety.safe)
        missing = goals[~reached[goals]]
        if self.world.cell_of is not None and missing.size:
            # States more than a cell (agents, monitors): a goal cell is reached in any of them.
            cells = self.world.cells()
            goals, missing = np.unique(cells[goals]), np.setdiff1d(cells[missing], cells[goals[reached[goals]]])
        if missing.size == 0:
            return
        span = self._goal_span(int(missing[0]))
        if missing.size == goals.size:
            self.warn(
                "no-goal-reachable",
                span,
                "no goal can be reached from the start by safe moves",
                "the safety rules wall the goal off; the robot will never be allowed to get there",
            )
        else:
            self.warn(
                "goal-unreachable",
                span,
                f"goal {_goal_names(self.world, missing)} cannot be reached from the start by safe moves",
            )

    def _goal_span(self, state: int) -> Span:
        tree_world = self.spec.tree.world
        if isinstance(self.spec.world, GridLayout) and isinstance(tree_world, GridWorld):
            from shieldlang.lang.syntax import GoalDecl, MapLayout

            row, col = self.spec.world.cell(state)
            for item in tree_world.items:
                if isinstance(item, MapLayout) and row < len(item.rows):
                    return item.rows[row].span
                if isinstance(item, GoalDecl):
                    for ref in item.cells:
                        if (ref.row, ref.col) == (row, col):
                            return ref.span
        return tree_world.span if tree_world.span != NO_SPAN else self._fallback_span()

    def _preferences(self, reachable_with_choice: np.ndarray) -> None:
        """Rules that never apply or never decide; unsafe choices counted where the robot can be."""
        rules = self.spec.preference_rules
        if not rules:
            return
        prefs = self.prefs
        eligible_count = int(eligible_states(self.world).sum())
        texts = [user_text(self.spec, r) for r in rules]
        for index, rule in enumerate(rules):
            yields = prefs.yields[index]
            decides = prefs.preference_rule == index
            if not yields.any():
                where = f" in {rule.scope}" if rule.scope is not None else ""
                self.warn(
                    "preference-never-applies",
                    rule.span,
                    f"`{texts[index]}` never applies: it yields no action in any free cell{where}",
                    _never_applies_hint(rule, self.world) if eligible_count else None,
                )
                continue
            if not decides.any():
                earlier = prefs.preference_rule[yields]
                first = int(earlier.min())
                self.warn(
                    "preference-shadowed",
                    rule.span,
                    f"`{texts[index]}` is never used: an earlier rule decides every state where it applies",
                    f"`{texts[first]}` comes first; reorder the rules or add `in LABEL` to the earlier one",
                )
                continue
            chosen = prefs.preferred
            states = np.flatnonzero(decides & reachable_with_choice)
            unsafe = states[~self.safety.safe[states, chosen[states]]]
            if unsafe.size and 2 * unsafe.size > states.size:
                self.warn(
                    "preference-mostly-unsafe",
                    rule.span,
                    f"`{texts[index]}` is unsafe in most states where it applies: in {unsafe.size} of the "
                    f"{states.size} reachable states it decides, {name_states(self.world, unsafe)}",
                    "the shield overrides it there (the `blocked` explanation), so it steers little; "
                    "add `in LABEL` to keep it where it can be followed, or choose another rule",
                )
            elif unsafe.size:
                self.warn(
                    "preference-unsafe",
                    rule.span,
                    f"`{texts[index]}` chooses an unsafe action in {unsafe.size} reachable state"
                    f"{'s' if unsafe.size != 1 else ''}: {name_states(self.world, unsafe)}",
                    "the shield overrides it there (the `blocked` explanation)",
                )
        self._preference_loops(texts)

    def _preference_loops(self, texts: list[str]) -> None:
        """Loops of two or more states whose safe preferred moves lead round and round, never
        to a goal (a clockwise rule and `towards goal` sending the robot back and forth)."""
        loops, total = self.loops or preference_loops(self.world, self.prefs.preferred, self.safety.safe)
        rules = self.spec.preference_rules
        for walk, inside in loops:
            involved = sorted({int(r) for r in self.prefs.preference_rule[inside] if r >= 0})
            path = " -> ".join(self.world.state_name(s) for s in walk)
            if inside.size > NAMED_CELLS:
                path += f" -> ... ({inside.size} states)"
            names = " and ".join(f"`{texts[r]}`" for r in involved)
            self.warn(
                "preference-loop",
                rules[involved[0]].span,
                f"preferred moves go round in a loop that never reaches a goal: {path} (by {names})",
                "where the agent's Q-values tie (early in training) the shield follows the loop; "
                "scope a rule with `in LABEL`, or drop one of them",
            )
        if total > len(loops):
            more = total - len(loops)
            self.warn("preference-loop", rules[0].span, f"... and {more} more loop{'s' if more != 1 else ''} of preferred moves")


def _goal_names(world: WorldModel, missing: np.ndarray) -> str:
    """The unreachable goals: states, or cells where the states are more than a cell."""
    if world.cell_of is None or world.shape is None:
        return name_states(world, missing)
    from shieldlang.worlds.model import describe_state

    text = ", ".join(describe_state(int(c), world.shape) for c in missing[:NAMED_CELLS])
    return text + (f" and {missing.size - NAMED_CELLS} more" if missing.size > NAMED_CELLS else "")


def _slippery_edge_hint(spec: Spec) -> str | None:
    """Why a slippery grid with `never leave grid` and only moves that slip loses everything:
    every move along the edge can slide off it (docs/rooms.md, "Slippery floors")."""
    layout = spec.world
    if not isinstance(layout, GridLayout) or layout.slip <= 0 or layout.moves != 4 or layout.stay:
        return None
    if not any(isinstance(rule, NeverLeaveGrid) for rule in spec.safety_rules):
        return None
    return (
        "on a slippery floor every move along the edge can slide off the grid, which `never leave grid` "
        "forbids; add `with stay` or `moves 8` (waiting and diagonal moves do not slip), or drop `never leave grid`"
    )


def _never_applies_hint(rule: Any, world: WorldModel) -> str | None:
    from shieldlang.lang.syntax import PreferAvoiding, PreferAwayFrom, PreferTowards, PreferTowardsGoal

    if isinstance(rule, PreferAvoiding):
        if not world.has_geometry:
            return "going around obstacles needs a world with rows and columns"
        return "no free cell touches an obstacle"
    if isinstance(rule, PreferTowardsGoal):
        return "no goal can be reached by safe moves"
    if isinstance(rule, PreferTowards):
        return f"no `{rule.label}` state can be reached by safe moves from a state outside it"
    if isinstance(rule, PreferAwayFrom):
        if not world.has_geometry:
            return "staying away needs a world with rows and columns"
        return f"no move ends farther from {rule.label} than where it starts (is the label empty?)"
    if rule.scope is not None:
        return f"`{rule.scope}` holds no free cell"
    visit = getattr(rule, "visit", None)
    if visit is not None:
        when = "after" if visit.after else "until"
        return f"no run reaches a free cell where the rule would apply {when} visiting `{visit.label}`"
    return None
