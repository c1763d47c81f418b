"""The `shieldlang` command: argument parsing and error reporting, nothing else.

Each command lives in `shieldlang.cli.<name>` as `add_arguments(parser)` and `run(args)`.
Command modules import only the standard library at top level, so `shieldlang --help` and
`shieldlang check` start fast; heavy packages are imported inside `run`.
"""

from __future__ import annotations

import argparse
import gc
import importlib
import importlib.util
import sys
from collections.abc import Sequence

from shieldlang.errors import ShieldlangError

#: (name, one-line help) in the order `--help` lists them.
COMMANDS: tuple[tuple[str, str], ...] = (
    ("check", "parse and check spec files; report every error"),
    ("fmt", "print a spec in canonical layout"),
    ("compile", "compile a spec into a shield artifact (.npz)"),
    ("show", "draw a spec's grid: obstacles, goal, preferred arrows, unsafe moves"),
    ("run", "train a shielded agent and watch it explain itself"),
    ("experiment", "compare preferences by accumulated reward (the paper's figure)"),
    ("verify", "run property-based checks on a spec's shield"),
    ("explain", "why (or why not) each move of one state, with the witness of an unsafe one"),
    ("export", "write a spec's world and property for Storm (DRN) and PRISM"),
    ("sweep", "run a sweep file's specs x conditions x agents x parameters x seeds, locally or on Ray"),
    ("report", "aggregate a sweep's results: bootstrap intervals, IQM, learning curves, plots"),
    ("studio", "a local web page: draw a grid, train, watch explanations; run a user study"),
    ("analyze", "a study's statistics: means, Wilcoxon tests, Cronbach's alpha, charts"),
)

DESCRIPTION = """\
shieldlang: say what a learning robot must never do and how you would like it to behave,
compile that into a shield, and let the shield keep any tabular agent safe and explain itself.
"""

EPILOG = """\
examples:
  shieldlang check specs/*.shield          check every spec, report every error
  shieldlang fmt specs/paper_clockwise.shield
  shieldlang compile specs/paper_clockwise.shield -o clockwise.npz
  shieldlang show specs/paper_clockwise.shield
  shieldlang run --condition L3            the paper's scenario, preferences and explanations on
  shieldlang verify specs/paper_clockwise.shield

exit codes: 0 success, 1 an error in a spec or data file (reported), 2 a usage error.
Run `shieldlang COMMAND --help` for each command's options and examples.
"""


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The whole command line; with `only` (the command `main` found in the arguments), only
    that command's module is imported and given its options, and the others are listed by name
    and help alone, since parsing never reaches them (importing all thirteen cost every
    command's start 3 ms, 10-15 ms where their bytecode is not cached)."""
    parser = argparse.ArgumentParser(
        prog="shieldlang",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action=_VersionAction, help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, help_text in COMMANDS:
        if only is not None and name != only:
            if importlib.util.find_spec(f"shieldlang.cli.{name}") is not None:
                sub.add_parser(name, help=help_text)
            continue
        module = _command_module(name)
        if module is None:
            continue
        command = sub.add_parser(
            name,
            help=help_text,
            description=getattr(module, "DESCRIPTION", help_text),
            epilog=getattr(module, "EPILOG", None),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        module.add_arguments(command)
        command.set_defaults(_module=module)
    return parser


def _command_module(name: str):  # type: ignore[no-untyped-def]
    try:
        return importlib.import_module(f"shieldlang.cli.{name}")
    except ModuleNotFoundError as error:
        if error.name == f"shieldlang.cli.{name}":
            return None
        raise


class _VersionAction(argparse.Action):
    """`--version`, reading the installed version only when asked (importlib.metadata is slow)."""

    def __init__(self, option_strings: Sequence[str], dest: str, **kwargs: object) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, help=str(kwargs.get("help", "")))

    def __call__(self, parser: argparse.ArgumentParser, namespace: object, values: object, option_string: str | None = None) -> None:
        print(f"shieldlang {_version()}")
        parser.exit()


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("shieldlang")
    except PackageNotFoundError:
        return "unknown"


def _command_in(argv: Sequence[str]) -> str | None:
    """The command `argv` names: its first word that is not an option (the top-level options,
    `-h` and `--version`, take no value), when it is one of COMMANDS."""
    for word in argv:
        if not word.startswith("-"):
            return word if word in _COMMAND_NAMES else None
    return None


_COMMAND_NAMES = frozenset(name for name, _ in COMMANDS)


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(_command_in(argv))
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return int(args._module.run(args) or 0)
    except ShieldlangError as error:
        print(error, file=sys.stderr)
        return 1
    except MemoryError:
        # The last line of defence: sizes from users are checked before allocation (the
        # `--max-states` limits, file sizes), but what passes them may still not fit.
        print(_out_of_memory(args.command), file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


#: The commands whose input is a data file (a study, a sweep's results), not a world.
_DATA_COMMANDS = frozenset({"analyze", "report"})


def _out_of_memory(command: str) -> str:
    if command in _DATA_COMMANDS:
        return (
            f"shieldlang {command}: error: out of memory: the input is too large for the memory this process may use\n"
            "hint: give a smaller file, or run where more memory is available"
        )
    return (
        f"shieldlang {command}: error: out of memory: the world is too large for the memory this process may use\n"
        "hint: `--max-states` (default 4,000,000) bounds a world's size, not every command's memory: "
        "use a smaller world, or run where more memory is available"
    )


#: Commands after which the process holds nothing the cyclic collector must finalize (every
#: file closed, no pool or child left). At exit Python's collections walk every object the
#: imports and the compile made, 20-40 ms of the whole `shieldlang compile`; frozen, they are
#: skipped (what reference counting does not free goes with the process).
_FREEZE_AT_EXIT = frozenset({"compile"})


def entry_point() -> None:
    argv = sys.argv[1:]
    code = main(argv)
    if _command_in(argv) in _FREEZE_AT_EXIT:
        gc.freeze()
    sys.exit(code)


if __name__ == "__main__":
    entry_point()
