"""The paper's accumulated-reward comparison from Python: what `shieldlang experiment` does.

    python examples/paper_experiment.py                       # 10 seeds x 300 episodes, a few seconds
    python examples/paper_experiment.py --seeds 2 --episodes 30 --out /tmp/quick

Writes OUT.csv (one row per episode) and OUT.png (mean accumulated reward, ± 1 standard error
over seeds), prints the summary table, and shows the spec a preference condition trains on:
the built-in scenario with its preferences block replaced by that one rule.
"""

from __future__ import annotations

import argparse
from importlib.resources import files

import shieldlang
from shieldlang.experiment.compare import PAPER_CONDITIONS, condition, run_experiment, variant_text
from shieldlang.experiment.plots import plot_experiment


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--out", default="paper_experiment", help="path prefix of the .csv and .png (default: ./paper_experiment)")
    args = parser.parse_args()

    text = files("shieldlang").joinpath("scenarios/paper.shield").read_text(encoding="utf-8")
    spec = shieldlang.loads(text, filename="paper.shield")

    # What "north" means: the same file, safety rules kept, one preference swapped in.
    north = variant_text(spec, condition("north"))
    print(north[north.index("safety {") :])

    # learning="paper": the paper's agent, which ranges over every action (the default ranges
    # over the safe ones; docs/paper.md shows both).
    result = run_experiment(spec, PAPER_CONDITIONS, seeds=args.seeds, episodes=args.episodes, params={"learning": "paper"})
    print(result.format_summary())

    # The curves themselves: mean accumulated reward after the last episode, by condition.
    for name in PAPER_CONDITIONS:
        curve = result.accumulated(name).mean(axis=0)
        print(f"{name:>14}: {curve[-1]:9.1f} after {curve.shape[0]} episodes")

    result.write_csv(f"{args.out}.csv")
    plot_experiment(result, f"{args.out}.png")
    print(f"wrote {args.out}.csv and {args.out}.png")


if __name__ == "__main__":
    main()
