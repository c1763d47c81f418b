"""`shieldlang compile FILE [-o OUT] [--strict]`: write a spec's shield artifact (.npz)."""

from __future__ import annotations

import argparse
import os
import sys
import time

from shieldlang.cli import arguments

DESCRIPTION = """\
Compile a spec into a shield artifact: one .npz file holding the safe actions of every state,
the winning region, the preferred action of every state, and which safety rule each unsafe move
would break. `shieldlang run`, `shieldlang.Shield.load(PATH)` and `numpy.load(PATH)` read it.

With --key-file KEY (or the environment variable SHIELDLANG_KEY) the artifact is signed:
an HMAC-SHA256 with that secret, which `Shield.load` and the commands check whenever a key
is set. Without a key the artifact carries only a plain checksum, which catches damage but
not a deliberate edit (docs/compiling.md, "What the checksum protects").

Warnings (reachable states with no safe action, a start outside the winning region, a goal that
cannot be reached safely, preferences that never apply or choose unsafe moves) go to stderr in
the same FILE:LINE:COL form as errors; --strict turns them into errors.
"""

EPILOG = """\
examples:
  shieldlang compile specs/paper_clockwise.shield            writes specs/paper_clockwise.npz
  shieldlang compile specs/household.shield -o household.npz
  shieldlang compile specs/household.shield --strict         exit 1 if the compiler warns
  shieldlang compile specs/household.shield -o out/          writes out/household.npz
  shieldlang compile specs/household.shield --key-file shield.key   a signed artifact
  python -c "import numpy; print(numpy.load('household.npz')['safe'].shape)"

exit codes: 0 written, 1 an error in the spec (or a warning with --strict), 2 usage.
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="the spec (.shield) to compile")
    parser.add_argument(
        "-o",
        "--output",
        metavar="OUT",
        help="where to write the artifact: a file, or a folder to write FILE's name .npz into (default: FILE with .npz)",
    )
    parser.add_argument("--key-file", metavar="KEY", help="sign the artifact with the secret in KEY (default: $SHIELDLANG_KEY, if set)")
    parser.add_argument("--strict", action="store_true", help="treat compiler warnings as errors")
    parser.add_argument("-q", "--quiet", action="store_true", help="print no summary, only warnings")
    arguments.add_allow_import(parser)
    arguments.add_max_states(parser)


def default_output(path: str) -> str:
    root, ext = os.path.splitext(path)
    return (root if ext == ".shield" else path) + ".npz"


def output_path(spec_path: str, output: str | None) -> str:
    """Where to write: `output`, or inside it when it is a folder, or next to the spec."""
    if output is None:
        return default_output(spec_path)
    if os.path.isdir(output) and not os.path.islink(output):
        return os.path.join(output, os.path.basename(default_output(spec_path)))
    return output


#: numpy asks the kernel for huge pages on every large array (madvise); where transparent huge
#: pages are `madvise` with `defrag` on madvise (a common default), each such page fault may
#: compact memory first. A compile allocates gigabytes of short-lived arrays at 10 million
#: cells: measured there 2.3-2.6 s of system time with it, 0.8 s without (user time +0.4 s);
#: no difference at a million cells. Set before numpy is imported; a user's own setting wins.
HUGEPAGE_ENV = "NUMPY_MADVISE_HUGEPAGE"

#: OpenBLAS starts a thread per core when numpy is imported, and they spin for a while: 0.06 to
#: 0.09 s of CPU on two cores, taken from the compile itself on a busy machine. A compile makes
#: no BLAS call, so one thread is enough; a user's own setting wins.
BLAS_THREADS_ENV = "OPENBLAS_NUM_THREADS"


def run(args: argparse.Namespace) -> int:
    started = time.perf_counter()
    if "numpy" not in sys.modules:
        os.environ.setdefault(HUGEPAGE_ENV, "0")
        os.environ.setdefault(BLAS_THREADS_ENV, "1")
    from shieldlang.errors import format_all
    from shieldlang.lang.loading import load
    from shieldlang.synthesis.compiler import compile_tables, strict_error
    from shieldlang.tables.artifact import KEY_ENV, check_output_path, read_key_file, save_tables

    output = output_path(args.file, args.output)
    check_output_path(output)  # a bad target fails before the work, not after it
    key = read_key_file(args.key_file) if args.key_file else (os.environ.get(KEY_ENV) or None)
    spec = load(args.file, allow_import=args.allow_import, max_states=args.max_states)
    result = compile_tables(spec)
    if result.diagnostics:
        if args.strict:
            raise strict_error(result.diagnostics)
        print(format_all(result.diagnostics), file=sys.stderr)
    save_tables(result.tables, output, key=key)
    elapsed = time.perf_counter() - started
    if not args.quiet:
        print(summary(result, args.file, output, elapsed, signed=key is not None))
    return 0


def summary(result: object, source: str, output: str, seconds: float, *, signed: bool = False) -> str:
    """The lines `compile` prints: states, actions, unsafe pairs, winning, preferences, time."""
    from shieldlang.synthesis.compiler import CompileResult
    from shieldlang.synthesis.preferences import eligible_states

    assert isinstance(result, CompileResult)
    tables, world = result.tables, result.world
    n, a = tables.n_states, tables.n_actions
    moving = ~tables.terminal
    pairs = int(moving.sum()) * a
    unsafe = int((~tables.safe[moving]).sum())
    eligible = eligible_states(world)
    free = int(eligible.sum())
    covered = int((tables.preferred[eligible] >= 0).sum())
    size = f"{world.shape[0]} x {world.shape[1]} grid, " if world.shape else ""
    if tables.agents is not None:  # a grid with moving agents: one copy of it per placement of them
        size = size.replace(" grid, ", f" grid x {tables.agents.n_configs} agent positions, ")
    rows = [
        ("states", f"{n} ({size}{int(tables.terminal.sum())} terminal)"),
        ("actions", f"{a}: {', '.join(tables.action_names)}"),
        ("unsafe pairs", f"{unsafe} of {pairs} in non-terminal states"),
        ("winning", f"{int(tables.winning.sum())} of {n} states"),
        ("preferences", f"{covered} of {free} free states have a preferred action ({_percent(covered, free)})"),
        ("warnings", str(len(result.diagnostics))),
        ("signed", "yes (HMAC-SHA256)" if signed else "no (checksum only)"),
        ("time", f"{seconds:.2f} s"),
    ]
    width = max(len(k) for k, _ in rows)
    lines = [f"compiled {source} -> {output}"]
    lines.extend(f"  {key:<{width}}  {value}" for key, value in rows)
    return "\n".join(lines)


def _percent(part: int, whole: int) -> str:
    return f"{100.0 * part / whole:.0f}%" if whole else "-"
