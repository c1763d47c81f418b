"""What every tabular agent offers, and the pieces all of them share.

An agent is anything with these three methods (`TabularAgent`); the shield and the training
loop need nothing else. Optional extras the loop uses when present:

    greedy(state) -> int      the greedy action (default: argmax of q_values, ties at random)
    end_episode() -> None     called after every episode (the agents decay epsilon there)
    on_policy: bool           True for SARSA: the loop then picks the next action before the
                              update and passes it as `next_action`
    use_shield(shield)        called once when training starts under a shield (the four agents
                              read `shield.safe` there, see "Learning under a shield")

Learning under a shield (`TabularParams.learning`). An action the shield never executes is
never learned about, so its Q-value stays at `initial_q`. With `learning="paper"` (the paper's
mechanism) the agent ignores that: its greedy choice and its bootstrap target range over every
action, the untouched value of an unsafe action can stay greedy for ever (the shield then
replaces it at random, also after exploration) and inflates `max Q(s', .)` next to walls. With
`learning="safe"` (the default) the greedy choice, the bootstrap target and Expected SARSA's
expectation range over the state's safe actions, which the shield gives through its public
`safe` table: the agent learns the values of the moves it can actually make. Exploration still
proposes any action (the shield replaces unsafe ones, and explains them), and the shield's
decisions do not change. Without a shield both modes are the same plain learner.

Speed. A step of these agents is a few reads and one write of Python floats: each Q-table is
a numpy array (`agent.q`, what users read and write) and a flat `memoryview` of the same memory
(`Q(s, a)` is `flat[s * A + a]`), which reads a scalar without numpy's per-call overhead; and
the agent's random numbers come from `UniformStream`, which draws them from the agent's numpy
generator a block at a time and hands them out one by one: the same numbers, in the same order,
as one `rng.random()` call per draw. Together they halve the cost of a step (benchmarks/README.md).

How: `use_shield` sets the Q-value of every unsafe pair to `UNSAFE_Q`, a floor no learned value
comes near, the way masked logits are set to minus infinity. Those pairs are never executed, so
never updated, and every `max` and `argmax` then skips them at no cost per step (the hot path
is the plain learner's). Finite rather than -inf, so that `unsafe_penalty` updates stay numbers.
"""

from __future__ import annotations

import copy
import itertools
import math
import struct
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, fields
from typing import Any, Protocol, runtime_checkable

import numpy as np

from agents.schedules import Schedule, make_schedule


@runtime_checkable
class TabularAgent(Protocol):
    """A learner over integer states and actions with a Q-value per pair."""

    def q_values(self, state: int) -> np.ndarray:
        """Q(state, a) for every action a (a view or a fresh array; do not modify it)."""
        ...

    def act(self, state: int) -> int:
        """The action the agent proposes in `state` (exploring as it sees fit)."""
        ...

    def update(
        self,
        state: int,
        action: int,
        reward: float,
        next_state: int,
        terminated: bool,
        next_action: int | None = None,
    ) -> None:
        """Learn from one transition; `action` is the action that was executed."""
        ...


