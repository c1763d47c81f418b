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
"""

EPILOG = """\
examples:
  shieldlang show specs/paper_clockwise.shield
  shieldlang show household.npz --limit 10         list at most 10 cells' unsafe moves
  shieldlang show specs/household.shield --png household.png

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
    arguments.add_allow_import(parser)
    arguments.add_max_states(parser)


def run(args: argparse.Namespace) -> int:
    from shieldlang.tables.render import render_png, render_text

    png = png_path(args.png) if args.png else None
    tables = load_any(args.file, allow_import=args.allow_import, max_states=args.max_states)
    if png is not None:
        render_png(tables, png)
        added = " (.png added to the name given)" if png != args.png else ""
        print(f"wrote {png}{added}")
    else:
        print(render_text(tables, limit=args.limit))
    return 0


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
