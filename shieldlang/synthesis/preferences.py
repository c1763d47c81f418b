"""Preferences: the one preferred action of every state (docs/design.md, "Preferences").

Rules are tried in order; the first that yields an action for a state decides it. Only free,
non-terminal states get one (-1 for obstacles, goals, terminal states). The table is the raw
preference: only `prefer going towards goal` looks at safety; the runtime checks the rest.

Everything works over the `WorldModel`: geometry and distances come from the model
(`neighbour`, `move_ends`, `distance_to`), directions map to actions by name
(`world.action_of`), so a gym world whose actions are called up/right/... gets the same rules. Each rule is a few whole-array operations, never a loop over states.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from shieldlang.errors import SpecError, diagnostic_at
from shieldlang.lang.syntax import (
    Direction,
    PreferAvoiding,
    PreferAwayFrom,
    PreferDirection,
    PreferenceRule,
    PreferTowards,
    PreferTowardsGoal,
    Rotation,
)
from shieldlang.synthesis.oriented import oriented_actions
from shieldlang.worlds.graph import UNREACHED, PredecessorIndex, backward_levels
from shieldlang.worlds.model import WorldModel

#: The 8 neighbours in the order docs/design.md fixes: (row offset, col offset) of the obstacle.
NEIGHBOURS: tuple[tuple[int, int], ...] = (
    (-1, 0),  # N
    (0, 1),  # E
    (1, 0),  # S
    (0, -1),  # W
    (-1, 1),  # NE
    (1, 1),  # SE
    (1, -1),  # SW
    (-1, -1),  # NW
)

_U, _R, _D, _L = Direction.UP, Direction.RIGHT, Direction.DOWN, Direction.LEFT

#: The move for each neighbour of NEIGHBOURS that is the obstacle. An obstacle to the north
#: means the robot is south of it: clockwise (right-hand rule) goes left, anticlockwise right.
AROUND: dict[Rotation, tuple[Direction, ...]] = {
    #                    o is N   E   S   W   NE  SE  SW  NW
    Rotation.CLOCKWISE: (_L, _U, _R, _D, _U, _R, _D, _L),
    Rotation.ANTICLOCKWISE: (_R, _D, _L, _U, _R, _D, _L, _U),
}


@dataclass(frozen=True, eq=False)
class PreferenceResult:
    preferred: np.ndarray  # int16 [S]
    preference_rule: np.ndarray  # int16 [S]
    #: per rule, bool [S]: where it would yield an action (in scope, on a free non-terminal state)
    yields: tuple[np.ndarray, ...]


def eligible_states(world: WorldModel) -> np.ndarray:
    """bool [S]: free, non-terminal states, the only ones that get a preferred action."""
    eligible = ~np.asarray(world.terminal, dtype=bool)
    for name in ("obstacle", "goal"):
        label = world.state_labels.get(name)
        if label is not None:
            eligible &= ~np.asarray(label, dtype=bool)
    return eligible


def compile_preferences(
    world: WorldModel,
    rules: Sequence[PreferenceRule],
    safe: np.ndarray,
    *,
    source: str = "",
    filename: str = "<spec>",
) -> PreferenceResult:
    """`preferred` and `preference_rule` of `rules` over `world` (`safe` for towards goal)."""
    n_states = world.n_states
    eligible = eligible_states(world)
    preferred = np.full(n_states, -1, dtype=np.int16)
    chosen_by = np.full(n_states, -1, dtype=np.int16)
    yields: list[np.ndarray] = []
    for index, rule in enumerate(rules):
        candidate = rule_actions(world, rule, safe, source=source, filename=filename)
        where = eligible & (candidate >= 0)
        if rule.scope is not None:
            where &= _label(world, rule.scope, rule, source, filename)
        yields.append(where)
        take = where & (preferred < 0)
        preferred[take] = candidate[take]
        chosen_by[take] = index
    return PreferenceResult(preferred=preferred, preference_rule=chosen_by, yields=tuple(yields))


def rule_actions(
    world: WorldModel,
    rule: PreferenceRule,
    safe: np.ndarray,
    *,
    source: str = "",
    filename: str = "<spec>",
) -> np.ndarray:
    """int64 [S]: the action `rule` yields in each state, -1 where it yields none (scope and
    eligibility are applied by the caller)."""
    n_states = world.n_states
    # Oriented worlds (MiniGrid): a wanted heading is `forward` or a turn (synthesis/oriented.py).
    oriented = oriented_actions(world, rule, safe, source=source, filename=filename)
    if oriented is not None:
        return oriented
    if isinstance(rule, PreferDirection):
        action = world.action_of(rule.direction)
        if action is None:
            raise SpecError(
                diagnostic_at(
                    source,
                    filename,
                    rule.span,
                    f"this world has no action called `{rule.direction.word}`",
                    hint="its actions are " + ", ".join(f"`{a}`" for a in world.action_names),
                )
            )
        return np.full(n_states, action, dtype=np.int64)
    if isinstance(rule, PreferAvoiding):
        if not world.has_geometry:
            what = "this PRISM model's states are" if world.kind == "prism" else "this world's states are"
            raise SpecError(
                diagnostic_at(
                    source,
                    filename,
                    rule.span,
                    f"`prefer avoiding obstacles` needs a grid: {what} not cells of one (no rows and columns)",
                    hint="`prefer going towards LABEL` works on any world"
                    + ("; a PRISM model over exactly the variables `row` and `col` is a grid" if world.kind == "prism" else ""),
                )
            )
        return around_obstacles(world, rule.rotation)
    if isinstance(rule, PreferTowardsGoal):
        return towards_goal(world, safe)
    if isinstance(rule, PreferAwayFrom):
        return away_from(world, _label(world, rule.label, rule, source, filename))
    if isinstance(rule, PreferTowards):
        return towards_label(world, safe, _label(world, rule.label, rule, source, filename))
    raise TypeError(f"not a preference rule: {rule!r}")


def around_obstacles(world: WorldModel, rotation: Rotation) -> np.ndarray:
    """The right-hand (clockwise) or left-hand rule around the first adjacent obstacle."""
    n_states = world.n_states
    result = np.full(n_states, -1, dtype=np.int64)
    obstacle = world.state_labels.get("obstacle")
    if not world.has_geometry or obstacle is None:
        return result
    moves = [world.action_of(direction) for direction in AROUND[rotation]]
    if None not in moves and not all(world.action_of(d) is not None for d in Direction if d.is_diagonal):
        # Only the writes below: one neighbour mask at a time (eight at once are 80 MB at 10
        # million cells). Last neighbour first, so the first in docs/design.md's order wins.
        for offset, action in reversed(list(zip(NEIGHBOURS, moves))):
            there = world.neighbour(obstacle, offset)
            assert there is not None and action is not None  # a world with geometry; no move missing
            result[there] = action
        return result
    # Whether the neighbour at each offset of NEIGHBOURS is an obstacle, per state.
    near: list[np.ndarray] = [world.neighbour(obstacle, offset) for offset in NEIGHBOURS]  # type: ignore[misc]
    # Last neighbour first, so the first neighbour in docs/design.md's order writes last and wins.
    for there, action in reversed(list(zip(near, moves))):
        if action is not None:
            result[there] = action
    if None in moves:
        # A neighbour whose move this world lacks still is "the first obstacle": it yields none.
        first = np.full(n_states, -1, dtype=np.int64)
        for k in reversed(range(len(NEIGHBOURS))):
            first[near[k]] = k
        lacking = np.array([m is None for m in moves] + [False])
        result[lacking[first]] = -1
    _diagonal_shortcuts(world, rotation, obstacle, near, result)
    return result


def _diagonal_shortcuts(world: WorldModel, rotation: Rotation, obstacle: np.ndarray, near: list[np.ndarray], result: np.ndarray) -> None:
    """Worlds with diagonal moves (`moves 8`): where the first obstacle is beside the robot
    (N, E, S or W) and the rule's cardinal move m, the robot turns the obstacle's corner in one
    diagonal move, m plus the step towards the obstacle, when that move ends in a free cell
    inside the grid (the cell beyond the obstacle in direction m): going round a lone obstacle
    visits its four sides, and along a wall (the cell beyond is wall) it keeps the cardinal
    move. Worlds without diagonals are left as they are (version 1's rule)."""
    if not all(world.action_of(d) is not None for d in Direction if d.is_diagonal):
        return
    first = np.full(world.n_states, len(NEIGHBOURS), dtype=np.int64)
    for k in reversed(range(len(NEIGHBOURS))):
        first[near[k]] = k
    free = ~np.asarray(obstacle, dtype=bool)
    for k in range(4):  # the obstacles beside the robot: N, E, S, W
        move = AROUND[rotation][k]
        towards = NEIGHBOURS[k]
        offset = (move.offset[0] + towards[0], move.offset[1] + towards[1])
        diagonal = next(d for d in Direction if d.offset == offset)
        open_cell = world.neighbour(free, offset)  # False beyond the edge
        take = (first == k) & open_cell  # type: ignore[operator]
        result[take] = world.action_of(diagonal)


def goal_distance(world: WorldModel, safe: np.ndarray) -> np.ndarray:
    """int64 [S]: moves on a shortest path to a goal using only safe actions (backward BFS,
    one numpy step per distance level); UNREACHED where there is none."""
    moving = ~np.asarray(world.terminal, dtype=bool)
    mask = (world.probability > 0) & (np.asarray(safe, dtype=bool) & moving[:, None])[:, :, None]
    preds = PredecessorIndex.build(world.next_state, mask)
    return backward_levels(preds, world.goal, world.n_states)


def goal_scores(world: WorldModel, safe: np.ndarray) -> np.ndarray:
    """float [S, A]: each safe action's expected distance to a goal after it (every outcome
    must reach one), inf for the others: what the `towards goal` rules rank."""
    distance = goal_distance(world, safe)
    possible = world.probability > 0
    succ = distance[world.next_state]
    reachable = (~possible | (succ < UNREACHED)).all(axis=2)
    expected = (np.where(possible, world.probability, 0.0) * np.where(possible, succ, 0)).sum(axis=2)
    return np.where(np.asarray(safe, dtype=bool) & reachable, expected, np.inf)


def towards_goal(world: WorldModel, safe: np.ndarray) -> np.ndarray:
    """The safe action whose successor is nearest a goal (expected distance when a move has
    several outcomes, all of which must reach a goal); ties by action index."""
    score = goal_scores(world, safe)
    best = score.argmin(axis=1)
    found = np.isfinite(score[np.arange(world.n_states), best])
    return np.where(found, best, -1).astype(np.int64)


def away_from(world: WorldModel, label: np.ndarray) -> np.ndarray:
    """The action whose end cell is farthest (Manhattan) from `label`, ties by action index;
    none unless it ends strictly farther than the state itself (and none without geometry)."""
    n_states = world.n_states
    end = world.move_ends()
    if end is None:
        return np.full(n_states, -1, dtype=np.int64)
    distance = world.distance_to(label)
    far = distance[end]
    best = far.argmax(axis=1)
    farther = far[np.arange(n_states), best] > distance
    return np.where(farther, best, -1).astype(np.int64)


def _label(world: WorldModel, name: str, rule: PreferenceRule, source: str, filename: str) -> np.ndarray:
    label = world.state_labels.get(name)
    if label is None:
        known = ", ".join(f"`{n}`" for n in sorted(world.state_labels))
        raise SpecError(
            diagnostic_at(
                source,
                filename,
                rule.span,
                f"`{name}` is not a label of this world",
                hint=f"labels: {known}" if known else None,
            )
        )
    return np.asarray(label, dtype=bool)


# ---------------------------------------------------------------- towards a label, and history


def towards_label(world: WorldModel, safe: np.ndarray, target: np.ndarray) -> np.ndarray:
    """`prefer going towards LABEL`: the safe action whose successor is nearest a `target`
    state along safe moves (expected distance when a move has several outcomes, all of which
    must reach the target), one of which is nearer than where it starts (never a bump or
    `stay`); ties by action index. Nothing in a target state (it is there), nor
    where no target can be reached that way. `goal` keeps `towards_goal`."""
    target = np.asarray(target, dtype=bool)
    moving = ~np.asarray(world.terminal, dtype=bool)
    mask = (world.probability > 0) & (np.asarray(safe, dtype=bool) & moving[:, None])[:, :, None]
    distance = backward_levels(PredecessorIndex.build(world.next_state, mask), target, world.n_states)
    possible = world.probability > 0
    succ = distance[world.next_state]
    reachable = (~possible | (succ < UNREACHED)).all(axis=2)
    expected = (np.where(possible, world.probability, 0.0) * np.where(possible, succ, 0)).sum(axis=2)
    # A first move of a shortest path can get nearer: never a move that only stays where it is
    # (a bump into the edge, `stay`), however near its successors' average.
    nearer = (possible & (succ < distance[:, None, None])).any(axis=2)
    score = np.where(np.asarray(safe, dtype=bool) & reachable & nearer, expected, np.inf)
    best = score.argmin(axis=1)
    found = np.isfinite(score[np.arange(world.n_states), best]) & ~target
    return np.where(found, best, -1).astype(np.int64)


def compile_product_preferences(
    product: Any,
    rules: Sequence[PreferenceRule],
    safe: np.ndarray,
    *,
    source: str = "",
    filename: str = "<spec>",
) -> PreferenceResult:
    """The preferred actions of a shield with history (`synthesis/product.py`'s `Product`).

    Rules that look only at the robot's cell are computed on the world and read at each product
    state's world state; `towards goal` and `towards LABEL` are shortest safe paths in the
    product itself (`safe` is the product's table: the path may have to fetch the charger
    first). `until visiting L` keeps a rule to the states whose history has not visited L,
    `after visiting L` to those whose history has. Otherwise as `compile_preferences`."""
    world: WorldModel = product.world
    base: WorldModel = product.base
    eligible = eligible_states(world)
    preferred = np.full(world.n_states, -1, dtype=np.int16)
    chosen_by = np.full(world.n_states, -1, dtype=np.int16)
    yields: list[np.ndarray] = []
    anywhere = np.ones((base.n_states, base.n_actions), dtype=bool)
    for index, rule in enumerate(rules):
        if isinstance(rule, (PreferTowardsGoal, PreferTowards)):
            candidate = rule_actions(world, rule, safe, source=source, filename=filename)
        else:
            candidate = product.lift(rule_actions(base, rule, anywhere, source=source, filename=filename))
        where = eligible & (candidate >= 0)
        if rule.scope is not None:
            where &= _label(world, rule.scope, rule, source, filename)
        if rule.visit is not None:
            visited = product.visited(rule.visit.label)
            where &= visited if rule.visit.after else ~visited
        yields.append(where)
        take = where & (preferred < 0)
        preferred[take] = candidate[take]
        chosen_by[take] = index
    return PreferenceResult(preferred=preferred, preference_rule=chosen_by, yields=tuple(yields))
