"""`shieldlang check FILE...`: parse and check specs, reporting every error of every file."""

from __future__ import annotations

import argparse
import sys

from shieldlang.cli import arguments

DESCRIPTION = """\
Parse and check spec files. Every error of every file is reported as
FILE:LINE:COL: error: MESSAGE, with the line, a caret under the problem, and a hint.
"""

EPILOG = """\
examples:
  shieldlang check specs/paper_clockwise.shield
  shieldlang check specs/*.shield
  shieldlang check --quiet my_robot.shield && echo fine

exit codes: 0 every file is fine, 1 some file has an error, 2 usage.
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", metavar="FILE", help="spec files (.shield) to check")
    parser.add_argument("-q", "--quiet", action="store_true", help="print only errors")
    arguments.add_allow_import(parser)
    arguments.add_max_states(parser)


def run(args: argparse.Namespace) -> int:
    from shieldlang.errors import ShieldlangError, printable
    from shieldlang.lang.loading import load

    failed = 0
    for path in args.files:
        try:
            spec = load(path, allow_import=args.allow_import, max_states=args.max_states)
        except ShieldlangError as error:
            failed += 1
            print(error, file=sys.stderr)
            continue
        for warning in spec.warnings:
            print(warning.format(), file=sys.stderr)
        if not args.quiet:
            print(f"{printable(path)}: ok ({_describe(spec)})")
    if len(args.files) > 1 and not args.quiet:
        print(f"{len(args.files) - failed} of {len(args.files)} files ok")
    return 1 if failed else 0


def _describe(spec: object) -> str:
    from shieldlang.errors import printable
    from shieldlang.lang.spec import GridLayout, Spec

    assert isinstance(spec, Spec)
    world = spec.world
    where = f"grid {world.rows} by {world.cols}" if isinstance(world, GridLayout) else f"gym {printable(world.env_id)}"
    rules, prefs = len(spec.safety_rules), len(spec.preference_rules)
    return f"{where}, {rules} safety rule{'' if rules == 1 else 's'}, {prefs} preference{'' if prefs == 1 else 's'}"
