"""Double Q-learning (van Hasselt 2010): two Q-tables, so the max does not overestimate.

    with probability 1/2:  a* = argmax_a QA(s', a);  QA(s, a) += alpha * (r + gamma * QB(s', a*) - QA(s, a))
    otherwise the same with A and B swapped

One table picks the next action, the other values it. The agent acts (and the shield compares
preferred actions) on the mean of the two tables. Under a shield with `learning="safe"` (the
default) the argmax and the greedy choice range over the safe actions.
"""

from __future__ import annotations

from operator import add

import numpy as np

from agents.base import EpsilonGreedyAgent, flat_view, greedy_index, index_error

#: Halving a float of magnitude above this is exact (2^-1021: the half is a normal float), so
#: there QA + QB orders the actions as the mean (QA + QB) / 2 does, ties included; the greedy
#: choice compares sums, one step fewer per action.
EXACT_HALVES = 2.0**-1021


class DoubleQLearning(EpsilonGreedyAgent):
    """Tabular Double Q-learning with epsilon-greedy exploration on (QA + QB) / 2."""

    name = "double-q"
    on_policy = False

    _qa: np.ndarray
    _qb: np.ndarray
    _flat_a: memoryview[float]
    _flat_b: memoryview[float]

    def reset_tables(self) -> None:
        self.qa = self.new_table()
        self.qb = self.new_table()

    @property
    def qa(self) -> np.ndarray:
        return self._qa

    @qa.setter
    def qa(self, table: np.ndarray) -> None:
        self._qa = self.checked_table(table)
        self._flat_a = flat_view(self._qa)

    @property
    def qb(self) -> np.ndarray:
        return self._qb

    @qb.setter
    def qb(self, table: np.ndarray) -> None:
        self._qb = self.checked_table(table)
        self._flat_b = flat_view(self._qb)

    def tables(self) -> tuple[np.ndarray, ...]:
        return (self.qa, self.qb)

    @property  # type: ignore[misc]  # read-only here: the mean of two tables is not stored
    def q(self) -> np.ndarray:  # type: ignore[override]
        """The Q-table the agent acts on: the mean of the two."""
        return (self.qa + self.qb) / 2.0

    def q_values(self, state: int) -> np.ndarray:
        return (self.qa[state] + self.qb[state]) / 2.0

    def act(self, state: int) -> int:
        if not 0 <= state < self.n_states:
            raise index_error("state", state, self.n_states)
        random = self.draws.random
        if random() < self.epsilon:
            return int(random() * self.n_actions)
        offset = state * self._row_bytes
        sums = list(map(add, self._read_row(self._flat_a, offset), self._read_row(self._flat_b, offset)))
        best = max(sums)
        if sums.count(best) == 1 and abs(best) > EXACT_HALVES:
            return sums.index(best)  # the argmax of the mean (QA + QB) / 2: halving keeps the order here
        return greedy_index(self.row(state), self.draws)  # ties, or values too small: on the mean itself

    def row(self, state: int) -> list[float]:
        """The mean of the two tables' rows, as floats (the values `act` and `greedy` use)."""
        if not 0 <= state < self.n_states:
            raise index_error("state", state, self.n_states)
        offset = state * self._row_bytes
        a = self._read_row(self._flat_a, offset)
        b = self._read_row(self._flat_b, offset)
        return [(x + y) / 2.0 for x, y in zip(a, b)]

    _row_values = row  # type: ignore[assignment]  # what the shield reads: the mean, a list

    def _q_pair(self, state: int, first: int, second: int) -> tuple[float, float]:
        """The mean of the two tables at (state, first) and (state, second), unchecked: two
        values of `row`, computed as it computes them (`float_pairs`)."""
        a, b = self._flat_a, self._flat_b
        base = state * self.n_actions
        i, j = base + first, base + second
        return (a[i] + b[i]) / 2.0, (a[j] + b[j]) / 2.0

    def update(
        self,
        state: int,
        action: int,
        reward: float,
        next_state: int,
        terminated: bool,
        next_action: int | None = None,
    ) -> None:
        n, n_states = self.n_actions, self.n_states
        if not (0 <= state < n_states and 0 <= action < n and 0 <= next_state < n_states):
            raise self.pair_error(state, action, next_state)
        draws = self.draws
        learner, critic = (self._flat_a, self._flat_b) if draws.random() < 0.5 else (self._flat_b, self._flat_a)
        if terminated:
            target = reward
        else:
            best = greedy_index(self._read_row(learner, next_state * self._row_bytes), draws)
            target = reward + self.params.gamma * critic[next_state * n + best]
        here = state * n + action
        learner[here] += self.params.learning_rate * (target - learner[here])
