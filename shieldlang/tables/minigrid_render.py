"""`show` for MiniGrid shields: the layout with the shield's overlay, as text or a picture.

Everything comes from the artifact's meta (`meta["minigrid"]`, written by worlds/minigrid.py):
the layout's size, MiniGrid's own encoding of its grid, and the cell and heading of every state.
The text view draws one character per cell (`#` wall, `~` lava, `G` goal, `D` door, `k` key,
`b` ball, `x` box, `_` floor, `.` empty; the start as `>` `v` `<` `^`, its heading) and marks
with `!` each free cell where moving forward is unsafe for some heading, then lists every unsafe
move with its consequence. The picture is MiniGrid's own rendering of the layout (its renderer,
so it needs minigrid) with a red bar on each side of a cell that the shield forbids entering
by moving forward from there, and the start agent drawn as MiniGrid draws it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from shieldlang.tables.compiled import CompiledTables

#: The codes of worlds/minigrid.py's static layout, as letters.
_LETTERS = {0: ".", 1: "#", 2: "_", 3: "~", 4: "G", 5: "D"}
_THINGS = {"key": "k", "ball": "b", "box": "x"}
_HEADING_ARROWS = (">", "v", "<", "^")
_HEADING_WORDS = ("east", "south", "west", "north")
_VECTORS = ((1, 0), (0, 1), (-1, 0), (0, -1))


def minigrid_meta(tables: CompiledTables) -> Mapping[str, Any] | None:
    """The MiniGrid part of the meta, when these are a MiniGrid world's tables."""
    world = tables.meta.world
    if world is None or world.kind != "minigrid":
        return None
    found = tables.meta.extra.get("minigrid")
    n_world = tables.n_states if tables.product is None else tables.product.n_world_states
    if not isinstance(found, dict) or len(found.get("cell", ())) != n_world:
        return None
    return found


def _forward_unsafe(tables: CompiledTables, grid: Mapping[str, Any]) -> np.ndarray:
    """bool [cells, 4]: moving forward is unsafe from that cell with that heading (some state)."""
    names = list(tables.action_names)
    width, height = int(grid["width"]), int(grid["height"])
    out = np.zeros((width * height, 4), dtype=bool)
    if "forward" not in names:
        return out
    cell = np.asarray(grid["cell"], dtype=np.int64)
    heading = np.asarray(grid["direction"], dtype=np.int64)
    world_state = _world_state(tables)
    unsafe = ~tables.safe[:, names.index("forward")] & ~tables.terminal
    out[cell[world_state[unsafe]], heading[world_state[unsafe]]] = True
    return out


def _world_state(tables: CompiledTables) -> np.ndarray:
    product = tables.product
    if product is None:
        return np.arange(tables.n_states)
    return np.asarray(product.world_state, dtype=np.int64)


def render_minigrid_text(tables: CompiledTables, grid: Mapping[str, Any], *, limit: int = 40, title: str | None = None) -> str:
    width, height = int(grid["width"]), int(grid["height"])
    names = tables.action_names
    world = tables.meta.world
    header = title or tables.meta.name or "shield"
    lines = [
        f"{header}: MiniGrid `{world.id if world else '?'}`, {width} x {height} layout, {tables.n_states} states, "
        f"{tables.n_actions} actions ({', '.join(names)})"
    ]
    static = list(grid["static"])
    letters = [_LETTERS.get(int(c), "?") for c in static]
    for cell, kind in grid.get("things", []):
        letters[int(cell)] = _THINGS.get(str(kind), "?")
    unsafe = _forward_unsafe(tables, grid)
    for cell in np.flatnonzero(unsafe.any(axis=1)).tolist():
        if letters[cell] in "._D":
            letters[cell] = "!"
    cells = np.asarray(grid["cell"], dtype=np.int64)
    headings = np.asarray(grid["direction"], dtype=np.int64)
    for start in tables.meta.start:
        ws = int(_world_state(tables)[int(start)])
        letters[int(cells[ws])] = _HEADING_ARROWS[int(headings[ws])]
    lines.append("     " + " ".join(str(x % 10) for x in range(width)) + "   x")
    for y in range(height):
        lines.append(f"  {y:>2} " + " ".join(letters[y * width : (y + 1) * width]))
    lines.append("   y")
    lines.append(
        "legend: # wall  ~ lava  G goal  D door  k key  b ball  x box  _ floor  . free  > v < ^ the start and its heading  "
        "! moving forward is unsafe here for some heading"
    )
    lines.extend(_unsafe_lines(tables, grid, limit))
    return "\n".join(lines)


