"""Drawing compiled tables: a text grid for the terminal, a PNG with matplotlib.

Both read only `CompiledTables` and their typed `Meta` (the `cells`, `labels` and `regions`
the compiler stores), so an artifact draws the same as the spec it came from. The picture
shows what a user needs to judge a spec: obstacles, start, goal, labelled cells by their
label's name (a FrozenLake hole is a `hole`), regions as outlines, the preferred move of each
cell, the cells outside the winning region, and which moves are unsafe.
"""

from __future__ import annotations

import dataclasses
import io
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from shieldlang.errors import DataError
from shieldlang.lang.syntax import Direction
from shieldlang.tables.compiled import LEAVES_WINNING, CompiledTables
from shieldlang.tables.joint import AGENTS_KEY, AgentLayout
from shieldlang.worlds.model import describe_state

_ARROW = {
    Direction.UP: "↑",
    Direction.RIGHT: "→",
    Direction.DOWN: "↓",
    Direction.LEFT: "←",
    Direction.UP_RIGHT: "↗",
    Direction.DOWN_RIGHT: "↘",
    Direction.DOWN_LEFT: "↙",
    Direction.UP_LEFT: "↖",
    Direction.STAY: "∘",
}
#: Every word a world may call a grid move by (`Direction.words`), -> its arrow and its offset.
ARROWS = {word: _ARROW[d] for d in Direction for word in d.words}
OFFSETS = {word: d.offset for d in Direction for word in d.words}

#: Largest grid drawn in a terminal; larger ones ask for --png.
TERMINAL_LIMIT = 80

#: Largest grid whose arrows, unsafe sides and label names the picture draws.
DETAIL_LIMIT = 60

LEGEND = (
    "legend: S start  G goal  # obstacle  ↑ → ↓ ← preferred move  · no preference\n"
    "        ! the preferred move is unsafe (the shield overrides it)  x outside the winning region"
)


def legend(action_names: Sequence[str]) -> str:
    """The text legend, with the arrows of the world's own moves (diagonals, `stay`)."""
    arrows = [ARROWS[name] for name in action_names if name in ARROWS]
    if len(arrows) <= 4:
        return LEGEND
    return LEGEND.replace("↑ → ↓ ←", " ".join(arrows), 1)


def cell_kinds(tables: CompiledTables) -> list[str] | None:
    """Rows of `.#GS` for a grid: from meta `cells`, else guessed from the tables
    (terminal cells in the winning region as goals, other terminal cells as obstacles)."""
    shape = tables.shape
    if shape is None:
        return None
    rows, cols = shape
    if tables.meta.cells is not None:
        return list(tables.meta.cells)
    kinds = np.full(rows * cols, ord("."), dtype=np.uint8)
    kinds[tables.terminal & tables.winning] = ord("G")
    kinds[tables.terminal & ~tables.winning] = ord("#")
    kinds[[s for s in tables.meta.start if 0 <= s < rows * cols]] = ord("S")
    return [row.tobytes().decode("ascii") for row in kinds.reshape(rows, cols)]


def _meta_shape(tables: CompiledTables) -> tuple[int, int] | None:
    """(rows, cols) of the tables' world, when they fit the tables."""
    return tables.shape


#: Phrases used when the tables carry none (hand-built tables, an older artifact).
FALLBACK_CONSEQUENCE = "break a safety rule"
FALLBACK_WINNING_CONSEQUENCE = "lead to a place where safety can no longer be guaranteed"


def consequence_phrase(rule: int, place: str, consequences: Sequence[str], winning_consequence: str | None) -> str:
    """The one consequence renderer (`show` and the runtime's explanations): the phrase after
    "would" for violation code `rule`, its `{cell}` naming `place`."""
    if rule == LEAVES_WINNING:
        phrase = winning_consequence or FALLBACK_WINNING_CONSEQUENCE
    elif 0 <= rule < len(consequences):
        phrase = consequences[rule]
    else:
        phrase = FALLBACK_CONSEQUENCE
    return phrase.replace("{cell}", place) if "{cell}" in phrase else phrase


def consequence_text(tables: CompiledTables, state: int, action: int) -> str:
    """What taking `action` in `state` would do, from the violation table and meta phrases."""
    rule = int(tables.violation[state, action])
    where = int(tables.violation_state[state, action])
    at = where if where >= 0 else state
    agents = tables.agents
    place = describe_state(at, tables.shape or _meta_shape(tables)) if agents is None else agents.place(agents.cell(at))
    meta = tables.meta
    phrases = tuple(str(p) for p in meta.get("consequences") or ())
    winning = meta.get("winning_consequence")
    phrase = consequence_phrase(rule, place, phrases, str(winning) if winning else None)
    return phrase if agents is None else agents.fill(phrase, at)


