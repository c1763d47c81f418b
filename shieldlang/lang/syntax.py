"""The syntax tree of a `.shield` file.

Nodes are frozen dataclasses holding tuples, never lists, so a tree is hashable and two trees
that say the same thing compare equal wherever they were written: every `span` is excluded from
comparison. The parser builds these nodes and nothing else; meaning lives in `checker`.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

from shieldlang.errors import NO_SPAN, Span


class Direction(enum.Enum):
    """A grid move; the value is the action index of a grid world with `moves 8 with stay`.

    The one home of the direction words: the action word (`up`, `up-right`), the compass word
    (`north`, `north-east`) and the letter (`n`, `ne`) a world may call its action, and the move's
    (row, col) offset. The four cardinal moves are actions 0-3 of every grid, the diagonals 4-7 of
    a `moves 8` grid; `STAY` is the last action of a grid `with stay` (4 or 8), so its index
    comes from the world's action names (`WorldModel.action_of`), never from this value.
    """

    UP = 0
    RIGHT = 1
    DOWN = 2
    LEFT = 3
    UP_RIGHT = 4
    DOWN_RIGHT = 5
    DOWN_LEFT = 6
    UP_LEFT = 7
    STAY = 8

    @property
    def word(self) -> str:
        """The action word: `up`, `right`, `down`, `left`, `up-right`, ..., `stay`."""
        return self.name.lower().replace("_", "-")

    @property
    def compass(self) -> str:
        """The compass word: `north`, `east`, `south`, `west`, `north-east`, ... (`stay`)."""
        return _DIRECTION_TABLE[self][0]

    @property
    def words(self) -> tuple[str, ...]:
        """Every word that names this direction: action word, compass word, compass letter."""
        compass, letter, _ = _DIRECTION_TABLE[self]
        return tuple(dict.fromkeys((self.word, compass, letter)))

    @property
    def offset(self) -> tuple[int, int]:
        """The (row, col) displacement of this move on a grid ((0, 0) for `stay`)."""
        return _DIRECTION_TABLE[self][2]

    @property
    def is_cardinal(self) -> bool:
        """One of the four moves every grid has."""
        return self.value < 4

    @property
    def is_diagonal(self) -> bool:
        return 4 <= self.value < 8

    @classmethod
    def cardinal(cls) -> tuple[Direction, ...]:
        """up, right, down, left: the moves of a `moves 4` grid, in action order."""
        return (cls.UP, cls.RIGHT, cls.DOWN, cls.LEFT)

    @classmethod
    def moves(cls, count: int = 4, stay: bool = False) -> tuple[Direction, ...]:
        """The actions of a grid with `moves COUNT [with stay]`, in action index order."""
        chosen = tuple(d for d in cls if d.value < count)
        return chosen + ((cls.STAY,) if stay else ())

    @classmethod
    def from_word(cls, word: str) -> Direction | None:
        """The direction `word` names (any case, surrounding space ignored), or None."""
        return _BY_WORD.get(word.strip().lower())


#: compass word, compass letter, (row, col) offset of each direction.
_DIRECTION_TABLE: dict[Direction, tuple[str, str, tuple[int, int]]] = {
    Direction.UP: ("north", "n", (-1, 0)),
    Direction.RIGHT: ("east", "e", (0, 1)),
    Direction.DOWN: ("south", "s", (1, 0)),
    Direction.LEFT: ("west", "w", (0, -1)),
    Direction.UP_RIGHT: ("north-east", "ne", (-1, 1)),
    Direction.DOWN_RIGHT: ("south-east", "se", (1, 1)),
    Direction.DOWN_LEFT: ("south-west", "sw", (1, -1)),
    Direction.UP_LEFT: ("north-west", "nw", (-1, -1)),
    Direction.STAY: ("stay", "stay", (0, 0)),
}

_BY_WORD: dict[str, Direction] = {word: d for d in Direction for word in d.words}


class Rotation(enum.Enum):
    CLOCKWISE = "clockwise"
    ANTICLOCKWISE = "anticlockwise"


class TemplateKind(enum.Enum):
    UNSAFE = "unsafe"
    PREFERRED = "preferred"
    BLOCKED = "blocked"


Cell = tuple[int, int]


def _span() -> Span:
    return field(default=NO_SPAN, compare=False, repr=False)  # type: ignore[return-value]


# ---------------------------------------------------------------- world grid items


@dataclass(frozen=True, slots=True)
class MapRow:
    """One row of a map: its cell characters without spaces, and where it was written."""

    cells: str
    span: Span = _span()
    #: The row as written from its first cell on (spaces kept), so an error can point at one cell.
    raw: str = field(default="", compare=False, repr=False)

    def cell_span(self, index: int) -> Span:
        """Where the `index`-th cell of this row was written (spaces between cells skipped)."""
        seen = -1
        for offset, char in enumerate(self.raw):
            if not char.isspace():
                seen += 1
                if seen == index:
                    column = self.span.column + offset
                    return Span(self.span.line, column, self.span.line, column + 1)
        return self.span


@dataclass(frozen=True, slots=True)
class MapLayout:
    rows: tuple[MapRow, ...]
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class Legend:
    letter: str
    label: str
    span: Span = _span()
    letter_span: Span = _span()
    label_span: Span = _span()


@dataclass(frozen=True, slots=True)
class CellRef:
    """A written coordinate `(row, col)`; kept with its span so errors can point at it."""

    row: int
    col: int
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class StartDecl:
    cell: CellRef
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class GoalDecl:
    cells: tuple[CellRef, ...]
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class ObstacleDecl:
    cells: tuple[CellRef, ...]
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class LabelDecl:
    """`label NAME (r, c), ...`: free cells that carry NAME."""

    name: str
    cells: tuple[CellRef, ...]
    span: Span = _span()
    name_span: Span = _span()


@dataclass(frozen=True, slots=True)
class RegionRect:
    """`region NAME rows A..B cols C..D`, bounds inclusive."""

    name: str
    rows: tuple[int, int]
    cols: tuple[int, int]
    span: Span = _span()
    name_span: Span = _span()


@dataclass(frozen=True, slots=True)
class RegionCells:
    name: str
    cells: tuple[CellRef, ...]
    span: Span = _span()
    name_span: Span = _span()


@dataclass(frozen=True, slots=True)
class RewardDecl:
    """`reward TARGET N`; TARGET is `step`, `goal`, `obstacle` or a label."""

    target: str
    value: float
    span: Span = _span()
    target_span: Span = _span()
    #: `reward LABEL N once`: paid only on the first entry into LABEL in a run (v2).
    once: bool = False


# ---------------------------------------------------------------- region algebra (v2)


@dataclass(frozen=True, slots=True)
class RegionName:
    """A label used inside a region expression."""

    name: str
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class RegionNot:
    operand: RegionExpr
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class RegionAnd:
    left: RegionExpr
    right: RegionExpr
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class RegionOr:
    left: RegionExpr
    right: RegionExpr
    span: Span = _span()


RegionExpr = RegionName | RegionNot | RegionAnd | RegionOr


@dataclass(frozen=True, slots=True)
class RegionAlgebra:
    """`region NAME = EXPR` (`or`, `and`, `not`, parentheses over labels): in grid and gym worlds."""

    name: str
    expr: RegionExpr
    span: Span = _span()
    name_span: Span = _span()


# ---------------------------------------------------------------- world grid v2 items


@dataclass(frozen=True, slots=True)
class MovesDecl:
    """`moves 4|8 [with stay]`: the robot's actions (`Direction.moves(count, stay)`)."""

    count: int
    stay: bool = False
    span: Span = _span()
    count_span: Span = _span()


