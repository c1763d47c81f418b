"""Probabilistic shields against an independent reference (tests/mdp_reference.py).

Random MDPs are small enough (S <= 6, A <= 3, K <= 3) for the reference to enumerate every
memoryless deterministic policy and solve each one's linear system.
"""

from __future__ import annotations

import itertools
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldlang.synthesis.probabilistic import (
    CONVERGENCE,
    TOLERANCE,
    min_reach_probability,
    probabilistic_shield,
    reach_probability,
    zero_set,
)
from shieldlang.worlds.graph import SCAN_BUDGET, PredecessorIndex
from shieldlang.worlds.model import WorldModel
from tests.mdp_reference import (
    SmallMDP,
    pmin_by_enumeration,
    policy_reach,
    qualitative_shield,
    risk_naive,
    zero_set_naive,
)
from tests.strategies import mdps


def small(world: WorldModel) -> SmallMDP:
    return SmallMDP.from_arrays(world.next_state, world.probability, world.terminal)


thresholds = st.sampled_from([0.0, 1e-3, 0.05, 0.1, 0.25, 0.5, 0.9, 1.0]) | st.floats(0.0, 1.0)


@settings(max_examples=100, deadline=None)
@given(mdps())
def test_pmin_matches_policy_enumeration(case: tuple[WorldModel, np.ndarray, np.ndarray]) -> None:
    world, bad, allowed = case
    pmin, zero, one, _, converged = min_reach_probability(world, bad, allowed)
    reference = pmin_by_enumeration(small(world), bad.tolist(), allowed)
    assert converged
    np.testing.assert_allclose(pmin, reference, rtol=0, atol=1e-8)
    # The graph algorithms are exact: no tolerance on which states are 0 or 1.
    assert zero.tolist() == [v == 0.0 for v in reference]
    assert zero.tolist() == zero_set_naive(small(world), bad.tolist(), allowed)
    assert one.tolist() == [abs(v - 1.0) < 1e-12 for v in reference]
    assert (pmin[zero] == 0.0).all() and (pmin[one] == 1.0).all()


@settings(max_examples=100, deadline=None)
@given(mdps(), thresholds)
def test_shield_follows_its_definition(case: tuple[WorldModel, np.ndarray, np.ndarray], threshold: float) -> None:
    world, bad, allowed = case
    result = probabilistic_shield(world, bad, allowed, threshold)
    mdp = small(world)
    reference = pmin_by_enumeration(mdp, bad.tolist(), allowed)
    risk = np.array(risk_naive(mdp, reference))
    np.testing.assert_allclose(result.risk, risk, rtol=0, atol=1e-8)
    assert not (result.safe & ~allowed).any(), "only allowed actions may be safe"
    for s in range(world.n_states):
        done = bool(world.terminal[s]) and not bad[s]
        if done:
            assert result.winning[s] and (result.safe[s] == allowed[s]).all()
            continue
        meets = [a for a in range(world.n_actions) if allowed[s, a] and result.risk[s, a] <= threshold + TOLERANCE]
        if threshold == 0.0:
            meets = [a for a in range(world.n_actions) if allowed[s, a] and all(reference[t] == 0.0 for t, _ in mdp.succ[s][a])]
        if meets:
            assert result.safe[s].tolist() == [a in meets for a in range(world.n_actions)]
            assert result.winning[s] == (not bad[s])
        else:
            assert not result.winning[s]
            if allowed[s].any():
                least = result.risk[s][allowed[s]].min()
                assert result.safe[s].tolist() == [
                    bool(allowed[s, a] and result.risk[s, a] <= least + TOLERANCE) for a in range(world.n_actions)
                ]
            else:
                assert not result.safe[s].any()


