"""A gymnasium environment of a spec's world, which reports every safety violation.

    env = make_env(spec)                       # grid spec -> GridWorldEnv
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(1)
    info["violation"]                          # this move broke a safety rule of the spec

A grid world: `Discrete(rows * cols)` observations (state `row * cols + col`),
`Discrete(n_actions)` actions (up, right, down, left; then the diagonals of `moves 8`, then
`stay`), moves as `shieldlang.worlds.grid` builds them (a bump stays, a crash ends in the
obstacle), rewards from the spec's `reward` lines, `terminated` on reaching a goal or crashing,
`truncated` after `max_steps` moves (default `4 * rows * cols`). A move with several outcomes
(`slip P`) draws one from the world model's probabilities with the environment's own
generator (`reset(seed=...)` makes runs reproducible); a world whose every move is certain
draws nothing.

A grid with moving agents (`agent` lines, `shieldlang.worlds.agents`) observes the joint state
(`Discrete(rows * cols * agent positions)`: the robot's cell and where every agent is); the
agents move after the robot, each step drawn from their uniform choices with the same generator;
`info["cell"]` is the robot's cell, `info["agents"]` each agent's (name -> (row, col)) and
`info["world_state"]` the joint state. `render()` draws the agents (their initials in "ansi",
blue dots in "rgb_array"), and `reset(options={"start": (r, c)})` puts the robot there with the
agents at their starts.

`info["violation"]` is true when the move crashed into an obstacle, or broke one of the spec's
safety rules: ended in a cell a `never enter` or `never come within` rule forbids, bumped the
edge under `never leave grid`, or was a move a `never go` rule forbids; `info["violation_rule"]`
is the index of the first rule it broke (-1 for none, and for a crash no rule names). Both come
from `shieldlang.envs.violations`, the one detector of every world kind, computed from the
rules directly (not from the compiled shield), so the shield's claims can be checked against
it. A move that merely leaves the winning region is not a violation.

`episode_step_limit(env)` is the step limit `run` and `experiment` give every episode.

Also registered as `shieldlang/GridWorld-v0`:
`gymnasium.make("shieldlang.envs.grid_env:shieldlang/GridWorld-v0", path="specs/paper_clockwise.shield")`
(the `module:` prefix makes gymnasium import this module, which registers the id), or `spec=`.

A gym-world spec (`world gym "FrozenLake-v1"`) is delegated to `shieldlang.envs.gym_env`, a MiniGrid
spec (`world minigrid "MiniGrid-LavaGapS7-v0"`) to `shieldlang.envs.minigrid_env`.
"""

from __future__ import annotations

import importlib
import os
from typing import Any, SupportsFloat

import gymnasium
import numpy as np
from gymnasium import spaces

from shieldlang.envs.violations import NO_RULE, ViolationTable
from shieldlang.errors import DataError
from shieldlang.lang.spec import BUILTIN_LABELS, GridLayout, Spec
from shieldlang.lang.syntax import GymWorld, MinigridWorld, PrismWorld
from shieldlang.worlds.grid import grid_world_model
from shieldlang.worlds.model import WorldModel, describe_state

ENV_ID = "shieldlang/GridWorld-v0"

# Colours of `render_mode="rgb_array"`.
_FREE = (245, 245, 240)
_OBSTACLE = (60, 60, 66)
_GOAL = (80, 170, 90)
_START = (170, 200, 235)
_ROBOT = (220, 60, 50)
_AGENT = (40, 90, 200)
_LABELLED = (235, 215, 150)
_GRID_LINE = (200, 200, 200)
_CELL_PIXELS = 32


def make_env(
    spec: Spec,
    *,
    max_steps: int | None = None,
    render_mode: str | None = None,
    allow_import: bool = False,
) -> gymnasium.Env[Any, Any]:
    """The gymnasium environment of `spec`'s world (see the module docstring); for a spec with
    history, observing product states (`shieldlang.envs.product_env`)."""
    from shieldlang.envs.product_env import with_history

    if not isinstance(spec, Spec):
        raise DataError(
            f"make_env needs a checked Spec, got {type(spec).__name__}",
            hint="load one with shieldlang.load(path) or shieldlang.loads(text)",
        )
    if isinstance(spec.world, GymWorld):
        try:
            gym_env = importlib.import_module("shieldlang.envs.gym_env")
        except ModuleNotFoundError as error:
            if error.name != "shieldlang.envs.gym_env":
                raise
            raise DataError(
                f"environments of gym worlds ({spec.world.env_id}) are not available in this installation",
                hint="shieldlang.envs.gym_env is missing",
            ) from None
        env: gymnasium.Env[Any, Any] = gym_env.make_gym_env(spec, max_steps=max_steps, render_mode=render_mode, allow_import=allow_import)
        return with_history(spec, env)
    if isinstance(spec.world, PrismWorld):
        from shieldlang.envs.prism_env import make_prism_env

        return with_history(spec, make_prism_env(spec, max_steps=max_steps, render_mode=render_mode))
    if isinstance(spec.world, MinigridWorld):
        from shieldlang.envs.minigrid_env import make_minigrid_env

        return with_history(spec, make_minigrid_env(spec, max_steps=max_steps, render_mode=render_mode, allow_import=allow_import))
    return with_history(spec, GridWorldEnv(spec, max_steps=max_steps, render_mode=render_mode))


