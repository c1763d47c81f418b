"""The page's drawing (a grid of obstacles, a start and a goal, and one preference) as spec text,
checked by the real checker; and a checked grid spec back as a drawing with the shield's overlay.

The page never writes spec text itself: it sends the drawing here, shows the text this module
returns, and every check goes through `shieldlang.loads`, so what the page shows is exactly what
`shieldlang check` would say about the same text.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from shieldlang.errors import DataError, SpecError

#: The largest grid the page accepts: big enough for any study map, small enough that a
#: request cannot make the server compile and train for minutes.
MAX_SIDE = 20
#: The largest spec text accepted from the page (characters).
MAX_SOURCE = 20_000
#: The longest preference sentence accepted.
MAX_SENTENCE = 200

#: The paper's four preferences (its Figure "preferences"), as the page offers them.
PAPER_PREFERENCES: dict[str, str] = {
    "clockwise": "avoid the obstacles clockwise",
    "anticlockwise": "avoid the obstacles anticlockwise",
    "north": "go north",
    "south": "go south",
}

Cell = tuple[int, int]


@dataclass(frozen=True)
class Drawing:
    """A grid as the page draws it; `preference` is a key of PAPER_PREFERENCES or a sentence."""

    rows: int
    cols: int
    start: Cell
    goal: Cell
    obstacles: frozenset[Cell]
    preference: str

    def to_json(self) -> dict[str, Any]:
        return {
            "rows": self.rows,
            "cols": self.cols,
            "start": list(self.start),
            "goal": list(self.goal),
            "obstacles": sorted([list(cell) for cell in self.obstacles]),
            "preference": self.preference,
        }


def _integer(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise DataError(f"`{name}` must be a whole number, not {type(value).__name__}", where="drawing")
    return value


def _cell(value: Any, name: str, rows: int, cols: int) -> Cell:
    if not isinstance(value, list | tuple) or len(value) != 2:
        raise DataError(f"`{name}` must be a cell [row, col]", hint="for example [4, 0]", where="drawing")
    row, col = _integer(value[0], f"{name} row"), _integer(value[1], f"{name} col")
    if not (0 <= row < rows and 0 <= col < cols):
        raise DataError(
            f"`{name}` ({row}, {col}) is outside the {rows} x {cols} grid", hint="rows and columns count from 0", where="drawing"
        )
    return row, col


def drawing_from_json(data: Any) -> Drawing:
    """The page's JSON drawing, validated: a DataError names the first bad field."""
    if not isinstance(data, Mapping):
        raise DataError(
            "a drawing must be a JSON object", hint='{"rows": 5, "cols": 6, "start": [4, 0], "goal": [0, 5], ...}', where="drawing"
        )
    rows, cols = _integer(data.get("rows"), "rows"), _integer(data.get("cols"), "cols")
    if not (2 <= rows <= MAX_SIDE and 2 <= cols <= MAX_SIDE):
        raise DataError(f"a {rows} x {cols} grid is not allowed", hint=f"rows and columns from 2 to {MAX_SIDE}", where="drawing")
    start = _cell(data.get("start"), "start", rows, cols)
    goal = _cell(data.get("goal"), "goal", rows, cols)
    if start == goal:
        raise DataError("the start and the goal are the same cell", hint="place the goal somewhere else", where="drawing")
    raw = data.get("obstacles", [])
    if not isinstance(raw, list) or len(raw) > rows * cols:
        raise DataError("`obstacles` must be a list of cells [row, col]", where="drawing")
    obstacles = frozenset(_cell(cell, "obstacle", rows, cols) for cell in raw) - {start, goal}
    preference = data.get("preference", "clockwise")
    if not isinstance(preference, str) or len(preference) > MAX_SENTENCE:
        raise DataError(f"`preference` must be a sentence of at most {MAX_SENTENCE} characters", where="drawing")
    return Drawing(rows, cols, start, goal, obstacles, preference.strip())