@settings(max_examples=100, deadline=None)
@given(mdps(), st.floats(0.0, 1.0), st.floats(0.0, 1.0))
def test_safe_set_only_grows_with_the_threshold(case: tuple[WorldModel, np.ndarray, np.ndarray], p: float, q: float) -> None:
    world, bad, allowed = case
    low, high = sorted((p, q))
    a = probabilistic_shield(world, bad, allowed, low)
    b = probabilistic_shield(world, bad, allowed, high)
    assert not (a.safe & ~b.safe).any()
    assert not (a.winning & ~b.winning).any()


@settings(max_examples=100, deadline=None)
@given(mdps())
def test_threshold_zero_is_the_qualitative_shield(case: tuple[WorldModel, np.ndarray, np.ndarray]) -> None:
    world, bad, allowed = case
    forbidden = ~allowed
    winning, safe = qualitative_shield(small(world), bad.tolist(), forbidden)
    result = probabilistic_shield(world, bad, allowed, 0.0)
    assert result.winning.tolist() == winning
    assert result.zero.tolist() == winning
    for s in np.flatnonzero(result.winning & ~world.terminal):
        assert result.safe[s].tolist() == safe[s], f"state {s}"
    # A terminal state keeps its allowed actions: the rule does not restrict what comes after
    # the end of an episode (the qualitative table decides those on its own).
    for s in np.flatnonzero(world.terminal & ~bad):
        assert result.safe[s].tolist() == allowed[s].tolist()
    # As the compiler composes it: the qualitative shield first, the rule's safe set ANDed in.
    # At threshold 0 the rule adds nothing on the winning region.
    composed = probabilistic_shield(world, bad, np.array(safe), 0.0)
    assert composed.winning.tolist() == winning
    for s in np.flatnonzero(composed.winning):
        assert (composed.safe[s] & np.array(safe[s])).tolist() == safe[s]


@settings(max_examples=100, deadline=None)
@given(mdps(), st.data())
def test_reach_probability_of_a_policy(case: tuple[WorldModel, np.ndarray, np.ndarray], data: st.DataObject) -> None:
    world, bad, _ = case
    policy = np.array(data.draw(st.lists(st.integers(0, world.n_actions - 1), min_size=world.n_states, max_size=world.n_states)))
    mdp = small(world)
    choice = {s: int(policy[s]) for s in range(world.n_states) if not bad[s] and not world.terminal[s]}
    np.testing.assert_allclose(reach_probability(world, bad, policy), policy_reach(mdp, bad.tolist(), choice), atol=1e-8)


def test_reference_on_a_hand_computed_chain() -> None:
    """0 --a0--> 1 (p 1/2) or 2 (p 1/2); 1 is bad; 2 is terminal; a1 stays at 0 for ever."""
    nxt = np.array([[[1, 2], [0, 0]], [[1, 1], [1, 1]], [[2, 2], [2, 2]]], dtype=np.int32)
    prob = np.array([[[0.5, 0.5], [1.0, 0.0]], [[1.0, 0.0], [1.0, 0.0]], [[1.0, 0.0], [1.0, 0.0]]])
    world = WorldModel(nxt, prob, np.zeros_like(prob), np.array([False, False, True]), np.array([0]), ("a0", "a1"))
    bad = np.array([False, True, False])
    only_a0 = np.array([[True, False], [True, True], [True, True]])
    mdp = small(world)
    assert pmin_by_enumeration(mdp, bad.tolist(), only_a0) == [0.5, 1.0, 0.0]
    assert pmin_by_enumeration(mdp, bad.tolist(), np.ones((3, 2), bool)) == [0.0, 1.0, 0.0]
    r = probabilistic_shield(world, bad, only_a0, 0.5)
    assert r.pmin.tolist() == [0.5, 1.0, 0.0] and r.winning.tolist() == [True, False, True]
    r = probabilistic_shield(world, bad, only_a0, 0.4)
    assert r.winning.tolist() == [False, False, True] and r.safe[0].tolist() == [True, False]
    # With a1 allowed the robot can wait at 0 for ever: Pmin 0, and a0 (risk 1/2) is unsafe.
    r = probabilistic_shield(world, bad, np.ones((3, 2), bool), 0.4)
    assert r.pmin[0] == 0.0 and r.safe[0].tolist() == [False, True]