# ---------------------------------------------------------------- agents


def agent_slice(tables: CompiledTables, config: int | None = None) -> tuple[CompiledTables, AgentLayout, np.ndarray]:
    """The tables of a grid with moving agents seen with the agents held in one configuration
    (their start by default): tables over the cells, which every grid drawing reads, the
    agents' layout, and the joint state of each cell (to name the consequences)."""
    agents = tables.agents
    assert agents is not None
    if config is None:
        config = agents.config(tables.meta.start[0]) if tables.meta.start else 0
    states = agents.states_of(config)
    meta = tables.meta
    extra = {k: v for k, v in meta.extra.items() if k != AGENTS_KEY}
    start = tuple(agents.cell(s) for s in meta.start)
    view = dataclasses.replace(
        tables,
        safe=tables.safe[states],
        winning=tables.winning[states],
        preferred=tables.preferred[states],
        preference_rule=tables.preference_rule[states],
        violation=tables.violation[states],
        violation_state=np.where(tables.violation_state[states] >= 0, tables.violation_state[states] % agents.n_cells, -1),
        terminal=tables.terminal[states],
        meta=meta.replace(extra=extra, start=start),
        forced_in=None,
        witness_action=None,
        witness_next=None,
        product=None,
    )
    return view, agents, states


def _agent_marks(agents: AgentLayout, config: int) -> dict[int, str]:
    """The text grid's letter of each agent, in the cell it is in (upper case, its name's first letter)."""
    return {int(agents.cells[i, config]): name[:1].upper() or "A" for i, name in enumerate(agents.names)}


def _agent_lines(agents: AgentLayout, config: int, per_agent: int = 8) -> list[str]:
    lines = []
    for i, name in enumerate(agents.names):
        letter = name[:1].upper() or "A"
        path = agents.paths[i]
        places = ", ".join(agents.place(c) for c in path[:per_agent]) + (
            f" and {len(path) - per_agent} more" if len(path) > per_agent else ""
        )
        how = "walks" if agents.kinds[i] == "walks" else "wanders over"
        lines.append(f"        {letter} {name} at {agents.place(int(agents.cells[i, config]))}, {how} {places}")
    if lines:
        lines[0] = "agents: " + lines[0].strip()
        lines.append("        (the grid shows the shield with every agent where it is; it changes as they move)")
    return lines


def render_text(tables: CompiledTables, *, limit: int = 40, title: str | None = None) -> str:
    """The tables as text: a grid (for grid worlds), the legend, and the unsafe moves."""
    from shieldlang.tables.minigrid_render import minigrid_meta, render_minigrid_text

    minigrid = minigrid_meta(tables)
    if minigrid is not None:  # a MiniGrid layout (tables/minigrid_render.py)
        return render_minigrid_text(tables, minigrid, limit=limit, title=title)
    if tables.agents is not None and tables.shape is None:
        return _render_agents_text(tables, limit=limit, title=title)
    names = tables.action_names
    shape = tables.shape
    lines: list[str] = []
    header = title or tables.meta.name or "shield"
    size = f"{shape[0]} x {shape[1]} grid" if shape else f"{tables.n_states} states"
    lines.append(f"{header}: {size}, {tables.n_actions} actions ({', '.join(names)})")
    cells = cell_kinds(tables)
    if shape is not None and cells is not None:
        rows, cols = shape
        if rows > TERMINAL_LIMIT or cols > TERMINAL_LIMIT:
            lines.append(f"(too large to draw in a terminal: {rows} x {cols}; use --png PATH)")
        else:
            lines.extend(_grid_lines(tables, cells, rows, cols))
            lines.append(legend(names))
            lines.extend(_label_lines(tables))
    else:
        lines.extend(_state_lines(tables, limit))
    lines.extend(_unsafe_lines(tables, limit))
    return "\n".join(lines)


