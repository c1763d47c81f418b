"""`shieldlang show FILE|ARTIFACT [--png PATH]`: draw a shield's grid."""

from __future__ import annotations

import argparse
import os
from typing import TYPE_CHECKING

from shieldlang.cli import arguments

if TYPE_CHECKING:
    from shieldlang.tables.compiled import CompiledTables

DESCRIPTION = """\
Draw a shield: obstacles (#), start (S), goal (G), the preferred move of every cell (↑ → ↓ ←),
cells outside the winning region (x), preferred moves the shield overrides (!), and the list of
unsafe moves with the rule each would break. FILE is a spec (.shield, compiled on the fly) or
an artifact that `shieldlang compile` wrote (.npz). --png draws the same as a picture
(needs matplotlib: pip install 'shieldlang[plot]').

A shield with rules over time decides by what the run remembers (its monitor state: "charger
not visited yet"). It is drawn once per monitor state that no rule has already broken (with
--png, one picture each, named PATH-m0.png, PATH-m1.png, ...), or only for the monitor state
--monitor N, or for where --history "down,down,right" leads from the start.
"""

EPILOG = """\
examples:
  shieldlang show specs/paper_clockwise.shield
  shieldlang show household.npz --limit 10         list at most 10 cells' unsafe moves
  shieldlang show specs/household.shield --png household.png
  shieldlang show robot.shield --history "down,down,right"   the shield after those moves
  shieldlang show robot.shield --monitor 1                    one monitor state of a rule over time

exit codes: 0 drawn, 1 an error in the spec or artifact, 2 usage.
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="a spec (.shield) or an artifact (.npz)")
    parser.add_argument("--png", metavar="PATH", help="write a picture to PATH instead of printing (.png is added to a name without one)")
    parser.add_argument(
        "--limit",
        type=int,
        default=40,
        metavar="N",
        help="list the unsafe moves of at most N cells (default 40; 0 none, -1 all)",
    )
    parser.add_argument(
        "--history",
        metavar="MOVES",
        help='a shield with rules over time: draw it where these moves from the start lead, e.g. "down,down,right"',
    )
    parser.add_argument("--monitor", type=int, metavar="N", help="a shield with rules over time: draw only monitor state N")
    arguments.add_allow_import(parser)
    arguments.add_max_states(parser)


def run(args: argparse.Namespace) -> int:
    from shieldlang.errors import DataError
    from shieldlang.tables.render import render_png, render_text

    png = png_path(args.png) if args.png else None
    tables = load_any(args.file, allow_import=args.allow_import, max_states=args.max_states)
    history = getattr(args, "history", None)
    monitor = getattr(args, "monitor", None)
    product = tables.product
    views: list[tuple[CompiledTables, str | None, str | None]]
    if product is None:
        if history is not None or monitor is not None:
            raise DataError(
                "this shield has no rules over time: --history and --monitor draw the monitor states of one that has",
                "draw it without them",
                args.file,
            )
        views = [(tables, None, png)]
    else:
        if history is not None and monitor is not None:
            raise DataError("give --history or --monitor, not both", None, args.file)
        if history is not None:
            view, title = history_view(tables, history, args.file)
            views = [(view, title, png)]
        elif monitor is not None:
            if not 0 <= monitor < product.n_monitor_states:
                raise DataError(
                    f"--monitor {monitor} is out of range: this shield has {product.n_monitor_states} monitor states "
                    f"(0..{product.n_monitor_states - 1})",
                    "run `shieldlang show FILE` without it to see them all",
                    args.file,
                )
            views = [(monitor_view(tables, monitor), monitor_title(tables, monitor), png)]
        else:
            shown = [m for m in range(product.n_monitor_states) if int(product.violated[m]) < 0] or [0]
            views = [(monitor_view(tables, m), monitor_title(tables, m), _numbered(png, m)) for m in shown]
            broken = product.n_monitor_states - len(shown)
            print(
                f"{tables.meta.name or 'shield'}: {product.n_states} product states, {product.n_monitor_states} monitor states "
                f"(what the rules remember); drawn: the {len(shown)} in which no rule is broken"
                + (f" ({broken} where one is: --monitor N)" if broken else "")
                + "; --history MOVES draws the one a run reaches\n"
            )
    texts = []
    for shown_tables, shown_title, target in views:
        if target is not None:
            render_png(shown_tables, target, title=shown_title)
            added = " (.png added to the name given)" if png != args.png and len(views) == 1 else ""
            print(f"wrote {target}{added}")
        else:
            texts.append(render_text(shown_tables, limit=args.limit, title=shown_title))
    if texts:
        print("\n\n".join(texts))
    return 0


def _numbered(png: str | None, monitor: int) -> str | None:
    if png is None:
        return None
    root, ext = os.path.splitext(png)
    return f"{root}-m{monitor}{ext or '.png'}"


def monitor_title(tables: CompiledTables, monitor: int) -> str:
    """ "household, monitor state 1 (charger visited)": how a view of one monitor state is titled."""
    product = tables.product
    assert product is not None
    names = product.monitor_names
    name = names[monitor] if 0 <= monitor < len(names) else None
    head = f"{tables.meta.name or 'shield'}, monitor state {monitor}"
    return f"{head} ({name})" if name else head


def monitor_view(tables: CompiledTables, monitor: int) -> CompiledTables:
    """The tables of one monitor state, over the world's own states: what `show` draws. A world
    state the product never pairs with this monitor state is drawn as a plain cell with every
    move allowed and none preferred (no run gets there with this history)."""
    import dataclasses

    import numpy as np

    product = tables.product
    assert product is not None
    rows = np.asarray(product.index)[:, monitor]
    present = rows >= 0
    take = np.where(present, rows, 0)
    world_of = np.asarray(product.world_state)

    def per_state(array: np.ndarray, fill: object) -> np.ndarray:
        out = np.asarray(array)[take].copy()
        out[~present] = fill
        return out

    def to_world(array: np.ndarray) -> np.ndarray:
        out = np.asarray(array)[take].copy()
        mapped = np.where(out >= 0, world_of[np.maximum(out, 0)], out)
        mapped[~present] = -1
        return mapped.astype(np.asarray(array).dtype)

    view = dataclasses.replace(
        tables,
        safe=per_state(tables.safe, True),
        winning=per_state(tables.winning, True),
        preferred=per_state(tables.preferred, -1),
        preference_rule=per_state(tables.preference_rule, -1),
        violation=per_state(tables.violation, -1),
        violation_state=to_world(tables.violation_state),
        terminal=np.asarray(tables.terminal)[take] & present,
        forced_in=None,
        witness_action=None,
        witness_next=None,
        product=None,
    )
    start = [int(s) for s in tables.meta.start if 0 <= s < len(world_of)]
    return dataclasses.replace(view, meta=tables.meta.replace(start=tuple(int(world_of[s]) for s in start)))


def history_view(tables: CompiledTables, history: str, where: str) -> tuple[CompiledTables, str]:
    """The view of the monitor state a history of moves from the start leads to, and its title.
    The moves follow the grid's geometry (a move off the grid stays; one into an obstacle ends
    there), so any grid artifact can be shown without its spec."""
    from shieldlang.errors import DataError
    from shieldlang.worlds.geometry import action_moves
    from shieldlang.worlds.model import describe_state

    product = tables.product
    assert product is not None
    shape = tables.world_shape
    names = tables.action_names
    if tables.agents is not None:
        raise DataError(
            "--history replays the robot's moves alone; in a world with moving agents the next state also depends on where they step",
            "use --monitor N instead",
            where,
        )
    if shape is None:
        raise DataError("--history follows moves on a grid; this world has no rows and columns", "use --monitor N instead", where)
    rows, cols = shape
    lowered = [n.lower() for n in names]
    moves = action_moves(names)
    words = [w.strip() for w in history.replace(";", ",").split(",") if w.strip()]
    world = _start_cell(tables)
    state = product.start(world)
    cells = tables.meta.cells
    for word in words:
        if word.lower() not in lowered:
            from shieldlang.errors import did_you_mean

            hint = did_you_mean(word, names) or f"the actions are {', '.join(names)}"
            raise DataError(f"--history: no action {word!r}", hint, where)
        action = lowered.index(word.lower())
        offset = moves[action]
        r, c = divmod(world, cols)
        if offset is not None and 0 <= r + offset[0] < rows and 0 <= c + offset[1] < cols:
            world = (r + offset[0]) * cols + (c + offset[1])
        state = product.step(state, action, world)
        if state < 0:
            raise DataError(f"--history: the compiled product has no state after {word} to {describe_state(world, shape)}", None, where)
        if cells is not None and cells[world // cols][world % cols] in "#G":
            break
    monitor = int(product.monitor_state[state])
    moved = ", ".join(words) if words else "no moves"
    title = f"{monitor_title(tables, monitor)}, after {moved}: at {describe_state(world, shape)}"
    return monitor_view(tables, monitor), title


def _start_cell(tables: CompiledTables) -> int:
    """The start's world state: the `S` of the drawn cells, else the first start state."""
    cells = tables.meta.cells
    if cells is not None:
        for r, row in enumerate(cells):
            if "S" in row:
                return r * len(row) + row.index("S")
    product = tables.product
    starts = tables.meta.start
    if starts and product is not None and 0 <= starts[0] < product.n_states:
        return int(product.world_state[starts[0]])
    return int(starts[0]) if starts else 0


