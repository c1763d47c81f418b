"""The four tabular agents' speed in two checkouts, side by side (issue 17's before and after).

    git worktree add /tmp/agents-before COMMIT
    PYTHONPATH=. .venv/bin/python benchmarks/learners_side_by_side.py /tmp/agents-before [--repeats 5]
    git worktree remove /tmp/agents-before

Each measurement is a fresh subprocess in one checkout running `agents.train` on the paper's
map (1000 episodes, no shield, seeds 0 to 2, the best of the three in CPU time), the two
checkouts alternating, so both see the same load; the best of `--repeats` per checkout is
printed with the load average. Not a `bench_*.py`: it needs a second checkout.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
NAMES = ("q-learning", "sarsa", "expected-sarsa", "double-q")
ONE_RUN = """
import sys, time
import agents, shieldlang
spec = shieldlang.load(sys.argv[1])
env = shieldlang.make_env(spec)
best = 0.0
for seed in range(3):
    agent = agents.make_agent(sys.argv[2], env.observation_space.n, env.action_space.n, seed=seed)
    start = time.process_time()
    result = agents.train(env, agent, None, 1000, seed=seed)
    best = max(best, result.steps / (time.process_time() - start))
print(best)
"""


def rate(tree: Path, name: str) -> float:
    """Steps per CPU second of one subprocess run in checkout `tree`."""
    spec = ROOT / "specs" / "paper_clockwise.shield"
    environment = {**os.environ, "PYTHONPATH": str(tree)}
    done = subprocess.run(
        [sys.executable, "-c", ONE_RUN, str(spec), name], cwd=tree, env=environment, capture_output=True, text=True, check=True
    )
    return float(done.stdout.strip())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=Path, help="the other checkout (a git worktree)")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f}")
    for name in NAMES:
        before = after = 0.0
        for _ in range(args.repeats):
            before = max(before, rate(args.before.resolve(), name))
            after = max(after, rate(ROOT, name))
        print(f"{name:15s} before {before:9.0f}  after {after:9.0f} steps/s  {after / before:.2f} x")
    print(f"load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
