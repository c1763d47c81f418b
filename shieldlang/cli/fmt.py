"""`shieldlang fmt FILE`: print a spec in canonical layout (parsing it again gives the same spec)."""

from __future__ import annotations

import argparse
import sys

DESCRIPTION = """\
Print a spec in canonical layout: blocks in a fixed order, two-space indentation, one space
between map cells, compass words for directions. Comments are kept where they were written
(above the line they annotate, or after its code). Parsing the output again gives the same spec.
"""

EPILOG = """\
examples:
  shieldlang fmt specs/household.shield            print the canonical form
  shieldlang fmt --write specs/*.shield            rewrite the files in place
  shieldlang fmt --check specs/*.shield            exit 1 if any file is not canonical

exit codes: 0 success (or already canonical), 1 an error or (with --check) a file differs, 2 usage.
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", metavar="FILE", help="spec files to format")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--write", action="store_true", help="rewrite each file in canonical layout")
    mode.add_argument("--check", action="store_true", help="exit 1 when a file differs from its canonical layout")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from shieldlang.errors import ShieldlangError, printable
    from shieldlang.lang.loading import read_spec_text
    from shieldlang.lang.parser import comments, parse
    from shieldlang.lang.printer import format_spec

    status = 0
    for path in args.files:
        try:
            text = read_spec_text(path)
            tree = parse(text, path)
            canonical = format_spec(tree, comments(text))
            _same_meaning(tree, text, canonical, path)
        except ShieldlangError as error:
            print(error, file=sys.stderr)
            status = 1
            continue
        if args.check:
            if canonical != text:
                print(f"{printable(path)}: not in canonical layout (`shieldlang fmt {printable(path)}` shows it)", file=sys.stderr)
                status = 1
        elif args.write:
            if canonical != text:
                Path(path).write_text(canonical, encoding="utf-8")
                print(f"{printable(path)}: rewritten")
        else:
            sys.stdout.write(printable(canonical, keep_layout=True) if sys.stdout.isatty() else canonical)
    return status


def _same_meaning(tree: object, text: str, canonical: str, path: str) -> None:
    """Refuse to print or write a layout that would change the spec or lose a comment (a
    formatter bug must never cost the user a line)."""
    from shieldlang.errors import DataError
    from shieldlang.lang.parser import comments, parse

    before = sorted(c.text for c in comments(text))  # a moved block takes its comments along
    after = sorted(c.text for c in comments(canonical))
    if parse(canonical, path) != tree or before != after:
        raise DataError(
            "the canonical layout would change this spec or lose a comment; the file is left as it is",
            "please report this as a bug of `shieldlang fmt`, with the file",
            where=path,
            code="unclassified",
        )
