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
    """A grid move; the value is the action index of a grid world."""

    UP = 0
    RIGHT = 1
    DOWN = 2
    LEFT = 3

    @property
    def word(self) -> str:
        return self.name.lower()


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


@dataclass(frozen=True, slots=True)
class MapLayout:
    rows: tuple[MapRow, ...]
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class Legend:
    letter: str
    label: str
    span: Span = _span()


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


@dataclass(frozen=True, slots=True)
class RegionRect:
    """`region NAME rows A..B cols C..D`, bounds inclusive."""

    name: str
    rows: tuple[int, int]
    cols: tuple[int, int]
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class RegionCells:
    name: str
    cells: tuple[CellRef, ...]
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class RewardDecl:
    """`reward TARGET N`; TARGET is `step`, `goal`, `obstacle` or a label."""

    target: str
    value: float
    span: Span = _span()


GridItem = MapLayout | Legend | StartDecl | GoalDecl | ObstacleDecl | LabelDecl | RegionRect | RegionCells | RewardDecl


@dataclass(frozen=True, slots=True)
class GridWorld:
    """`world grid [R by C] { ... }`; `size` is None for the map form."""

    size: tuple[int, int] | None
    items: tuple[GridItem, ...]
    span: Span = _span()


# ---------------------------------------------------------------- world gym items

OptionValue = str | int | float | bool


@dataclass(frozen=True, slots=True)
class GymOption:
    name: str
    value: OptionValue
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class TileLabel:
    """`label NAME = tile "X"`: states whose map letter is X."""

    name: str
    tile: str
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class RewardBelowLabel:
    """`label NAME = reward below N`: transitions whose reward is below N."""

    name: str
    threshold: float
    span: Span = _span()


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


@dataclass(frozen=True, slots=True)
class NeverLeaveGrid:
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class NeverGo:
    """`never go DIRECTION in LABEL`."""

    direction: Direction
    label: str
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class NeverComeWithin:
    """`never come within K of LABEL` (Manhattan distance)."""

    distance: int
    label: str
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class NeverTake:
    """`never take LABEL`, LABEL a transition label."""

    label: str
    span: Span = _span()


SafetyRule = NeverEnter | NeverLeaveGrid | NeverGo | NeverComeWithin | NeverTake


@dataclass(frozen=True, slots=True)
class Safety:
    rules: tuple[SafetyRule, ...]
    lookahead: int | None = None
    span: Span = _span()
    #: Where each `lookahead` line stood, so the checker can report a repeated or late one.
    lookahead_spans: tuple[Span, ...] = field(default=(), compare=False, repr=False)


# ---------------------------------------------------------------- preferences


@dataclass(frozen=True, slots=True)
class PreferDirection:
    direction: Direction
    scope: str | None = None
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class PreferAvoiding:
    rotation: Rotation
    scope: str | None = None
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class PreferTowardsGoal:
    scope: str | None = None
    span: Span = _span()


@dataclass(frozen=True, slots=True)
class PreferAwayFrom:
    label: str
    scope: str | None = None
    span: Span = _span()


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
