"""Shielded learning ends at least as well as unshielded (issue 11), on small random maps.

The fast form of `benchmarks/bench_learning.py`: a few 8 x 9 maps of the same corpus
(`agents.corpus`), every condition, the default settings and budget; the final greedy episode
must reach the goal within 1.25 x the shortest safe path + 2. A regression to the paper's
learning mode fails here (the last test shows that it does, on these very maps).
"""

from __future__ import annotations

import pytest

import agents
from agents.corpus import Outcome, judge, random_map
from shieldlang.lang.loading import loads

MAPS = (0, 2, 5)
CONDITIONS = ("none", "L1", "L2", "L3", "L4")


def _spec(number: int):  # type: ignore[no-untyped-def]
    return loads(random_map(number, rows=8, cols=9), filename=f"random-{number}")


def _explain(outcome: Outcome, number: int) -> str:
    return (
        f"map {number}, {outcome.agent} {outcome.condition} (learning {outcome.learning}): final greedy episode "
        f"{outcome.steps} moves, reached goal {outcome.reached}; allowed {outcome.allowed} (shortest {outcome.shortest})"
    )


@pytest.mark.parametrize("number", MAPS)
@pytest.mark.parametrize("condition", CONDITIONS)
def test_q_learning_ends_near_a_shortest_path_under_every_condition(number: int, condition: str) -> None:
    outcome = judge(_spec(number), condition, "q-learning", seed=number)
    assert outcome.ok, _explain(outcome, number)
    if condition != "none":
        assert outcome.violations == 0


@pytest.mark.parametrize("name", [n for n in agents.AGENTS if n != "q-learning"])
@pytest.mark.parametrize("condition", ["L1", "L2"])
def test_every_agent_ends_near_a_shortest_path_under_the_shield(name: str, condition: str) -> None:
    for number in MAPS[:2]:
        outcome = judge(_spec(number), condition, name, seed=number)
        assert outcome.ok and outcome.violations == 0, _explain(outcome, number)


def test_the_papers_learning_mode_fails_on_these_maps() -> None:
    """What the default fixes: an agent that ranges over unsafe, never-learned actions meanders
    on at least one of the maps above (so the tests above can fail)."""
    outcomes = [judge(_spec(n), c, "q-learning", seed=n, learning="paper") for n in MAPS for c in ("L1", "L2")]
    assert not all(o.ok for o in outcomes)


def test_the_corpus_is_seeded_and_walled() -> None:
    assert random_map(3) == random_map(3) and random_map(3) != random_map(4)
    for number in range(20):
        spec = loads(random_map(number))
        assert 7 <= spec.world.rows <= 25 and 7 <= spec.world.cols <= 25
        assert spec.world.obstacles.any() and 1 <= len(spec.preference_rules) <= 2
