"""People and other agents: the joint world of the robot and every `agent` of a grid (v2).

docs/rooms.md, "People who move". A grid with agents is a game: a state is the robot's cell
and where every agent is. The agents' positions together form a **configuration**; agents
move whatever the robot does, so the configurations are a Markov chain of their own:

- a walker (`walks CELL, ...`) follows its closed route one cell a step; all walkers share one
  clock, whose phase runs over the least common multiple of their route lengths (two walkers
  on routes of length 40 are always at the same index: 40 configurations, not 1600);
- a wanderer (`wanders in LABEL`) stays or moves to a 4-adjacent free cell of its region, each
  with the same probability; its positions are the cells it can reach from its start.

Every combination of clock phase and wanderer positions is reachable (a wanderer may stay
while the others move), so configurations are numbered densely in mixed radix (clock first,
then the wanderers in spec order) and joint state `q * rows * cols + cell` is the robot in
`cell` with the agents in configuration `q`: the world's states are `Q` copies of the grid.

Each step the robot moves first (every outcome of the robot's own world, slips included),
then every agent; the successors of `(state, action)` are all combinations, with the
product of the robot's and the agents' (uniform) probabilities. The qualitative shield treats
every positive-probability successor as possible: the agents play against the robot.

An agent's name labels the states where the robot stands in the agent's cell (after the
whole step: it walked into the robot, or the robot into it and it stayed), and, as a
transition label of the same name, the moves whose end cell is the agent's cell before the
agent moves (the robot moved into it: a swap is one such move). `never enter NAME` forbids
both. Distances to an agent (`never come within K [moves] of NAME`) are measured per
configuration after the whole step.

Everything is whole-array numpy; only the wanderers' reachable cells take a loop, one
dilation of a rows x cols mask per step of the region's diameter.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from shieldlang.errors import DataError
from shieldlang.lang.spec import AgentSpec, GridLayout
from shieldlang.lang.syntax import Cell
from shieldlang.worlds.geometry import FAR, grid_moves
from shieldlang.worlds.graph import UNREACHED
from shieldlang.worlds.model import LazyReward, WorldModel, describe_state

#: A wanderer's moves: stay, then the 4-neighbourhood (up, right, down, left).
WANDER_STEPS: tuple[Cell, ...] = ((0, 0), (-1, 0), (0, 1), (1, 0), (0, -1))

#: Bytes per transition slot of the joint world (successor, probability, a collision label
#: per agent, the violation and predecessor tables the compiler builds over it): what the
#: size message estimates.
BYTES_PER_SLOT = 40


@dataclass(frozen=True, eq=False)
class AgentMotion:
    """How the agents move, whatever the robot does: configurations `0..Q-1` and their
    successors. `cells[i, q]` is agent `i`'s cell (`row * cols + col`) in configuration `q`;
    `successor[q, j]` / `probability[q, j]` the configurations after one step (slots with
    probability 0 are padding and point back at `q`); `start` the configuration of the
    agents' start cells."""

    names: tuple[str, ...]
    kinds: tuple[str, ...]  # "walks" or "wanders", per agent
    cells: np.ndarray  # int64 [n_agents, Q]
    successor: np.ndarray  # int64 [Q, Kq]
    probability: np.ndarray  # float64 [Q, Kq]
    start: int
    #: int64 [n_agents, Q]: each agent's own position per configuration, a walker's index on
    #: its route (its start is 0), a wanderer's cell (a route may pass a cell twice)
    positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 1), dtype=np.int64))
    #: per agent: its route (walkers, in walking order from the start) or the cells it may
    #: reach (wanderers), as cells `row * cols + col`: what `show` draws
    paths: tuple[tuple[int, ...], ...] = ()

    @property
    def n_configs(self) -> int:
        return int(self.successor.shape[0])

    def describe(self, config: int, cols: int) -> str:
        """ "the person at (3, 3), the dog at (2, 2)": where every agent is in `config`."""
        return ", ".join(
            f"the {name.replace('_', ' ')} at {describe_state(int(self.cells[i, config]), (0, cols))}" for i, name in enumerate(self.names)
        )


