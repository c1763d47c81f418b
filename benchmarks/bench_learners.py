"""The four tabular agents' training speed on the paper's map, unshielded and shielded (issue 17).

Steps per second of `agents.train` (1000 episodes, CPU time, best of REPEATS alternating runs),
for Q-learning, SARSA, Expected SARSA and Double Q-learning, without a shield and under the L3
shield (preferences and explanations on), and the ratio of the two (target: at least 0.85).

    PYTHONPATH=. .venv/bin/python benchmarks/run.py learners --write
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import agents
import shieldlang

ROOT = Path(__file__).resolve().parent.parent
REPEATS = 5
EPISODES = 1000
NAMES = ("q-learning", "sarsa", "expected-sarsa", "double-q")


def _rate(env: Any, name: str, shield: Any, seed: int) -> float:
    agent = agents.make_agent(name, env.observation_space.n, env.action_space.n, seed=seed)
    start = time.process_time()
    result = agents.train(env, agent, shield, EPISODES, seed=seed)
    return result.steps / (time.process_time() - start)


def run() -> list[dict[str, Any]]:
    spec = shieldlang.load(ROOT / "specs" / "paper_clockwise.shield")
    env = shieldlang.make_env(spec)
    shield = shieldlang.compile(spec, preferences=True, explanations=True, seed=0)
    rows: list[dict[str, Any]] = []
    for name in NAMES:
        plain = shielded = 0.0
        for repeat in range(REPEATS):
            plain = max(plain, _rate(env, name, None, repeat))
            shielded = max(shielded, _rate(env, name, shield, repeat))
        figure = f"learners, paper map, {EPISODES} episodes"
        rows.append({"benchmark": figure, "figure": f"{name} steps/s, unshielded", "value": round(plain), "unit": "steps/s", "target": ""})
        rows.append(
            {"benchmark": figure, "figure": f"{name} steps/s, shielded (L3)", "value": round(shielded), "unit": "steps/s", "target": ""}
        )
        rows.append(
            {
                "benchmark": figure,
                "figure": f"{name} shielded / unshielded",
                "value": round(shielded / plain, 3),
                "unit": "ratio",
                "target": ">= 0.85",
            }
        )
    return rows
