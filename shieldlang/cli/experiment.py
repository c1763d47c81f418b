"""`shieldlang experiment [FILE]`: the paper's comparison of preferences by accumulated reward."""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any

from shieldlang.cli import arguments

PAPER_COMPARISON = "none,north,south,clockwise,anticlockwise"
BANDS: tuple[str, ...] = ("se", "sd", "iqr", "none")

DESCRIPTION = """\
Train one agent per condition and seed on FILE's world (default: the built-in scenario of the
paper) and compare the conditions by accumulated reward, as the paper's figure does. Seeds run in
parallel, one process per core; a run's rows depend only on its condition and seed.

conditions (--compare, comma-separated, any case):
  none           no shield: traditional reinforcement learning, the paper's baseline
  north, south   FILE's safety rules with the single preference `prefer going north` (south)
  clockwise      ... `prefer avoiding obstacles clockwise`
  anticlockwise  ... `prefer avoiding obstacles anticlockwise`
  spec           FILE's own safety and preference rules
  L1 .. L4       the paper's presets on FILE's own rules (the safety shield is on in all four;
                 explanations never change an action, so L1 = L3 and L2 = L4 in every row)

The CSV has one row per episode: condition, seed, episode (1-based), reward (the episode's sum of
rewards), cumulative_reward (the running sum over episodes: the accumulated reward), violations
(steps of the episode that crashed or broke a safety rule). The plot shows each condition's mean
accumulated reward per episode with a band over seeds (--band; default: ± 1 standard error) and
needs matplotlib (pip install 'shieldlang[plot]').

At the end a table gives, per condition: the final accumulated reward (mean ± std over seeds,
and the standard error the plot's default band shows), violations and crashes (totals), and
from when the greedy policy is on a shortest path: every --eval-every episodes the current
greedy policy plays one episode without exploring or learning (shielded where the condition has
a shield); it counts when it reaches the goal in the fewest moves a safe path needs (on a grid;
in a gym world, when it gets there at all); the figure is the episode after which every later
such evaluation did ("not settled" when a later one still failed), and "at the end" counts the
seeds whose last evaluation reached the goal at all, and by a shortest path.

--learning paper reproduces the paper's figure (its agent learns over every action, also the
unsafe ones the shield never executes); the default, --learning safe, ranges the agent's greedy
choice and targets over the safe actions (docs/agents.md, docs/paper.md).
"""

