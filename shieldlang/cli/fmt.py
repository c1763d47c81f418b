"""`shieldlang fmt FILE`: print a spec in canonical layout (parsing it again gives the same spec)."""

from __future__ import annotations

import argparse
import sys

DESCRIPTION = """\
Print a spec in canonical layout: blocks in a fixed order, two-space indentation, one space
between map cells, canonical words for every rule. Comments are not kept. Parsing the output
again gives the same spec.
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

    from shieldlang.errors import ShieldlangError
    from shieldlang.lang.loading import read_spec_text
    from shieldlang.lang.parser import parse
    from shieldlang.lang.printer import format_spec

    status = 0
    for path in args.files:
        try:
            text = read_spec_text(path)
            canonical = format_spec(parse(text, path))
        except ShieldlangError as error:
            print(error, file=sys.stderr)
            status = 1
            continue
        if args.check:
            if canonical != text:
                print(f"{path}: not in canonical layout (run `shieldlang fmt --write {path}`)", file=sys.stderr)
                status = 1
        elif args.write:
            if canonical != text:
                Path(path).write_text(canonical, encoding="utf-8")
                print(f"{path}: rewritten")
        else:
            sys.stdout.write(canonical)
    return status
