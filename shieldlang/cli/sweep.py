"""`shieldlang sweep SWEEP.toml`: every (spec, condition, agent, parameters, seed) of a sweep
file, on this machine or on Ray, streamed to one results file that a rerun resumes."""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any

from shieldlang.cli import arguments

DESCRIPTION = """\
Run the product of a sweep file's specs, conditions, agents, parameter grid and seeds: one
training run each, exactly as `shieldlang experiment` trains (docs/sweeps.md). Every run is
seeded on its own, so the rows do not depend on --jobs or on Ray. Rows are appended to --out
as runs finish; running the same command again skips the runs already recorded, so a killed
sweep resumes where it stopped.

The results have one row per run: spec, condition, agent, seed, each parameter by name, then
episodes, steps, total_reward, violations, overrides, final_reward and final_steps (of the
final greedy episode), reached_goal (that episode ended in a goal), crashes, settled, and run
(the run's identity). With `curves = true` in the sweep file, STEM.curves.csv beside them gets
one row per episode, for `shieldlang report`'s learning curves.
"""

EPILOG = """\
examples:
  shieldlang sweep examples/sweep.toml --dry-run      the number of runs and an estimate
  shieldlang sweep examples/sweep.toml --out results.csv
  shieldlang sweep examples/sweep.toml --out results.parquet --jobs 2
  shieldlang sweep examples/sweep.toml --ray          a local Ray (pip install 'shieldlang[ray]')
  shieldlang sweep examples/sweep.toml --ray auto     the Ray cluster this machine belongs to
  shieldlang sweep examples/sweep.toml --ray ray://head:10001
  shieldlang report results.csv --plot report.png

exit codes: 0 success, 1 an error in the sweep file, a spec or the output (reported), 2 usage,
130 interrupted (the rows so far are kept: run the same command to resume).
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="SWEEP.toml", help="the sweep file (TOML)")
    parser.add_argument("--out", metavar="PATH", help="results file, .csv or .parquet (default: the file's `out`, else STEM.csv here)")
    parser.add_argument(
        "--jobs", type=arguments.positive, default=None, metavar="N", help=f"local processes (default: every core, {os.cpu_count()} here)"
    )
    parser.add_argument(
        "--ray",
        nargs="?",
        const="",
        default=None,
        metavar="ADDRESS",
        help="run on Ray: a local instance, or the cluster at ADDRESS (auto, ray://HOST:10001)",
    )
    parser.add_argument("--dry-run", action="store_true", help="print the number of runs and an estimate of the time, run nothing")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from shieldlang.sweep.output import output_format
    from shieldlang.sweep.planning import describe
    from shieldlang.sweep.runner import default_output, estimate, prepare, run_sweep
    from shieldlang.sweep.sweepfile import load_sweep

    sweep = load_sweep(args.file)
    out = args.out or sweep.out or default_output(args.file)
    output_format(out)
    _check_folder(out)
    if args.ray is not None and not args.dry_run:
        from shieldlang.sweep.ray_backend import require_ray

        require_ray()
    plan = prepare(sweep, out)
    print(f"sweep {args.file}: {describe(sweep)}")
    if plan.recorded or plan.foreign:
        note = f"; {plan.foreign} other rows there belong to no run of this sweep" if plan.foreign else ""
        print(f"  {plan.recorded} already recorded in {out}, {len(plan.pending)} to run{note}")
    if args.dry_run:
        per_run = estimate(plan)
        workers = args.jobs or os.cpu_count() or 1
        cpu = per_run * len(plan.pending)
        where = "on the Ray cluster's CPUs" if args.ray is not None else f"on {workers} process{'es' * (workers != 1)} here"
        print(f"  estimate: {per_run:.3g} s per run, {_duration(cpu)} of CPU; about {_duration(cpu / workers)} {where}")
        return 0
    if not plan.pending:
        run_sweep(sweep, out, jobs=1, plan=plan)  # no runs; folds a Parquet journal a kill left
        print(f"  nothing to run: every run is in {out}")
        return 0
    return _run(args, sweep, out, plan, run_sweep)


def _run(args: argparse.Namespace, sweep: Any, out: str, plan: Any, run_sweep: Any) -> int:
    from tqdm import tqdm

    tqdm.monitor_interval = 0  # no monitor thread: the worker processes are forked after this
    bar = tqdm(
        total=len(plan.jobs),
        initial=plan.recorded,
        desc="sweep",
        unit="run",
        file=sys.stderr,
        disable=True if args.quiet else None,  # None: no bar when stderr is not a terminal
        dynamic_ncols=True,
        smoothing=0.1,
    )

    recorded = [plan.recorded]

    def on_records(records: list[Any]) -> None:
        recorded[0] += len(records)
        last = records[-1].row
        bar.set_postfix_str(f"{last['condition']} seed {last['seed']}", refresh=False)
        bar.update(len(records))

    try:
        outcome = run_sweep(
            sweep, out, jobs=args.jobs, ray=args.ray is not None, ray_address=args.ray or None, on_records=on_records, plan=plan
        )
    except KeyboardInterrupt:
        bar.close()
        print(f"interrupted: {recorded[0]} of {len(plan.jobs)} runs are in {out}; run the same command again to resume", file=sys.stderr)
        return 130
    finally:
        bar.close()
    print(
        f"  ran {outcome.ran} runs in {_duration(outcome.seconds)} on {outcome.where} "
        f"(workers in runs {100 * outcome.utilisation:.0f}% of the time); wrote {out}"
    )
    return 0


def _check_folder(path: str) -> None:
    from shieldlang.errors import DataError

    if os.path.isdir(path):
        raise DataError("the output path is a directory", hint="give a file name, e.g. results.csv", where=path)
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise DataError("cannot write the results: no such folder", hint=f"create {folder} first", where=path)


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.1f} s"
    if seconds < 5400:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"