EPILOG = f"""\
examples:
  shieldlang experiment --learning paper --seeds 10 --episodes 300 --csv out.csv --plot out.png
                                              the paper's figure on the built-in scenario
  shieldlang experiment specs/household.shield --compare none,spec,L2 --seeds 4 --episodes 100
  shieldlang experiment --compare L1,L2,L3,L4 --seeds 3 --episodes 50 --jobs 1
  shieldlang experiment --param learning_rate=0.5 --max-steps 60 --csv out.csv

defaults: --compare {PAPER_COMPARISON}, --seeds 10, --episodes 300, --agent
q-learning with the agents' default hyper-parameters (epsilon falls over two thirds of the
episodes, as in `shieldlang run`), the world's own step limit (4 x cells on a grid).

exit codes: 0 success, 1 an error in the spec, a condition name or an output path (reported), 2 usage.
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", nargs="?", metavar="FILE", help="spec file (default: the built-in paper scenario)")
    parser.add_argument(
        "--compare",
        default=PAPER_COMPARISON,
        metavar="LIST",
        help=f"comma-separated conditions (default: {PAPER_COMPARISON})",
    )
    parser.add_argument("--seeds", type=arguments.positive, default=10, metavar="N", help="runs per condition (default: 10)")
    parser.add_argument("--first-seed", type=arguments.seed, default=0, metavar="N", help="seeds are N, N+1, ... (default: 0)")
    parser.add_argument("--episodes", type=arguments.positive, default=300, metavar="N", help="episodes per run (default: 300)")
    parser.add_argument("--csv", metavar="PATH", help="write one row per episode to PATH")
    parser.add_argument("--plot", metavar="PATH", help="draw the accumulated reward to PATH (.png, .svg, .pdf)")
    parser.add_argument("--band", choices=BANDS, default="se", help="the band over seeds in the plot (default: se)")
    arguments.add_learning_options(parser)
    parser.add_argument(
        "--eval-every", type=arguments.positive, default=5, metavar="N", help="a greedy evaluation every N episodes (default: 5)"
    )
    parser.add_argument(
        "--jobs", type=arguments.positive, default=None, metavar="N", help=f"processes (default: every core, {os.cpu_count()} here)"
    )
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    arguments.add_allow_import(parser)
    arguments.add_max_states(parser)


check_output = arguments.check_output


def run(args: argparse.Namespace) -> int:
    helper = None
    if args.plot:  # first: matplotlib is imported there while this process loads and trains
        from shieldlang.experiment.plots import check_matplotlib, plot_helper

        check_matplotlib()
        helper = plot_helper()
    try:
        return _run(args, helper)
    finally:
        if helper is not None:
            helper.close()


def _run(args: argparse.Namespace, helper: Any) -> int:
    from shieldlang.experiment.compare import parse_conditions, run_experiment

    conditions = parse_conditions(args.compare)
    if args.plot:
        check_output(args.plot, "plot")
    if args.csv:
        check_output(args.csv, "csv")
    spec = arguments.load_spec(args.file, args.allow_import, args.max_states)
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    bar = _progress_bar(args.quiet, len(conditions) * len(seeds))

    from shieldlang.experiment.compare import CsvStream

    stream = CsvStream(args.csv) if args.csv else None  # each run's rows on disk as it finishes

    def on_run(result: Any) -> None:
        if stream is not None:
            stream(result)
        bar.set_postfix_str(f"{result.condition} seed {result.seed}", refresh=False)
        bar.update(1)

    try:
        result = run_experiment(
            spec,
            conditions,
            seeds,
            args.episodes,
            agent=args.agent,
            params=dict(args.param) | ({"learning": args.learning} if args.learning is not None else {}),
            max_steps=args.max_steps,
            eval_every=args.eval_every,
            unsafe_penalty=args.unsafe_penalty,
            jobs=args.jobs,
            allow_import=args.allow_import,
            on_run=on_run,
        )
    except BaseException:
        if stream is not None:
            stream.close()
            if stream.runs:
                sys.stderr.write(f"kept the {stream.runs} finished runs in {args.csv} ({stream.rows} rows)\n")
        raise
    finally:
        bar.close()
    if stream is not None:
        stream.close()
    if args.plot:  # drawn in the helper while this process writes the CSV
        from shieldlang.experiment.plots import plot_experiment

        plot_experiment(result, args.plot, band=args.band, helper=helper)
    print(result.format_summary())
    if args.csv:
        result.write_csv(args.csv)
        rows = sum(len(runs) for runs in result.runs.values()) * args.episodes
        print(f"wrote {args.csv} ({rows} rows)")
    if args.plot:
        helper.result()
        print(f"wrote {args.plot}")
    return 0


class _NoBar:
    """What the experiment asks of a progress bar, doing nothing (tqdm's import is 30 ms)."""

    def set_postfix_str(self, text: str, refresh: bool = True) -> None:
        pass

    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


def _progress_bar(quiet: bool, total: int) -> Any:
    """tqdm on stderr when it is a terminal and not --quiet, else a bar that does nothing."""
    if quiet or not sys.stderr.isatty():
        return _NoBar()
    from tqdm import tqdm

    tqdm.monitor_interval = 0  # no monitor thread: the worker processes are forked after this
    return tqdm(total=total, desc="experiment", unit="run", file=sys.stderr, dynamic_ncols=True, leave=False)