@dataclass(frozen=True, slots=True)
class SlipDecl:
    """`slip P`: a cardinal move goes sideways with probability P (P/2 each side)."""

    probability: float
    span: Span = _span()
    probability_span: Span = _span()


@dataclass(frozen=True, slots=True)
class AgentDecl:
    """`agent NAME starts CELL walks CELL, ...` (a closed route) or `... wanders in LABEL`.

    Exactly one of `route` (the listed cells, in order, the start among them) and `wanders_in`
    is set.
    """

    name: str
    start: CellRef
    route: tuple[CellRef, ...] | None = None
    wanders_in: str | None = None
    span: Span = _span()
    name_span: Span = _span()
    wanders_span: Span = _span()


GridItem = (
    MapLayout
    | Legend
    | StartDecl
    | GoalDecl
    | ObstacleDecl
    | LabelDecl
    | RegionRect
    | RegionCells
    | RewardDecl
    | RegionAlgebra
    | MovesDecl
    | SlipDecl
    | AgentDecl
)


@dataclass(frozen=True, slots=True)
class GridWorld:
    """`world grid [R by C] { ... }`; `size` is None for the map form."""

    size: tuple[int, int] | None
    items: tuple[GridItem, ...]
    span: Span = _span()
    #: The word `grid`, and `R by C` when a size is given: what world-level errors point at.
    keyword_span: Span = _span()
    size_span: Span = _span()


# ---------------------------------------------------------------- world gym items

OptionValue = str | int | float | bool


@dataclass(frozen=True, slots=True)
class GymOption:
    name: str
    value: OptionValue
    span: Span = _span()
    name_span: Span = _span()


@dataclass(frozen=True, slots=True)
class TileLabel:
    """`label NAME = tile "X"`: states whose map letter is X."""

    name: str
    tile: str
    span: Span = _span()
    name_span: Span = _span()


