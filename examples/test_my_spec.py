"""A property test of your own spec, in a few lines. Run it with `pytest examples/test_my_spec.py`.

Copy this file next to your spec and change SPEC. The checks judge each decision against a fresh
reference compilation of the spec, so they test your compiled artifact and the runtime together.
"""

from pathlib import Path

import numpy as np
from hypothesis import given

import shieldlang
from shieldlang.testing import check_decision, check_goal_reachable, decision_inputs, reference

SPEC = Path(__file__).resolve().parent.parent / "specs" / "household.shield"

spec = shieldlang.load(SPEC)
shield = shieldlang.compile(spec, seed=0)
ref = reference(spec)


@given(decision_inputs(shield))
def test_every_decision_follows_the_rules(inputs: tuple[int, int, np.ndarray]) -> None:
    state, proposed, q_values = inputs
    check_decision(shield, state, proposed, q_values, ref=ref)


@given(decision_inputs(shield))
def test_the_robot_never_comes_near_the_human(inputs: tuple[int, int, np.ndarray]) -> None:
    # A property of this spec in particular: from a safe place, no executed move ends within
    # distance 1 of the person on the sofa.
    state, proposed, q_values = inputs
    if not ref.tables.winning[state] or ref.world.terminal[state]:
        return
    action = shield.decide(state, proposed, q_values).action
    cols = spec.world.cols
    human = np.argwhere(spec.world.labels["human"])
    end = int(ref.world.next_state[state, action, 0])
    r, c = divmod(end, cols)
    assert np.abs(human - [r, c]).sum(axis=1).min() > 1


def test_the_goal_stays_reachable() -> None:
    check_goal_reachable(shield, ref)
