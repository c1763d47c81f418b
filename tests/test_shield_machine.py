"""Stateful test: episodes in random grid worlds, shielded, with arbitrary proposals and Q-values.

A hypothesis `RuleBasedStateMachine` builds a random grid spec, compiles it (full or
one-step shield, preferences and explanations on or off), wraps the world in `ShieldWrapper`
with a Q-value callback, and then resets and steps at will. After every step the invariants of
docs/design.md must hold for the decision just made.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

from shieldlang.envs.grid_env import make_env  # noqa: E402
from shieldlang.envs.wrapper import ShieldWrapper  # noqa: E402
from shieldlang.lang import loading as frontend
from shieldlang.runtime import build
from tests.test_env import grid_specs  # noqa: E402

Q_VALUES = st.lists(st.integers(-3, 3).map(float), min_size=4, max_size=4)


class ShieldedEpisodes(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self.q = np.zeros(4)
        self.last: dict[str, Any] | None = None
        self.done = False

    @initialize(case=grid_specs(), preferences=st.booleans(), explanations=st.booleans(), seed=st.integers(0, 1000))
    def build(self, case: tuple[str, Any, list[str], Any], preferences: bool, explanations: bool, seed: int) -> None:
        text = case[0]
        if "never enter obstacle" not in text:  # crashes count as violations; let the shield know
            text = (
                text.replace("safety {\n", "safety {\n  never enter obstacle\n")
                if "safety {" in text
                else text + "safety {\n  never enter obstacle\n}\n"
            )
            text = text.replace("never enter obstacle\n  lookahead 1\n", "lookahead 1\n  never enter obstacle\n")
        spec = frontend.loads(text)
        self.shield = build.compile(spec, preferences=preferences, explanations=explanations, seed=seed)
        self.env = ShieldWrapper(make_env(spec, max_steps=25), self.shield, q_values=lambda s: self.q, seed=seed)
        self.state, _ = self.env.reset(seed=seed)
        self.safe = np.asarray(self.shield.safe)
        self.winning = np.asarray(self.shield.winning)
        self.preferred = np.asarray(self.shield.preferred)

    @rule(seed=st.integers(0, 1000))
    def reset(self, seed: int) -> None:
        self.state, _ = self.env.reset(seed=seed)
        self.done = False
        self.last = None

    @precondition(lambda self: not self.done)
    @rule(proposal=st.integers(0, 3), q=Q_VALUES)
    def step(self, proposal: int, q: list[float]) -> None:
        self.q = np.array(q)
        before = self.state
        state, _, terminated, truncated, info = self.env.step(proposal)
        self.last = {"before": before, "after": state, "q": self.q, "proposal": proposal, **info}
        self.state = state
        self.done = terminated or truncated

    @invariant()
    def executed_action_is_safe_when_possible(self) -> None:
        if self.last is None:
            return
        d, s = self.last["shield"], self.last["before"]
        assert d.state == s and d.proposed == self.last["proposal"]
        if self.safe[s].any():
            assert self.safe[s, d.action]
            assert d.kind != "no_safe_action"
        else:
            assert d.kind == "no_safe_action" and d.action == d.proposed

    @invariant()
    def a_violation_only_when_nothing_was_safe(self) -> None:
        if self.last is not None and self.last["violation"]:
            assert self.last["shield"].kind == "no_safe_action"

    @invariant()
    def winning_states_stay_winning(self) -> None:
        """The full shield: always. `lookahead 1` calls every state outside the bad ones
        winning, so there it holds only where the state had a safe action."""
        if self.last is None:
            return
        before = self.last["before"]
        full = self.shield.meta.get("lookahead") is None
        if self.winning[before] and (full or self.safe[before].any()):
            assert self.winning[self.last["after"]]
        if full and self.winning[before] and not self.shield.terminal[before]:
            assert self.safe[before].any()

    @invariant()
    def preferred_action_rule(self) -> None:
        if self.last is None:
            return
        d, s, q = self.last["shield"], self.last["before"], self.last["q"]
        p = int(self.preferred[s]) if self.shield.preferences else -1
        if p >= 0 and self.safe[s, d.proposed] and self.safe[s, p]:
            assert (d.action == p) == (q[p] >= q[d.proposed] or p == d.proposed)
        if d.kind == "preferred":
            assert d.action == p and q[p] >= q[d.proposed]

    @invariant()
    def explanations_when_due(self) -> None:
        if self.last is None:
            return
        d, s = self.last["shield"], self.last["before"]
        p = int(self.preferred[s]) if self.shield.preferences else -1
        due = self.shield.explanations and (d.action != d.proposed or (p >= 0 and p != d.action and not self.safe[s, p]))
        assert (d.explanation is not None) == due
        if d.explanation is not None:
            assert "{" not in d.explanation and "}" not in d.explanation


ShieldedEpisodes.TestCase.settings = settings(max_examples=40, stateful_step_count=30, deadline=None)
TestShieldedEpisodes = ShieldedEpisodes.TestCase