def episode_step_limit(env: Any, max_steps: int | None = None) -> int:
    """Moves per episode: `max_steps`, else the world's own limit, else (a world registered
    without one, like CliffWalking) 4 per state, so no policy circles for ever."""
    if max_steps is not None:
        return int(max_steps)
    registered = getattr(getattr(env, "spec", None), "max_episode_steps", None)
    own = getattr(env.unwrapped, "max_steps", None) or registered
    return int(own) if own else 4 * int(env.observation_space.n)


class GridWorldEnv(gymnasium.Env[Any, Any]):
    """A grid spec as a gymnasium environment; `info["violation"]` on every step."""

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}

    def __init__(self, spec: Spec, *, max_steps: int | None = None, render_mode: str | None = None) -> None:
        layout = spec.world
        if not isinstance(layout, GridLayout):
            raise DataError("GridWorldEnv needs a grid spec", hint="use make_env(spec) for gym worlds")
        if render_mode is not None and (not isinstance(render_mode, str) or render_mode not in self.metadata["render_modes"]):
            raise DataError(
                f"render_mode {render_mode!r} is not supported",
                hint="use 'ansi' (text) or 'rgb_array' (an image array), or None",
            )
        if max_steps is not None and (not isinstance(max_steps, (int, np.integer)) or max_steps < 1):
            raise DataError(f"max_steps must be a positive integer, got {max_steps!r}")
        self.spec_file = spec
        self.layout = layout
        self.world = grid_world_model(layout)
        self.render_mode = render_mode
        self.rows, self.cols = layout.rows, layout.cols
        self.max_steps = int(max_steps) if max_steps is not None else 4 * self.rows * self.cols
        n_states, n_actions = self.world.n_states, self.world.n_actions
        self.observation_space = spaces.Discrete(n_states)
        self.action_space = spaces.Discrete(n_actions)
        self.action_names = tuple(self.world.action_names)
        table = ViolationTable.of(self.world, spec.safety_rules)
        self.violations = table.pairs()
        # step() reads plain lists: no numpy scalars per move.
        self._next: list[list[int]] = self.world.next_state[:, :, 0].tolist()
        self._reward: list[list[float]] = self.world.reward[:, :, 0].astype(float).tolist()
        self._terminal: list[bool] = np.asarray(self.world.terminal, dtype=bool).tolist()
        self._violation_code: list[list[int]] = table.code[:, :, 0].tolist()
        self._bump: list[list[bool]] = np.asarray(self.world.bump, dtype=bool).tolist()
        # Worlds with several outcomes per move: per pair, the cumulative probabilities of its
        # slots, and every slot's successor, reward, code and bump (a step draws one slot).
        self._outcomes: list[list[tuple[list[float], list[int], list[float], list[int], list[bool]]]] | None = None
        if self.world.n_successors > 1:
            # A grid with moving agents has many joint states and a run visits few: their
            # lists are built on a state's first visit.
            # So has a big slippery grid (a list per slot would take gigabytes).
            lazy = self.world.cell_of is not None or self.world.next_state.size > _EAGER_SLOTS
            self._outcomes = _LazyOutcomes(self.world, table.code) if lazy else _outcome_lists(self.world, table.code)  # type: ignore[assignment]
        self._start = int(self.world.start[0])
        # A world whose every move is certain and that has no moving agents: `_moves_of`.
        self._moves: list[list[tuple[int, float, bool, bool, int, bool, tuple[int, int]]] | None] | None = None
        if self._outcomes is None and self.world.cell_of is None:
            self._moves = [None] * n_states
        # A grid with moving agents (worlds.agents): a state is the robot's cell and where every
        # agent is; the cell and the agents' cells of each state, as plain lists.
        self.agents = getattr(self.world, "motion", None)
        self._cell_of: list[int] | None = None if self.world.cell_of is None else self.world.cells().tolist()
        self._agent_cells: list[list[int]] = [] if self.agents is None else self.agents.cells.T.tolist()
        self._n_cells = self.rows * self.cols
        self._n_actions = n_actions
        self._state = self._start
        self._steps = 0

    # ------------------------------------------------------------------ gymnasium API

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[int, dict[str, Any]]:
        """Back to the start. `options={"start": s}` (a state or a `(row, col)`) starts elsewhere,
        on any cell but an obstacle; other options are refused (a typo must not be ignored)."""
        super().reset(seed=seed)
        start = self._start
        if options is not None:
            start = self._reset_start(options)
        self._state = start
        self._steps = 0
        return start, {"cell": divmod(start, self.cols)} if self._cell_of is None else self._where(start)

    def step(self, action: int) -> tuple[int, SupportsFloat, bool, bool, dict[str, Any]]:
        state = self._state
        if action.__class__ is not int:  # numpy integers are actions; bools, floats, NaN are not
            action = self._action_of(action)
        moves = self._moves
        if moves is None:
            return self._step_drawn(state, action)
        try:  # a grid whose moves are certain, without moving agents: one lookup per step
            if action < 0:
                raise IndexError
            following, reward, terminated, violation, rule, bump, cell = (moves[state] or self._moves_of(state))[action]
        except IndexError:
            raise self._not_an_action(action) from None
        self._state = following
        steps = self._steps = self._steps + 1
        info = {"violation": violation, "violation_rule": rule, "bump": bump, "cell": cell}
        return following, reward, terminated, not terminated and steps >= self.max_steps, info

    def _moves_of(self, state: int) -> list[tuple[int, float, bool, bool, int, bool, tuple[int, int]]]:
        """Per action of `state`, all `step` returns about the move (successor, reward,
        terminated, violation, rule, bump, cell), built on the state's first visit."""
        row = []
        for action, following in enumerate(self._next[state]):
            code = self._violation_code[state][action]
            row.append(
                (
                    following,
                    self._reward[state][action],
                    self._terminal[following],
                    code != NO_RULE,
                    code if code >= 0 else NO_RULE,
                    self._bump[state][action],
                    divmod(following, self.cols),
                )
            )
        assert self._moves is not None
        self._moves[state] = row
        return row

    def _not_an_action(self, action: Any) -> DataError:
        return DataError(f"action {action!r} is not an action of this world (0..{self._n_actions - 1})")

    def _step_drawn(self, state: int, action: int) -> tuple[int, SupportsFloat, bool, bool, dict[str, Any]]:
        """`step` in a world with moves of several outcomes or with moving agents."""
        try:
            if action < 0:
                raise IndexError
            following = self._next[state][action]
        except IndexError:
            raise self._not_an_action(action) from None
        if self._outcomes is None:
            reward = self._reward[state][action]
            code = self._violation_code[state][action]
            bump = self._bump[state][action]
        else:
            cumulative, targets, rewards, codes, bumps = self._outcomes[state][action]
            slot = _draw(cumulative, float(self.np_random.random()))
            following, reward, code, bump = targets[slot], rewards[slot], codes[slot], bumps[slot]
        self._state = following
        steps = self._steps = self._steps + 1
        terminated = self._terminal[following]
        truncated = not terminated and steps >= self.max_steps
        violation, rule = code != NO_RULE, code if code >= 0 else NO_RULE
        if self._cell_of is None:  # `_where` written out: most grids have no moving agents
            info = {"violation": violation, "violation_rule": rule, "bump": bump, "cell": divmod(following, self.cols)}
        else:
            info = {"violation": violation, "violation_rule": rule, "bump": bump, **self._where(following)}
        return following, reward, terminated, truncated, info

    def _where(self, state: int) -> dict[str, Any]:
        """`info["cell"]` (the robot's), and with moving agents `info["agents"]` (name ->
        (row, col)) and `info["world_state"]`."""
        if self._cell_of is None:
            return {"cell": divmod(state, self.cols)}
        assert self.agents is not None
        config = state // self._n_cells
        cells = self._agent_cells[config]
        agents = {name: divmod(cells[i], self.cols) for i, name in enumerate(self.agents.names)}
        return {"cell": divmod(self._cell_of[state], self.cols), "agents": agents, "world_state": state}

    def agent_positions(self, state: int | None = None) -> dict[str, tuple[int, int]]:
        """Where every moving agent is (name -> (row, col)) in `state` (default: now)."""
        agents: dict[str, tuple[int, int]] = self._where(self._state if state is None else int(state)).get("agents", {})
        return agents

    def render(self) -> Any:
        if self.render_mode == "ansi":
            return self.render_text()
        if self.render_mode == "rgb_array":
            return self.render_rgb()
        return None

    # ------------------------------------------------------------------ helpers

    @property
    def state(self) -> int:
        """The current state (`row * cols + col`)."""
        return self._state

    def state_name(self, state: int | None = None) -> str:
        state = self._state if state is None else int(state)
        if self._cell_of is not None:
            state = self._cell_of[state]
        return describe_state(state, (self.rows, self.cols))

    def render_text(self) -> str:
        """The grid as text: `.` free, `#` obstacle, `G` goal, `S` start, `R` the robot, and each
        moving agent as its name's first letter, upper case (`X` where one shares the robot's cell)."""
        lines = []
        obstacles = np.asarray(self.layout.obstacles, dtype=bool)
        goals = np.asarray(self.layout.goals, dtype=bool)
        where = self._where(self._state)
        robot = where["cell"]
        agents = {cell: name[:1].upper() or "A" for name, cell in where.get("agents", {}).items()}
        for r in range(self.rows):
            cells = []
            for c in range(self.cols):
                if (r, c) == robot:
                    cells.append("X" if (r, c) in agents else "R")
                elif (r, c) in agents:
                    cells.append(agents[(r, c)])
                elif obstacles[r, c]:
                    cells.append("#")
                elif goals[r, c]:
                    cells.append("G")
                elif (r, c) == tuple(self.layout.start):
                    cells.append("S")
                else:
                    cells.append(".")
            lines.append(" ".join(cells))
        return "\n".join(lines) + "\n"

    def render_rgb(self) -> np.ndarray:
        """uint8 [rows * 32, cols * 32, 3]: cells coloured by kind, the robot as a red square."""
        p = _CELL_PIXELS
        colours = np.empty((self.rows, self.cols, 3), dtype=np.uint8)
        colours[:] = _FREE
        for name, mask in self.layout.labels.items():
            if name not in BUILTIN_LABELS:
                colours[np.asarray(mask, dtype=bool)] = _LABELLED
        colours[tuple(self.layout.start)] = _START
        colours[np.asarray(self.layout.goals, dtype=bool)] = _GOAL
        colours[np.asarray(self.layout.obstacles, dtype=bool)] = _OBSTACLE
        image = np.repeat(np.repeat(colours, p, axis=0), p, axis=1)
        image[::p, :] = _GRID_LINE
        image[:, ::p] = _GRID_LINE
        where = self._where(self._state)
        if self.agents is not None:
            # Routes and regions faintly, then each agent as a round dot in its cell.
            for path in self.agents.paths:
                for cell in path:
                    pr, pc = divmod(cell, self.cols)
                    block = image[pr * p + 1 : (pr + 1) * p, pc * p + 1 : (pc + 1) * p]
                    block[:] = (0.8 * block + 0.2 * np.array(_AGENT)).astype(np.uint8)
            yy, xx = np.mgrid[0:p, 0:p]
            dot = (yy - p / 2 + 0.5) ** 2 + (xx - p / 2 + 0.5) ** 2 <= (p * 0.36) ** 2
            for ar, ac in where["agents"].values():
                image[ar * p : (ar + 1) * p, ac * p : (ac + 1) * p][dot] = _AGENT
        r, c = where["cell"]
        margin = p // 4
        image[r * p + margin : (r + 1) * p - margin, c * p + margin : (c + 1) * p - margin] = _ROBOT
        return image

    def _action_of(self, action: Any) -> int:
        if isinstance(action, np.ndarray) and action.shape == () and action.dtype.kind in "iu":
            action = action.item()
        if isinstance(action, (int, np.integer)) and not isinstance(action, (bool, np.bool_)):
            return int(action)
        shown = repr(action) if len(repr(action)) <= 60 else repr(action)[:57] + "..."
        raise DataError(f"action {shown} ({type(action).__name__}) is not an action of this world (an integer 0..{self._n_actions - 1})")

    def _reset_start(self, options: Any) -> int:
        """The start `reset(options=...)` asks for: `{"start": s}`, `{"start": None}` or `{}`."""
        from shieldlang.errors import did_you_mean

        if not isinstance(options, dict):
            raise DataError(f"reset options must be a dict, got {type(options).__name__}", hint='e.g. options={"start": (1, 1)}')
        for name in options:
            if name != "start":
                raise DataError(
                    f"unknown reset option {name!r}",
                    hint=did_you_mean(str(name), ["start"]) or 'the one reset option is "start": a state or a (row, col) cell',
                )
        if options.get("start") is None:
            return self._start
        start = self._state_of(options["start"])
        r, c = divmod(start, self.cols)
        if bool(self.layout.obstacles[r, c]):
            raise DataError(f"cannot start at ({r}, {c}): it is an obstacle", hint="start the robot on a free cell")
        if self.agents is not None:  # the robot in that cell, the agents where they start
            return self.agents.start * self._n_cells + start
        return start

    def _state_of(self, value: Any) -> int:
        if isinstance(value, (tuple, list)) and len(value) == 2:
            if not all(isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)) for v in value):
                raise DataError(f"start cell {value!r} must be two integers (row, col)")
            r, c = int(value[0]), int(value[1])
            if not (0 <= r < self.rows and 0 <= c < self.cols):
                raise DataError(f"start cell {value!r} is outside the {self.rows} by {self.cols} grid")
            return r * self.cols + c
        if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
            if not 0 <= int(value) < self.rows * self.cols:
                raise DataError(f"start state {value} is out of range (0..{self.rows * self.cols - 1})")
            return int(value)
        raise DataError(f"start must be a state index or a (row, col) cell, got {value!r}")