def _render_agents_text(tables: CompiledTables, *, limit: int, title: str | None) -> str:
    """`render_text` of a grid with moving agents: the grid with the agents where they start."""
    view, agents, states = agent_slice(tables)
    config = agents.config(int(states[0]))
    rows, cols = agents.shape
    header = title or tables.meta.name or "shield"
    lines = [
        f"{header}: {rows} x {cols} grid with {len(agents.names)} moving agent{'s' if len(agents.names) != 1 else ''}, "
        f"{tables.n_states} states ({agents.n_configs} agent positions), {tables.n_actions} actions ({', '.join(tables.action_names)})"
    ]
    cells = cell_kinds(view)
    if cells is not None and rows <= TERMINAL_LIMIT and cols <= TERMINAL_LIMIT:
        lines.extend(_grid_lines(view, cells, rows, cols, marks=_agent_marks(agents, config)))
        lines.append(legend(tables.action_names))
        lines.extend(_label_lines(view))
    elif cells is not None:
        lines.append(f"(too large to draw in a terminal: {rows} x {cols}; use --png PATH)")
    lines.extend(_agent_lines(agents, config))
    lines.extend(_unsafe_lines(tables, limit, states=states))
    return "\n".join(lines)


def labels_of(tables: CompiledTables) -> dict[str, list[int]]:
    """The user labels stored by the compiler (meta `labels`): name -> states."""
    return {name: list(states) for name, states in tables.meta.labels.items()}


def _places(states: Sequence[int], shape: tuple[int, int] | None, limit: int) -> str:
    cells = ", ".join(describe_state(s, shape) for s in states[:limit])
    more = f" and {len(states) - limit} more" if len(states) > limit else ""
    return cells + more


def _label_lines(tables: CompiledTables, per_label: int = 6) -> list[str]:
    """`regions: ...` then `labels: ...`, one name a line, a few places each."""
    out = []
    for title, entries in (("regions", tables.meta.regions), ("labels", tables.meta.labels)):
        lines = [f"        {name}: {_places(states, tables.shape, per_label)}" for name, states in entries.items()]
        if lines:
            out.extend([f"{title}: " + lines[0].strip(), *lines[1:]])
    return out


def _terminal_letters(tables: CompiledTables, cells: Sequence[str]) -> dict[int, str]:
    """A terminal free cell that carries a label (a FrozenLake hole) shows the label's first
    letter, so it does not read as an ordinary cell."""
    letters: dict[int, str] = {}
    for name, states in tables.meta.labels.items():
        for s in states:
            if tables.terminal[s] and s not in letters:
                letters[s] = name[:1].upper() or "?"
    return letters


def _grid_lines(tables: CompiledTables, cells: Sequence[str], rows: int, cols: int, marks: Mapping[int, str] | None = None) -> list[str]:
    names = tables.action_names
    safe = tables.safe
    letters = _terminal_letters(tables, cells)
    width = len(str(rows - 1))
    head = " " * (width + 2) + "".join(f"{c % 100:<3}" for c in range(cols))
    out = [head.rstrip()]
    for r in range(rows):
        parts = []
        for c in range(cols):
            s = r * cols + c
            kind = cells[r][c]
            p = int(tables.preferred[s])
            if marks and s in marks:
                symbol = marks[s]
            elif kind in "#GS":
                symbol = kind
            elif s in letters:
                symbol = letters[s]
            elif p >= 0:
                symbol = ARROWS.get(names[p], "*")
            else:
                symbol = "·"
            marker = " "
            if kind not in "#G" and not tables.terminal[s]:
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


def _unsafe_lines(tables: CompiledTables, limit: int, states: np.ndarray | None = None) -> list[str]:
    """The unsafe moves of every state (or of `states`: a grid with agents shows the states
    of one configuration), each with its consequence."""
    if limit == 0:
        return []
    shape = tables.shape
    agents = tables.agents
    names = tables.action_names
    moving = ~tables.terminal
    if states is not None:
        moving = moving & np.isin(np.arange(tables.n_states), states)
    states = np.flatnonzero(moving & ~tables.safe.all(axis=1))
    if states.size == 0:
        return ["no unsafe moves"]
    out = [f"unsafe moves ({int((~tables.safe[moving]).sum())} in {states.size} states):"]
    shown = states if limit < 0 else states[:limit]
    for s in shown:
        parts = [f"{names[a]} would {consequence_text(tables, int(s), int(a))}" for a in np.flatnonzero(~tables.safe[s])]
        place = describe_state(int(s), shape) if agents is None else agents.place(agents.cell(int(s)))
        out.append(f"  {place}: " + "; ".join(parts))
    if shown.size < states.size:
        out.append(f"  ... and {states.size - shown.size} more states (--limit -1 lists all)")
    return out


# ---------------------------------------------------------------- PNG