@dataclass(frozen=True)
class JointSize:
    """How big the joint world of a layout is, known before any joint array exists."""

    cells: int
    configs: int
    successors: int  # per (state, action): robot outcomes x agent moves

    @property
    def states(self) -> int:
        return self.cells * self.configs

    def bytes(self, n_actions: int) -> int:
        return self.states * n_actions * self.successors * BYTES_PER_SLOT


# ---------------------------------------------------------------- the agents' own motion


def _route(agent: AgentSpec, cols: int) -> np.ndarray:
    """A walker's route as cells, rotated so that its start comes first."""
    assert agent.route is not None
    cells = [r * cols + c for r, c in agent.route]
    start = agent.start[0] * cols + agent.start[1]
    at = cells.index(start) if start in cells else 0
    return np.asarray(cells[at:] + cells[:at], dtype=np.int64)


def _wander_cells(agent: AgentSpec, layout: GridLayout) -> np.ndarray:
    """bool [rows, cols]: the cells a wanderer can reach from its start, stepping between
    4-adjacent free cells of its region (its start is one of them even outside it)."""
    rows, cols = layout.rows, layout.cols
    if agent.region is None:
        raise DataError(f"agent `{agent.name}` has neither a route nor a region")
    allowed = np.asarray(agent.region, dtype=bool).reshape(rows, cols) & ~np.asarray(layout.obstacles, dtype=bool)
    allowed[agent.start] = True
    reached = np.zeros((rows, cols), dtype=bool)
    reached[agent.start] = True
    while True:  # one dilation per step of the region's diameter
        grown = reached.copy()
        grown[1:, :] |= reached[:-1, :]
        grown[:-1, :] |= reached[1:, :]
        grown[:, 1:] |= reached[:, :-1]
        grown[:, :-1] |= reached[:, 1:]
        grown &= allowed
        if (grown == reached).all():
            return reached
        reached = grown


