"""MiniGrid worlds: the states MiniGrid's dynamics reach from a reset layout, as a WorldModel.

A MiniGrid state is more than a cell: the agent's position and direction, what it carries,
every door's open/locked bits and where each key, ball and box lies. This module splits it in
two. The **configuration** is the part only `pickup`, `drop` and `toggle` change (carried
object, doors, loose objects); the **slot** is the agent's `(cell, direction)`. Within one
configuration `left`, `right` and `forward` are whole-array operations over every slot; the
actions that change the configuration are few per configuration (one per object the agent
can face, one per free cell it can drop onto) and go through a dict of configurations. The
configurations are found by a worklist from the reset layout, then every state reachable from
the start (terminal states are not left) is kept and numbered.

The dynamics are a re-implementation of `MiniGridEnv.step` (minigrid 2.3 - 3.x), for the
objects it knows: walls, floor, lava, goals, doors, keys, balls and boxes. tests/test_minigrid.py
checks every `(state, action)` of every supported small environment against `env.step` from
that state restored. Environments are refused (never a wrong shield) when their class
overrides `step` (Fetch, GoToDoor, Dynamic-Obstacles, KeyCorridor, ... judge or move things
inside it), when the layout holds an object of another class (a subclass may behave
differently), when the agent can reach the edge of the grid (MiniGrid would look past it), or
when the layout has more states than the limit.

Rules this module fixes (docs/minigrid.md repeats them):

- **Cells.** Cell `y * width + x` (row y, column x, MiniGrid's `(x, y)` = `agent_pos`);
  states name their place in MiniGrid's own order, "(x, y)", since that is what
  `env.agent_pos` prints.
- **Actions** are MiniGrid's: `left, right, forward, pickup, drop, toggle, done` (0..6).
- **Rewards.** MiniGrid pays `1 - 0.9 * step_count / max_steps` for reaching the goal; the step
  count is not in the state, so the model pays 1.0 (the sign and where it is paid are exact).
- **Terminal states**: the agent stands on lava or on a goal (MiniGrid's `terminated`).
  Truncation (`max_steps`) is the episode limit, not a state.
- **Labels.** `tile "T"`: the agent's cell holds a T (only lava, goal, floor and open doors can
  hold the agent); `facing "T"`: the cell in front of it holds one; `carrying "T"`: it carries
  one. Built in: `goal` = tile goal, `lava` and `obstacle` = tile lava (a spec's own label of
  the same name wins), and `heading east` ... `heading north` (names no spec can write: the
  agent's heading, which `going D` reads in rules, lifted to products like any label).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shieldlang.errors import DataError, SpecError, diagnostic_at
from shieldlang.lang.syntax import Direction, GymOption, MinigridWorld, ObjectLabel, RegionAlgebra, Span
from shieldlang.worlds.model import WorldModel

#: MiniGrid's actions, in its order (`minigrid.core.actions.Actions`).
ACTION_NAMES: tuple[str, ...] = ("left", "right", "forward", "pickup", "drop", "toggle", "done")
LEFT, RIGHT, FORWARD, PICKUP, DROP, TOGGLE, DONE = range(7)

#: How explanations say each action: after "because" ("moving forward would ..."), after
#: "I" ("I turned right"), and after "could not" ("I could not move forward").
ACTION_PHRASES: tuple[str, ...] = (
    "turning left",
    "turning right",
    "moving forward",
    "picking up",
    "dropping",
    "toggling",
    "doing nothing",
)
ACTION_PAST: tuple[str, ...] = ("turned left", "turned right", "moved forward", "picked up", "dropped", "toggled", "did nothing")
ACTION_BASE: tuple[str, ...] = ("turn left", "turn right", "move forward", "pick up", "drop", "toggle", "do nothing")

#: `agent_dir` 0..3: MiniGrid's DIR_TO_VEC (x, y) and the heading's name.
DIR_VECTORS: tuple[tuple[int, int], ...] = ((1, 0), (0, 1), (-1, 0), (0, -1))
HEADINGS: tuple[Direction, ...] = (Direction.RIGHT, Direction.DOWN, Direction.LEFT, Direction.UP)
HEADING_WORDS: tuple[str, ...] = ("east", "south", "west", "north")

#: Object types this module models, with the cell codes of the per-configuration grids.
EMPTY, WALL, FLOOR, LAVA, GOAL, DOOR, KEY, BALL, BOX = range(9)
TYPE_CODES: Mapping[str, int] = {
    "empty": EMPTY,
    "wall": WALL,
    "floor": FLOOR,
    "lava": LAVA,
    "goal": GOAL,
    "door": DOOR,
    "key": KEY,
    "ball": BALL,
    "box": BOX,
}
SUPPORTED_TYPES: tuple[str, ...] = ("wall", "floor", "lava", "goal", "door", "key", "ball", "box")
_MOVABLE = (KEY, BALL, BOX)
_STATIC = {"wall": WALL, "floor": FLOOR, "lava": LAVA, "goal": GOAL}

#: The default limit on enumerated states (configurations x cells x 4 directions).
DEFAULT_MAX_STATES = 4_000_000

#: An object that moves: (type, color, contents) with contents another such triple or None.
Thing = tuple[str, str, Any]
#: A configuration: (carried thing or None, door bits per door, ((cell, thing), ...) sorted).
Config = tuple[Any, tuple[int, ...], tuple[tuple[int, Thing], ...]]


class MinigridWorldError(DataError):
    """A MiniGrid environment or layout this module cannot model faithfully (or at all)."""

    def __init__(self, message: str, hint: str | None = None, where: str | None = None, code: str = "minigrid-world") -> None:
        super().__init__(message, hint, where, code)


def import_minigrid() -> Any:
    """`minigrid` (which registers its ids with gymnasium), or a clear error naming the extra."""
    try:
        import minigrid
    except ImportError:
        raise MinigridWorldError(
            "`world minigrid` needs the minigrid package, which is not installed",
            "pip install 'shieldlang[minigrid]'",
        ) from None
    return minigrid


# ---------------------------------------------------------------- the layout of a live env


def base_env(env: Any) -> Any:
    """The MiniGridEnv under any stack of wrappers (observation wrappers, TimeLimit, ...)."""
    from minigrid.minigrid_env import MiniGridEnv

    seen = 0
    current = env
    while not isinstance(current, MiniGridEnv):
        inner = getattr(current, "env", None)
        if inner is None or seen > 64:
            unwrapped = getattr(env, "unwrapped", None)
            if isinstance(unwrapped, MiniGridEnv):
                return unwrapped
            raise MinigridWorldError(
                f"{type(env).__name__} is not a MiniGrid environment",
                "pass a MiniGrid env (gymnasium.make('MiniGrid-...')), with any wrappers on top",
            )
        current = inner
        seen += 1
    return current


def unsupported_step(cls: type) -> str | None:
    """Why an env class's dynamics are not MiniGrid's own `step`, or None when they are."""
    from minigrid.minigrid_env import MiniGridEnv

    if not (isinstance(cls, type) and issubclass(cls, MiniGridEnv)):
        return f"`{getattr(cls, '__name__', cls)}` is not a MiniGrid environment"
    for name in ("step", "front_pos", "dir_vec"):
        own = getattr(cls, name, None)
        if own is not getattr(MiniGridEnv, name):
            owner = next((c.__name__ for c in cls.__mro__ if name in vars(c)), cls.__name__)
            return f"`{owner}` overrides MiniGrid's `{name}` (it changes the world inside a step), which shieldlang does not model"
    return None


def _object_classes() -> dict[str, type]:
    from minigrid.core import world_object as wo

    return {
        "wall": wo.Wall,
        "floor": wo.Floor,
        "lava": wo.Lava,
        "goal": wo.Goal,
        "door": wo.Door,
        "key": wo.Key,
        "ball": wo.Ball,
        "box": wo.Box,
    }


@dataclass(frozen=True, eq=False)
class Layout:
    """A reset MiniGrid layout: the static cells, the doors and the loose objects.

    static  int8 [H * W]  EMPTY, WALL, FLOOR, LAVA, GOAL or DOOR per cell
    doors   cell of each door, in cell order; `door_colors` their colours
    config  the configuration at reset; `start` the agent's slot (cell * 4 + dir)
    key     bytes that identify the layout (per-reset shields are cached by it)
    """

    width: int
    height: int
    static: np.ndarray
    doors: tuple[int, ...]
    door_colors: tuple[str, ...]
    config: Config
    start: int
    key: bytes
    class_name: str
    encoding: np.ndarray  # uint8 [W, H, 3]: MiniGrid's own `grid.encode()` at reset (for drawing)

    @property
    def n_cells(self) -> int:
        return self.width * self.height


def _exactly(obj: Any, cls: type) -> bool:
    """Whether `obj` is of class `cls` itself (a subclass may behave differently)."""
    return type(obj) is cls


def _thing(obj: Any, classes: Mapping[str, type], where: str) -> Thing:
    kind = getattr(obj, "type", None)
    if kind not in ("key", "ball", "box") or not _exactly(obj, classes[kind]):
        raise MinigridWorldError(f"{where} holds a {type(obj).__name__} (`{kind}`), which shieldlang does not model", _SUPPORTED_HINT)
    contents = None
    if kind == "box" and obj.contains is not None:
        contents = _thing(obj.contains, classes, f"a box {where.removeprefix('cell ')}")
    return (str(kind), str(obj.color), contents)


_SUPPORTED_HINT = "MiniGrid worlds may hold walls, floor, lava, goals, doors, keys, balls and boxes (docs/minigrid.md)"


def read_layout(env: Any) -> Layout:
    """The layout of a MiniGrid env as it stands (just reset). Raises MinigridWorldError for
    anything this module does not model."""
    base = base_env(env)
    why = unsupported_step(type(base))
    if why is not None:
        raise MinigridWorldError(why, "only environments that keep MiniGrid's own step can be shielded exactly (docs/minigrid.md)")
    classes = _object_classes()
    width, height = int(base.width), int(base.height)
    static = np.zeros(width * height, dtype=np.int8)
    doors: list[int] = []
    colors: list[str] = []
    door_bits: list[int] = []
    things: list[tuple[int, Thing]] = []
    for y in range(height):
        for x in range(width):
            obj = base.grid.get(x, y)
            cell = y * width + x
            if obj is None:
                continue
            kind = getattr(obj, "type", None)
            if kind not in classes or not _exactly(obj, classes[kind]):
                raise MinigridWorldError(
                    f"cell ({x}, {y}) of `{type(base).__name__}` holds a {type(obj).__name__} (`{kind}`), which shieldlang does not model",
                    _SUPPORTED_HINT,
                )
            if kind in _STATIC:
                static[cell] = _STATIC[kind]
            elif kind == "door":
                static[cell] = DOOR
                doors.append(cell)
                colors.append(str(obj.color))
                door_bits.append(int(bool(obj.is_open)) | 2 * int(bool(obj.is_locked)))
            else:
                things.append((cell, _thing(obj, classes, f"cell ({x}, {y})")))
    carried = None
    if base.carrying is not None:
        carried = _thing(base.carrying, classes, "the agent's hand")
    x, y = (int(v) for v in base.agent_pos)
    direction = int(base.agent_dir)
    config: Config = (carried, tuple(door_bits), tuple(sorted(things)))
    encoding = np.asarray(base.grid.encode(), dtype=np.uint8)
    key = repr((width, height, encoding.tobytes(), x, y, direction, carried, config)).encode()
    start = (y * width + x) * 4 + direction
    return Layout(width, height, static, tuple(doors), tuple(colors), config, start, key, type(base).__name__, encoding)


def config_of(env: Any, layout: Layout) -> Config:
    """The configuration of a live env of `layout` (doors where the layout has them)."""
    base = base_env(env)
    width = layout.width
    bits = []
    for cell in layout.doors:
        door = base.grid.grid[cell]
        if door is None or getattr(door, "type", None) != "door":
            raise MinigridWorldError(f"the door at ({cell % width}, {cell // width}) is gone: this env is not the layout of the shield")
        bits.append(int(bool(door.is_open)) | 2 * int(bool(door.is_locked)))
    classes = _object_classes()
    things = []
    for cell, obj in enumerate(base.grid.grid):
        if obj is not None and obj.type in ("key", "ball", "box"):
            things.append((cell, _thing(obj, classes, f"cell ({cell % width}, {cell // width})")))
    carried = _thing(base.carrying, classes, "the agent's hand") if base.carrying is not None else None
    return (carried, tuple(bits), tuple(things))


# ---------------------------------------------------------------- enumeration


@dataclass(frozen=True, eq=False)
class Enumeration:
    """Every reachable state of a layout: configuration, slot, and the transitions."""

    configs: tuple[Config, ...]
    occupancy: np.ndarray  # int8 [C, H * W]: the cell codes of each configuration
    state_config: np.ndarray  # int32 [S]
    state_slot: np.ndarray  # int32 [S]: cell * 4 + dir
    next_state: np.ndarray  # int32 [S, 7]
    terminated: np.ndarray  # bool [S, 7]: the step ended the episode (entered lava or a goal)
    reward: np.ndarray  # float64 [S, 7]
    start: int


def _occupancy(layout: Layout, config: Config) -> np.ndarray:
    occ = layout.static.copy()
    carried, bits, things = config
    for cell, thing in things:
        occ[cell] = TYPE_CODES[thing[0]]
    return occ


def _overlap(layout: Layout, occ: np.ndarray, bits: Sequence[int]) -> np.ndarray:
    ok = (occ == EMPTY) | (occ == FLOOR) | (occ == LAVA) | (occ == GOAL)
    for door, b in zip(layout.doors, bits):
        ok[door] = bool(b & 1)
    return ok


#: The last few enumerations, by layout and limit: the checker, the compiler and the runtime
#: ask for the same layout in turn.
_ENUMERATIONS: OrderedDict[tuple[bytes, int], Enumeration] = OrderedDict()
_KEPT_ENUMERATIONS = 4


def enumerate_states(layout: Layout, max_states: int = DEFAULT_MAX_STATES) -> Enumeration:
    """Every state reachable from the layout's start (cached for the last few layouts)."""
    key = (layout.key, int(max_states))
    found = _ENUMERATIONS.get(key)
    if found is None:
        found = _enumerate(layout, max_states)
        _ENUMERATIONS[key] = found
        if len(_ENUMERATIONS) > _KEPT_ENUMERATIONS:
            _ENUMERATIONS.popitem(last=False)
    else:
        _ENUMERATIONS.move_to_end(key)
    return found