_KIND_COLOURS = {
    ".": (1.0, 1.0, 1.0),
    "#": (0.25, 0.25, 0.28),
    "G": (0.55, 0.85, 0.55),
    "S": (0.60, 0.75, 0.95),
}
_KIND_NAMES = {"#": "obstacle", "G": "goal", "S": "start"}
_OUTSIDE = (0.97, 0.72, 0.72)
#: Label and region colours, in turn (colour-blind safe: Okabe-Ito).
_PALETTE = ("#e69f00", "#56b4e9", "#cc79a7", "#009e73", "#d55e00", "#0072b2", "#f0e442")


def png_bytes(tables: CompiledTables, *, title: str | None = None, paths: Sequence[Sequence[int]] = ()) -> bytes:
    """The picture of a grid world's tables, as PNG bytes: cell kinds, labelled cells tinted
    and named, regions outlined, outside-winning cells, preferred arrows and a red tick on each
    side of a cell whose move is unsafe (arrows, ticks and names up to 60 x 60). `paths` are
    explanations' witnesses (states), drawn as numbered lines from their first cell."""
    from shieldlang.tables.minigrid_render import minigrid_meta, minigrid_png_bytes

    minigrid = minigrid_meta(tables)
    if minigrid is not None:  # MiniGrid's own rendering with the overlay (tables/minigrid_render.py)
        return minigrid_png_bytes(tables, minigrid, title=title, paths=paths)
    plt = _pyplot()
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    agent_view: tuple[AgentLayout, int] | None = None
    if tables.agents is not None and tables.shape is None:
        # A grid with moving agents: drawn with the agents where they start, paths by cell.
        tables, layout, slice_states = agent_slice(tables)
        paths = [[layout.cell(s) for s in path] for path in paths]
        agent_view = (layout, layout.config(int(slice_states[0])))
    shape = tables.shape
    if shape is None:
        raise DataError("only worlds with rows and columns can be drawn", "use `shieldlang show FILE` without --png")
    rows, cols = shape
    kinds = np.array([list(r) for r in (cell_kinds(tables) or ["." * cols] * rows)])
    image = np.ones((rows, cols, 3))
    for kind, colour in _KIND_COLOURS.items():
        image[kinds == kind] = colour
    winning = tables.winning.reshape(rows, cols)
    outside = ~winning & np.isin(kinds, [".", "S"]) & ~tables.terminal.reshape(rows, cols)
    image[outside] = _OUTSIDE
    labels = labels_of(tables)
    label_colours = {name: _PALETTE[i % len(_PALETTE)] for i, name in enumerate(labels)}
    for name, states in labels.items():
        if states:
            ys, xs = np.divmod(np.asarray(states), cols)
            image[ys, xs] = 0.45 * image[ys, xs] + 0.55 * np.array(_rgb(label_colours[name]))

    detail = rows <= DETAIL_LIMIT and cols <= DETAIL_LIMIT
    cell = min(0.55, 11.0 / max(rows, cols))  # inches per cell
    fig, ax = plt.subplots(figsize=(max(3.0, cell * cols) + 0.6, max(2.5, cell * rows) + 0.8))
    font = max(5.0, min(10.0, cell * 72 * 0.30))
    try:
        ax.imshow(image, interpolation="nearest")
        names = tables.action_names
        handles: list[Any] = [
            Patch(facecolor=_KIND_COLOURS[k], edgecolor="#999999", label=_KIND_NAMES[k]) for k in "#GS" if (kinds == k).any()
        ]
        if outside.any():
            handles.append(Patch(facecolor=_OUTSIDE, label="outside the winning region"))
        for name in labels:
            handles.append(Patch(facecolor=label_colours[name], label=f"{name} (label)"))
        if detail:
            _draw_arrows(ax, tables, cols, names)
            ticks = _unsafe_ticks(tables, cols, names)
            if ticks:
                ax.add_collection(LineCollection(ticks, colors="#c01010", linewidths=max(1.0, cell * 4)))
            fits = max(1, int(0.85 * cell * 72 / (font * 0.8 * 0.62)))  # characters of that size in one cell
            for name, states in labels.items():
                shown = name if len(name) <= fits else name[: max(1, fits - 1)] + "…"
                for state in states:
                    y, x = divmod(state, cols)
                    ax.text(x, y + 0.32, shown, fontsize=font * 0.8, color="#222222", ha="center", va="center", clip_on=True)
        for index, (region, region_states) in enumerate(tables.meta.regions.items()):
            outline_colour = _PALETTE[(len(labels) + index) % len(_PALETTE)]
            mask = np.zeros(rows * cols, dtype=bool)
            mask[list(region_states)] = True
            ax.add_collection(LineCollection(_outline(mask.reshape(rows, cols)), colors=outline_colour, linewidths=2.2, linestyles="--"))
            handles.append(Line2D([], [], color=outline_colour, linewidth=2.2, linestyle="--", label=f"{region} (region)"))
        if detail:
            handles.append(Line2D([], [], color="#1f4e9c", marker=r"$\rightarrow$", linestyle="", markersize=10, label="preferred move"))
            handles.append(
                Line2D([], [], color="#d08000", marker=r"$\rightarrow$", linestyle="", markersize=10, label="preferred move, unsafe")
            )
            handles.append(Line2D([], [], color="#c01010", linewidth=2.0, label="unsafe move (red side)"))
        step = 1 if max(rows, cols) <= 30 else (5 if max(rows, cols) <= 150 else 10)
        ax.set_xticks(range(0, cols, step))
        ax.set_yticks(range(0, rows, step))
        ax.tick_params(labelsize=max(6.0, min(9.0, font)), length=2)
        ax.set_xlabel("column")
        ax.set_ylabel("row")
        if detail:
            ax.set_xticks(np.arange(-0.5, cols, 1), minor=True)
            ax.set_yticks(np.arange(-0.5, rows, 1), minor=True)
            ax.grid(which="minor", color="#bbbbbb", linewidth=0.5)
            ax.tick_params(which="minor", length=0)
        if agent_view is not None:
            handles.extend(_draw_agents(ax, agent_view[0], agent_view[1], font))
        if paths:
            handles.append(_draw_paths(ax, paths, cols, font))
        ax.set_title(title or tables.meta.name or "shield")
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, frameon=False)
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png", dpi=120, bbox_inches="tight")  # tight: no tick label or legend is cut
    finally:
        plt.close(fig)
    return buffer.getvalue()


