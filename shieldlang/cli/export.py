"""`shieldlang export FILE --drn OUT.drn --prism OUT.prism`: the shield's world for Storm and PRISM."""

from __future__ import annotations

import argparse
import sys

from shieldlang.cli import arguments

DESCRIPTION = """\
Write the spec's world, with its safety rules made visible, as a model Storm and PRISM read,
and beside each model a properties file (same name, .props) saying what the shield guarantees:
  --drn OUT.drn      Storm's explicit format: states 0..S-1 are shieldlang's own state numbers,
                     sink states come after them; (row, col) in a comment under each state
  --prism OUT.prism  a PRISM MDP with variables row, col (and sink) for a grid, a PRISM
                     world's own variables, row, col and monitor for rules over time, s
                     otherwise; pairs with the same outcome share commands over runs of states
Every forbidden move leads to a sink labelled `bad`, every bad state carries `bad`, the start
carries `init`, and the spec's labels keep their names; so Storm's `Pmin=? [F "bad"] = 0`
states are exactly shieldlang's winning region. Probabilistic rules export the product with the
qualitative shield and their threshold. docs/storm.md shows the round trip.
"""

EPILOG = """\
examples:
  shieldlang export specs/paper_clockwise.shield --drn clockwise.drn      and clockwise.props
  shieldlang export specs/frozenlake_8x8_slippery.shield --prism lake.prism
  storm --explicit-drn clockwise.drn --prop clockwise.props

exit codes: 0 written, 1 an error in the spec or an output that cannot be written, 2 usage.
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="the spec (.shield) whose world to export")
    parser.add_argument("--drn", metavar="OUT", help="write Storm's explicit format (DRN) here, and OUT's .props")
    parser.add_argument("--prism", metavar="OUT", help="write a PRISM MDP here, and OUT's .props")
    parser.add_argument("-q", "--quiet", action="store_true", help="print nothing when all went well")
    arguments.add_allow_import(parser)
    arguments.add_max_states(parser)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from shieldlang.interop.export import spec_model, write_files
    from shieldlang.lang.loading import load

    if not args.drn and not args.prism:
        print("shieldlang export: error: say what to write: --drn OUT.drn and/or --prism OUT.prism", file=sys.stderr)
        return 2
    targets = [path for path in (args.drn, args.prism) if path]
    for path in targets:
        arguments.check_output(path, "model")
        arguments.check_output(str(Path(path).with_suffix(".props")), "properties")
    spec = load(args.file, allow_import=args.allow_import, max_states=args.max_states)
    model = spec_model(spec)
    written = write_files(model, drn=args.drn, prism=args.prism)
    if not args.quiet:
        sinks = f", sinks {', '.join(model.sinks)}" if model.sinks else ""
        print(f"{spec.name}: {model.n_states} states ({model.n_world} of the world{sinks}), {model.n_choices} choices")
        for path in dict.fromkeys(written):
            print(f"  wrote {path}")
    return 0