def _enumerate(layout: Layout, max_states: int) -> Enumeration:
    """Configurations by a worklist, slots by whole arrays, then the reachable states."""
    n_cells = layout.n_cells
    n_slots = n_cells * 4
    if n_slots > max_states:
        raise _too_many(layout, n_slots, max_states)
    slots = np.arange(n_slots, dtype=np.int64)
    cell_of_slot, dir_of_slot = slots // 4, slots % 4
    dx = np.array([v[0] for v in DIR_VECTORS])[dir_of_slot]
    dy = np.array([v[1] for v in DIR_VECTORS])[dir_of_slot]
    x, y = cell_of_slot % layout.width, cell_of_slot // layout.width
    fx = np.clip(x + dx, 0, layout.width - 1)
    fy = np.clip(y + dy, 0, layout.height - 1)
    front = fy * layout.width + fx
    turn_left = cell_of_slot * 4 + (dir_of_slot - 1) % 4
    turn_right = cell_of_slot * 4 + (dir_of_slot + 1) % 4
    ahead = front * 4 + dir_of_slot
    door_of_cell = {cell: i for i, cell in enumerate(layout.doors)}

    configs: list[Config] = [layout.config]
    config_id: dict[Config, int] = {layout.config: 0}
    blocks_next: list[np.ndarray] = []
    blocks_term: list[np.ndarray] = []
    blocks_reward: list[np.ndarray] = []
    occupancies: list[np.ndarray] = []

    def identify(config: Config) -> int:
        found = config_id.get(config)
        if found is None:
            found = len(configs)
            if (found + 1) * n_slots > max_states:
                raise _too_many(layout, (found + 1) * n_slots, max_states)
            config_id[config] = found
            configs.append(config)
        return found

    def expand(c: int) -> None:
        config = configs[c]
        carried, bits, things = config
        occ = _occupancy(layout, config)
        overlap = _overlap(layout, occ, bits)
        base = c * n_slots
        nxt = np.empty((n_slots, 7), dtype=np.int64)
        term = np.zeros((n_slots, 7), dtype=bool)
        reward = np.zeros((n_slots, 7), dtype=np.float64)
        own = base + slots
        nxt[:, LEFT] = base + turn_left
        nxt[:, RIGHT] = base + turn_right
        front_occ = occ[front]
        moves = overlap[front]
        nxt[:, FORWARD] = np.where(moves, base + ahead, own)
        term[:, FORWARD] = (front_occ == LAVA) | (front_occ == GOAL)
        reward[:, FORWARD] = np.where(front_occ == GOAL, 1.0, 0.0)
        for a in (PICKUP, DROP, TOGGLE, DONE):
            nxt[:, a] = own
        # Only slots the agent can stand in change the configuration (the others are not states).
        standing = overlap[cell_of_slot]
        by_front: dict[tuple[int, int], int] = {}

        def event(action: int, where: np.ndarray, make: Any) -> None:
            for slot in np.flatnonzero(where & standing).tolist():
                f = int(front[slot])
                target = by_front.get((action, f))
                if target is None:
                    new = make(f)
                    target = -1 if new is None else identify(new)
                    by_front[(action, f)] = target
                if target >= 0:
                    nxt[slot, action] = target * n_slots + slot

        thing_at = dict(things)
        if carried is None:
            event(PICKUP, np.isin(front_occ, _MOVABLE), lambda f: (thing_at[f], bits, tuple(t for t in things if t[0] != f)))
        else:
            event(DROP, front_occ == EMPTY, lambda f: (None, bits, tuple(sorted((*things, (f, carried))))))

        def toggled(f: int) -> Config | None:
            if occ[f] == BOX:
                contents = thing_at[f][2]
                rest = tuple(t for t in things if t[0] != f)
                return (carried, bits, tuple(sorted((*rest, (f, contents)))) if contents is not None else rest)
            i = door_of_cell[f]
            b = bits[i]
            if b & 2:  # locked: opens with a key of its colour, else nothing happens
                if carried is not None and carried[0] == "key" and carried[1] == layout.door_colors[i]:
                    return (carried, bits[:i] + (1,) + bits[i + 1 :], things)
                return None
            return (carried, bits[:i] + (b ^ 1,) + bits[i + 1 :], things)

        event(TOGGLE, (front_occ == DOOR) | (front_occ == BOX), toggled)
        blocks_next.append(nxt)
        blocks_term.append(term)
        blocks_reward.append(reward)
        occupancies.append(occ)

    done = 0
    while done < len(configs):
        expand(done)
        done += 1

    raw_next = np.concatenate(blocks_next)
    raw_term = np.concatenate(blocks_term)
    raw_reward = np.concatenate(blocks_reward)
    occupancy = np.stack(occupancies)
    n_raw = raw_next.shape[0]
    # A raw state is terminal when the agent stands on lava or a goal.
    raw_cell = np.tile(cell_of_slot, len(configs))
    raw_occ = occupancy[np.repeat(np.arange(len(configs)), n_slots), raw_cell]
    raw_terminal = (raw_occ == LAVA) | (raw_occ == GOAL)
    from shieldlang.worlds.graph import forward_reachable

    step = np.broadcast_to(~raw_terminal[:, None, None], (n_raw, 7, 1))
    reached = forward_reachable(raw_next[:, :, None], step, np.array([layout.start], dtype=np.int64))
    states = np.flatnonzero(reached)
    renumber = np.full(n_raw, -1, dtype=np.int64)
    renumber[states] = np.arange(states.size)
    sub_next = raw_next[states]
    terminal_states = raw_terminal[states]
    # Terminal states are not left: their actions stay put (the episode is over).
    sub_next = np.where(terminal_states[:, None], states[:, None], sub_next)
    next_state = renumber[sub_next].astype(np.int32)
    term = raw_term[states] & ~terminal_states[:, None]
    reward = np.where(terminal_states[:, None], 0.0, raw_reward[states])
    return Enumeration(
        configs=tuple(configs),
        occupancy=occupancy,
        state_config=(states // n_slots).astype(np.int32),
        state_slot=(states % n_slots).astype(np.int32),
        next_state=next_state,
        terminated=term,
        reward=reward,
        start=int(renumber[layout.start]),
    )


def _too_many(layout: Layout, count: int, limit: int) -> MinigridWorldError:
    return MinigridWorldError(
        f"the layout of `{layout.class_name}` has more than {limit:,} states to enumerate (at least {count:,}: its keys, "
        "doors and objects take many configurations, each with every cell and heading)",
        "raise the limit (`--max-states N`, `max_states=` in Python), or use a layout with fewer keys, balls and boxes",
    )


# ---------------------------------------------------------------- the world model


@dataclass(frozen=True, eq=False)
class MinigridWorldModel(WorldModel):
    """A WorldModel whose states are MiniGrid states (see the module docstring).

    `shape` is None on purpose: the generic passes read a shape as "states are cells, actions
    are moves"; here `cell_of` gives each state's cell, `width`/`height` the grid, and
    `direction_of` the heading, and the oriented passes ask for them.
    """

    width: int = 0
    height: int = 0
    direction_of: np.ndarray | None = None  # int8 [S]: agent_dir 0..3
    layout: Layout | None = None
    enumeration: Enumeration | None = None
    #: configuration -> its index, and [C, H * W * 4] slot -> state (-1: not reachable)
    config_index: Mapping[Config, int] = field(default_factory=dict)
    slot_state: np.ndarray | None = None

    def __post_init__(self) -> None:
        # No derived moves: MiniGrid's `left` and `right` are turns, not moves west and east.
        pass

    def cell_name(self, cell: int) -> str:
        return f"({cell % self.width}, {cell // self.width})"

    def state_name(self, state: int) -> str:
        """ "(x, y) facing east": MiniGrid's coordinates and the agent's heading."""
        assert self.cell_of is not None and self.direction_of is not None
        return f"{self.cell_name(int(self.cell_of[state]))} facing {HEADING_WORDS[int(self.direction_of[state])]}"

    def distance_to(self, target: np.ndarray) -> np.ndarray:
        """Manhattan distance between cells when `target` is a set of cells (a tile label),
        else the fewest actions (turns count) to a target state."""
        target = np.asarray(target, dtype=bool)
        cells = self.cells()
        target_cells = np.zeros(self.width * self.height, dtype=bool)
        target_cells[cells[target]] = True
        if np.array_equal(target_cells[cells], target):
            from shieldlang.worlds.geometry import manhattan_distance

            per_cell = manhattan_distance(target_cells.reshape(self.height, self.width)).reshape(-1)
            return np.asarray(per_cell)[cells]
        from shieldlang.worlds.graph import PredecessorIndex, backward_levels

        preds = PredecessorIndex.build(self.next_state, self.possible)
        return backward_levels(preds, target, self.n_states)

    def state_of(self, env: Any) -> int:
        """The state index of a live env of this layout. Raises MinigridWorldError when the
        env is in a state this model does not have (another layout)."""
        assert self.layout is not None and self.slot_state is not None
        base = base_env(env)
        x, y = (int(v) for v in base.agent_pos)
        if not (0 <= x < self.width and 0 <= y < self.height) or (base.width, base.height) != (self.width, self.height):
            raise MinigridWorldError(f"the env's agent at ({x}, {y}) is outside this shield's {self.width} x {self.height} layout")
        slot = (y * self.width + x) * 4 + int(base.agent_dir)
        if self.layout.doors or self.layout.config[2] or self.layout.config[0] is not None or base.carrying is not None:
            config = self.config_index.get(config_of(base, self.layout))
        else:
            config = 0
        state = -1 if config is None else int(self.slot_state[config, slot])
        if state < 0:
            raise MinigridWorldError(
                f"the env's state (agent at ({x}, {y}) facing {HEADING_WORDS[int(base.agent_dir) % 4]}) is not one this shield's layout reaches",
                "the env's layout is not the one the shield was compiled for: compile per layout (ShieldWrapper(env, spec))",
            )
        return state


def build_world(
    layout: Layout,
    labels: Sequence[ObjectLabel] = (),
    *,
    regions: Sequence[RegionAlgebra] = (),
    description: Mapping[str, Any] | None = None,
    max_states: int = DEFAULT_MAX_STATES,
) -> MinigridWorldModel:
    """The world model of a layout, with the spec's object labels and the built-in ones."""
    found = enumerate_states(layout, max_states)
    n_states = int(found.next_state.shape[0])
    slot = found.state_slot.astype(np.int64)
    cell = slot // 4
    x, y = cell % layout.width, cell // layout.width
    edge = (x == 0) | (y == 0) | (x == layout.width - 1) | (y == layout.height - 1)
    if edge.any():
        where = int(cell[np.flatnonzero(edge)[0]])
        raise MinigridWorldError(
            f"the agent can reach ({where % layout.width}, {where // layout.width}) on the edge of `{layout.class_name}`'s layout, where MiniGrid would look past the grid",
            "shieldlang models layouts whose agent stays inside the outer ring of cells",
        )
    direction = (slot % 4).astype(np.int8)
    occ = found.occupancy[found.state_config, cell]
    front_cell = _front_cells(layout, slot)
    front_occ = found.occupancy[found.state_config, front_cell]
    carried = np.array([TYPE_CODES[c[0][0]] if c[0] is not None else EMPTY for c in found.configs], dtype=np.int8)[found.state_config]
    state_labels: dict[str, np.ndarray] = {"goal": occ == GOAL, "lava": occ == LAVA, "obstacle": occ == LAVA}
    # The heading of each state, as labels no spec can name (a space), so a product with
    # monitors lifts them like any label: what `going D` reads (synthesis/oriented.py).
    for h, word in enumerate(HEADING_WORDS):
        state_labels[f"heading {word}"] = direction == h
    for item in labels:
        code = TYPE_CODES.get(item.object_type, -1)
        if item.kind == "tile":
            mask = occ == code
        elif item.kind == "facing":
            mask = front_occ == code
        else:
            mask = carried == code
        state_labels[item.name] = np.asarray(mask, dtype=bool)
    if regions:  # `region NAME = EXPR` over the state labels (names resolved by the checker)
        from shieldlang.lang.region_algebra import names, resolve

        empty = np.zeros(n_states, dtype=bool)
        used = {u.name for d in regions for u in names(d.expr)}
        state_labels.update(resolve(regions, {name: state_labels.get(name, empty) for name in used} | state_labels))
    terminal = (occ == LAVA) | (occ == GOAL)
    n_slots = layout.n_cells * 4
    slot_state = np.full((len(found.configs), n_slots), -1, dtype=np.int64)
    slot_state[found.state_config, found.state_slot] = np.arange(n_states)
    cell_names = [f"({c % layout.width}, {c // layout.width})" for c in range(layout.n_cells)]
    display: dict[str, Any] = {
        "action_phrases": list(ACTION_PHRASES),
        "action_past": list(ACTION_PAST),
        "action_base": list(ACTION_BASE),
        "state_phrases": [cell_names[c] for c in cell.tolist()],
        "minigrid": {
            "width": layout.width,
            "height": layout.height,
            "static": [int(v) for v in layout.static.tolist()],
            "cell": [int(v) for v in cell.tolist()],
            "direction": [int(v) for v in direction.tolist()],
            "things": [[int(c), t[0]] for c, t in layout.config[2]],
            "encoding": [int(v) for v in layout.encoding.reshape(-1).tolist()],
        },
    }
    return MinigridWorldModel(
        next_state=found.next_state[:, :, None],
        probability=np.ones((n_states, 7, 1), dtype=np.float64),
        reward=found.reward[:, :, None],
        terminal=terminal,
        start=np.array([found.start], dtype=np.int64),
        action_names=ACTION_NAMES,
        state_labels=state_labels,
        bump=np.zeros((n_states, 7), dtype=bool),
        # Lava and floor are areas: explanations say "enter the lava at (3, 4)".
        regions=frozenset({"lava", *(i.name for i in labels if i.kind == "tile" and i.object_type in ("lava", "floor"))}),
        shape=None,
        moves=None,
        description=dict(description or {"kind": "minigrid"}),
        display=display,
        cell_of=cell,
        width=layout.width,
        height=layout.height,
        direction_of=direction,
        layout=layout,
        enumeration=found,
        config_index={c: i for i, c in enumerate(found.configs)},
        slot_state=slot_state,
    )


def _front_cells(layout: Layout, slot: np.ndarray) -> np.ndarray:
    cell, direction = slot // 4, slot % 4
    dx = np.array([v[0] for v in DIR_VECTORS])[direction]
    dy = np.array([v[1] for v in DIR_VECTORS])[direction]
    x = np.clip(cell % layout.width + dx, 0, layout.width - 1)
    y = np.clip(cell // layout.width + dy, 0, layout.height - 1)
    return np.asarray(y * layout.width + x, dtype=np.int64)


# ---------------------------------------------------------------- ids, options and the spec


@dataclass(frozen=True)
class MinigridTarget:
    """What a `world minigrid` id names: its class, registered kwargs and typed options."""

    env_id: str
    creator: Any
    registered_id: str | None
    registered_kwargs: Mapping[str, Any]


#: MiniGridEnv's own constructor options a spec may set (they do not change the dynamics but
#: are the env's, so `make_env` passes them on).
_BASE_OPTIONS: Mapping[str, tuple[type, ...]] = {
    "max_steps": (int,),
    "see_through_walls": (bool,),
    "agent_view_size": (int,),
    "highlight": (bool,),
    "tile_size": (int,),
    "agent_pov": (bool,),
    "screen_size": (int,),
}
_NOT_OPTIONS = frozenset({"self", "render_mode", "mission_space", "grid_size", "width", "height"})


def minigrid_ids() -> list[str]:
    """The registered ids whose entry point is a MiniGrid environment (after `import minigrid`)."""
    import gymnasium

    import_minigrid()
    return sorted(k for k, spec in gymnasium.registry.items() if "minigrid" in str(spec.entry_point).lower())


def resolve(node: MinigridWorld, allow_import: bool) -> MinigridTarget:
    """The class and registered kwargs of the block's id (imports only with permission)."""
    import gymnasium

    from shieldlang.worlds.gym import GymWorldError, resolve_id

    import_minigrid()
    if ":" not in node.env_id and node.env_id not in gymnasium.registry:
        raise MinigridWorldError(f"unknown MiniGrid environment `{node.env_id}`", _id_hint(node.env_id))
    try:
        target = resolve_id(node.env_id, allow_import, node)  # type: ignore[arg-type]
    except GymWorldError as exc:
        raise MinigridWorldError(exc.message, exc.hint) from None
    creator = target.creator
    from minigrid.minigrid_env import MiniGridEnv

    if not (isinstance(creator, type) and issubclass(creator, MiniGridEnv)):
        raise MinigridWorldError(
            f"`{node.env_id}` is not a MiniGrid environment",
            "use `world gym` for gymnasium's toy-text worlds" if target.registered_id else "name a MiniGridEnv subclass",
        )
    return MinigridTarget(node.env_id, creator, target.registered_id, dict(target.registered_kwargs))


def _id_hint(env_id: str) -> str | None:
    from shieldlang.errors import did_you_mean

    return did_you_mean(env_id, minigrid_ids())


def option_types(target: MinigridTarget) -> dict[str, tuple[tuple[type, ...] | None, Any]]:
    """Each option a spec may write: its types and default. `seed` is the reset seed."""
    import inspect

    from shieldlang.worlds.gym import _annotation_types, _value_types

    known: dict[str, tuple[tuple[type, ...] | None, Any]] = {"seed": ((int,), 0)}
    for cls in reversed(target.creator.__mro__):
        init = vars(cls).get("__init__")
        if init is None or cls is object:
            continue
        try:
            params = inspect.signature(init).parameters.values()
        except (TypeError, ValueError):
            continue
        for param in params:
            if param.kind in (inspect.Parameter.VAR_KEYWORD, inspect.Parameter.VAR_POSITIONAL) or param.name in _NOT_OPTIONS:
                continue
            default = target.registered_kwargs.get(param.name, None if param.default is inspect.Parameter.empty else param.default)
            allowed, writable = _annotation_types(param.annotation)
            if not writable:
                known.pop(param.name, None)
                continue
            if allowed is None:
                allowed = _value_types(default) if default is not None else _BASE_OPTIONS.get(param.name)
            if allowed is None and default is not None:
                known.pop(param.name, None)  # a tuple, a class: nothing a spec can write
                continue
            known[param.name] = (allowed, default)  # None: nothing says, any value goes
    return known


def world_options(node: MinigridWorld) -> dict[str, Any]:
    options: dict[str, Any] = {}
    for item in node.items:
        if isinstance(item, GymOption):
            options.setdefault(item.name, item.value)
    return options


#: One problem with a block: where, what, a hint.
Problem = tuple[Span, str, str | None]


def typed_options(node: MinigridWorld, target: MinigridTarget) -> tuple[dict[str, Any], int, list[Problem]]:
    """The constructor options (typed), the reset seed, and the problems with them."""
    from shieldlang.errors import did_you_mean
    from shieldlang.worlds.gym import OptionSpec, _show

    known = option_types(target)
    problems: list[Problem] = []
    options: dict[str, Any] = {}
    seed = 0
    seen: set[str] = set()
    for item in node.items:
        if not isinstance(item, GymOption) or item.name in seen:
            continue
        seen.add(item.name)
        if item.name == "render_mode":
            problems.append((item.span, "`render_mode` is not a world option", "pass `render_mode` to `make_env` instead"))
            continue
        if item.name not in known:
            hint = did_you_mean(item.name, known, known=f"the options of `{node.env_id}`")
            problems.append((item.span, f"`{node.env_id}` has no option `{item.name}`", hint))
            continue
        types, default = known[item.name]
        option = OptionSpec(item.name, types, default)
        if not option.accepts(item.value):
            example = f"for example `option {item.name} {_show(default)}`" if default is not None else None
            problems.append((item.span, f"option `{item.name}` takes {option.kind}, not {_show(item.value)}", example))
            continue
        if item.name == "seed":
            if int(item.value) < 0:
                problems.append((item.span, f"the seed is a whole number from 0, not {item.value}", "for example `option seed 0`"))
                continue
            seed = int(item.value)
            continue
        options[item.name] = option.convert(item.value)
    return options, seed, problems


def construct(target: MinigridTarget, options: Mapping[str, Any], **runtime: Any) -> Any:
    """The env of `target` (gymnasium.make for a registered id). Raises MinigridWorldError."""
    import gymnasium

    try:
        if target.registered_id is not None:
            return gymnasium.make(target.registered_id, disable_env_checker=True, **{**runtime, **options})
        kwargs = dict(options)
        if runtime.get("render_mode") is not None:
            kwargs["render_mode"] = runtime["render_mode"]
        return target.creator(**kwargs)
    except Exception as exc:
        shown = ", ".join(f"{k}={v!r}" for k, v in options.items())
        raise MinigridWorldError(
            f"cannot build `{target.env_id}`" + (f" with {shown}" if shown else "") + f": {type(exc).__name__}: {exc}"
        ) from None


def reset_layout(env: Any, seed: int) -> Layout:
    """Reset `env` with `seed` and read its layout."""
    try:
        env.reset(seed=seed)
    except Exception as exc:
        raise MinigridWorldError(f"`reset(seed={seed})` of the environment failed: {type(exc).__name__}: {exc}") from None
    return read_layout(env)


_LAYOUTS: dict[tuple[str, str, int], Layout] = {}


def spec_layout(node: MinigridWorld, allow_import: bool = False) -> tuple[Layout, MinigridTarget, dict[str, Any], int]:
    """The reset layout of a block's id, options and seed (cached: checker, compiler and
    runtime ask for the same few)."""
    target = resolve(node, allow_import)
    options, seed, problems = typed_options(node, target)
    if problems:
        raise MinigridWorldError(problems[0][1], problems[0][2])
    key = (node.env_id, repr(sorted(options.items())), seed)
    layout = _LAYOUTS.get(key)
    if layout is None:
        why = unsupported_step(target.creator)
        if why is not None:
            raise MinigridWorldError(why, "only environments that keep MiniGrid's own step can be shielded exactly (docs/minigrid.md)")
        env = construct(target, options)
        try:
            layout = reset_layout(env, seed)
        finally:
            env.close()
        if len(_LAYOUTS) > 64:
            _LAYOUTS.clear()
        _LAYOUTS[key] = layout
    return layout, target, options, seed


def object_labels(node: MinigridWorld) -> list[ObjectLabel]:
    """The block's labels, the first of each name."""
    seen: set[str] = set()
    labels = []
    for item in node.items:
        if isinstance(item, ObjectLabel) and item.name not in seen:
            seen.add(item.name)
            labels.append(item)
    return labels


def description(node: MinigridWorld) -> dict[str, Any]:
    """The artifact's `meta["world"]`: kind, id, and the options as written (seed included)."""
    return {"kind": "minigrid", "id": node.env_id, "options": world_options(node)}


def minigrid_world_model(spec: Any, *, allow_import: bool = False, max_states: int | None = None) -> MinigridWorldModel:
    """The world model of a spec whose world is a `world minigrid` block (SpecError when the
    block does not check or the layout is not one shieldlang models); `max_states` defaults to
    the limit the spec was loaded with."""
    node = spec.world
    if max_states is None:
        max_states = int(getattr(spec, "max_states", DEFAULT_MAX_STATES))
    if not isinstance(node, MinigridWorld):
        raise TypeError("minigrid_world_model needs a spec whose world is a `world minigrid` block")
    try:
        layout, _, _, _ = spec_layout(node, allow_import)
        return build_world(layout, object_labels(node), regions=_regions(node), description=description(node), max_states=max_states)
    except MinigridWorldError as exc:
        raise SpecError(diagnostic_at(spec.source, spec.filename, node.span, exc.message, exc.hint, code="minigrid-world")) from None


def layout_world(spec: Any, layout: Layout, *, max_states: int | None = None) -> MinigridWorldModel:
    """The world model of a layout a live env was reset to, with `spec`'s labels and regions
    (the per-reset shields of `ShieldWrapper(env, spec)`). Raises MinigridWorldError."""
    node = spec.world
    if max_states is None:
        max_states = int(getattr(spec, "max_states", DEFAULT_MAX_STATES))
    if not isinstance(node, MinigridWorld):
        return build_world(layout, max_states=max_states)
    return build_world(layout, object_labels(node), regions=_regions(node), description=description(node), max_states=max_states)


def _regions(node: MinigridWorld) -> list[RegionAlgebra]:
    return [item for item in node.items if isinstance(item, RegionAlgebra)]
