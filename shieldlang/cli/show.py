"""`shieldlang show FILE|ARTIFACT [--png PATH]`: draw a shield's grid."""

from __future__ import annotations

import argparse

from shieldlang.cli import arguments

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
    parser.add_argument("--png", metavar="PATH", help="write a picture to PATH instead of printing")
    parser.add_argument(
        "--limit",
        type=int,
        default=40,
        metavar="N",
        help="list the unsafe moves of at most N cells (default 40; 0 none, -1 all)",
    )
    arguments.add_allow_import(parser)


def run(args: argparse.Namespace) -> int:
    from shieldlang.tables.render import render_png, render_text

    tables = load_any(args.file, allow_import=args.allow_import)
    if args.png:
        render_png(tables, args.png)
        print(f"wrote {args.png}")
    else:
        print(render_text(tables, limit=args.limit))
    return 0


def load_any(path: str, *, allow_import: bool = False):  # type: ignore[no-untyped-def]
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

    return compile_tables(load(path, allow_import=allow_import)).tables
