"""Benchmark: probabilistic shields on a random MDP of 100 000 states (target: 2 s).

Each row times `probabilistic_shield` (the exact zero and one sets, value iteration for the
rest, the risk table and the safe set) on a random MDP with 4 actions and 3 successors per
pair, successors drawn uniformly, probabilities from uniform weights. Two bad-set densities:
5 % (the graph algorithm decides nearly every state) and 30 % (value iteration has about 70 000
undetermined states). A third row, without a target, shows the hard case for value iteration:
successors drawn near the state (a ring), where probability mass drains slowly.

    PYTHONPATH=. .venv/bin/python benchmarks/bench_probabilistic.py
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from shieldlang.synthesis.probabilistic import probabilistic_shield
from shieldlang.worlds.model import WorldModel

N_STATES = 100_000
N_ACTIONS = 4
N_SUCCESSORS = 3
TARGET_SECONDS = 2.0
REPEATS = 3


def random_mdp(seed: int, bad_fraction: float, local: bool = False) -> tuple[WorldModel, np.ndarray]:
    rng = np.random.default_rng(seed)
    shape = (N_STATES, N_ACTIONS, N_SUCCESSORS)
    if local:
        offsets = rng.integers(-50, 51, size=shape)
        next_state = ((np.arange(N_STATES)[:, None, None] + offsets) % N_STATES).astype(np.int32)
    else:
        next_state = rng.integers(0, N_STATES, size=shape, dtype=np.int32)
    weights = rng.random(shape) + 1e-3
    probability = weights / weights.sum(axis=2, keepdims=True)
    world = WorldModel(
        next_state=next_state,
        probability=probability,
        reward=np.zeros(shape),
        terminal=rng.random(N_STATES) < 0.01,
        start=np.array([0]),
        action_names=tuple(f"a{i}" for i in range(N_ACTIONS)),
    )
    return world, rng.random(N_STATES) < bad_fraction


def _time(world: WorldModel, bad: np.ndarray, threshold: float) -> tuple[float, Any]:
    allowed = np.ones((world.n_states, world.n_actions), dtype=bool)
    best, result = float("inf"), None
    for _ in range(REPEATS):
        start = time.perf_counter()
        result = probabilistic_shield(world, bad, allowed, threshold)
        best = min(best, time.perf_counter() - start)
    return best, result


def run() -> list[dict[str, Any]]:
    """Rows: benchmark, figure, value, unit, target (None where there is none)."""
    rows: list[dict[str, Any]] = []
    cases = [
        ("5 % bad", 0.05, False, TARGET_SECONDS),
        ("30 % bad", 0.30, False, TARGET_SECONDS),
        ("30 % bad, local successors", 0.30, True, None),
    ]
    for name, fraction, local, target in cases:
        world, bad = random_mdp(seed=0, bad_fraction=fraction, local=local)
        seconds, result = _time(world, bad, threshold=0.1)
        undetermined = int((~result.zero & ~result.one).sum())
        label = f"probabilistic shield, random MDP 100k x 4 x 3, {name}"
        rows.append({"benchmark": label, "figure": "time (best of 3)", "value": round(seconds, 3), "unit": "s", "target": target})
        rows.append({"benchmark": label, "figure": "undetermined states", "value": undetermined, "unit": "states", "target": None})
        rows.append({"benchmark": label, "figure": "full sweeps", "value": int(result.iterations), "unit": "sweeps", "target": None})
    return rows


def main() -> None:
    for row in run():
        target = "" if row["target"] is None else f"  (target <= {row['target']} {row['unit']})"
        print(f"{row['benchmark']}: {row['figure']} = {row['value']} {row['unit']}{target}")


if __name__ == "__main__":
    main()
