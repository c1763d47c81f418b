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
    """A grid move; the value is the action index of a grid world.

    The one home of the direction words: the action word (`up`), the compass word (`north`)
    and the letter (`n`) a world may call its action, and the move's (row, col) offset.
    """

    UP = 0
    RIGHT = 1
    DOWN = 2
    LEFT = 3

    @property
    def word(self) -> str:
        """The action word: `up`, `right`, `down`, `left` (a grid world's action names)."""
        return self.name.lower()

    @property
    def compass(self) -> str:
        """The compass word: `north`, `east`, `south`, `west` (the paper's phrasing)."""
        return _DIRECTION_TABLE[self][0]

    @property
    def words(self) -> tuple[str, ...]:
        """Every word that names this direction: action word, compass word, compass letter."""
        compass, letter, _ = _DIRECTION_TABLE[self]
        return (self.word, compass, letter)

    @property
    def offset(self) -> tuple[int, int]:
        """The (row, col) displacement of this move on a grid."""
        return _DIRECTION_TABLE[self][2]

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


GridItem = MapLayout | Legend | StartDecl | GoalDecl | ObstacleDecl | LabelDecl | RegionRect | RegionCells | RewardDecl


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


GymItem = GymOption | TileLabel | RewardBelowLabel


@dataclass(frozen=True, slots=True)
class GymWorld:
    env_id: str
    items: tuple[GymItem, ...]
    span: Span = _span()


World = GridWorld | GymWorld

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
    """`never come within K of LABEL` (Manhattan distance)."""

    distance: int
    label: str
    span: Span = _span()
    label_span: Span = _span()


@dataclass(frozen=True, slots=True)
class NeverTake:
    """`never take LABEL`, LABEL a transition label."""

    label: str
    span: Span = _span()
    label_span: Span = _span()


SafetyRule = NeverEnter | NeverLeaveGrid | NeverGo | NeverComeWithin | NeverTake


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


@dataclass(frozen=True, slots=True)
class PreferAvoiding:
    rotation: Rotation
    scope: str | None = None
    span: Span = _span()
    scope_span: Span = _span()


@dataclass(frozen=True, slots=True)
class PreferTowardsGoal:
    scope: str | None = None
    span: Span = _span()
    scope_span: Span = _span()


@dataclass(frozen=True, slots=True)
class PreferAwayFrom:
    label: str
    scope: str | None = None
    span: Span = _span()
    label_span: Span = _span()
    scope_span: Span = _span()


PreferenceRule = PreferDirection | PreferAvoiding | PreferTowardsGoal | PreferAwayFrom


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