def png_path(name: str) -> str:
    """The file `--png NAME` writes: NAME, with `.png` added when it has no extension and
    does not exist yet; a different extension is refused (the picture is always a PNG)."""
    from shieldlang.errors import DataError

    if os.path.isdir(name):
        raise DataError("this is a folder", f"give a file name in it, e.g. {os.path.join(name, 'shield.png')}", name)
    root, ext = os.path.splitext(name)
    if not ext:
        # an existing file (or device) is written as named; a new name gets the extension
        return name if os.path.exists(name) else name + ".png"
    if ext.lower() != ".png":
        raise DataError(f"--png writes a PNG picture, not `{ext}`", f"give a name ending in .png, e.g. {root}.png", name)
    return name


def load_any(path: str, *, allow_import: bool = False, max_states: int | None = None) -> CompiledTables:
    """Tables from an artifact, or compiled from a spec; decided by the file's first bytes."""
    try:
        with open(path, "rb") as handle:
            magic = handle.read(4)
    except OSError:
        magic = b""
    if magic.startswith(b"PK") or path.endswith(".npz"):
        from shieldlang.tables.artifact import load_tables

        return load_tables(path)
    from shieldlang.lang.loading import load
    from shieldlang.synthesis.compiler import compile_tables

    limit = {} if max_states is None else {"max_states": max_states}
    return compile_tables(load(path, allow_import=allow_import, **limit)).tables
