"""The explanation policy: which due explanations are shown (runtime.policy)."""

from __future__ import annotations

import numpy as np
import pytest

import shieldlang
from shieldlang.errors import DataError
from shieldlang.lang.loading import loads
from shieldlang.runtime.policy import POLICIES, ExplanationPolicy
from tests.test_why import LANE


@pytest.fixture(scope="module")
def shield() -> shieldlang.Shield:
    return shieldlang.compile(loads(LANE, "lane.shield"), seed=0)


def shown(policy: ExplanationPolicy, decisions: list, episodes: list[int]) -> list[int]:  # type: ignore[type-arg]
    return [i for i, (d, e) in enumerate(zip(decisions, episodes)) if policy.admit(d, e)]


def test_each_policy(shield: shieldlang.Shield) -> None:
    q = np.zeros(4)
    unsafe = shield.decide(0, 0, q)  # up at (0, 0): leaves the grid
    preferred = shield.decide(6, 0, q)  # up at (1, 1): the preferred right replaces it
    kept = shield.decide(6, 1, q)  # right at (1, 1): nothing to explain
    assert unsafe.explanation and preferred.explanation and kept.explanation is None
    decisions = [unsafe, unsafe, preferred, kept, unsafe, preferred]
    episodes = [0, 0, 0, 0, 1, 1]
    assert shown(ExplanationPolicy("every"), decisions, episodes) == [0, 1, 2, 4, 5]
    assert shown(ExplanationPolicy("episode"), decisions, episodes) == [0, 2, 4, 5]
    assert shown(ExplanationPolicy("first"), decisions, episodes) == [0, 2]
    capped = ExplanationPolicy("first", cap=1)
    assert shown(capped, decisions, episodes) == [0] and capped.held_back == 1
    assert shown(ExplanationPolicy("off"), decisions, episodes) == []
    # surprise: the preferred action executed is what the preference predicts; the unsafe
    # override at (0, 0) (no preference there) is not what the proposal predicts
    assert preferred.action == preferred.preferred
    assert shown(ExplanationPolicy("surprise"), decisions, episodes) == [0, 4]


def test_a_bad_policy_is_refused() -> None:
    with pytest.raises(DataError, match="no explanation policy 'evry'") as caught:
        ExplanationPolicy("evry")
    assert "every" in str(caught.value)
    with pytest.raises(DataError, match="cap"):
        ExplanationPolicy("first", cap=0)


def test_run_offers_every_policy() -> None:
    import argparse

    from shieldlang.cli import run

    parser = argparse.ArgumentParser()
    run.add_arguments(parser)
    action = next(a for a in parser._actions if a.dest == "explain")
    assert tuple(action.choices) == POLICIES  # type: ignore[arg-type]


def test_the_wrapper_applies_a_policy(shield: shieldlang.Shield) -> None:
    from shieldlang.envs.grid_env import make_env
    from shieldlang.envs.wrapper import ShieldWrapper

    env = ShieldWrapper(make_env(loads(LANE, "lane.shield")), shield, explain="episode")
    env.reset(seed=0)
    steps = [env.step(0)[4] for _ in range(12)]  # always up: overridden at the top edge
    due = [info["shield"].explanation for info in steps if info["shield"].explanation]
    texts = [info["explanation"] for info in steps if info["explanation"] is not None]
    assert texts == list(dict.fromkeys(due)) and len(due) > len(texts)  # each distinct one once
    env.reset(seed=0)
    assert env.step(0)[4]["explanation"] == texts[0]  # a new episode shows it again
    plain = ShieldWrapper(make_env(loads(LANE, "lane.shield")), shield)
    plain.reset(seed=0)
    assert "explanation" not in plain.step(0)[4]