def render_png(
    tables: CompiledTables, path: str | os.PathLike[str], *, title: str | None = None, paths: Sequence[Sequence[int]] = ()
) -> None:
    """Draw the tables (`png_bytes`) and write the picture to `path`, reporting a failed write
    (a full disk, `/dev/full`, a missing folder) as a DataError."""
    data = png_bytes(tables, title=title, paths=paths)
    where = os.fspath(path)
    try:
        with open(where, "wb") as handle:
            handle.write(data)
    except OSError as error:
        raise DataError(f"cannot write the picture: {error.strerror or error}", where=where) from None


def _draw_paths(ax: Any, paths: Sequence[Sequence[int]], cols: int, font: float) -> Any:
    """Witness paths: a line through the cell centres, a dot where each starts, the number of
    each move beside the cell it reaches, a cross where it ends (the violation); a move that
    stays in place (a bump, a forbidden move) is a ring. Returns the legend entry."""
    from matplotlib.lines import Line2D

    colour = "#7b2cbf"
    for path in paths:
        ys, xs = np.divmod(np.asarray(path, dtype=np.int64), cols)
        ax.plot(xs, ys, color=colour, linewidth=2.4, alpha=0.85, solid_capstyle="round", zorder=5)
        ax.plot(xs[0], ys[0], "o", color=colour, markersize=7, zorder=6)
        ax.plot(xs[-1], ys[-1], "X", color=colour, markersize=10, markeredgecolor="white", zorder=6)
        for step in range(1, len(path)):
            stays = path[step] == path[step - 1]
            if stays:
                ax.plot(xs[step], ys[step], "o", markersize=16, markerfacecolor="none", markeredgecolor=colour, zorder=6)
            dx = -0.28 if stays else 0.28
            ax.text(xs[step] + dx, ys[step] - 0.28, str(step), fontsize=font, color=colour, ha="center", va="center", zorder=7)
    return Line2D([], [], color=colour, linewidth=2.4, marker="X", label="witness: the forced run, its moves numbered")


#: Agents' colours, in turn (dark, to stand out from the label tints).
_AGENT_COLOURS = ("#1b3a8a", "#7a1f5c", "#2d6a2d", "#8a4b00")


