"""Expected SARSA (van Seijen et al. 2009): SARSA with the expectation over the next action.

    Q(s, a) <- Q(s, a) + alpha * (r + gamma * sum_a' pi(a' | s') Q(s', a') - Q(s, a))

`pi` is the agent's own epsilon-greedy policy (greedy mass shared among tied actions). Taking
the expectation removes the variance of sampling `a'`. Under a shield the executed actions
differ from `pi`'s: with `learning="paper"` this learns the values of the agent's unshielded
policy, as Q-learning learns the greedy one's; with `learning="safe"` (the default) `pi` is the
policy the shield executes (its greedy part over the safe actions, its random part spread over
them too).
"""

from __future__ import annotations

from agents.base import EpsilonGreedyAgent, epsilon_greedy_probabilities


class ExpectedSARSA(EpsilonGreedyAgent):
    """Tabular Expected SARSA with epsilon-greedy exploration and a decaying epsilon."""

    name = "expected-sarsa"
    on_policy = False

    def update(
        self,
        state: int,
        action: int,
        reward: float,
        next_state: int,
        terminated: bool,
        next_action: int | None = None,
    ) -> None:
        if terminated:
            target = reward
        else:
            q_next = self.q[next_state]
            expected = float(epsilon_greedy_probabilities(q_next, self.epsilon, self.allowed_at(next_state)) @ q_next)
            target = reward + self.params.gamma * expected
        self.q[state, action] += self.params.learning_rate * (target - self.q[state, action])
