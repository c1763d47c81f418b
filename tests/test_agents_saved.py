"""The agents learn exactly what they learned before their speed work (issue 17).

`tests/fixtures/agents_learned.json` holds, per case, what a seeded training run produced
before the agents, the training loop and the grid environment were made faster: a hash of
every Q-table's bytes, each episode's reward, steps and violations, the shield's overrides and
explanations, and the greedy evaluation episode after it. A faster step must give the same
floats, bit for bit, from the same random numbers in the same order.

Regenerate (only when a change of results is intended, and say so in the commit):

    PYTHONPATH=. .venv/bin/python tests/test_agents_saved.py > tests/fixtures/agents_learned.json
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parent.parent
SAVED = ROOT / "tests" / "fixtures" / "agents_learned.json"
EPISODES = 40
AGENT_NAMES = ("q-learning", "sarsa", "expected-sarsa", "double-q")

#: (spec, shielded, learning, unsafe_penalty): the plain grid, a slippery one (the env draws),
#: one with moving agents and one with rules over time (a product env).
CASES: tuple[tuple[str, bool, str, float | None], ...] = (
    ("paper_clockwise", False, "safe", None),
    ("paper_clockwise", True, "safe", None),
    ("paper_clockwise", True, "paper", None),
    ("paper_clockwise", True, "safe", -10.0),
    ("mopped_hall", False, "safe", None),
    ("mopped_hall", True, "safe", None),
    ("household_person", True, "safe", None),
    ("household_over_time", True, "paper", None),
)


def case_id(spec: str, shielded: bool, learning: str, penalty: float | None, agent: str) -> str:
    return f"{spec}/{'shielded' if shielded else 'plain'}/{learning}/{penalty}/{agent}"


def fingerprint(spec_name: str, shielded: bool, learning: str, penalty: float | None, agent_name: str) -> dict[str, Any]:
    """What one seeded run learns and does, in a form that compares exactly."""
    import agents
    import shieldlang

    spec = shieldlang.load(ROOT / "specs" / f"{spec_name}.shield")
    env = shieldlang.make_env(spec)
    shield = shieldlang.compile(spec, preferences=True, explanations=True, seed=1) if shielded else None
    n_states, n_actions = env.observation_space.n, env.action_space.n  # type: ignore[attr-defined]
    agent = agents.make_agent(agent_name, n_states, n_actions, seed=7, learning=learning, epsilon_decay_episodes=30)
    result = agents.train(env, agent, shield, EPISODES, seed=5, unsafe_penalty=penalty)
    final = agents.evaluate(env, agent, shield, max_steps=200)
    digest = hashlib.sha256()
    for table in agent.tables():
        digest.update(table.tobytes())
    return {
        "q_sha256": digest.hexdigest(),
        "episodes": [[e.reward, e.steps, e.violations, e.terminated, e.truncated, e.final_state] for e in result.episodes],
        "summary": result.summary(),
        "explained": [[d.kind, d.action] for e in result.episodes for d in e.explanations][:50],
        "final": [final.reward, final.steps, final.final_state, final.terminated],
        "epsilon": agent.epsilon,
    }


def all_fingerprints() -> dict[str, Any]:
    return {case_id(*case, agent): fingerprint(*case, agent) for case in CASES for agent in AGENT_NAMES}


@pytest.mark.parametrize("case", CASES, ids=lambda case: f"{case[0]}-{case[1]}-{case[2]}-{case[3]}")
@pytest.mark.parametrize("agent", AGENT_NAMES)
def test_a_seeded_run_learns_the_saved_values(case: tuple[str, bool, str, float | None], agent: str) -> None:
    saved = json.loads(SAVED.read_text())[case_id(*case, agent)]
    assert json.loads(json.dumps(fingerprint(*case, agent))) == saved


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    json.dump(all_fingerprints(), sys.stdout, indent=1, sort_keys=True)
    sys.stdout.write("\n")