@dataclass
class TabularParams:
    """Hyper-parameters shared by the tabular agents (defaults suit the paper's 5 by 6 grid)."""

    learning_rate: float = 0.2
    """alpha: how far one update moves Q(s, a) towards its target"""
    gamma: float = 0.95
    """discount of future rewards"""
    epsilon_start: float = 1.0
    """exploration rate in the first episode"""
    epsilon_end: float = 0.05
    """exploration rate once the decay is over"""
    epsilon_decay_episodes: int = 100
    """episodes over which epsilon falls from epsilon_start to epsilon_end"""
    epsilon_schedule: str = "linear"
    """shape of that fall: linear, exponential or constant (epsilon_start throughout)"""
    initial_q: float = 0.0
    """the value every Q(s, a) starts from"""
    learning: str = "safe"
    """under a shield: `safe` (greedy choice and targets over the safe actions) or `paper`
    (over every action, as in the paper); see the module docstring"""

    def schedule(self) -> Schedule:
        return make_schedule(self.epsilon_schedule, self.epsilon_start, self.epsilon_end, self.epsilon_decay_episodes)

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    def check(self) -> None:
        """Refuse values no run could want, with the field named: wrong types (`gamma=None`,
        `learning_rate="fast"`), non-finite numbers, values out of range."""
        from shieldlang.errors import DataError

        for name in _REAL_FIELDS:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise DataError(f"{name} must be a number, got {value!r}", hint=_HINTS[name])
            if not math.isfinite(float(value)):
                raise DataError(f"{name} must be a finite number, got {value!r}", hint=_HINTS[name])
        decay = self.epsilon_decay_episodes
        if isinstance(decay, bool) or not isinstance(decay, (int, np.integer)):
            raise DataError(
                f"epsilon_decay_episodes must be a whole number of episodes, got {decay!r}", hint=_HINTS["epsilon_decay_episodes"]
            )
        if not 0.0 < self.learning_rate <= 1.0:
            raise DataError(f"learning_rate must be in (0, 1], got {self.learning_rate}", hint=_HINTS["learning_rate"])
        if not 0.0 <= self.gamma <= 1.0:
            raise DataError(f"gamma must be in [0, 1], got {self.gamma}", hint=_HINTS["gamma"])
        for name in ("epsilon_start", "epsilon_end"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise DataError(f"{name} must be in [0, 1], got {value}", hint=_HINTS[name])
        if decay < 0:
            raise DataError(f"epsilon_decay_episodes must be >= 0, got {decay}", hint=_HINTS["epsilon_decay_episodes"])
        if self.epsilon_schedule not in SCHEDULES:
            raise DataError(f"unknown epsilon_schedule {self.epsilon_schedule!r}", hint=_HINTS["epsilon_schedule"])
        if self.learning not in LEARNING_MODES:
            raise DataError(f"unknown learning {self.learning!r}", hint=_HINTS["learning"])


#: The values of `TabularParams.epsilon_schedule` and `TabularParams.learning`.
SCHEDULES: tuple[str, ...] = ("linear", "exponential", "constant")
LEARNING_MODES: tuple[str, ...] = ("safe", "paper")

_REAL_FIELDS: tuple[str, ...] = ("learning_rate", "gamma", "epsilon_start", "epsilon_end", "initial_q")
_HINTS: dict[str, str] = {
    "learning_rate": "a number in (0, 1], e.g. learning_rate=0.2",
    "gamma": "a number in [0, 1], e.g. gamma=0.95",
    "epsilon_start": "a number in [0, 1], e.g. epsilon_start=1.0",
    "epsilon_end": "a number in [0, 1], e.g. epsilon_end=0.05",
    "initial_q": "a finite number, e.g. initial_q=0",
    "epsilon_decay_episodes": "a whole number of episodes >= 0, e.g. epsilon_decay_episodes=100",
    "epsilon_schedule": "linear, exponential or constant",
    "learning": "safe (greedy choice and targets over the safe actions) or paper (over every action, as in the paper)",
}


def check_parameter(name: str, value: Any) -> None:
    """Refuse one `TabularParams` field's value as `check` would (what `--param` checks
    while the command line is read)."""
    TabularParams(**{name: value}).check()


def _not_finite(q: Any) -> Exception:
    from shieldlang.errors import DataError

    return DataError(
        f"the Q-values are not finite numbers ({q!r})",
        hint="a reward, initial_q or unsafe penalty is infinite or not a number; rewards must be finite",
    )


#: The Q-value `learning="safe"` gives unsafe pairs: far below any learned value, finite.
UNSAFE_Q = -1e300


class UniformStream:
    """Uniform draws in [0, 1) from `rng`, a block at a time: `stream.random()` returns the
    numbers successive `rng.random()` calls would, about three times as fast (one numpy call
    per `BLOCK` draws, and `random` is a C iterator's `__next__`, no Python frame per draw).
    It has `random()` only, so it can stand wherever a generator's `random()` is all that is
    used. The generator runs ahead by up to a block: draw from the stream, not from the
    generator, once a stream is made."""

    BLOCK = 1024

    def __init__(self, rng: np.random.Generator, pending: Sequence[float] = ()) -> None:
        self.rng = rng
        self._current: Iterator[float] = iter(list(pending))  # the block being drawn from
        self.random: Callable[[], float] = itertools.chain.from_iterable(self._blocks()).__next__

    def _blocks(self) -> Iterator[Iterator[float]]:
        """The pending draws, then block after block: each kept in `_current`, so that a copy
        knows where the stream stands (pickling itertools objects is gone in Python 3.14)."""
        yield self._current
        while True:
            self._current = iter(_block(self.rng, self.BLOCK))
            yield self._current

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickled and copied as the generator plus the draws left in the current block (a
        copy of a list iterator does not move the original)."""
        return (UniformStream, (self.rng, list(copy.copy(self._current))))


def _block(rng: np.random.Generator, size: int) -> list[float]:
    return rng.random(size).tolist()  # type: ignore[no-any-return]


def flat_view(table: np.ndarray) -> memoryview[float]:
    """A flat float64 `memoryview` of a C-contiguous `[S, A]` table, sharing its memory."""
    return table.data.cast("B").cast("d")


def row_reader(n_actions: int) -> Callable[[memoryview[float], int], tuple[float, ...]]:
    """`read(flat, state * 8 * n_actions)`: Q(state, .) from a flat view as a tuple of floats,
    in one C call (`struct.unpack_from`; slicing the view and `tolist()` makes an object more)."""
    return struct.Struct(f"{n_actions}d").unpack_from


def contiguous_table(table: Any) -> np.ndarray:
    """`table` as the C-contiguous float64 array a flat view needs (itself when it is one)."""
    array = np.asarray(table, dtype=np.float64)
    return array if array.flags.c_contiguous and array.ndim == 2 else np.ascontiguousarray(array, dtype=np.float64)


def greedy_index(values: Sequence[Any], draw: Any) -> int:
    """argmax of the plain list or tuple `values`, ties broken by `draw.random()`; the hot
    path of `greedy_action`."""
    best = max(values)
    if best != best:  # NaN
        raise _not_finite(values)
    if values.count(best) == 1:
        return values.index(best)
    ties = [a for a, value in enumerate(values) if value == best]
    if not ties:
        raise _not_finite(values)
    return ties[int(draw.random() * len(ties))]


def greedy_action(q: Any, rng: np.random.Generator | UniformStream) -> int:
    """argmax of `q`, ties broken at random (a fresh Q-table would otherwise always pick 0).
    A DataError, not an IndexError, for NaN values.

    Plain Python over the few values of one state: for a handful of actions that is several
    times faster than numpy's per-call overhead.
    """
    values = q.tolist() if isinstance(q, np.ndarray) else list(q)
    return greedy_index(values, rng)


def epsilon_greedy(q: np.ndarray, epsilon: float, rng: np.random.Generator | UniformStream) -> int:
    """A uniformly random action (any action: a shield replaces unsafe ones) with probability
    epsilon, else the greedy one."""
    if rng.random() < epsilon:
        return int(rng.random() * q.shape[0])
    return greedy_action(q, rng)


def epsilon_greedy_probabilities(q: np.ndarray, epsilon: float, allowed: Sequence[int] | None = None) -> np.ndarray:
    """pi(a | s) of `epsilon_greedy` for one state: ties share the greedy mass. With `allowed`,
    the policy as a shield executes it: unsafe proposals become uniformly random safe actions,
    so all of it falls on the allowed actions."""
    n = q.shape[0]
    if allowed is None:
        best = q == q.max()
        return np.full(n, epsilon / n) + best * ((1.0 - epsilon) / best.sum())
    index = np.asarray(allowed, dtype=np.int64)
    inside = q[index]
    best = inside == inside.max()
    pi = np.zeros(n)
    pi[index] = epsilon / index.size + best * ((1.0 - epsilon) / best.sum())
    return pi


def check_sizes(n_states: Any, n_actions: Any) -> tuple[int, int]:
    from shieldlang.errors import DataError

    for value, what in ((n_states, "n_states"), (n_actions, "n_actions")):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise DataError(f"{what} must be a positive integer, got {value!r}")
    return int(n_states), int(n_actions)


class EpsilonGreedyAgent:
    """What the four algorithms share: a seeded generator, a Q-table, a decaying epsilon and
    epsilon-greedy acting. Each algorithm adds only its `update` (Double Q-learning its two
    tables). Read a subclass top to bottom; this is the rest of it."""

    name = "tabular"
    on_policy = False

    def __init__(
        self,
        n_states: int,
        n_actions: int,
        *,
        seed: int | None = None,
        params: TabularParams | None = None,
    ) -> None:
        self.n_states, self.n_actions = check_sizes(n_states, n_actions)
        self.params = params or TabularParams()
        self.params.check()
        self.rng = np.random.default_rng(seed)
        self.draws = UniformStream(self.rng)
        self._read_row = row_reader(self.n_actions)  # Q(s, .) is _read_row(flat, s * _row_bytes)
        self._row_bytes = 8 * self.n_actions
        self.reset_tables()
        self.schedule = self.params.schedule()
        self.episode = 0
        self.epsilon = self.schedule(0)

    _q: np.ndarray
    _flat: memoryview[float]

    @property
    def q(self) -> np.ndarray:
        """The Q-table `[S, A]` (read and write it freely; a new table may be assigned)."""
        return self._q

    @q.setter
    def q(self, table: np.ndarray) -> None:
        self._q = self.checked_table(table)
        self._flat = flat_view(self._q)

    def checked_table(self, table: Any) -> np.ndarray:
        """`table` as a C-contiguous float64 `[S, A]` array of this agent's size: the flat view
        reads `s * A + a`, so a table of another shape would be read from the wrong cells."""
        array = contiguous_table(table)
        if array.shape != (self.n_states, self.n_actions):
            from shieldlang.errors import DataError

            raise DataError(
                f"a Q-table of shape {array.shape} for an agent of {self.n_states} states and {self.n_actions} actions",
                hint=f"assign an array of shape ({self.n_states}, {self.n_actions})",
            )
        return array

    #: Per state, the actions the greedy choice and the targets range over: None for a state
    #: where that is every action; None as a whole when unrestricted (no shield, or `paper`).
    allowed: list[tuple[int, ...] | None] | None = None
    _masked: np.ndarray | None = None

    def new_table(self) -> np.ndarray:
        return np.full((self.n_states, self.n_actions), self.params.initial_q, dtype=np.float64)

    def reset_tables(self) -> None:
        self.q = self.new_table()

    def tables(self) -> tuple[np.ndarray, ...]:
        """The Q-tables the agent learns in (Double Q-learning has two)."""
        return (self.q,)

    def use_shield(self, shield: Any) -> None:
        """Learn under `shield`: with `learning="safe"`, range the greedy choice and the targets
        over its safe actions (`shield.safe`, the public table), by giving the unsafe pairs the
        value `UNSAFE_Q`; with `paper`, ignore it. A second call (another shield) first gives
        the pairs masked before back their `initial_q`."""
        if self._masked is not None:
            for table in self.tables():
                table[self._masked] = self.params.initial_q
        self.allowed, self._masked = None, None
        if self.params.learning == "paper":
            return
        self.allowed = allowed_actions(shield, self.n_states, self.n_actions)
        if self.allowed is None:
            return
        safe = np.asarray(shield.safe, dtype=bool)
        restricted = np.array([a is not None for a in self.allowed], dtype=bool)
        self._masked = restricted[:, None] & ~safe
        for table in self.tables():
            table[self._masked] = UNSAFE_Q

    def allowed_at(self, state: int) -> tuple[int, ...] | None:
        """The actions of `state` the agent ranges over; None: every action."""
        allowed = self.allowed
        return None if allowed is None else allowed[state]

    def q_values(self, state: int) -> np.ndarray:
        return self.q[state]

    def row(self, state: int) -> list[float]:
        """Q(state, .) as a list of floats, from the flat view (the agents' hot path)."""
        if not 0 <= state < self.n_states:
            raise index_error("state", state, self.n_states)
        return list(self._read_row(self._flat, state * self._row_bytes))

    def _row_values(self, state: int) -> tuple[float, ...]:
        """`row` as a tuple, unchecked: for the shield, which reads it only for a state it has
        checked (`float_rows`)."""
        return self._read_row(self._flat, state * self._row_bytes)

    def _q_pair(self, state: int, first: int, second: int) -> tuple[float, float]:
        """Q(state, first) and Q(state, second), unchecked: two values of `_row_values(state)`
        without reading the row (`float_pairs`)."""
        flat = self._flat
        base = state * self.n_actions
        return flat[base + first], flat[base + second]

    def act(self, state: int) -> int:
        if not 0 <= state < self.n_states:
            raise index_error("state", state, self.n_states)
        random = self.draws.random
        if random() < self.epsilon:
            return int(random() * self.n_actions)
        values = self._read_row(self._flat, state * self._row_bytes)
        best = max(values)
        if values.count(best) == 1 and best == best:  # one greedy action: `greedy_index`'s first case
            return values.index(best)
        return greedy_index(values, self.draws)  # ties, broken at random (or NaN, an error)

    def greedy(self, state: int, rng: np.random.Generator | None = None) -> int:
        """The greedy action; ties broken from `rng` (default: the agent's own draws,
        which an evaluation with a generator of its own leaves alone)."""
        return greedy_index(self.row(state), rng or self.draws)

    def pair_error(self, state: int, action: int, next_state: int) -> Exception:
        """The error for a transition with an index outside the table (the flat view would
        read a neighbouring row): the updates test `0 <= index < size` inline, then call this."""
        for what, value, size in (
            ("state", state, self.n_states),
            ("action", action, self.n_actions),
            ("state", next_state, self.n_states),
        ):
            if not 0 <= value < size:
                return index_error(what, value, size)
        return index_error("state", state, self.n_states)

    def learn_towards(self, state: int, action: int, target: float) -> None:
        """Q(state, action) += learning_rate * (target - Q(state, action)), in the flat view."""
        if not 0 <= action < self.n_actions:
            raise index_error("action", action, self.n_actions)
        if not 0 <= state < self.n_states:
            raise index_error("state", state, self.n_states)
        flat = self._flat
        index = state * self.n_actions + action
        flat[index] += self.params.learning_rate * (target - flat[index])

    def update(
        self,
        state: int,
        action: int,
        reward: float,
        next_state: int,
        terminated: bool,
        next_action: int | None = None,
    ) -> None:
        """Learn from one transition: each algorithm's own rule (its file)."""
        raise NotImplementedError

    def end_episode(self) -> None:
        self.episode += 1
        self.epsilon = self.schedule(self.episode)

    #: What `__getstate__` leaves out: views and readers of the tables, rebuilt on unpickling.
    _DERIVED = ("_flat", "_flat_a", "_flat_b", "_read_row")

    def __getstate__(self) -> dict[str, Any]:
        """Pickled (and deep-copied) without the flat views, which cannot be: the tables
        travel, and `__setstate__` views them again."""
        return {name: value for name, value in self.__dict__.items() if name not in self._DERIVED}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._read_row = row_reader(self.n_actions)
        for table, view in (("_q", "_flat"), ("_qa", "_flat_a"), ("_qb", "_flat_b")):
            if table in state:
                setattr(self, view, flat_view(state[table]))


def float_rows(agent: Any) -> Any:
    """The agent's `row` (Q-values of a state as plain floats), when it gives the same
    values as its `q_values`: one of this package's agents, or a subclass that overrides
    `q_values` only together with `row`. None otherwise (then `q_values` is what counts).
    The unchecked tuple form `_row_values` where `row` is not overridden after it."""
    if not isinstance(agent, EpsilonGreedyAgent):
        return None
    if not issubclass(_owner(agent, "row"), _owner(agent, "q_values")):
        return None
    return agent._row_values if issubclass(_owner(agent, "_row_values"), _owner(agent, "row")) else agent.row


def float_pairs(agent: Any) -> Callable[[int, int, int], tuple[float, float]] | None:
    """`agent._q_pair`, two of the values `float_rows` gives (`_q_pair(state, a, b)` is
    Q(state, a), Q(state, b), unchecked) without the whole row: what the training loop compares
    a preferred action with the proposal by (for Double Q-learning, whose row is a mean per
    action, a third of the cost). None unless `float_rows` is the unchecked `_row_values` and a
    subclass overrides `_row_values` only together with `_q_pair`."""
    if float_rows(agent) is None or not issubclass(_owner(agent, "_row_values"), _owner(agent, "row")):
        return None
    if not issubclass(_owner(agent, "_q_pair"), _owner(agent, "_row_values")):
        return None
    return agent._q_pair  # type: ignore[no-any-return]


def _owner(agent: Any, name: str) -> type:
    """The class of `agent`'s that defines `name` last (first in the method resolution order)."""
    return next(c for c in type(agent).__mro__ if name in vars(c))


def index_error(what: str, value: Any, size: int) -> Exception:
    from shieldlang.errors import DataError

    return DataError(f"{what} {value!r} is out of range: this agent has {size} {what}s (0 to {size - 1})")


def allowed_actions(shield: Any, n_states: int, n_actions: int) -> list[tuple[int, ...] | None] | None:
    """Per state, the shield's safe actions (None where every action is safe, or none is: the
    shield then lets any proposal through); None when that holds in every state, or `shield`
    has no `safe` table."""
    from shieldlang.errors import DataError

    table = getattr(shield, "safe", None)
    if table is None:
        return None
    safe = np.asarray(table, dtype=bool)
    if safe.shape != (n_states, n_actions):
        raise DataError(
            f"the shield is for {safe.shape[0]} states and {safe.shape[1] if safe.ndim == 2 else '?'} actions, "
            f"the agent for {n_states} and {n_actions}",
            hint="compile the shield from the spec of the world the agent learns in",
        )
    counts = safe.sum(axis=1)
    allowed: list[tuple[int, ...] | None] = [None] * n_states
    restricted = np.flatnonzero((counts > 0) & (counts < n_actions)).tolist()
    if not restricted:
        return None
    for state in restricted:
        allowed[state] = tuple(np.flatnonzero(safe[state]).tolist())
    return allowed
