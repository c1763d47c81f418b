"""Drawing compiled tables: a text grid for the terminal, a PNG with matplotlib.

Both read only `CompiledTables` (and the `cells` rows the compiler stores in `meta`), so an
artifact draws the same as the spec it came from. The picture shows what a user needs to
judge a spec: obstacles, start, goal, the preferred move of each cell, the cells outside the
winning region, and which moves are unsafe and why.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from shieldlang.errors import DataError
from shieldlang.tables.compiled import LEAVES_WINNING, CompiledTables
from shieldlang.worlds.model import describe_state

ARROWS = {"up": "↑", "right": "→", "down": "↓", "left": "←", "north": "↑", "east": "→", "south": "↓", "west": "←"}
OFFSETS = {"up": (-1, 0), "right": (0, 1), "down": (1, 0), "left": (0, -1)}
OFFSETS.update({"north": (-1, 0), "east": (0, 1), "south": (1, 0), "west": (0, -1)})

#: Largest grid drawn in a terminal; larger ones ask for --png.
TERMINAL_LIMIT = 80

LEGEND = (
    "legend: S start  G goal  # obstacle  ↑ → ↓ ← preferred move  · no preference\n"
    "        ! the preferred move is unsafe (the shield overrides it)  x outside the winning region"
)


def cell_kinds(tables: CompiledTables) -> list[str] | None:
    """Rows of `.#GS` for a grid: from `meta["cells"]`, else guessed from the tables
    (terminal cells in the winning region as goals, other terminal cells as obstacles)."""
    shape = tables.shape or _meta_shape(tables)
    if shape is None:
        return None
    rows, cols = shape
    cells = tables.meta.get("cells")
    if isinstance(cells, list) and len(cells) == rows and all(isinstance(r, str) and len(r) == cols for r in cells):
        return list(cells)
    kinds = np.full(rows * cols, ord("."), dtype=np.uint8)
    kinds[tables.terminal & tables.winning] = ord("G")
    kinds[tables.terminal & ~tables.winning] = ord("#")
    for start in tables.meta.get("start") or ():
        if isinstance(start, int) and 0 <= start < rows * cols:
            kinds[start] = ord("S")
    return [row.tobytes().decode("ascii") for row in kinds.reshape(rows, cols)]


def _meta_shape(tables: CompiledTables) -> tuple[int, int] | None:
    world = tables.meta.get("world") or {}
    rows, cols = world.get("rows"), world.get("cols")
    if isinstance(rows, int) and isinstance(cols, int) and rows * cols == tables.n_states:
        return rows, cols
    return None


def consequence_text(tables: CompiledTables, state: int, action: int) -> str:
    """What taking `action` in `state` would do, from the violation table and meta phrases."""
    rule = int(tables.violation[state, action])
    where = int(tables.violation_state[state, action])
    shape = tables.shape or _meta_shape(tables)
    if rule == LEAVES_WINNING:
        phrase = str(tables.meta.get("winning_consequence") or "leave the winning region")
    else:
        phrases = tables.meta.get("consequences") or ()
        phrase = str(phrases[rule]) if 0 <= rule < len(phrases) else "break a safety rule"
    return phrase.replace("{cell}", describe_state(where if where >= 0 else state, shape))


def render_text(tables: CompiledTables, *, limit: int = 40, title: str | None = None) -> str:
    """The tables as text: a grid (for grid worlds), the legend, and the unsafe moves."""
    names = tables.action_names
    shape = tables.shape or _meta_shape(tables)
    lines: list[str] = []
    header = title or str(tables.meta.get("name") or "shield")
    size = f"{shape[0]} x {shape[1]} grid" if shape else f"{tables.n_states} states"
    lines.append(f"{header}: {size}, {tables.n_actions} actions ({', '.join(names)})")
    cells = cell_kinds(tables)
    if shape is not None and cells is not None:
        rows, cols = shape
        if rows > TERMINAL_LIMIT or cols > TERMINAL_LIMIT:
            lines.append(f"(too large to draw in a terminal: {rows} x {cols}; use --png PATH)")
        else:
            lines.extend(_grid_lines(tables, cells, rows, cols))
            lines.append(LEGEND)
            lines.extend(_label_lines(tables))
    else:
        lines.extend(_state_lines(tables, limit))
    lines.extend(_unsafe_lines(tables, limit))
    return "\n".join(lines)


def labels_of(tables: CompiledTables) -> dict[str, list[int]]:
    """The user labels stored by the compiler (`meta["labels"]`): name -> states."""
    labels = tables.meta.get("labels")
    if not isinstance(labels, dict):
        return {}
    return {str(k): [int(s) for s in v] for k, v in labels.items() if isinstance(v, list)}


def _label_lines(tables: CompiledTables, per_label: int = 6) -> list[str]:
    lines = []
    for name, states in labels_of(tables).items():
        cells = ", ".join(describe_state(s, tables.shape) for s in states[:per_label])
        more = f" and {len(states) - per_label} more" if len(states) > per_label else ""
        lines.append(f"        {name}: {cells}{more}")
    return ["labels:" + lines[0][7:], *lines[1:]] if lines else []


def _grid_lines(tables: CompiledTables, cells: Sequence[str], rows: int, cols: int) -> list[str]:
    names = tables.action_names
    safe = tables.safe
    width = len(str(rows - 1))
    head = " " * (width + 2) + "".join(f"{c % 100:<3}" for c in range(cols))
    out = [head.rstrip()]
    for r in range(rows):
        parts = []
        for c in range(cols):
            s = r * cols + c
            kind = cells[r][c]
            p = int(tables.preferred[s])
            if kind in "#G":
                symbol = kind
            elif kind == "S":
                symbol = "S"
            elif p >= 0:
                symbol = ARROWS.get(names[p], "*")
            else:
                symbol = "·"
            marker = " "
            if kind not in "#G":
                if not tables.winning[s]:
                    marker = "x"
                elif p >= 0 and not safe[s, p]:
                    marker = "!"
            parts.append(symbol + marker + " ")
        out.append(f"{r:>{width}}  " + "".join(parts).rstrip())
    return out


def _state_lines(tables: CompiledTables, limit: int) -> list[str]:
    names = tables.action_names
    out = ["state  safe actions                     preferred"]
    # -1 lists every state; 0 (no unsafe-move list) still shows the first 20.
    shown = tables.n_states if limit < 0 else min(tables.n_states, limit or 20)
    for s in range(shown):
        if tables.terminal[s]:
            safe_text = "(terminal)"
        else:
            safe_text = ", ".join(names[a] for a in np.flatnonzero(tables.safe[s])) or "none"
            if not tables.winning[s]:
                safe_text += "  [outside the winning region]"
        p = int(tables.preferred[s])
        out.append(f"{s:<6} {safe_text:<32} {names[p] if p >= 0 else '-'}")
    if shown < tables.n_states:
        out.append(f"... and {tables.n_states - shown} more states")
    return out


def _unsafe_lines(tables: CompiledTables, limit: int) -> list[str]:
    if limit == 0:
        return []
    shape = tables.shape or _meta_shape(tables)
    names = tables.action_names
    moving = ~tables.terminal
    states = np.flatnonzero(moving & ~tables.safe.all(axis=1))
    if states.size == 0:
        return ["no unsafe moves"]
    out = [f"unsafe moves ({int((~tables.safe[moving]).sum())} in {states.size} states):"]
    shown = states if limit < 0 else states[:limit]
    for s in shown:
        parts = [f"{names[a]} would {consequence_text(tables, int(s), int(a))}" for a in np.flatnonzero(~tables.safe[s])]
        out.append(f"  {describe_state(int(s), shape)}: " + "; ".join(parts))
    if shown.size < states.size:
        out.append(f"  ... and {states.size - shown.size} more states (--limit -1 lists all)")
    return out


# ---------------------------------------------------------------- PNG


def render_png(tables: CompiledTables, path: str | os.PathLike[str], *, title: str | None = None) -> None:
    """Draw the grid to a PNG: cell kinds, outside-winning cells, preferred arrows (grids up
    to 60 x 60) and a red tick on each side of a cell whose move is unsafe."""
    plt = _pyplot()
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Patch

    shape = tables.shape or _meta_shape(tables)
    if shape is None:
        raise DataError("only worlds with rows and columns can be drawn", "use `shieldlang show FILE` without --png")
    rows, cols = shape
    cells = cell_kinds(tables) or ["." * cols] * rows
    kinds = np.array([list(r) for r in cells])
    colours = {
        ".": (1.0, 1.0, 1.0),
        "#": (0.25, 0.25, 0.28),
        "G": (0.55, 0.85, 0.55),
        "S": (0.60, 0.75, 0.95),
    }
    image = np.ones((rows, cols, 3))
    for kind, colour in colours.items():
        image[kinds == kind] = colour
    outside = (~tables.winning.reshape(rows, cols)) & np.isin(kinds, [".", "S"])
    image[outside] = (0.97, 0.72, 0.72)

    scale = max(4.0, min(12.0, 0.45 * max(rows, cols)))
    fig, ax = plt.subplots(figsize=(scale * cols / max(rows, cols) + 1.5, scale * rows / max(rows, cols) + 1.0))
    try:
        ax.imshow(image, interpolation="nearest")
        names = tables.action_names
        if rows <= 60 and cols <= 60:
            preferred = tables.preferred
            states = np.flatnonzero(preferred >= 0)
            offsets = np.array([OFFSETS.get(names[a], (0, 0)) for a in range(tables.n_actions)], dtype=float)
            if states.size:
                dr = offsets[preferred[states], 0]
                dc = offsets[preferred[states], 1]
                ok = tables.safe[states, preferred[states]]
                y, x = np.divmod(states, cols)
                for mask, arrow_colour in ((ok, "#1f4e9c"), (~ok, "#d08000")):
                    if mask.any():
                        ax.quiver(
                            x[mask],
                            y[mask],
                            dc[mask],
                            dr[mask],  # y grows downwards here
                            color=arrow_colour,
                            angles="xy",
                            scale_units="xy",
                            scale=2.2,
                            width=0.006,
                            pivot="middle",
                        )
            segments: list[Any] = []
            moving = np.flatnonzero(~tables.terminal)
            for a in range(tables.n_actions):
                off = OFFSETS.get(names[a])
                if off is None:
                    continue
                bad = moving[~tables.safe[moving, a]]
                y, x = np.divmod(bad, cols)
                cy, cx = y + 0.42 * off[0], x + 0.42 * off[1]
                hy, hx = 0.3 * abs(off[1]), 0.3 * abs(off[0])
                segments.extend(zip(zip(cx - hx, cy - hy), zip(cx + hx, cy + hy)))
            if segments:
                ax.add_collection(LineCollection(segments, colors="#c01010", linewidths=2.0))
            for name, labelled in labels_of(tables).items():
                for state in labelled:
                    y0, x0 = divmod(state, cols)
                    ax.text(x0 - 0.44, y0 - 0.44, name[:3], fontsize=6.5, color="#6a2c91", ha="left", va="top")
        ax.set_xticks(range(cols) if cols <= 30 else [])
        ax.set_yticks(range(rows) if rows <= 30 else [])
        ax.set_xticks(np.arange(-0.5, cols, 1), minor=True)
        ax.set_yticks(np.arange(-0.5, rows, 1), minor=True)
        if rows <= 60 and cols <= 60:
            ax.grid(which="minor", color="#cccccc", linewidth=0.5)
        ax.tick_params(which="minor", length=0)
        ax.set_title(title or str(tables.meta.get("name") or "shield"))
        handles = [
            Patch(color=colours["#"], label="obstacle"),
            Patch(color=colours["G"], label="goal"),
            Patch(color=colours["S"], label="start"),
            Patch(color=(0.97, 0.72, 0.72), label="outside the winning region"),
            Patch(color="#1f4e9c", label="preferred move"),
            Patch(color="#d08000", label="preferred move, unsafe"),
            Patch(color="#c01010", label="unsafe move (red side)"),
        ]
        if labels_of(tables):
            handles.append(Patch(color="#6a2c91", label="labelled cell (first letters of the label)"))
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
        fig.tight_layout()
        try:
            fig.savefig(os.fspath(path), dpi=120)
        except OSError as error:
            raise DataError(f"cannot write the picture: {error.strerror or error}", where=os.fspath(path)) from None
    finally:
        plt.close(fig)


def _pyplot() -> Any:
    try:
        import matplotlib
    except ImportError:
        raise DataError(
            "drawing a PNG needs matplotlib, which is not installed",
            "pip install 'shieldlang[plot]'",
        ) from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
