"""A brute-force reference for worlds with moving agents: the safety game written out with
plain Python loops, from the layout alone (no world model, no numpy arrays of transitions).

A state is `(robot cell, positions)`, a walker's position being its index on its route and a
wanderer's its cell; states are those reachable from the start configuration with the robot
anywhere. Each step the robot moves (every outcome of its move: a slip goes to either side),
then every agent makes each of its possible moves. The robot enters an agent when its move
ends in the agent's cell before the agent moves (it moved into it; a swap is one case), or
after the whole step they share a cell. `never come within K [moves] of NAME` is judged after
the whole step. The winning region is the greatest fixed point, by repeated sweeps.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

from shieldlang.lang.spec import GridLayout
from shieldlang.lang.syntax import Direction

Cell = tuple[int, int]
State = tuple[Cell, tuple[object, ...]]


@dataclass(frozen=True)
class Rule:
    """`never enter obstacle` (kind "obstacle"), `never enter NAME` ("enter"), `never come
    within K of NAME` ("within", Manhattan) or `... K moves of NAME` ("walking"), `never
    leave grid` ("grid")."""

    kind: str
    agent: str = ""
    distance: int = 0


def robot_outcomes(layout: GridLayout, cell: Cell, direction: Direction) -> list[tuple[Cell, bool]]:
    """Where the robot may end, and whether that outcome bumped the edge (docs/rooms.md:
    a cardinal move slips to either perpendicular side with P / 2)."""
    dr, dc = direction.offset
    offsets = [(dr, dc)]
    if layout.slip > 0 and direction.is_cardinal:
        offsets = ([(dr, dc)] if layout.slip < 1 else []) + [(dc, -dr), (-dc, dr)]
    out = []
    for odr, odc in offsets:
        r, c = cell[0] + odr, cell[1] + odc
        if 0 <= r < layout.rows and 0 <= c < layout.cols:
            out.append(((r, c), False))
        else:
            out.append((cell, (odr, odc) != (0, 0)))
    return out


def _free(layout: GridLayout, cell: Cell) -> bool:
    return not bool(layout.obstacles[cell])


def agent_moves(layout: GridLayout, index: int, position: object) -> list[object]:
    """Every position agent `index` may take next."""
    agent = layout.agents[index]
    if agent.route is not None:
        assert isinstance(position, int)
        return [(position + 1) % len(_route(layout, index))]
    assert isinstance(position, tuple) and agent.region is not None
    moves: list[object] = [position]
    r, c = position
    for dr, dc in ((-1, 0), (0, 1), (1, 0), (0, -1)):
        nr, nc = r + dr, c + dc
        if 0 <= nr < layout.rows and 0 <= nc < layout.cols and agent.region[nr, nc] and _free(layout, (nr, nc)):
            moves.append((nr, nc))
    return moves


def _route(layout: GridLayout, index: int) -> list[Cell]:
    agent = layout.agents[index]
    assert agent.route is not None
    route = [tuple(c) for c in agent.route]
    at = route.index(tuple(agent.start)) if tuple(agent.start) in route else 0
    return route[at:] + route[:at]  # type: ignore[return-value]


def agent_cell(layout: GridLayout, index: int, position: object) -> Cell:
    if layout.agents[index].route is not None:
        assert isinstance(position, int)
        return _route(layout, index)[position]
    assert isinstance(position, tuple)
    return position  # type: ignore[return-value]


def start_positions(layout: GridLayout) -> tuple[object, ...]:
    return tuple(0 if a.route is not None else tuple(a.start) for a in layout.agents)


def configurations(layout: GridLayout) -> list[tuple[object, ...]]:
    """Every agent configuration reachable from the start one (a plain worklist)."""
    first = start_positions(layout)
    seen = {first}
    todo = [first]
    while todo:
        config = todo.pop()
        for following in _config_moves(layout, config):
            if following not in seen:
                seen.add(following)
                todo.append(following)
    return sorted(seen, key=repr)


def _config_moves(layout: GridLayout, config: tuple[object, ...]) -> Iterator[tuple[object, ...]]:
    combos: list[tuple[object, ...]] = [()]
    for index, position in enumerate(config):
        combos = [c + (m,) for c in combos for m in agent_moves(layout, index, position)]
    yield from combos


def _walking(layout: GridLayout, start: Cell, target: Cell, limit: int) -> int:
    """Fewest robot moves from `start` to `target` through non-obstacle cells (the target
    may be anything), or limit + 1 when more than `limit`."""
    if start == target:
        return 0
    if not _free(layout, start):
        return limit + 1
    frontier, seen = [start], {start}
    for level in range(1, limit + 1):
        following = []
        for cell in frontier:
            for d in layout.directions:
                dr, dc = d.offset
                r, c = cell[0] + dr, cell[1] + dc
                if not (0 <= r < layout.rows and 0 <= c < layout.cols) or (r, c) in seen:
                    continue
                if (r, c) == target:
                    return level
                seen.add((r, c))
                if _free(layout, (r, c)):
                    following.append((r, c))
        frontier = following
    return limit + 1


def _bad_state(layout: GridLayout, rules: Sequence[Rule], robot: Cell, config: tuple[object, ...]) -> bool:
    names = [a.name for a in layout.agents]
    for rule in rules:
        if rule.kind == "obstacle" and not _free(layout, robot):
            return True
        if rule.kind in ("enter", "within", "walking"):
            where = agent_cell(layout, names.index(rule.agent), config[names.index(rule.agent)])
            if rule.kind == "enter" and where == robot:
                return True
            if rule.kind == "within" and abs(where[0] - robot[0]) + abs(where[1] - robot[1]) <= rule.distance:
                return True
            if rule.kind == "walking" and _walking(layout, robot, where, rule.distance) <= rule.distance:
                return True
    return False


@dataclass
class Game:
    """The explicit game: per state and action, its successors, and whether the move itself
    is forbidden (it bumps under `never leave grid`, or moves into an agent's cell)."""

    states: list[State]
    terminal: dict[State, bool]
    bad: dict[State, bool]
    successors: dict[tuple[State, int], list[State]]
    forbidden: dict[tuple[State, int], bool]


def build_game(layout: GridLayout, rules: Sequence[Rule]) -> Game:
    names = [a.name for a in layout.agents]
    entered = [names.index(r.agent) for r in rules if r.kind == "enter"]
    leave_grid = any(r.kind == "grid" for r in rules)
    states: list[State] = []
    terminal: dict[State, bool] = {}
    bad: dict[State, bool] = {}
    successors: dict[tuple[State, int], list[State]] = {}
    forbidden: dict[tuple[State, int], bool] = {}
    configs = configurations(layout)
    for config in configs:
        for r in range(layout.rows):
            for c in range(layout.cols):
                state: State = ((r, c), config)
                states.append(state)
                terminal[state] = bool(layout.obstacles[r, c] or layout.goals[r, c])
                bad[state] = _bad_state(layout, rules, (r, c), config)
    for state in states:
        robot, config = state
        for a, direction in enumerate(layout.directions):
            if terminal[state]:
                successors[(state, a)] = [state]
                forbidden[(state, a)] = False
                continue
            found: list[State] = []
            broke = False
            for end, bumped in robot_outcomes(layout, robot, direction):
                if bumped and leave_grid:
                    broke = True
                for index in entered:
                    if end != robot and end == agent_cell(layout, index, config[index]):
                        broke = True
                for following in _config_moves(layout, config):
                    found.append((end, following))
            successors[(state, a)] = found
            forbidden[(state, a)] = broke
    return Game(states, terminal, bad, successors, forbidden)


def solve(game: Game) -> tuple[dict[State, bool], dict[tuple[State, int], bool]]:
    """The winning region and the safe actions, as docs/design.md defines them: in the
    winning region a move is safe when it is allowed and every successor stays winning;
    elsewhere when it is allowed and no successor is bad."""
    winning = {s: not game.bad[s] for s in game.states}
    n_actions = len({a for _, a in game.successors})
    changed = True
    while changed:
        changed = False
        for s in game.states:
            if not winning[s] or game.terminal[s]:
                continue
            if not any(not game.forbidden[(s, a)] and all(winning[t] for t in game.successors[(s, a)]) for a in range(n_actions)):
                winning[s] = False
                changed = True
    safe: dict[tuple[State, int], bool] = {}
    for s in game.states:
        for a in range(n_actions):
            allowed = not game.forbidden[(s, a)]
            if winning[s]:
                safe[(s, a)] = allowed and all(winning[t] for t in game.successors[(s, a)])
            else:
                safe[(s, a)] = allowed and not any(game.bad[t] for t in game.successors[(s, a)])
    return winning, safe


def robot_distribution(layout: GridLayout, cell: Cell, direction: Direction) -> list[tuple[Cell, float]]:
    """The robot's outcomes with their probabilities (meant 1 - P, each side P / 2)."""
    outcomes = robot_outcomes(layout, cell, direction)
    if len(outcomes) == 1:
        return [(outcomes[0][0], 1.0)]
    weights = ([1.0 - layout.slip] if layout.slip < 1 else []) + [layout.slip / 2, layout.slip / 2]
    return [(end, w) for (end, _), w in zip(outcomes, weights)]


def min_collision_probability(layout: GridLayout, agent: str, sweeps: int = 3000) -> dict[State, float]:
    """Per state, the least probability over the robot's policies of ever running into `agent`
    (moving into its cell, being walked into, swapping), the agents moving uniformly: value
    iteration from 0, plain loops. Terminal states other than collisions count 0."""
    names = [a.name for a in layout.agents]
    index = names.index(agent)
    game = build_game(layout, [Rule("enter", agent)])
    value = {s: (1.0 if game.bad[s] else 0.0) for s in game.states}
    transitions: dict[tuple[State, int], list[tuple[State, float, bool]]] = {}
    for state in game.states:
        robot, config = state
        for a, direction in enumerate(layout.directions):
            rows: list[tuple[State, float, bool]] = []
            if not game.terminal[state]:
                moves = list(_config_moves(layout, config))
                for end, p_robot in robot_distribution(layout, robot, direction):
                    into = end != robot and end == agent_cell(layout, index, config[index])
                    for following in moves:
                        rows.append(((end, following), p_robot / len(moves), into))
            transitions[(state, a)] = rows
    for _ in range(sweeps):
        changed = 0.0
        for state in game.states:
            if game.bad[state] or game.terminal[state]:
                continue
            best = min(
                sum(p * (1.0 if into else value[t]) for t, p, into in transitions[(state, a)]) for a in range(len(layout.directions))
            )
            changed = max(changed, abs(best - value[state]))
            value[state] = best
        if changed < 1e-13:
            break
    return value