@dataclass(frozen=True, slots=True)
class RewardBelowLabel:
    """`label NAME = reward below N`: transitions whose reward is below N."""

    name: str
    threshold: float
    span: Span = _span()
    name_span: Span = _span()


GymItem = GymOption | TileLabel | RewardBelowLabel | RegionAlgebra


@dataclass(frozen=True, slots=True)
class GymWorld:
    env_id: str
    items: tuple[GymItem, ...]
    span: Span = _span()


# ---------------------------------------------------------------- world minigrid (v2)


@dataclass(frozen=True, slots=True)
class ObjectLabel:
    """`label NAME = tile "T" | facing "T" | carrying "T"` in a MiniGrid world.

    `kind` is `tile` (the agent's cell holds a T), `facing` (the cell in front of it does) or
    `carrying` (it carries a T).
    """

    name: str
    kind: str
    object_type: str
    span: Span = _span()
    name_span: Span = _span()
    type_span: Span = _span()


MinigridItem = GymOption | ObjectLabel | RegionAlgebra


@dataclass(frozen=True, slots=True)
class MinigridWorld:
    """`world minigrid "ID" { option seed N; label ... }`."""

    env_id: str
    items: tuple[MinigridItem, ...]
    span: Span = _span()
    id_span: Span = _span()


# ---------------------------------------------------------------- world prism (v2)


@dataclass(frozen=True, slots=True)
class ConstantDecl:
    """`constant NAME VALUE`: binds an undefined constant of the PRISM model."""

    name: str
    value: OptionValue
    span: Span = _span()
    name_span: Span = _span()


@dataclass(frozen=True, slots=True)
class PrismLabel:
    """`label NAME = "TEXT"`: the model's own label TEXT, or a PRISM expression over its variables."""

    name: str
    expression: str
    span: Span = _span()
    name_span: Span = _span()
    expression_span: Span = _span()


PrismItem = ConstantDecl | PrismLabel | RegionAlgebra


@dataclass(frozen=True, slots=True)
class PrismWorld:
    """`world prism "model.prism" { ... }`: a PRISM MDP as the world (path relative to the spec)."""

    path: str
    items: tuple[PrismItem, ...]
    span: Span = _span()
    path_span: Span = _span()


World = GridWorld | GymWorld | MinigridWorld | PrismWorld

# ---------------------------------------------------------------- safety


@dataclass(frozen=True, slots=True)
class NeverEnter:
    """`never enter LABEL [with probability above P]`."""

    label: str
    probability: float | None = None
    span: Span = _span()
    label_span: Span = _span()
    probability_span: Span = _span()


@dataclass(frozen=True, slots=True)
class NeverLeaveGrid:
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class NeverGo:
    """`never go DIRECTION in LABEL`."""

    direction: Direction
    label: str
    span: Span = _span()
    label_span: Span = _span()


@dataclass(frozen=True, slots=True)
class NeverComeWithin:
    """`never come within K of LABEL` (Manhattan distance), or `within K moves of LABEL`
    (`walking`: the fewest of the world's moves through cells that are not obstacles)."""

    distance: int
    label: str
    span: Span = _span()
    label_span: Span = _span()
    walking: bool = False


@dataclass(frozen=True, slots=True)
class NeverTake:
    """`never take LABEL`, LABEL a transition label."""

    label: str
    span: Span = _span()
    label_span: Span = _span()


@dataclass(frozen=True, slots=True)
class NeverEnterGoing:
    """`never enter LABEL going D` (`exception` False) or `never enter LABEL except going D`
    (`exception` True): about moves that end in LABEL from outside it."""

    label: str
    direction: Direction
    exception: bool = False
    span: Span = _span()
    label_span: Span = _span()
    direction_span: Span = _span()


# ---------------------------------------------------------------- safety over time (v2)


@dataclass(frozen=True, slots=True)
class NeverEnterVisiting:
    """`never enter LABEL before visiting OTHER` (`after` False) or `... after visiting OTHER`."""

    label: str
    visited: str
    after: bool = False
    span: Span = _span()
    label_span: Span = _span()
    visited_span: Span = _span()


@dataclass(frozen=True, slots=True)
class NeverEnterMoreThan:
    """`never enter LABEL more than N times`: the (N+1)-th entry is the violation."""

    label: str
    times: int
    span: Span = _span()
    label_span: Span = _span()
    times_span: Span = _span()


@dataclass(frozen=True, slots=True)
class NeverStayFor:
    """`never stay in LABEL for more than K steps`."""

    label: str
    steps: int
    span: Span = _span()
    label_span: Span = _span()
    steps_span: Span = _span()


@dataclass(frozen=True, slots=True)
class ReachWithin:
    """`after visiting TRIGGER, reach TARGET within K steps`."""

    trigger: str
    target: str
    steps: int
    span: Span = _span()
    trigger_span: Span = _span()
    target_span: Span = _span()
    steps_span: Span = _span()