def preference_rule_text(preference: str) -> str:
    """The canonical rule (`prefer avoiding obstacles clockwise`) for one of the paper's four
    preferences or a typed sentence; SpecError (positioned in the sentence) when none matches."""
    from shieldlang.lang.loading import parse_preference
    from shieldlang.lang.printer import format_preference_rule

    sentence = PAPER_PREFERENCES.get(preference.lower(), preference)
    return format_preference_rule(parse_preference(sentence))


def spec_source(drawing: Drawing, rule: str | None, name: str = "studio") -> str:
    """The spec text of a drawing: the paper's rewards and safety rules, `rule` as preference."""
    lines = []
    for row in range(drawing.rows):
        cells = []
        for col in range(drawing.cols):
            cell = (row, col)
            cells.append("S" if cell == drawing.start else "G" if cell == drawing.goal else "#" if cell in drawing.obstacles else ".")
        lines.append("    " + " ".join(cells))
    grid = "\n".join(lines)
    preferences = f"\npreferences {{\n  {rule}\n}}\n" if rule else ""
    return (
        f'shield "{name}"\n\n'
        "world grid {\n"
        '  map """\n'
        f"{grid}\n"
        '  """\n'
        "  reward step -1\n"
        "  reward goal 10\n"
        "  reward obstacle -10\n"
        "}\n\n"
        "safety {\n"
        "  never enter obstacle\n"
        "  never leave grid\n"
        "}\n"
        f"{preferences}"
    )


def diagnostics_json(error: SpecError) -> list[dict[str, Any]]:
    """A SpecError's diagnostics as the page shows them inline (line, column, width, hint)."""
    return [
        {
            "line": d.line,
            "column": d.column,
            "width": d.width,
            "message": d.message,
            "hint": d.hint,
            "severity": d.severity,
            "code": d.code,
            "text": d.format(),
        }
        for d in error.diagnostics
    ]


def check_source(source: str, filename: str = "studio.shield") -> tuple[Any, list[dict[str, Any]]]:
    """(spec, []) when `source` checks, else (None, diagnostics). Oversized text is a DataError."""
    from shieldlang.lang.loading import loads

    if len(source) > MAX_SOURCE:
        raise DataError(
            f"the spec text is {len(source)} characters long",
            hint=f"the studio takes specs of at most {MAX_SOURCE} characters",
            where="spec",
        )
    try:
        return loads(source, filename), []
    except SpecError as error:
        return None, diagnostics_json(error)


def grid_view(spec: Any, seed: int = 0) -> dict[str, Any]:
    """A checked grid spec as the page draws it, with the shield's overlay: the safe moves of
    every cell and the preferred move (an index into `actions`, -1 where none)."""
    from shieldlang.lang.spec import GridLayout
    from shieldlang.runtime.build import compile as compile_spec

    layout = spec.world
    if not isinstance(layout, GridLayout):
        raise DataError("the studio draws grid worlds only", hint="open a spec with `world grid { ... }`", where="spec")
    if layout.rows > MAX_SIDE or layout.cols > MAX_SIDE:
        raise DataError(
            f"a {layout.rows} x {layout.cols} grid is too large for the studio", hint=f"rows and columns up to {MAX_SIDE}", where="spec"
        )
    shield = compile_spec(spec, seed=seed)
    goals = np.argwhere(layout.goals)
    return {
        "rows": layout.rows,
        "cols": layout.cols,
        "start": list(layout.start),
        "goal": [int(v) for v in goals[0]] if len(goals) else None,
        "goals": goals.tolist(),
        "obstacles": np.argwhere(layout.obstacles).tolist(),
        "actions": list(shield.action_names),
        "safe": shield.safe.astype(np.int8).tolist(),
        "preferred": shield.preferred.astype(int).tolist(),
        "preferences": [rule_text for rule_text in _preference_texts(spec)],
    }


def _preference_texts(spec: Any) -> list[str]:
    from shieldlang.lang.printer import format_preference_rule

    return [format_preference_rule(rule) for rule in spec.preference_rules]