def _place(grid: Mapping[str, Any], cell: int) -> str:
    width = int(grid["width"])
    return f"({cell % width}, {cell // width})"


def _unsafe_lines(tables: CompiledTables, grid: Mapping[str, Any], limit: int) -> list[str]:
    from shieldlang.tables.render import consequence_phrase

    if limit == 0:
        return []
    names = tables.action_names
    cells = np.asarray(grid["cell"], dtype=np.int64)
    headings = np.asarray(grid["direction"], dtype=np.int64)
    world_state = _world_state(tables)
    moving = ~tables.terminal
    states = np.flatnonzero(moving & ~tables.safe.all(axis=1))
    if states.size == 0:
        return ["no unsafe moves"]
    out = [f"unsafe moves ({int((~tables.safe[moving]).sum())} in {states.size} states):"]
    shown = states if limit < 0 else states[:limit]
    meta = tables.meta
    phrases = tuple(meta.consequences)
    for s in shown.tolist():
        ws = int(world_state[s])
        parts = []
        for a in np.flatnonzero(~tables.safe[s]).tolist():
            where = int(tables.violation_state[s, a])
            at = int(world_state[where]) if where >= 0 else ws
            phrase = consequence_phrase(int(tables.violation[s, a]), _place(grid, int(cells[at])), phrases, meta.winning_consequence)
            parts.append(f"{names[a]} would {phrase}")
        out.append(f"  {_place(grid, int(cells[ws]))} facing {_HEADING_WORDS[int(headings[ws])]}: " + "; ".join(parts))
    if shown.size < states.size:
        out.append(f"  ... and {states.size - shown.size} more states (--limit -1 lists all)")
    return out


def minigrid_png_bytes(
    tables: CompiledTables, grid: Mapping[str, Any], *, title: str | None = None, paths: Sequence[Sequence[int]] = ()
) -> bytes:
    """MiniGrid's rendering of the layout with the shield's overlay, as PNG bytes; `paths`
    (explanations' witnesses, states) drawn as numbered lines through the cells' centres."""
    import io

    from shieldlang.errors import DataError

    try:
        from minigrid.core.grid import Grid
    except ImportError:
        raise DataError("drawing a MiniGrid layout needs minigrid, which is not installed", "pip install 'shieldlang[minigrid]'") from None
    width, height = int(grid["width"]), int(grid["height"])
    encoding = np.asarray(grid["encoding"], dtype=np.uint8).reshape(width, height, 3)
    layout, _ = Grid.decode(encoding)
    tile = 32
    cells = np.asarray(grid["cell"], dtype=np.int64)
    headings = np.asarray(grid["direction"], dtype=np.int64)
    start = int(_world_state(tables)[int(tables.meta.start[0])]) if tables.meta.start else 0
    agent = (int(cells[start]) % width, int(cells[start]) // width)
    image = np.array(layout.render(tile, agent, int(headings[start])), dtype=np.uint8)
    unsafe = _forward_unsafe(tables, grid)
    bar = max(3, tile // 8)
    for cell, heading in np.argwhere(unsafe).tolist():
        x, y = cell % width, cell // width
        top, left = y * tile, x * tile
        if heading == 0:
            image[top : top + tile, left + tile - bar : left + tile] = (230, 30, 30)
        elif heading == 1:
            image[top + tile - bar : top + tile, left : left + tile] = (230, 30, 30)
        elif heading == 2:
            image[top : top + tile, left : left + bar] = (230, 30, 30)
        else:
            image[top : top + bar, left : left + tile] = (230, 30, 30)
    from shieldlang.tables.render import _pyplot

    plt = _pyplot()
    figure = plt.figure(figsize=(image.shape[1] / 80 + 0.4, image.shape[0] / 80 + 0.8), dpi=100)
    axes = figure.add_subplot(1, 1, 1)
    axes.imshow(image)
    axes.set_axis_off()
    world_state = _world_state(tables)
    for number, path in enumerate(paths, start=1):
        where = [int(cells[world_state[int(s)]]) for s in path]
        xs = [(c % width + 0.5) * tile for c in where]
        ys = [(c // width + 0.5) * tile for c in where]
        axes.plot(xs, ys, color="#0072b2", linewidth=2.5, marker="o", markersize=4)
        axes.annotate(str(number), (xs[0], ys[0]), color="white", fontsize=9, ha="center", va="center", weight="bold")
    world = tables.meta.world
    axes.set_title(
        f"{title or tables.meta.name or 'shield'}: {world.id if world else ''}\nred bar: moving forward across it is unsafe", fontsize=8
    )
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", bbox_inches="tight")
    plt.close(figure)
    return buffer.getvalue()