# Past-time formulas of `always FORMULA` (docs/language.md, "Time").


@dataclass(frozen=True, slots=True)
class FormulaConst:
    value: bool
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class FormulaIn:
    """`in LABEL`: the state at this position carries LABEL."""

    label: str
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class FormulaDid:
    """`did D`: the move into this position was action D (false at position 0)."""

    direction: Direction
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class FormulaNot:
    operand: Formula
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class FormulaBinary:
    """`left OP right`, OP one of `and`, `or`, `implies`, `since`."""

    op: str
    left: Formula
    right: Formula
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class FormulaUnary:
    """`OP operand`, OP one of `previously`, `once`, `historically`; `within` bounds `once`
    and `historically` to the last K positions (`once within K F`)."""

    op: str
    operand: Formula
    within: int | None = None
    span: Span = _span()


Formula = FormulaConst | FormulaIn | FormulaDid | FormulaNot | FormulaBinary | FormulaUnary


@dataclass(frozen=True, slots=True)
class Always:
    """`always FORMULA`: violated at the first position where FORMULA is false."""

    formula: Formula
    span: Span = _span()


#: The safety rules over time: they need a monitor (synthesis/monitors.py).
TemporalRule = NeverEnterVisiting | NeverEnterMoreThan | NeverStayFor | ReachWithin | Always

SafetyRule = NeverEnter | NeverLeaveGrid | NeverGo | NeverComeWithin | NeverTake | NeverEnterGoing | TemporalRule


@dataclass(frozen=True, slots=True)
class Safety:
    rules: tuple[SafetyRule, ...]
    lookahead: int | None = None
    span: Span = _span()
    #: Where each `lookahead` line stood, so the checker can report a repeated or late one.
    lookahead_spans: tuple[Span, ...] = field(default=(), compare=False, repr=False)
    #: Where the first `lookahead` line's number stood.
    lookahead_value_span: Span = _span()


# ---------------------------------------------------------------- preferences


@dataclass(frozen=True, slots=True)
class PreferDirection:
    direction: Direction
    scope: str | None = None
    span: Span = _span()
    scope_span: Span = _span()
    #: `until visiting L` / `after visiting L` (v2), after any `in LABEL` scope.
    visit: VisitScope | None = None


@dataclass(frozen=True, slots=True)
class PreferAvoiding:
    rotation: Rotation
    scope: str | None = None
    span: Span = _span()
    scope_span: Span = _span()
    #: `until visiting L` / `after visiting L` (v2), after any `in LABEL` scope.
    visit: VisitScope | None = None


@dataclass(frozen=True, slots=True)
class PreferTowardsGoal:
    scope: str | None = None
    span: Span = _span()
    scope_span: Span = _span()
    #: `until visiting L` / `after visiting L` (v2), after any `in LABEL` scope.
    visit: VisitScope | None = None


@dataclass(frozen=True, slots=True)
class PreferAwayFrom:
    label: str
    scope: str | None = None
    span: Span = _span()
    label_span: Span = _span()
    scope_span: Span = _span()
    #: `until visiting L` / `after visiting L` (v2), after any `in LABEL` scope.
    visit: VisitScope | None = None


@dataclass(frozen=True, slots=True)
class PreferTowards:
    """`prefer going towards LABEL` for a label other than `goal`: a first move of a shortest
    safe path to the nearest LABEL state."""

    label: str
    scope: str | None = None
    span: Span = _span()
    label_span: Span = _span()
    scope_span: Span = _span()
    visit: VisitScope | None = None


@dataclass(frozen=True, slots=True)
class VisitScope:
    """`until visiting LABEL` (`after` False) or `after visiting LABEL` on a preference (v2)."""

    label: str
    after: bool = False
    span: Span = _span()
    label_span: Span = _span()


PreferenceRule = PreferDirection | PreferAvoiding | PreferTowardsGoal | PreferAwayFrom | PreferTowards


@dataclass(frozen=True, slots=True)
class Preferences:
    rules: tuple[PreferenceRule, ...]
    span: Span = _span()


# ---------------------------------------------------------------- explanations


@dataclass(frozen=True, slots=True)
class Template:
    kind: TemplateKind
    text: str
    span: Span = _span()
    #: The string token as written (quotes and escapes kept): template errors point inside it.
    raw: str = field(default="", compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class Explanations:
    templates: tuple[Template, ...]
    span: Span = _span()


# ---------------------------------------------------------------- the file


@dataclass(frozen=True, slots=True)
class SpecFile:
    name: str | None
    world: World
    safety: Safety | None = None
    preferences: Preferences | None = None
    explanations: Explanations | None = None
    span: Span = _span()
    #: Where the `shield "NAME"` line stood (NO_SPAN without one).
    header_span: Span = _span()
