"""`shieldlang verify FILE`: the standard property-based checks of a spec's shield."""

from __future__ import annotations

import argparse
import sys

from shieldlang.cli import arguments

DESCRIPTION = """\
Compile the spec and check, with hypothesis, the properties every shield must have:
  safety     no unsafe action is executed while a safe one exists (any Q-values, proposal, seed)
  winning    from a winning state every executed action stays in the winning region
  runtime    the preferred action is executed exactly when it is safe and its Q-value is at least
             the current choice's; an explanation is given exactly when due, fully rendered,
             naming both actions it contrasts (the report says which templates name none)
  explanations  every answer of `shield.why` is faithful (docs/explanations.md): its verdict
             matches the tables, its witness follows possible moves and ends in a violation of
             the rule it names, within forced_in moves
  goal       the goal stays reachable under the shield wherever it was reachable safely; fails
             when no goal is reachable from the start at all, skipped without goal cells
  roundtrip  printing the spec and parsing it again gives the same spec
Decisions are judged against a fresh reference compilation of the spec. On a failure the shrunk
counterexample (found with hypothesis.find, seeded by --seed) is printed and the exit code is 1.
With --storm the world is also exported and checked by Storm (docs/storm.md): its winning
region, the safe actions derived from it and, for probabilistic rules, Pmin with a sound method
are compared with the tables state by state; each difference is printed with its cell.
"""

EPILOG = """\
examples:
  shieldlang verify specs/paper_clockwise.shield
  shieldlang verify specs/household.shield --examples 2000 --seed 7
  shieldlang verify my_robot.shield --artifact my_robot.npz    check a compiled artifact
  shieldlang verify specs/frozenlake_8x8_slippery.shield --storm   and compare with Storm

exit codes: 0 every property holds, 1 a property fails (or Storm disagrees) or the spec has an
error, 2 usage (or --storm without stormpy installed).
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="the spec (.shield) whose shield to check")
    parser.add_argument("--examples", type=arguments.positive, default=500, metavar="N", help="examples per property (default 500)")
    parser.add_argument("--seed", type=arguments.seed, default=0, metavar="N", help="hypothesis and shield seed (default 0)")
    parser.add_argument("--artifact", metavar="NPZ", help="check this compiled artifact instead of compiling FILE afresh")
    parser.add_argument(
        "--storm",
        action="store_true",
        help="also compare the winning region, safe actions and Pmin with Storm's, state by state (needs shieldlang[storm])",
    )
    arguments.add_allow_import(parser)
    arguments.add_max_states(parser)


def run(args: argparse.Namespace) -> int:
    from shieldlang.lang.loading import load
    from shieldlang.testing import verify

    if args.storm and not _storm_ready():
        return 2
    spec = load(args.file, allow_import=args.allow_import, max_states=args.max_states)
    shield = None
    if args.artifact:
        from shieldlang.runtime.shield import Shield

        shield = Shield.load(args.artifact, spec=spec, seed=args.seed)
    report = verify(spec, shield=shield, examples=args.examples, seed=args.seed)
    print(report.format())
    if args.storm:
        from shieldlang.interop.storm import cross_check_spec

        storm_report = cross_check_spec(spec, tables=shield.tables if shield is not None else None)
        print(storm_report.format())
        return 0 if report.ok and storm_report.ok else 1
    return 0 if report.ok else 1


def _storm_ready() -> bool:
    """Whether stormpy can be imported; if not, say how to install it."""
    from shieldlang.interop.storm import missing_stormpy, stormpy_available

    if stormpy_available():
        return True
    print(missing_stormpy(), file=sys.stderr)
    return False
