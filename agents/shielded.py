"""A shielded agent: the inner agent proposes, the shield decides, the agent learns what ran.

    proposed = agent.act(state)
    decision = shield.decide(state, proposed, agent.q_values(state))
    execute decision.action; later agent.update(state, decision.action, ...)

The shield is used only through its public calls (`decide`, or `decider`, which makes the
same decisions and reads the Q-values only in the steps that compare them), so any
`TabularAgent` can be shielded and any shield-like object with `decide` can shield it.

An agent that learns only from executed actions never learns anything about the unsafe
actions it proposes: their Q-values stay at `initial_q`. The agents of this package therefore
learn over the shield's safe actions by default (`TabularParams.learning="safe"`, see
`agents.base`): wrapping one here calls its `use_shield(shield)`. With `learning="paper"` those
untouched values can stay greedy for ever (the shield then replaces them at random, even after
exploration). `unsafe_penalty=R` (off by default) adds the remedy of Alshiekh et al. (2018):
each replaced proposal is also learned as a transition that ends with reward R.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from agents.base import TabularAgent, float_rows, greedy_action
from shieldlang.runtime.shield import Decision, Shield

Decide = Callable[[int, int], Decision]


def bound_decider(agent: TabularAgent, shield: Any) -> Decide:
    """`shield`'s per-step call for `agent`: `Shield.decider` bound to the agent's Q-values
    (read only in the steps whose decision depends on them; this package's agents hand them
    over as plain floats). A shield-like object with only `decide` is called through that."""
    bind = getattr(shield, "decider", None)
    if bind is not None:
        rows = float_rows(agent)
        if rows is not None and isinstance(shield, Shield):
            return shield.decider(rows, float_lists=True)  # plain floats: no numpy per step
        return bind(agent.q_values)  # type: ignore[no-any-return]
    q_values = agent.q_values
    return lambda state, proposed: shield.decide(state, proposed, q_values(state))  # type: ignore[no-any-return]


class ShieldedAgent:
    """Wraps `agent` (any `TabularAgent`) so that every action it takes passed `shield`.

    `greedy=True` proposes the greedy action instead of exploring (an evaluation episode).
    `unsafe_penalty`: see the module docstring (None: learn from executed actions only).
    `last_decision` is the decision behind the last `act`.
    """

    def __init__(
        self,
        agent: TabularAgent,
        shield: Shield,
        *,
        greedy: bool = False,
        unsafe_penalty: float | None = None,
    ) -> None:
        self.agent = agent
        self.shield = shield
        self.greedy_only = greedy
        self.unsafe_penalty = unsafe_penalty
        self.last_decision: Decision | None = None
        self._rng: np.random.Generator | None = None  # only for agents without greedy()
        self._decide: tuple[Any, Any, Decide] | None = None  # (agent, shield, their bound_decider)
        use = getattr(agent, "use_shield", None)
        if use is not None:
            use(shield)

    @property
    def on_policy(self) -> bool:
        return bool(getattr(self.agent, "on_policy", False))

    def q_values(self, state: int) -> np.ndarray:
        return self.agent.q_values(state)

    def greedy(self, state: int, rng: np.random.Generator | None = None) -> int:
        """The inner agent's greedy proposal (its own `greedy`, else argmax with random ties)."""
        chooser = getattr(self.agent, "greedy", None)
        if chooser is not None:
            return int(chooser(state) if rng is None else chooser(state, rng=rng))
        if rng is None:
            if self._rng is None:
                self._rng = np.random.default_rng(0)
            rng = self._rng
        return greedy_action(np.asarray(self.agent.q_values(state)), rng)

    def propose(self, state: int) -> int:
        """What the inner agent would do, before the shield."""
        if self.greedy_only:
            return self.greedy(state)
        return self.agent.act(state)

    def act(self, state: int) -> int:
        proposed = self.propose(state)
        bound = self._decide
        if bound is None or bound[0] is not self.agent or bound[1] is not self.shield:  # built once, again if either is replaced
            bound = self._decide = (self.agent, self.shield, bound_decider(self.agent, self.shield))
        decision = bound[2](state, proposed)  # shield.decide(state, proposed, agent.q_values(state))
        self.last_decision = decision
        if self.unsafe_penalty is not None and decision.kind == "unsafe" and not self.greedy_only:
            self.agent.update(state, proposed, self.unsafe_penalty, state, True)
        return decision.action

    def update(
        self,
        state: int,
        action: int,
        reward: float,
        next_state: int,
        terminated: bool,
        next_action: int | None = None,
    ) -> None:
        """Pass the transition on; `action` (and `next_action`) are the EXECUTED actions."""
        self.agent.update(state, action, reward, next_state, terminated, next_action)

    def end_episode(self) -> None:
        end = getattr(self.agent, "end_episode", None)
        if end is not None:
            end()

    def __getattr__(self, name: str) -> Any:
        # epsilon, q, params, ...: whatever the inner agent has.
        if name == "agent":
            raise AttributeError(name)
        return getattr(self.agent, name)