def test_no_allowed_action_means_no_guarantee() -> None:
    nxt = np.zeros((2, 1, 1), dtype=np.int32) + np.array([[[1]], [[1]]], dtype=np.int32)
    prob = np.ones((2, 1, 1))
    world = WorldModel(nxt, prob, np.zeros_like(prob), np.array([False, True]), np.array([0]), ("go",))
    r = probabilistic_shield(world, np.array([False, False]), np.array([[False], [True]]), 0.5)
    assert r.pmin.tolist() == [1.0, 0.0]
    assert r.winning.tolist() == [False, True] and not r.safe[0].any()


def test_zero_set_is_linear_on_a_long_chain() -> None:
    """A chain of 200 000 states, each stepping towards a bad end: every state is lost."""
    n = 200_000
    nxt = np.minimum(np.arange(n, dtype=np.int32) + 1, n - 1)[:, None, None]
    prob = np.ones((n, 1, 1))
    world = WorldModel(nxt, prob, np.zeros_like(prob), np.zeros(n, bool), np.array([0]), ("on",))
    bad = np.zeros(n, bool)
    bad[-1] = True
    assert not zero_set(world, bad).any()
    pmin, _, one, iterations, _ = min_reach_probability(world, bad)
    assert one.all() and iterations == 0 and (pmin == 1.0).all()


@pytest.mark.parametrize("threshold", [-0.1, 1.5, float("nan")])
def test_threshold_must_be_a_probability(threshold: float) -> None:
    world = WorldModel(np.zeros((1, 1, 1), np.int32), np.ones((1, 1, 1)), np.zeros((1, 1, 1)), np.array([False]), np.array([0]), ("a",))
    with pytest.raises(ValueError):
        probabilistic_shield(world, np.array([False]), np.array([[True]]), threshold)


def _exact_policy_reach(mdp: SmallMDP, bad: list[bool], choice: dict[int, int]) -> list[Fraction]:
    """Reachability of `bad` under `choice`, in exact rationals: Gaussian elimination over
    `Fraction` on the states that can reach a state of value 1 (the others have value 0)."""
    n = mdp.n_states
    succ = {s: [(t, Fraction(p).limit_denominator(1000)) for t, p in mdp.succ[s][a]] for s, a in choice.items()}
    one = {s for s in range(n) if bad[s] or (not mdp.terminal[s] and s not in choice)}
    reaches, changed = set(one), True
    while changed:
        changed = False
        for s, outs in succ.items():
            if s not in reaches and any(t in reaches for t, _ in outs):
                reaches.add(s)
                changed = True
    free = [s for s in succ if s in reaches and s not in one]
    index = {s: i for i, s in enumerate(free)}
    rows = []
    for s in free:
        row = [Fraction(0)] * (len(free) + 1)
        row[index[s]] += 1
        for t, p in succ[s]:
            if t in index:
                row[index[t]] -= p
            elif t in one:
                row[-1] += p
        rows.append(row)
    for col in range(len(free)):  # Gauss-Jordan; the system is non-singular (every free state drains)
        pivot = next(r for r in range(col, len(free)) if rows[r][col] != 0)
        rows[col], rows[pivot] = rows[pivot], rows[col]
        rows[col] = [v / rows[col][col] for v in rows[col]]
        for r in range(len(free)):
            if r != col and rows[r][col] != 0:
                factor = rows[r][col]
                rows[r] = [v - factor * w for v, w in zip(rows[r], rows[col])]
    value = [Fraction(1) if s in one else Fraction(0) for s in range(n)]
    for s in free:
        value[s] = rows[index[s]][-1]
    return value


