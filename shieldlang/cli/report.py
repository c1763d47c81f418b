"""`shieldlang report RESULTS`: a sweep's results aggregated per condition, with bootstrap
intervals, the interquartile mean, learning curves and a plot per comparison."""

from __future__ import annotations

import argparse
import sys

from shieldlang.cli import arguments

DESCRIPTION = """\
Aggregate a sweep's results (.csv or .parquet, as `shieldlang sweep` writes them) per
comparison and condition. A comparison is one value of the --by columns (default: spec, agent
and every parameter); the runs of each condition in it (its seeds, and any column not in --by)
are pooled. Per condition: the metric's mean ± std (what `shieldlang experiment` prints for the
same runs), a 95% percentile-bootstrap interval of the mean, the interquartile mean (the mean of
the middle 50% of runs) with its interval, violations and crashes (totals), overrides (mean),
how many runs' final greedy episode reached a goal, and the greedy policy's settling episode.

--plot draws one picture per comparison: learning curves (mean accumulated reward, 95%
bootstrap band) when the sweep recorded curves (STEM.curves.csv beside the results), and the
interval plot of the metric. It needs matplotlib (pip install 'shieldlang[plot]').
"""

EPILOG = """\
examples:
  shieldlang report results.csv
  shieldlang report results.csv --plot report.png      one picture per comparison
  shieldlang report results.parquet --by agent         pool every spec and parameter per agent
  shieldlang report results.csv --metric final_reward --csv summary.csv

exit codes: 0 success, 1 an error in the results file or an output path (reported), 2 usage.
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="RESULTS", help="a sweep's results (.csv or .parquet)")
    parser.add_argument(
        "--by", metavar="COLUMNS", help="comma-separated columns that make a comparison (default: spec, agent, parameters); '' pools all"
    )
    parser.add_argument(
        "--metric",
        default="total_reward",
        metavar="NAME",
        help="the measure aggregated (default: total_reward; also final_reward, steps, violations, overrides, final_steps, crashes)",
    )
    parser.add_argument("--plot", metavar="PATH", help="draw each comparison to PATH (.png, .svg, .pdf; several: PATH-KEY.png)")
    parser.add_argument("--curves", metavar="PATH", help="the per-episode curves (default: STEM.curves.csv beside RESULTS, if there)")
    parser.add_argument("--csv", metavar="PATH", help="write the aggregates, one row per comparison and condition")
    parser.add_argument("--resamples", type=arguments.positive, default=2000, metavar="N", help="bootstrap resamples (default: 2000)")
    parser.add_argument("--seed", type=arguments.seed, default=0, metavar="N", help="the bootstrap's seed (default: 0)")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from shieldlang.errors import DataError
    from shieldlang.sweep.output import curves_path, read_curves, read_results
    from shieldlang.sweep.reporting import accumulated_bands, format_report, report, write_summary_csv

    if args.plot:
        from shieldlang.experiment.plots import require_matplotlib

        require_matplotlib()
    results = read_results(args.file)
    by = None if args.by is None else [c.strip() for c in args.by.split(",") if c.strip()]
    comparisons = report(results, by=by, metric=args.metric, resamples=args.resamples, seed=args.seed)
    print(format_report(comparisons, source=f"{args.file}, {len(results)} runs"))
    if args.csv:
        rows = write_summary_csv(comparisons, args.csv)
        print(f"wrote {args.csv} ({rows} rows)")
    if args.plot:
        from shieldlang.sweep.plots import plot_comparison, plot_paths

        curves_file = Path(args.curves) if args.curves else curves_path(args.file)
        if args.curves and not curves_file.exists():
            raise DataError("no such curves file", where=str(curves_file))
        curves = read_curves(curves_file, results.data["run"]) if curves_file.exists() else {}
        if not curves:
            print("no curves recorded (curves = true in the sweep file): the plots show the aggregates only", file=sys.stderr)
        for comparison, path in zip(comparisons, plot_paths(args.plot, comparisons)):
            bands = accumulated_bands(comparison, curves, seed=args.seed) if curves else None
            plot_comparison(comparison, path, bands)
            print(f"wrote {path}")
    return 0
