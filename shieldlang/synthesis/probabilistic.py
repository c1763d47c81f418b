"""Probabilistic shields: `never enter L with probability above p` (docs/design.md).

`Pmin(s)` is the smallest probability, over all policies that use only *allowed* actions, of
ever reaching a bad state from `s`. It is found in three steps, each linear or close to it:

1. the states with `Pmin = 0`, exactly, by the graph algorithm of the qualitative shield
   (`graph.winning_region`): the greatest set of states outside `bad` in which every
   non-terminal state has an allowed action all of whose positive-probability successors stay
   in the set (a backward worklist over predecessors, one numpy step per frontier);
2. the states with `Pmin = 1`, exactly: those that cannot reach the first set at all along
   allowed actions without passing through `bad` (`graph.backward_reachable` from it);
3. value iteration for the rest, on those states only (modified policy iteration: between
   full sweeps, a few cheap sweeps along the current greedy policy, then a jump to where they
   are heading), until a *proven* bound on the error is at most 1e-10: every reported `Pmin`
   is within 1e-10 of the true value (up to floating-point rounding). A small change per
   sweep is no such bound (mass that drains slowly leaves values low by far more than the
   change); the bound comes from a weight vector, see `_bounded_iteration`.

`risk[s, a] = sum_s' P(s' | s, a) Pmin(s')` is the probability of reaching `bad` after taking
`a` and then playing as safely as the allowed actions permit. An allowed action is safe when its
risk is at most `p` (plus 1e-12); where none is, the least risky allowed actions are safe and
the state is not winning.

Conventions (docs/gym-worlds.md explains them):

- A terminal state outside `bad` has `Pmin = 0`, is winning, and keeps all its allowed
  actions: the episode is over, there is nothing left to bound.
- A non-terminal state with no allowed action has `Pmin = 1`: no policy obeys the other rules
  there, so nothing can be guaranteed (the minimum over an empty set of policies). This keeps
  threshold 0 exactly the qualitative shield: with `allowed = not F`, `winning` is the
  qualitative winning region and `safe` its full shield on every winning state.
- At threshold 0 "safe" means risk exactly 0 (all successors in the first set), never a
  rounding of a small positive risk.
- The bound is per decision: every safe action, followed by the best continuation, reaches
  `bad` with probability at most `p`. It is not a bound on a whole episode of arbitrary safe
  choices, which may each spend up to `p`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from shieldlang.worlds.graph import backward_reachable, gather, row_any, slots_any, winning_region
from shieldlang.worlds.model import WorldModel

#: Slack on the threshold, and on "as risky as the least risky action".
TOLERANCE = 1e-12

#: Value iteration stops when its proven error bound is at most this.
CONVERGENCE = 1e-10

#: Rounding in one Bellman sweep of values in [0, 1] (a few ulps), added to each residual so
#: that the bound covers it too.
ROUNDING = 8 * float(np.finfo(np.float64).eps)

#: Full sweeps without a smaller residual after which the bound has met the rounding floor
#: (a chain that drains very slowly: the result then says it did not converge, and its bound).
STALLED_SWEEPS = 100

#: Value iteration gives up after this many full sweeps (the result says it did not converge).
MAX_ITERATIONS = 1_000_000

#: Sweeps along the current greedy policy between two full sweeps (modified policy iteration):
#: a quarter of the work of a full sweep each with four actions. 32 is near the best on the
#: benchmark MDPs, with `_extrapolated`'s jump after them (0.16 s uniform, 0.42 s on the ring,
#: against 0.17 s and 0.70 s with 24, 0.18 s and 0.46 s with 48).
EVALUATION_SWEEPS = 32

#: Largest rate of decay `_extrapolated` trusts (it then jumps at most 1e4 steps ahead).
EXTRAPOLATION_RATE = 1.0 - 1e-4


@dataclass(frozen=True, eq=False)
class ProbabilisticResult:
    """The shield of one probabilistic rule.

    safe       bool    [S, A]  allowed and within the bound (or least risky where none is)
    winning    bool    [S]     outside `bad`, and some allowed action meets the bound (or terminal)
    pmin       float64 [S]     smallest probability of ever reaching `bad`
    risk       float64 [S, A]  sum_s' P(s'|s,a) pmin(s')
    zero       bool    [S]     pmin is exactly 0 (the graph algorithm)
    one        bool    [S]     pmin is exactly 1 (`bad`, and states that cannot avoid it)
    iterations int             full value-iteration sweeps used
    converged  bool            the proven error bound is at most CONVERGENCE
    error      float           proven bound on |pmin - Pmin| (0 where the graph decides all)
    """

    safe: np.ndarray
    winning: np.ndarray
    pmin: np.ndarray
    risk: np.ndarray
    zero: np.ndarray
    one: np.ndarray
    iterations: int = 0
    converged: bool = True
    error: float = 0.0


def _check_inputs(world: WorldModel, bad: np.ndarray, allowed: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    n_states, n_actions = world.n_states, world.n_actions
    bad = np.asarray(bad, dtype=bool)
    if bad.shape != (n_states,):
        raise ValueError(f"bad must have shape ({n_states},), not {bad.shape}")
    if allowed is None:
        allowed = np.ones((n_states, n_actions), dtype=bool)
    allowed = np.asarray(allowed, dtype=bool)
    if allowed.shape != (n_states, n_actions):
        raise ValueError(f"allowed must have shape ({n_states}, {n_actions}), not {allowed.shape}")
    return bad, allowed


def zero_set(world: WorldModel, bad: np.ndarray, allowed: np.ndarray | None = None) -> np.ndarray:
    """States with `Pmin = 0` (bool [S]): the greatest fixed point, by a backward worklist.

    With `allowed = not F` this is exactly the qualitative winning region of docs/design.md,
    and it is computed by the same function (`graph.winning_region`).
    """
    bad, allowed = _check_inputs(world, bad, allowed)
    return _zero_set(world, bad, allowed)


def _zero_set(world: WorldModel, bad: np.ndarray, allowed: np.ndarray) -> np.ndarray:
    terminal = np.asarray(world.terminal, dtype=bool)
    return winning_region(world.next_state, world.possible, terminal, bad, ~allowed)


def _can_reach(world: WorldModel, targets: np.ndarray, blocked: np.ndarray, allowed: np.ndarray) -> np.ndarray:
    """States that reach `targets` with positive probability along allowed actions, never
    moving on from a `blocked` state (bad or terminal).

    Only the slots out of the other states (`free`) can be on such a path, so the search runs
    on a compact graph of those states alone, every target merged into one sink and the slots
    into blocked states dropped: where the targets are most states (the zero set of a world
    with few bad states) it is a graph of the few others, not a pass over every slot."""
    free = np.flatnonzero(~(blocked | targets))
    n_free = free.size
    compact = np.full(world.n_states, -1, dtype=np.int32 if n_free < np.iinfo(np.int32).max else np.int64)
    compact[free] = np.arange(n_free)
    compact[targets] = n_free  # the sink
    next_state = compact[world.next_state[free]]
    step = (world.probability[free] > 0) & allowed[free][:, :, None] & (next_state >= 0)
    np.maximum(next_state, 0, out=next_state)  # a dropped slot: any state will do
    sink_row = np.full((1,) + next_state.shape[1:], n_free, dtype=next_state.dtype)
    sink = np.zeros(n_free + 1, dtype=bool)
    sink[n_free] = True
    reach = backward_reachable(np.concatenate([next_state, sink_row]), np.concatenate([step, np.zeros_like(step[:1])]), sink)
    found = np.array(targets, dtype=bool)
    found[free[reach[:n_free]]] = True
    return found


def min_reach_probability(
    world: WorldModel, bad: np.ndarray, allowed: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, bool]:
    """`(pmin, zero, one, iterations, converged)` for reaching `bad` under allowed actions."""
    bad, allowed = _check_inputs(world, bad, allowed)
    return _min_reach(world, bad, allowed)


def _min_reach(world: WorldModel, bad: np.ndarray, allowed: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, bool]:
    pmin, zero, one, iterations, error = _min_reach_bounded(world, bad, allowed)
    return pmin, zero, one, iterations, error <= CONVERGENCE


def _min_reach_bounded(world: WorldModel, bad: np.ndarray, allowed: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, float]:
    """`(pmin, zero, one, full sweeps, proven error bound)`."""
    zero = _zero_set(world, bad, allowed)
    one = ~_can_reach(world, zero, bad | np.asarray(world.terminal, dtype=bool), allowed)
    pmin = np.where(one, 1.0, 0.0)
    undetermined = np.flatnonzero(~zero & ~one)
    if undetermined.size == 0:
        return pmin, zero, one, 0, 0.0
    successors = world.next_state[undetermined].astype(np.intp)  # [n, A, K]
    values, iterations, error = _bounded_iteration(successors, world.probability[undetermined], ~allowed[undetermined], pmin, undetermined)
    pmin[undetermined] = values
    return pmin, zero, one, iterations, error


def _bounded_iteration(
    successors: np.ndarray, weights: np.ndarray, blocked: np.ndarray, fixed: np.ndarray, undetermined: np.ndarray
) -> tuple[np.ndarray, int, float]:
    """`Pmin` on the undetermined states (successors, weights [n, A, K], blocked [n, A]),
    with a proven bound on its error; `fixed` holds the value of every other state.

    The zero and one sets are exact, so the undetermined states hold no end component (one
    that avoided `bad` would lie in the zero set): every policy leaves them almost surely, and
    the Bellman operator `T` (minimum over allowed actions) has the single fixed point `Pmin`.

    Values: modified policy iteration from 1 (a full sweep picks the greedy policy, then
    EVALUATION_SWEEPS cheap sweeps follow it and `_extrapolated` guesses where they lead). The
    bound holds for any vector `x`, however it was found: a weight vector `w >= 1` with
    `c = w - max_a P_a w > 0` (P_a restricted to the undetermined states; `w` is found by
    sweeps of `w <- 1 + max_a P_a w`, the longest expected time to leave, which exists because
    no policy stays for ever). With the residual `r = |T x - x|` and `d = max(r / c)`, a line
    of algebra gives `x - d w <= T(x - d w)` and `T(x + d w) <= x + d w`; iterating `T` from
    either converges to `Pmin`, monotonically, so `x - d w <= Pmin <= x + d w` (sound up to
    floating-point rounding, which ROUNDING adds to `r`). The iteration stops when
    `d max(w) <= CONVERGENCE`, or when the residual stops falling (the rounding floor, which
    `w` amplifies where mass drains very slowly: then `converged` is False and `error` says
    how far off the values may be).
    """
    n = undetermined.size
    rows = np.arange(n)
    # Compact indices: undetermined state i is slot i, any other state s is slot n + 2 + s,
    # or n and n + 1 where its value is 0 or 1 (every state of the zero and one sets), so a
    # sweep reads one contiguous vector (its head the iterate), the part it reads small enough
    # to stay in the cache, and never scatters.
    slot = np.arange(n + 2, n + 2 + fixed.size)
    slot[fixed == 0.0] = n
    slot[fixed == 1.0] = n + 1
    slot[undetermined] = rows
    successors = slot[successors]
    values = np.concatenate([np.ones(n), [0.0, 1.0], fixed])
    inside = np.zeros(values.size)  # the weight vector, 0 outside the undetermined states

    def bellman(into: np.ndarray, vector: np.ndarray) -> np.ndarray:
        into[:n] = vector
        return np.einsum("sak,sak->sa", weights, into[successors])

    x = values[:n].copy()
    weight: np.ndarray | None = None
    slack = np.zeros(n)
    best, error = x, np.inf
    iterations = 0
    smallest, stalled = np.inf, 0
    weighed = 0
    while iterations < MAX_ITERATIONS:
        iterations += 1
        q = bellman(values, x)
        q[blocked] = np.inf
        policy = q.argmin(axis=1)
        swept = q[rows, policy]
        # The residual, plus what rounding may hide in it (values are at most 1).
        residual = np.abs(swept - x) + ROUNDING
        largest = float(residual.max())
        if largest < CONVERGENCE:
            # The weight vector costs full sweeps: grow it only every few sweeps of the values.
            if weight is None or iterations - weighed >= WEIGHT_EVERY:
                weight, slack = _improve_weight(weight, slack, residual, lambda w: _max_sweep(bellman(inside, w), blocked))
                weighed = iterations
            if weight is not None and (slack > 0).all():
                bound = float((residual / slack).max() * weight.max())
                if bound < error:
                    best, error = x, bound
                if error <= CONVERGENCE:
                    break
            if largest < smallest:
                smallest, stalled = largest, 0
            else:
                stalled += 1
                if stalled > STALLED_SWEEPS:  # the rounding floor: the bound cannot shrink further
                    break
        x = older = old = swept
        chosen_successors, chosen_weights = successors[rows, policy].T.copy(), weights[rows, policy].T.copy()
        for _ in range(EVALUATION_SWEEPS):
            values[:n] = x
            older, old = old, x
            x = chosen_weights[0] * values.take(chosen_successors[0])
            for k in range(1, chosen_weights.shape[0]):
                x += chosen_weights[k] * values.take(chosen_successors[k])
        x = _extrapolated(older, old, x)
    return best, iterations, error


def _extrapolated(older: np.ndarray, old: np.ndarray, new: np.ndarray) -> np.ndarray:
    """The limit of the policy sweeps, guessed from their last three iterates.

    Sweeps along one policy shrink the error by its chain's largest eigenvalue `rate` each,
    along that eigenvalue's vector once the others have died out, so the steps shrink by `rate`
    too and the rest of the way is `step * rate / (1 - rate)` (`rate` the least-squares ratio
    of the last two steps). On the benchmark MDPs this removes most of the error at once: 18
    full sweeps become 11, and 102 become 32 where mass drains slowly. The guess needs no
    proof: the bound is worked out for whatever vector the sweeps reach (`_bounded_iteration`),
    and clipping to [0, 1] only moves a value towards its true one."""
    before, after = older - old, old - new
    # Sums of products, not `@`: a BLAS dot product starts threads that keep a core busy.
    square = float((before * before).sum())
    if not square > 0.0:
        return new
    rate = float((after * before).sum()) / square
    if not 0.0 < rate < EXTRAPOLATION_RATE:
        return new
    guess: np.ndarray = np.clip(new - after * (rate / (1.0 - rate)), 0.0, 1.0)
    return guess


def _max_sweep(q: np.ndarray, blocked: np.ndarray) -> np.ndarray:
    q[blocked] = -np.inf
    return q.max(axis=1)


#: Sweeps of the weight vector per attempt at a bound (more only while they help).
WEIGHT_SWEEPS = 8

#: Full value sweeps between two attempts at a better weight vector.
WEIGHT_EVERY = 8


def _improve_weight(
    weight: np.ndarray | None, slack: np.ndarray, residual: np.ndarray, sweep: Callable[[np.ndarray], np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """A few more sweeps of `w <- 1 + max_a P_a w`, kept while the bound factor
    `max(residual / c) max(w)` falls by a tenth or more (or `c` is not yet positive)."""
    if weight is None:
        weight = np.ones(residual.size)
        slack = weight - sweep(weight)
    best = np.inf if not (slack > 0).all() else float((residual / slack).max() * weight.max())
    for _ in range(WEIGHT_SWEEPS):
        grown = 1.0 + (weight - slack)  # 1 + max_a P_a w, from the last sweep
        grown_slack = grown - sweep(grown)
        factor = np.inf if not (grown_slack > 0).all() else float((residual / grown_slack).max() * grown.max())
        if factor > 0.9 * best and best < np.inf:
            break
        weight, slack, best = grown, grown_slack, factor
    return weight, slack


def probabilistic_shield(world: WorldModel, bad: np.ndarray, allowed: np.ndarray, threshold: float) -> ProbabilisticResult:
    """The safe actions of `never enter bad with probability above threshold`.

    `allowed` is what the qualitative rules permit (the compiler passes their shield); only
    those actions are used to compute `Pmin` and only those may be safe. The compiler ANDs
    `safe` into its table and `winning` into its winning region.
    """
    threshold = float(threshold)
    if not 0.0 <= threshold <= 1.0:
        raise ValueError(f"threshold must be a probability in [0, 1], not {threshold}")
    bad, allowed = _check_inputs(world, bad, allowed)
    pmin, zero, one, iterations, error = _min_reach_bounded(world, bad, allowed)

    # The gather block by block (graph.gather), the same einsum: the same risk to the bit.
    risk = np.einsum("sak,sak->sa", world.probability, gather(pmin, world.next_state))
    if threshold == 0.0:
        meets = allowed & ~slots_any(~zero, world.next_state, world.possible)
    else:
        meets = allowed & (risk <= threshold + TOLERANCE)
    has_safe = row_any(meets)
    safe = meets
    # The least risky allowed actions, only in the (few) rows where none meets the bound.
    short = np.flatnonzero(~has_safe)
    if short.size:
        short_risk, short_allowed = risk[short], allowed[short]
        least = np.where(short_allowed, short_risk, np.inf).min(axis=1, keepdims=True)
        safe[short] = short_allowed & (short_risk <= least + TOLERANCE)

    terminal = np.asarray(world.terminal, dtype=bool)
    done = terminal & ~bad
    safe[done] = allowed[done]
    winning = ~bad & (has_safe | terminal)
    return ProbabilisticResult(
        safe=safe,
        winning=winning,
        pmin=pmin,
        risk=risk,
        zero=zero,
        one=one,
        iterations=iterations,
        converged=error <= CONVERGENCE,
        error=error,
    )


def reach_probability(world: WorldModel, bad: np.ndarray, policy: np.ndarray) -> np.ndarray:
    """Probability (float64 [S]) of ever reaching `bad` when following `policy`.

    `policy` is an action per state (int [S]) or a distribution over actions per state
    (float [S, A], rows summing to 1). Terminal states end the episode. Used to measure what
    a shielded agent actually risks (for instance the uniform policy over `safe`).
    """
    n_states, n_actions = world.n_states, world.n_actions
    bad = np.asarray(bad, dtype=bool)
    policy = np.asarray(policy)
    if policy.ndim == 1:
        matrix = np.zeros((n_states, n_actions), dtype=np.float64)
        matrix[np.arange(n_states), policy.astype(np.intp)] = 1.0
    else:
        matrix = policy.astype(np.float64)
    if matrix.shape != (n_states, n_actions):
        raise ValueError(f"policy must have shape ({n_states},) or ({n_states}, {n_actions})")
    terminal = np.asarray(world.terminal, dtype=bool)
    # States that can reach `bad` along the chain, without passing a terminal state.
    reach = _can_reach(world, bad, bad | terminal, matrix > 0)
    value = np.where(bad, 1.0, 0.0)
    live = np.flatnonzero(reach & ~bad & ~terminal)
    if live.size == 0:
        return value
    # One action per state: the policy's mixture of the slots of every action.
    weights = (matrix[live][:, :, None] * world.probability[live]).reshape(live.size, 1, -1)
    successors = world.next_state[live].astype(np.intp).reshape(live.size, 1, -1)
    value[live], _, _ = _bounded_iteration(successors, weights, np.zeros((live.size, 1), dtype=bool), value, live)
    return value
