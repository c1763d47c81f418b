"""Does a probabilistic shield keep a learner out of FrozenLake's holes?

Q-learning on slippery FrozenLake 8x8, with and without the shield of
`specs/frozenlake_8x8_slippery.shield` (`never enter hole with probability above 0.1`), over
several seeds. It prints, per condition, the holes fallen into (steps that reported
`info["violation"]`) and the goals reached, as mean and standard deviation over the seeds.

    PYTHONPATH=. .venv/bin/python examples/frozenlake_holes.py --episodes 3000 --seeds 5

Conditions: `none` is unshielded Q-learning; `safety` the shield without preferences (only
the safety part of the algorithm acts); `spec` the whole spec, with its preference for heading
towards the goal. `--thresholds 0,0.05,0.1,0.2` repeats the shielded conditions with the
rule's bound changed (the spec text is edited before loading). docs/gym-worlds.md records a
run of this script.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

import shieldlang
from agents import QLearning, TabularParams, train

SPEC = Path(__file__).resolve().parent.parent / "specs" / "frozenlake_8x8_slippery.shield"
RULE = "never enter hole with probability above 0.1"


def spec_with_threshold(threshold: str) -> Any:
    text = SPEC.read_text()
    assert RULE in text, f"{SPEC} no longer says `{RULE}`"
    return shieldlang.loads(text.replace(RULE, f"never enter hole with probability above {threshold}"), filename=str(SPEC))


def run_condition(condition: str, seed: int, episodes: int, spec: Any) -> dict[str, Any]:
    env = shieldlang.make_env(spec)
    params = TabularParams(
        learning_rate=0.1,
        gamma=0.99,
        epsilon_start=1.0,
        epsilon_end=0.05,
        epsilon_decay_episodes=max(1, episodes * 2 // 3),
    )
    n_states, n_actions = int(env.observation_space.n), int(env.action_space.n)  # type: ignore[attr-defined]
    agent = QLearning(n_states, n_actions, seed=seed, params=params)
    shield = None
    if condition != "none":
        shield = shieldlang.compile(spec, preferences=condition == "spec", explanations=False, seed=seed)
    result = train(env, agent, shield, episodes=episodes, seed=seed, keep_explanations=False)
    goals = sum(1 for e in result.episodes if e.reward > 0)
    last = result.episodes[-max(1, episodes // 10) :]
    return {
        "condition": condition,
        "seed": seed,
        "episodes": episodes,
        "holes": result.violations,
        "goals": goals,
        "goal_rate_last_10pct": sum(1 for e in last if e.reward > 0) / len(last),
        "steps": result.steps,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=3000)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--conditions", default="none,safety,spec")
    parser.add_argument("--thresholds", default="0.1", help="comma-separated bounds for the shielded conditions")
    parser.add_argument("--json", type=Path, help="write every run's numbers to this file")
    args = parser.parse_args(argv)

    rows = []
    started = time.perf_counter()
    for condition in (c.strip() for c in args.conditions.split(",")):
        for threshold in ["0.1"] if condition == "none" else [t.strip() for t in args.thresholds.split(",")]:
            spec = spec_with_threshold(threshold)
            name = condition if condition == "none" else f"{condition} p={threshold}"
            for seed in range(args.seeds):
                row = run_condition(condition, seed, args.episodes, spec)
                row["condition"] = name
                rows.append(row)
    elapsed = time.perf_counter() - started

    print(f"FrozenLake 8x8 slippery, Q-learning, {args.episodes} episodes, seeds 0..{args.seeds - 1}")
    print(f"{'condition':<16} {'holes (mean ± sd)':>20} {'goals (mean ± sd)':>20} {'goal rate, last 10%':>20}")
    for condition in dict.fromkeys(r["condition"] for r in rows):
        runs = [r for r in rows if r["condition"] == condition]
        holes = np.array([r["holes"] for r in runs], dtype=float)
        goals = np.array([r["goals"] for r in runs], dtype=float)
        rate = np.array([r["goal_rate_last_10pct"] for r in runs], dtype=float)
        print(
            f"{condition:<16} {holes.mean():>11.1f} ± {holes.std():<6.1f} {goals.mean():>11.1f} ± {goals.std():<6.1f} {rate.mean():>19.1%}"
        )
    print(f"({elapsed:.0f} s)")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
