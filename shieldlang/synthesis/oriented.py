"""Preferences in oriented worlds (MiniGrid): a wanted heading becomes `forward` or a turn.

In a world whose agent has a heading and turns (actions `left`, `right`, `forward`), a rule
that wants heading D (docs/language.md, "world minigrid") yields `forward` where the agent
already faces D, else the turn that faces D soonest: `right` for a quarter turn clockwise,
`left` for one anticlockwise, and `right` when D is behind it (both turns are as soon).

- `prefer going D`: heading D everywhere (north, east, south or west).
- `prefer avoiding obstacles clockwise|anticlockwise`: the heading of the grid rule, from the
  first adjacent obstacle cell in the usual neighbour order; the obstacles are the `obstacle`
  label's cells, else the lava.
- `prefer going towards goal`: the first action of a shortest safe path (the generic rule),
  ties broken `forward`, then `right`, then `left`.
- `prefer staying away from X`: the heading whose next cell is farthest (Manhattan, cells)
  from X, strictly farther than the agent's cell, ties in the order east, south, west, north.

An oriented world is a model with `direction_of` (the heading of each state, 0 east, 1 south,
2 west, 3 north, MiniGrid's `agent_dir`), `cell_of`, `width` and `height`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shieldlang.errors import SpecError, diagnostic_at
from shieldlang.lang.syntax import Direction, PreferAvoiding, PreferAwayFrom, PreferDirection, PreferTowardsGoal
from shieldlang.worlds.model import WorldModel

#: Headings in MiniGrid's order (`agent_dir`) and their (dx, dy) on the grid.
HEADINGS: tuple[Direction, ...] = (Direction.RIGHT, Direction.DOWN, Direction.LEFT, Direction.UP)
_VECTORS = ((1, 0), (0, 1), (-1, 0), (0, -1))


def is_oriented(world: WorldModel) -> bool:
    """Whether the world's agent has a heading and turns (a MiniGrid world)."""
    return getattr(world, "direction_of", None) is not None and {"left", "right", "forward"} <= set(world.action_names)


def going_pairs(world: WorldModel, direction: Direction) -> np.ndarray | None:
    """bool [S, A]: the pairs that go `direction` in an oriented world (or the product of one),
    `forward` while facing it; None for every other world (there an action named D goes D).
    Diagonals and `stay` are never gone."""
    if "heading north" not in world.state_labels or "forward" not in world.action_names:
        return None
    pairs = np.zeros((world.n_states, world.n_actions), dtype=bool)
    if direction in HEADINGS:
        word = ("east", "south", "west", "north")[HEADINGS.index(direction)]
        pairs[:, list(world.action_names).index("forward")] = np.asarray(world.state_labels[f"heading {word}"], dtype=bool)
    return pairs


def _turns(world: WorldModel) -> bool:
    """An oriented world, or the product of one with monitors (its states carry no heading)."""
    return is_oriented(world) or (world.description.get("kind") == "minigrid" and {"left", "right", "forward"} <= set(world.action_names))


def heading_actions(world: WorldModel, heading: np.ndarray) -> np.ndarray:
    """int64 [S]: `forward` where the agent faces `heading` (0..3, -1 none), else the turn
    that faces it soonest (`right` when it is behind)."""
    names = list(world.action_names)
    forward, right, left = names.index("forward"), names.index("right"), names.index("left")
    facing = np.asarray(world.direction_of, dtype=np.int64)  # type: ignore[attr-defined]
    turn = (np.asarray(heading, dtype=np.int64) - facing) % 4
    action = np.select([turn == 0, turn == 3], [forward, left], default=right)
    return np.where(np.asarray(heading) >= 0, action, -1).astype(np.int64)


def oriented_actions(world: WorldModel, rule: Any, safe: np.ndarray, *, source: str = "", filename: str = "<spec>") -> np.ndarray | None:
    """The actions `rule` yields in an oriented world, or None when the world is not oriented
    or the rule wants no heading (the generic rule then applies)."""
    if isinstance(rule, PreferTowardsGoal) and _turns(world):
        return _towards_goal(world, safe)  # needs no heading: also over a product's states
    if not is_oriented(world):
        return None
    n_states = world.n_states
    if isinstance(rule, PreferDirection):
        if rule.direction not in HEADINGS:
            raise SpecError(
                diagnostic_at(
                    source,
                    filename,
                    rule.span,
                    f"a MiniGrid agent heads north, east, south or west, not `{rule.direction.word}`",
                    hint="`prefer going north` turns the agent to face north, then moves forward",
                )
            )
        return heading_actions(world, np.full(n_states, HEADINGS.index(rule.direction)))
    if isinstance(rule, PreferAvoiding):
        return heading_actions(world, _around(world, rule))
    if isinstance(rule, PreferAwayFrom):
        label = world.state_labels.get(rule.label)
        if label is None:
            return None  # the generic rule reports the unknown label
        return heading_actions(world, _away(world, np.asarray(label, dtype=bool)))
    return None


def _grid(world: WorldModel) -> tuple[int, int, np.ndarray]:
    return int(world.width), int(world.height), world.cells()  # type: ignore[attr-defined]


def _around(world: WorldModel, rule: PreferAvoiding) -> np.ndarray:
    from shieldlang.synthesis.preferences import AROUND, NEIGHBOURS

    width, height, cells = _grid(world)
    mask = world.state_labels.get("obstacle")
    if mask is None:
        mask = world.state_labels.get("lava")
    heading = np.full(world.n_states, -1, dtype=np.int64)
    if mask is None:
        return heading
    per_cell = np.zeros(width * height, dtype=bool)
    per_cell[cells[np.asarray(mask, dtype=bool)]] = True
    # A cell-level obstacle map: every cell that some state there labels (lava is a cell's).
    padded = np.zeros((height + 2, width + 2), dtype=bool)
    padded[1:-1, 1:-1] = per_cell.reshape(height, width)
    x, y = cells % width, cells // width
    wanted = [HEADINGS.index(d) if d in HEADINGS else -1 for d in AROUND[rule.rotation]]
    for (dr, dc), h in reversed(list(zip(NEIGHBOURS, wanted))):
        near = padded[1 + y + dr, 1 + x + dc]
        heading[near] = h
    return heading


def _away(world: WorldModel, label: np.ndarray) -> np.ndarray:
    width, height, cells = _grid(world)
    distance = np.asarray(world.distance_to(label), dtype=np.float64)
    per_cell = np.full(width * height, -np.inf)
    per_cell[cells] = distance
    x, y = cells % width, cells // width
    best = np.full(world.n_states, -1, dtype=np.int64)
    best_distance = distance.copy()
    for h, (dx, dy) in enumerate(_VECTORS):
        nx, ny = np.clip(x + dx, 0, width - 1), np.clip(y + dy, 0, height - 1)
        there = per_cell[ny * width + nx]
        better = there > best_distance
        best[better] = h
        best_distance = np.where(better, there, best_distance)
    return best


def _towards_goal(world: WorldModel, safe: np.ndarray) -> np.ndarray:
    """The generic shortest-safe-path rule, ties broken forward, right, left, then the rest."""
    from shieldlang.synthesis.preferences import goal_scores

    score = goal_scores(world, safe)
    names = list(world.action_names)
    order = [names.index(n) for n in ("forward", "right", "left")]
    order += [a for a in range(world.n_actions) if a not in order]
    ranked = score[:, order]
    pick = ranked.argmin(axis=1)
    found = np.isfinite(ranked[np.arange(world.n_states), pick])
    return np.where(found, np.asarray(order)[pick], -1).astype(np.int64)