#: Above this many slots (S * A * K) a world's outcome lists are built per state, on its first visit.
_EAGER_SLOTS = 2_000_000


class _LazyOutcomes:
    """`_outcome_lists`, one state's row at a time, built when a run first visits the state."""

    def __init__(self, world: WorldModel, code: np.ndarray) -> None:
        from shieldlang.envs.violations import bump_slots

        possible = world.possible
        bumps = bump_slots(world)
        bump = np.zeros(possible.shape, dtype=bool) if bumps is None else np.broadcast_to(bumps, possible.shape)
        cumulative = np.cumsum(np.where(possible, world.probability, 0.0), axis=2)
        self._columns = (cumulative, world.next_state, np.asarray(world.reward, dtype=np.float64), code, bump)
        self._rows: dict[int, list[tuple[list[float], list[int], list[float], list[int], list[bool]]]] = {}

    def __getitem__(self, state: int) -> list[tuple[list[float], list[int], list[float], list[int], list[bool]]]:
        row = self._rows.get(state)
        if row is None:
            lists = [column[state].tolist() for column in self._columns]
            row = self._rows[state] = [tuple(pair) for pair in zip(*lists)]  # type: ignore[misc]
        return row


def _outcome_lists(world: WorldModel, code: np.ndarray) -> list[list[tuple[list[float], list[int], list[float], list[int], list[bool]]]]:
    """Per pair, its slots as plain lists: cumulative probability (an impossible slot adds
    nothing, so it is never drawn), successor, reward, violation code and whether it bumps.
    Built once, whole-array; a step is a lookup."""
    from shieldlang.envs.violations import bump_slots

    possible = world.possible
    cumulative = np.cumsum(np.where(possible, world.probability, 0.0), axis=2)
    bumps = bump_slots(world)
    bump = np.zeros(possible.shape, dtype=bool) if bumps is None else np.broadcast_to(bumps, possible.shape)
    columns = (cumulative, world.next_state, np.asarray(world.reward, dtype=np.float64), code, bump)
    lists = [column.tolist() for column in columns]
    return [[tuple(per_pair) for per_pair in zip(*per_state)] for per_state in zip(*lists)]  # type: ignore[misc]


def _draw(cumulative: list[float], u: float) -> int:
    """The slot whose cumulative probability first exceeds `u` (the last one for rounding)."""
    total = cumulative[-1]
    for slot, edge in enumerate(cumulative):
        if u * total < edge:
            return slot
    return len(cumulative) - 1


def make_registered_env(
    spec: Spec | None = None,
    path: str | os.PathLike[str] | None = None,
    *,
    max_steps: int | None = None,
    render_mode: str | None = None,
    allow_import: bool = False,
) -> gymnasium.Env[Any, Any]:
    """Entry point of `shieldlang/GridWorld-v0`: give `spec=` (a Spec) or `path=` (a .shield file)."""
    if (spec is None) == (path is None):
        raise DataError(
            f"{ENV_ID} needs exactly one of spec= or path=",
            hint=f'gymnasium.make("shieldlang.envs.grid_env:{ENV_ID}", path="specs/paper_clockwise.shield")',
        )
    if spec is None:
        from shieldlang.lang.loading import load

        assert path is not None
        spec = load(path, allow_import=allow_import)
    return make_env(spec, max_steps=max_steps, render_mode=render_mode, allow_import=allow_import)


if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="shieldlang.envs.grid_env:make_registered_env")
