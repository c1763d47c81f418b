"""The checked spec: a syntax tree whose names all resolve, plus the grid it describes.

`checker.check` builds a `Spec`; everything downstream (the world model, the compiler) reads
only this, never the text or the parser.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from shieldlang.errors import Diagnostic
from shieldlang.lang.limits import DEFAULT_MAX_STATES
from shieldlang.lang.syntax import (
    Cell,
    Direction,
    GymWorld,
    MinigridWorld,
    PreferenceRule,
    PrismWorld,
    SafetyRule,
    SpecFile,
    TemplateKind,
    TemporalRule,
)

#: A grid world's action names, in action index order (`Direction` owns the words).
ACTION_NAMES: tuple[str, ...] = tuple(d.word for d in Direction.cardinal())

#: Row and column offset of each grid action, in action index order.
MOVES: tuple[Cell, ...] = tuple(d.offset for d in Direction.cardinal())

#: The map letters every grid has, and the labels they define.
BUILTIN_LETTERS: Mapping[str, str] = {".": "free", "#": "obstacle", "S": "start", "G": "goal"}

#: Labels every grid has (`show` draws them as cell kinds, not as labels).
BUILTIN_LABELS: tuple[str, ...] = ("obstacle", "goal", "start", "free")

DEFAULT_REWARDS: Mapping[str, float] = {"step": -1.0, "goal": 10.0, "obstacle": -10.0}

#: The placeholders an explanation template may use (docs/language.md): the checker refuses others,
#: the runtime renders these.
PLACEHOLDERS: tuple[str, ...] = ("chosen", "proposed", "preferred", "consequence", "preference", "state", "row", "col")

DEFAULT_TEMPLATES: Mapping[TemplateKind, str] = {
    TemplateKind.UNSAFE: "I went {chosen} instead of {proposed}, because going {proposed} would {consequence}.",
    TemplateKind.PREFERRED: "I went {chosen} instead of {proposed}, because you prefer {preference}.",
    TemplateKind.BLOCKED: "I could not go {preferred} as you prefer, because it would {consequence}.",
}


@dataclass(frozen=True)
class AgentSpec:
    """A checked `agent` line: another body on the grid (v2).

    `route` is the closed walk (cells in order, starting at the start cell) of an agent that
    `walks`; `region` the cells (bool [rows, cols]) an agent that `wanders in LABEL` may occupy.
    """

    name: str
    start: Cell
    route: tuple[Cell, ...] | None = None
    region: np.ndarray | None = field(default=None, compare=False)
    region_label: str | None = None


@dataclass(frozen=True, eq=False)
class GridLayout:
    """The cells of a grid world. Masks are bool arrays of shape (rows, cols).

    `labels` maps every name a rule may use to its cells: the built-in `obstacle`, `goal`,
    `start` and `free`, legend labels, `label` declarations and regions.
    """

    rows: int
    cols: int
    start: Cell
    obstacles: np.ndarray
    goals: np.ndarray
    labels: Mapping[str, np.ndarray]
    rewards: Mapping[str, float]
    #: v2: `moves 4|8`, `with stay`, `slip P`, the agents, and the labels whose reward is `once`.
    moves: int = 4
    stay: bool = False
    slip: float = 0.0
    agents: tuple[AgentSpec, ...] = ()
    once_rewards: frozenset[str] = frozenset()

    @property
    def directions(self) -> tuple[Direction, ...]:
        """The robot's actions in index order."""
        return Direction.moves(self.moves, self.stay)

    @property
    def n_states(self) -> int:
        return self.rows * self.cols

    @property
    def transition_slots(self) -> int:
        """Cells x actions x outcomes: the size of the world model's arrays (a cardinal move on
        a slippery floor has up to 3 outcomes), known before any array exists."""
        outcomes = 3 if self.slip > 0 and any(d.is_cardinal for d in self.directions) else 1
        return self.n_states * len(self.directions) * outcomes

    def state(self, cell: Cell) -> int:
        return cell[0] * self.cols + cell[1]

    def cell(self, state: int) -> Cell:
        return divmod(int(state), self.cols)  # type: ignore[return-value]


@dataclass(frozen=True, eq=False)
class Spec:
    """A spec that passed the checker. `world` is a `GridLayout` or the gym world's syntax node."""

    tree: SpecFile
    name: str
    filename: str
    source: str
    world: GridLayout | GymWorld | MinigridWorld | PrismWorld
    templates: Mapping[TemplateKind, str] = field(default_factory=lambda: dict(DEFAULT_TEMPLATES))
    #: What the checker warns about without refusing the spec (a bidirectional-text mark).
    warnings: tuple[Diagnostic, ...] = ()
    #: The limit on states it was loaded with (`--max-states`): the compiler holds the product
    #: of a spec with history (synthesis/product.py) to it too.
    max_states: int = DEFAULT_MAX_STATES

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.source.encode("utf-8")).hexdigest()

    @property
    def safety_rules(self) -> tuple[SafetyRule, ...]:
        return self.tree.safety.rules if self.tree.safety else ()

    @property
    def lookahead(self) -> int | None:
        return self.tree.safety.lookahead if self.tree.safety else None

    @property
    def temporal_rules(self) -> tuple[TemporalRule, ...]:
        """The safety rules that need a monitor (v2 "safety over time")."""
        from shieldlang.lang.syntax import Always, NeverEnterMoreThan, NeverEnterVisiting, NeverStayFor, ReachWithin

        kinds = (NeverEnterVisiting, NeverEnterMoreThan, NeverStayFor, ReachWithin, Always)
        return tuple(r for r in self.safety_rules if isinstance(r, kinds))

    @property
    def preference_rules(self) -> tuple[PreferenceRule, ...]:
        return self.tree.preferences.rules if self.tree.preferences else ()

    @property
    def is_grid(self) -> bool:
        return isinstance(self.world, GridLayout)
