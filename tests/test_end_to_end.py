"""From spec file to trained agent, for every spec in specs/ and the built-in scenario:
without a shield the robot breaks the rules while it explores; under L1..L4 it never does
(probabilistic specs promise a bound on risk, not zero, so there: fewer violations)."""

from __future__ import annotations

from pathlib import Path

import pytest

import agents
import shieldlang
from shieldlang.envs.grid_env import make_env
from shieldlang.runtime.conditions import CONDITIONS

ROOT = Path(__file__).resolve().parent.parent
SPECS = sorted((ROOT / "specs").glob("*.shield")) + [ROOT / "shieldlang" / "scenarios" / "paper.shield"]
EPISODES = 60


def _violations(spec: shieldlang.Spec, condition: str, seed: int) -> int:
    env = make_env(spec)
    try:
        agent = agents.make_agent("q-learning", env.observation_space.n, env.action_space.n, seed=seed)
        shield = CONDITIONS[condition].apply(shieldlang.compile(spec, seed=seed))
        return agents.train(env, agent, shield, EPISODES, seed=seed, max_steps=200).violations
    finally:
        env.close()


@pytest.mark.parametrize("path", SPECS, ids=lambda p: p.name)
def test_unshielded_breaks_rules_and_shielded_never_does(path: Path) -> None:
    spec = shieldlang.load(path)
    probabilistic = any(getattr(rule, "probability", None) is not None for rule in spec.safety_rules)
    unshielded = sum(_violations(spec, "none", seed) for seed in range(2))
    assert unshielded > 0, "exploring without a shield should break a rule now and then"
    for condition in ("L1", "L2", "L3", "L4"):
        shielded = sum(_violations(spec, condition, seed) for seed in range(2))
        if probabilistic:
            assert shielded < unshielded, condition
        else:
            assert shielded == 0, f"{condition}: {shielded} violations under the shield"