def _draw_agents(ax: Any, agents: AgentLayout, config: int, font: float) -> list[Any]:
    """Each agent where it is in `config` (a dot with its initial), a walker's closed route as
    a dotted loop through the cell centres, a wanderer's reachable cells outlined dotted.
    Returns the legend entries."""
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D

    rows, cols = agents.shape
    handles: list[Any] = []
    for i, name in enumerate(agents.names):
        colour = _AGENT_COLOURS[i % len(_AGENT_COLOURS)]
        path = list(agents.paths[i])
        if agents.kinds[i] == "walks" and len(path) > 1:
            ys, xs = np.divmod(np.asarray(path + path[:1], dtype=np.int64), cols)
            ax.plot(xs, ys, color=colour, linewidth=1.6, linestyle=":", alpha=0.9, zorder=4)
            how = "; dotted: its route"
        elif path:
            mask = np.zeros(rows * cols, dtype=bool)
            mask[path] = True
            ax.add_collection(LineCollection(_outline(mask.reshape(rows, cols)), colors=colour, linewidths=1.6, linestyles=":"))
            how = "; dotted: where it roams"
        else:
            how = ""
        y, x = divmod(int(agents.cells[i, config]), cols)
        ax.plot(x, y, "o", color=colour, markersize=max(8.0, font * 1.8), markeredgecolor="white", zorder=7)
        ax.text(x, y, name[:1].upper(), color="white", fontsize=font, ha="center", va="center", fontweight="bold", zorder=8)
        handles.append(Line2D([], [], color=colour, marker="o", linestyle=":", label=f"{name} (moving agent{how})"))
    return handles


def _rgb(colour: str) -> tuple[float, float, float]:
    value = colour.lstrip("#")
    return (int(value[0:2], 16) / 255, int(value[2:4], 16) / 255, int(value[4:6], 16) / 255)


def _draw_arrows(ax: Any, tables: CompiledTables, cols: int, names: Sequence[str]) -> None:
    preferred = tables.preferred
    states = np.flatnonzero((preferred >= 0) & ~tables.terminal)
    if not states.size:
        return
    offsets = np.array([OFFSETS.get(names[a], (0, 0)) for a in range(tables.n_actions)], dtype=float)
    dr = offsets[preferred[states], 0]
    dc = offsets[preferred[states], 1]
    ok = tables.safe[states, preferred[states]]
    y, x = np.divmod(states, cols)
    still = (dr == 0) & (dc == 0)  # `stay` (or a move without an offset): a ring, not an arrow
    for mask, colour in ((still & ok, "#1f4e9c"), (still & ~ok, "#d08000")):
        if mask.any():
            ax.scatter(x[mask], y[mask], s=28, facecolors="none", edgecolors=colour, linewidths=1.2)
    for mask, colour in ((ok, "#1f4e9c"), (~ok, "#d08000")):
        if mask.any():
            ax.quiver(
                x[mask],
                y[mask],
                dc[mask],
                dr[mask],  # y grows downwards here
                color=colour,
                angles="xy",
                scale_units="xy",
                scale=2.2,
                width=0.006,
                pivot="middle",
            )


def _unsafe_ticks(tables: CompiledTables, cols: int, names: Sequence[str]) -> list[Any]:
    segments: list[Any] = []
    moving = np.flatnonzero(~tables.terminal)
    for a in range(tables.n_actions):
        off = OFFSETS.get(names[a])
        if off is None:
            continue
        bad = moving[~tables.safe[moving, a]]
        y, x = np.divmod(bad, cols)
        if off == (0, 0):
            continue  # `stay`: no side to mark
        # Across the move's direction, at the side (or, for a diagonal, the corner) it leaves by.
        half = 0.3 if 0 in off else 0.12
        cy, cx = y + 0.42 * off[0], x + 0.42 * off[1]
        hy, hx = half * off[1], -half * off[0]
        segments.extend(zip(zip(cx - hx, cy - hy), zip(cx + hx, cy + hy)))
    return segments


def _outline(mask: np.ndarray) -> list[Any]:
    """The cell edges between `mask` and the rest (the outline of a region), as segments."""
    padded = np.pad(mask, 1)
    segments: list[Any] = []
    # horizontal edges: between row r-1 and row r (r = 0..rows), under each column
    ys, xs = np.nonzero(padded[1:, 1:-1] != padded[:-1, 1:-1])
    segments.extend(((x - 0.5, y - 0.5), (x + 0.5, y - 0.5)) for y, x in zip(ys.tolist(), xs.tolist()))
    ys, xs = np.nonzero(padded[1:-1, 1:] != padded[1:-1, :-1])
    segments.extend(((x - 0.5, y - 0.5), (x - 0.5, y + 0.5)) for y, x in zip(ys.tolist(), xs.tolist()))
    return segments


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