def _exact_pmin(world: WorldModel, bad: np.ndarray, allowed: np.ndarray) -> list[Fraction]:
    """Pmin in exact rationals: the minimum over every memoryless deterministic policy."""
    mdp = small(world)
    choosers = [s for s in range(world.n_states) if not bad[s] and not world.terminal[s] and allowed[s].any()]
    options = [np.flatnonzero(allowed[s]).tolist() for s in choosers]
    best: list[Fraction] | None = None
    for combo in itertools.product(*options):
        value = _exact_policy_reach(mdp, bad.tolist(), dict(zip(choosers, combo)))
        best = value if best is None else [min(x, y) for x, y in zip(best, value)]
    assert best is not None
    return best


#: Floating-point rounding on top of the proven bound (the world's probabilities are floats).
ROUNDING = 1e-13


@settings(max_examples=40, deadline=None)
@given(mdps(max_states=5))
def test_every_pmin_is_within_its_proven_bound_of_the_exact_rational_value(case: tuple[WorldModel, np.ndarray, np.ndarray]) -> None:
    world, bad, allowed = case
    result = probabilistic_shield(world, bad, allowed, 0.1)
    exact = _exact_pmin(world, bad, allowed)
    assert result.converged and result.error <= CONVERGENCE
    for s in range(world.n_states):
        assert abs(Fraction(float(result.pmin[s])) - exact[s]) <= Fraction(result.error + ROUNDING), f"state {s}"


@pytest.mark.parametrize("stay", [0.99, 0.9999])
def test_slow_draining_mass_is_not_stopped_early(stay: float) -> None:
    """One state that stays with probability `stay` and otherwise goes to bad or to a safe
    end, half each: Pmin = 1/2 exactly. A sweep changes its value by ever less long before it
    is near 1/2 (the old stopping rule, "no change of 1e-10", was off by about 1e-10 / (1 -
    stay)); the proven bound holds it to 1e-10."""
    leave = (1 - stay) / 2
    nxt = np.array([[[0, 1, 2]], [[1, 1, 1]], [[2, 2, 2]]], dtype=np.int32)
    prob = np.array([[[stay, leave, leave]], [[1.0, 0, 0]], [[1.0, 0, 0]]])
    world = WorldModel(nxt, prob, np.zeros_like(prob), np.array([False, False, True]), np.array([0]), ("on",))
    bad = np.array([False, True, False])
    result = probabilistic_shield(world, bad, np.ones((3, 1), bool), 0.5)
    assert abs(result.pmin[0] - 0.5) <= CONVERGENCE
    assert result.error <= CONVERGENCE
    chain = reach_probability(world, bad, np.zeros(3, dtype=int))
    assert abs(chain[0] - 0.5) <= CONVERGENCE


@settings(max_examples=200, deadline=None)
@given(mdps(max_states=8), st.data())
def test_predecessor_index_answers_the_same_before_and_after_its_sort(
    case: tuple[WorldModel, np.ndarray, np.ndarray], data: st.DataObject
) -> None:
    """The zero and one sets' searches look predecessors up in an index that scans its slots
    for the first lookups and sorts them only after (`graph.SCAN_BUDGET`): both give the same
    pairs, once per slot into a state asked for and once more per repeat of that state."""
    world, _, _ = case
    n, n_actions, _ = world.next_state.shape
    mask = np.asarray(data.draw(st.lists(st.booleans(), min_size=world.next_state.size, max_size=world.next_state.size))).reshape(
        world.next_state.shape
    )
    states = np.array(data.draw(st.lists(st.integers(0, n - 1), max_size=2 * n)), dtype=np.int64)
    want = sorted(
        s * n_actions + a
        for t in states.tolist()
        for s, a, k in itertools.product(range(n), range(n_actions), range(world.next_state.shape[2]))
        if mask[s, a, k] and world.next_state[s, a, k] == t and s != t
    )
    index = PredecessorIndex.build(world.next_state, mask)
    for _ in range(SCAN_BUDGET + 2):  # the scans (where the index is put off), then the sorted index
        assert sorted(index.pairs_into(states).tolist()) == want
        assert sorted(index.sources_of(states).tolist()) == sorted(pair // n_actions for pair in want)