def _wander_moves(reached: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A wanderer's positions (cells, ascending), and per position its successor positions
    and their (uniform) probabilities, `[P, k]` with k the most moves any position has."""
    rows, cols = reached.shape
    cells = np.flatnonzero(reached.reshape(-1))
    position = np.full(rows * cols, -1, dtype=np.int64)
    position[cells] = np.arange(cells.size)
    r, c = np.divmod(cells, cols)
    targets = np.full((cells.size, len(WANDER_STEPS)), -1, dtype=np.int64)
    for j, (dr, dc) in enumerate(WANDER_STEPS):
        rr, cc = r + dr, c + dc
        inside = (rr >= 0) & (rr < rows) & (cc >= 0) & (cc < cols)
        targets[inside, j] = position[rr[inside] * cols + cc[inside]]
    valid = targets >= 0
    # Valid moves first in every row (a stable sort keeps stay first), then cut to the widest.
    order = np.argsort(~valid, axis=1, kind="stable")
    targets = np.take_along_axis(targets, order, axis=1)
    valid = np.take_along_axis(valid, order, axis=1)
    width = int(valid.sum(axis=1).max())
    targets, valid = targets[:, :width], valid[:, :width]
    count = valid.sum(axis=1, keepdims=True)
    own = np.arange(cells.size, dtype=np.int64)[:, None]
    return cells, np.where(valid, targets, own), np.where(valid, 1.0 / count, 0.0)


@dataclass(frozen=True)
class _Component:
    """One digit of a configuration: the walkers' shared clock, or one wanderer."""

    size: int
    successor: np.ndarray  # int64 [size, k]
    probability: np.ndarray  # float64 [size, k]
    start: int


def _components(layout: GridLayout) -> tuple[list[_Component], list[tuple[str, int, np.ndarray, np.ndarray]]]:
    """The digits of a configuration, and per agent (in spec order) its kind, its digit, and
    its cell and own position for each value of that digit (a walker's by clock phase)."""
    cols = layout.cols
    walkers = [a for a in layout.agents if a.route is not None]
    routes = {a.name: _route(a, cols) for a in walkers}
    components: list[_Component] = []
    agents: list[tuple[str, int, np.ndarray, np.ndarray]] = []
    if walkers:
        period = math.lcm(*(int(r.size) for r in routes.values()))
        phase = np.arange(period, dtype=np.int64)
        components.append(_Component(period, ((phase + 1) % period)[:, None], np.ones((period, 1)), 0))
    for agent in layout.agents:
        if agent.route is not None:
            route = routes[agent.name]
            index = np.arange(components[0].size) % route.size
            agents.append(("walks", 0, route[index], index))
        else:
            cells, successor, probability = _wander_moves(_wander_cells(agent, layout))
            start = int(np.searchsorted(cells, agent.start[0] * cols + agent.start[1]))
            agents.append(("wanders", len(components), cells, cells))
            components.append(_Component(int(cells.size), successor, probability, start))
    return components, agents


def joint_size(layout: GridLayout, robot_successors: int | None = None) -> JointSize:
    """The joint world's size, computed from the layout alone (cheap: no joint array), so a
    world too big to build is refused before anything is allocated. `robot_successors`
    defaults to what the layout's slip gives (3 with a slip, else 1)."""
    components, _ = _components(layout) if layout.agents else ([], [])
    if robot_successors is None:
        robot_successors = 3 if layout.slip > 0 else 1
    configs = math.prod(c.size for c in components)
    moves = math.prod(int(c.successor.shape[1]) for c in components)
    return JointSize(layout.rows * layout.cols, configs, robot_successors * moves)


def size_problem(layout: GridLayout, max_states: int) -> str | None:
    """Why the layout's joint world is over `max_states`, in words, or None when it fits."""
    if not layout.agents:
        return None
    size = joint_size(layout)
    if size.states <= max_states:
        return None
    needed = size.bytes(len(layout.directions))
    return (
        f"the robot and its agents have {size.cells:,} cells x {size.configs:,} agent positions = "
        f"{size.states:,} joint states, more than the limit of {max_states:,} (about {_bytes(needed)} to build)"
    )


def size_hint(layout: GridLayout) -> str:
    """How to go past the limit, or avoid it: what the size message's hint says."""
    states = joint_size(layout).states
    return (
        f"if the size is meant, raise the limit: `--max-states {states}` on the command line, "
        f"`load(..., max_states={states})` in Python; or make it smaller: each wanderer multiplies the "
        "states by the cells it can reach, the walkers by the least common multiple of their route lengths"
    )


def _bytes(count: int) -> str:
    value = float(count)
    for unit in ("bytes", "KB", "MB", "GB", "TB"):
        if value < 1000 or unit == "TB":
            return f"{value:,.0f} {unit}"
        value /= 1000
    return f"{value:,.0f} TB"  # pragma: no cover - the loop always returns


def agent_motion(layout: GridLayout) -> AgentMotion:
    """The agents' configurations and their moves (module docstring)."""
    components, agents = _components(layout)
    dims = [c.size for c in components]
    n_configs = math.prod(dims)
    digits = np.indices(dims, dtype=np.int64).reshape(len(dims), n_configs) if dims else np.zeros((0, 1), dtype=np.int64)
    successor = np.zeros((n_configs, 1), dtype=np.int64)
    probability = np.ones((n_configs, 1), dtype=np.float64)
    for i, component in enumerate(components):
        successor = (successor[:, :, None] * component.size + component.successor[digits[i]][:, None, :]).reshape(n_configs, -1)
        probability = (probability[:, :, None] * component.probability[digits[i]][:, None, :]).reshape(n_configs, -1)
    own = np.arange(n_configs, dtype=np.int64)[:, None]
    successor = np.where(probability > 0, successor, own)
    start = int(np.ravel_multi_index([c.start for c in components], dims)) if dims else 0
    cells = np.empty((len(agents), n_configs), dtype=np.int64)
    positions = np.empty((len(agents), n_configs), dtype=np.int64)
    paths: list[tuple[int, ...]] = []
    for index, (kind, digit, digit_cells, digit_positions) in enumerate(agents):
        cells[index] = digit_cells[digits[digit]]
        positions[index] = digit_positions[digits[digit]]
        spec_agent = layout.agents[index]
        if kind == "walks":
            paths.append(tuple(int(c) for c in _route(spec_agent, layout.cols)))
        else:
            paths.append(tuple(int(c) for c in digit_cells))
    return AgentMotion(
        names=tuple(a.name for a in layout.agents),
        kinds=tuple(kind for kind, _, _, _ in agents),
        cells=cells,
        successor=successor,
        probability=probability,
        start=start,
        positions=positions,
        paths=tuple(paths),
    )


# ---------------------------------------------------------------- the joint world


@dataclass(frozen=True, eq=False)
class AgentWorldModel(WorldModel):
    """The joint world: `Q` copies of the grid, one per agent configuration (state
    `q * rows * cols + cell`). Geometry answers (`distance_to`, `neighbour`, `move_ends`)
    are per configuration, so a rule or preference about a label that moves with an agent
    reads where that agent is in each state; static labels read the same in every copy."""

    motion: AgentMotion | None = field(default=None, kw_only=True)

    @property
    def n_configs(self) -> int:
        return 1 if self.motion is None else self.motion.n_configs

    @property
    def agent_names(self) -> tuple[str, ...]:
        """The agents' names: labels that move (the rules' wording reads "the person")."""
        return () if self.motion is None else self.motion.names

    def config_of(self, state: int) -> int:
        """The agents' configuration in joint `state`."""
        return int(state) // self._cells

    def agent_cells(self, state: int) -> dict[str, Cell]:
        """Where every agent is in joint `state`: name -> (row, col)."""
        assert self.motion is not None and self.shape is not None
        q = self.config_of(state)
        cols = self.shape[1]
        return {name: divmod(int(self.motion.cells[i, q]), cols) for i, name in enumerate(self.motion.names)}  # type: ignore[misc]

    def joint_state(self, cell: int, config: int | None = None) -> int:
        """The joint state of the robot in `cell` with the agents in `config` (default: their start)."""
        assert self.motion is not None
        q = self.motion.start if config is None else int(config)
        return q * self._cells + int(cell)

    @property
    def _cells(self) -> int:
        assert self.shape is not None
        return self.shape[0] * self.shape[1]

    def _layers(self, per_state: np.ndarray) -> np.ndarray:
        assert self.shape is not None
        return np.asarray(per_state).reshape(self.n_configs, *self.shape)

    def distance_to(self, target: np.ndarray) -> np.ndarray:
        """int64 [S]: Manhattan distance from the robot's cell to the nearest `target` cell of
        the same configuration (where the agents are after the whole step)."""
        return manhattan_layers(self._layers(np.asarray(target, dtype=bool))).reshape(-1)

    def walking_distance_to(self, target: np.ndarray, limit: int | None = None) -> np.ndarray:
        """int64 [S]: the fewest robot moves (the world's own offsets, through cells that are
        not obstacles) from the robot's cell to the nearest `target` cell of the same
        configuration; `UNREACHED` beyond `limit` moves or where no path is."""
        assert self.shape is not None and self.moves is not None
        obstacle = self.state_labels.get("obstacle")
        free = np.ones(self._cells, dtype=bool) if obstacle is None else ~np.asarray(obstacle[: self._cells], dtype=bool)
        return walking_layers(self._layers(np.asarray(target, dtype=bool)), free.reshape(self.shape), self.moves, limit).reshape(-1)

    def neighbour(self, mask: np.ndarray, offset: Cell) -> np.ndarray | None:
        """bool [S]: whether the cell at `offset` from the robot's is in `mask`, in the same
        configuration (False beyond the edge)."""
        rows, cols = self.shape or (0, 0)
        dr, dc = offset
        padded = np.zeros((self.n_configs, rows + 2, cols + 2), dtype=bool)
        padded[:, 1:-1, 1:-1] = self._layers(np.asarray(mask, dtype=bool))
        return padded[:, 1 + dr : 1 + dr + rows, 1 + dc : 1 + dc + cols].reshape(-1)

    def move_ends(self) -> np.ndarray | None:
        """int64 [S, A]: the joint state each action's move ends in on the grid, the agents
        where they are (whatever the transitions do)."""
        if self.shape is None or self.moves is None:
            return None
        ends, _ = grid_moves(self.shape[0], self.shape[1], self.moves)
        base = np.arange(self.n_configs, dtype=np.int64)[:, None, None] * self._cells
        return (base + ends[None]).reshape(-1, ends.shape[1])

    def state_name(self, state: int) -> str:
        """ "(2, 3) with the person at (3, 3)": the robot's cell and where the agents are."""
        if self.motion is None or self.shape is None:
            return super().state_name(state)
        cell = describe_state(int(state) % self._cells, self.shape)
        return f"{cell} with {self.motion.describe(self.config_of(state), self.shape[1])}"


def manhattan_layers(mask: np.ndarray) -> np.ndarray:
    """int64 [Q, rows, cols]: per layer, the Manhattan distance to the layer's nearest True
    cell (`FAR` in a layer without one). The separable L1 transform of
    `geometry.manhattan_distance`, over every layer at once."""
    g = np.where(mask, np.int64(0), FAR)
    for axis in (2, 1):
        length = g.shape[axis]
        shape = [1, 1, 1]
        shape[axis] = length
        idx = np.arange(length, dtype=np.int64).reshape(shape)
        forward = np.minimum.accumulate(g - idx, axis=axis) + idx
        backward = np.flip(np.minimum.accumulate(np.flip(g + idx, axis=axis), axis=axis), axis=axis) - idx
        g = np.minimum(np.minimum(forward, backward), FAR)
    return g


def walking_layers(mask: np.ndarray, free: np.ndarray, moves: Sequence[Cell | None], limit: int | None = None) -> np.ndarray:
    """int64 [Q, rows, cols]: per layer, the fewest moves (`moves` offsets, every cell of the
    way not an obstacle: `free` [rows, cols]) to the layer's nearest True cell; `UNREACHED`
    where there is none within `limit` moves. One dilation of every layer per distance."""
    layers, rows, cols = mask.shape
    distance = np.where(mask, np.int64(0), UNREACHED)
    frontier = mask.copy()
    reached = mask.copy()
    offsets = [m for m in moves if m is not None and m != (0, 0)]
    level = 0
    while frontier.any() and (limit is None or level < limit):
        level += 1
        grown = np.zeros_like(frontier)
        for dr, dc in offsets:
            # A cell is one move from the frontier when its move by (dr, dc) lands there.
            src = (slice(max(-dr, 0), rows - max(dr, 0)), slice(max(-dc, 0), cols - max(dc, 0)))
            dst = (slice(max(dr, 0), rows + min(dr, 0)), slice(max(dc, 0), cols + min(dc, 0)))
            grown[:, src[0], src[1]] |= frontier[:, dst[0], dst[1]]
        grown &= free[None] & ~reached
        distance[grown] = level
        reached |= grown
        frontier = grown
    return distance


def agent_world_model(robot_world: WorldModel, layout: GridLayout, *, max_states: int | None = None) -> AgentWorldModel:
    """The joint game of the robot's own world (`grid_world_model` without agents: its moves,
    slips, terminals, labels) and `layout.agents` (module docstring).

    `max_states` refuses a joint world over that many states before building it (the
    checker does this with `--max-states`; a DataError here)."""
    if robot_world.shape is None:
        raise DataError("agents move on a grid: this world has no rows and columns")
    rows, cols = robot_world.shape
    n_cells = rows * cols
    if robot_world.n_states != n_cells:
        raise DataError(f"agents need the robot's own grid world ({n_cells} states), not one of {robot_world.n_states}")
    if max_states is not None:
        problem = size_problem(layout, max_states)
        if problem is not None:
            raise DataError(problem, hint=size_hint(layout))
    motion = agent_motion(layout)
    n_configs = motion.n_configs
    n_states = n_configs * n_cells
    n_actions, k_robot = robot_world.n_actions, robot_world.n_successors
    k_agents = int(motion.successor.shape[1])
    dtype = np.int32 if n_states < 2**31 else np.int64

    terminal_cell = np.asarray(robot_world.terminal, dtype=bool)
    robot_next = np.asarray(robot_world.next_state, dtype=np.int64)
    robot_prob = np.asarray(robot_world.probability, dtype=np.float64)
    # [Q, n, A, Kr, Kq]: robot outcome first, agents' move second.
    next_state = (motion.successor[:, None, None, None, :] * n_cells + robot_next[None, :, :, :, None]).astype(dtype)
    probability = robot_prob[None, :, :, :, None] * motion.probability[:, None, None, None, :]
    here = np.arange(n_states, dtype=dtype).reshape(n_configs, n_cells)[:, :, None, None, None]
    # A terminal cell ends the episode: its state stays itself, as in the grid.
    slot_zero = np.zeros((1, 1, 1, k_robot, k_agents), dtype=bool)
    slot_zero[..., 0, 0] = True
    stops = terminal_cell[None, :, None, None, None]
    probability = np.where(stops, np.where(slot_zero, 1.0, 0.0), probability)
    next_state = np.where(stops | (probability <= 0), here, next_state)

    # Collisions: the robot's move ends in the agent's cell before the agent moves (it moved
    # into the agent, a swap among them), as a transition label; after the whole step, as a
    # state label.
    moving = (robot_next != np.arange(n_cells)[:, None, None])[None, :, :, :, None]
    possible = probability > 0
    transition_labels: dict[str, np.ndarray] = {}
    for name, mask in robot_world.transition_labels.items():
        lifted = np.broadcast_to(np.asarray(mask, dtype=bool)[None, :, :, :, None], next_state.shape)
        transition_labels[name] = lifted.reshape(n_states, n_actions, -1).copy()
    state_labels: dict[str, np.ndarray] = {
        name: np.tile(np.asarray(mask, dtype=bool), n_configs) for name, mask in robot_world.state_labels.items()
    }
    for index, name in enumerate(motion.names):
        before = motion.cells[index]  # [Q]
        into = (robot_next[None, :, :, :, None] == before[:, None, None, None, None]) & moving & possible
        transition_labels[name] = into.reshape(n_states, n_actions, -1)
        there = np.zeros((n_configs, n_cells), dtype=bool)
        there[np.arange(n_configs), before] = True
        state_labels[name] = there.reshape(-1)

    shape5 = next_state.shape

    # `reward NAME N` for an agent: paid on every step in which the robot runs into it (moves
    # into its cell, is walked into, or they swap), the two ways `never enter NAME` forbids.
    agent_rewards = {name: float(value) for name, value in layout.rewards.items() if name in motion.names and value}

    def reward_table() -> np.ndarray:
        lifted = np.broadcast_to(np.asarray(robot_world.reward, dtype=np.float64)[None, :, :, :, None], shape5)
        table = np.where(possible, lifted, 0.0).reshape(n_states, n_actions, -1)
        if agent_rewards:
            successors = next_state.reshape(n_states, n_actions, -1)
            live = (possible & ~stops).reshape(n_states, n_actions, -1)
            for name, value in agent_rewards.items():
                met = transition_labels[name] | state_labels[name][successors]
                table = table + np.where(met & live, value, 0.0)
        return table

    bump = None if robot_world.bump is None else np.tile(np.asarray(robot_world.bump, dtype=bool), (n_configs, 1))
    crash = None if robot_world.crash is None else np.tile(np.asarray(robot_world.crash, dtype=bool), n_configs)
    display: dict[str, Any] = {**dict(robot_world.display), "agents": agents_meta(motion)}
    return AgentWorldModel(
        next_state=next_state.reshape(n_states, n_actions, -1),
        probability=probability.reshape(n_states, n_actions, -1),
        reward=cast(np.ndarray, LazyReward(reward_table)),
        terminal=np.tile(terminal_cell, n_configs),
        start=(motion.start * n_cells + np.asarray(robot_world.start, dtype=np.int64)).astype(np.int64),
        action_names=robot_world.action_names,
        state_labels=state_labels,
        transition_labels=transition_labels,
        bump=bump,
        shape=(rows, cols),
        moves=robot_world.moves,
        crash=crash,
        regions=robot_world.regions,
        description=robot_world.description,
        display=display,
        cell_of=np.tile(np.arange(n_cells, dtype=np.int64), n_configs),
        motion=motion,
    )


def agents_meta(motion: AgentMotion) -> dict[str, Any]:
    """The artifact's `meta["agents"]`: enough to name and draw every state without the spec
    (joint state `q * rows * cols + cell`; `cells[i][q]` agent i's cell in configuration q)."""
    return {
        "names": list(motion.names),
        "kinds": list(motion.kinds),
        "configs": motion.n_configs,
        "cells": motion.cells.tolist(),
        "paths": [list(p) for p in motion.paths],
    }
