"""`shieldlang analyze STUDY.db|CSV`: the statistics and figures the paper reports."""

from __future__ import annotations

import argparse

DESCRIPTION = """\
Analyse a study run with `shieldlang studio --study`: from its database or its CSV export,
per condition the mean, standard deviation and median of every factor (a factor's score is the
mean of its items) and of the transparency score T = 0.385 L + 0.352 P + 0.299 E; Wilcoxon
signed-rank tests between every two conditions (z and p, * p<.05, ** p<=.001); Cronbach's
alpha per factor and condition, with the dropped items and without, and alpha if an item is
deleted where alpha is below .6; and the paper's bar charts with significance stars (--plot).
"""

EPILOG = """\
examples:
  shieldlang analyze paper-study.db                     the report
  shieldlang analyze answers.csv --plot figures/        and the charts, one PNG per group
  shieldlang analyze paper-study.db --drop uncanny --drop weird --all-tests --json out.json

A study database drops the items its study file names in `drop` (the paper's study: uncanny
and weird); --drop replaces that list, --no-drop scores every item.

exit codes: 0 success, 1 an error in the data (reported), 2 usage.
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("data", metavar="STUDY", help="the study's .db file, or its CSV export")
    parser.add_argument(
        "--drop", action="append", metavar="ITEM", help="score factors without ITEM (repeatable; default: the study file's `drop`)"
    )
    parser.add_argument("--no-drop", action="store_true", help="score every item, dropping none")
    parser.add_argument("--all-tests", action="store_true", help="list every pair of conditions, not only the significant ones")
    parser.add_argument("--plot", metavar="DIR", help="write the bar charts as PNG files into DIR")
    parser.add_argument("--json", metavar="PATH", help="write every number as JSON to PATH")
    parser.add_argument("--tests-csv", metavar="PATH", help="write every Wilcoxon test as CSV to PATH")


def run(args: argparse.Namespace) -> int:
    import json

    from shieldlang.errors import DataError
    from shieldlang.studio.analysis import analyze, format_report, load_responses, tests_csv

    if args.no_drop and args.drop:
        raise DataError("--drop and --no-drop contradict each other", hint="give one of them")
    responses = load_responses(args.data)
    result = analyze(responses, [] if args.no_drop else args.drop)
    print(format_report(result, args.all_tests))
    outputs = []
    if args.json:
        outputs.append((args.json, json.dumps(result.to_json(), indent=2) + "\n"))
    if args.tests_csv:
        outputs.append((args.tests_csv, tests_csv(result)))
    for path, text in outputs:
        try:
            with open(path, "w", encoding="utf-8") as handle:
                handle.write(text)
        except OSError as error:
            raise DataError(f"cannot write: {error.strerror or error}", where=path) from None
    if args.plot:
        from shieldlang.studio.charts import save_charts

        for path in save_charts(result, args.plot):
            print(f"wrote {path}")
    return 0
