"""`shieldlang check FILE...`: parse and check specs, reporting every error of every file."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from shieldlang.cli import arguments

DESCRIPTION = """\
Parse and check spec files. Every error of every file is reported as
FILE:LINE:COL: error: MESSAGE, with the line, a caret under the problem, and a hint. The
compiler's warnings (a goal no safe path reaches, preferred moves that go round in a loop, a
preference that is unsafe where it applies or always shadowed) are reported the same way, as
FILE:LINE:COL: warning: ...; they do not make the check fail.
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
        try:
            compile_warnings = _compile_warnings(spec)
        except ShieldlangError as error:
            failed += 1
            print(error, file=sys.stderr)
            continue
        for warning in compile_warnings:
            print(warning.format(), file=sys.stderr)
        if not args.quiet:
            print(f"{printable(path)}: ok ({_describe(spec)})")
    if len(args.files) > 1 and not args.quiet:
        print(f"{len(args.files) - failed} of {len(args.files)} files ok")
    return 1 if failed else 0


def _compile_warnings(spec: Any) -> list[Any]:
    """What `compile` would warn about (an unreachable goal, loops of preferred moves, ...):
    a spec can be well-formed and still mean something its author did not intend."""
    from shieldlang.synthesis.compiler import compile_tables

    return list(compile_tables(spec).diagnostics)


def _describe(spec: object) -> str:
    from shieldlang.errors import printable
    from shieldlang.lang.spec import GridLayout, Spec
    from shieldlang.lang.syntax import GymWorld, MinigridWorld

    assert isinstance(spec, Spec)
    world = spec.world
    if isinstance(world, GridLayout):
        where = f"grid {world.rows} by {world.cols}"
        extras = [f"{world.moves} moves"] if world.moves != 4 else []
        if world.stay:
            extras.append("stay")
        if world.slip:
            extras.append(f"slip {world.slip:g}")
        if world.agents:
            extras.append(f"{len(world.agents)} agent{'' if len(world.agents) == 1 else 's'}")
        where += f" ({', '.join(extras)})" if extras else ""
    elif isinstance(world, (GymWorld, MinigridWorld)):
        where = f"{'gym' if isinstance(world, GymWorld) else 'minigrid'} {printable(world.env_id)}"
    else:
        where = f"prism {printable(world.path)}"
    rules, prefs = len(spec.safety_rules), len(spec.preference_rules)
    return f"{where}, {rules} safety rule{'' if rules == 1 else 's'}, {prefs} preference{'' if prefs == 1 else 's'}"
