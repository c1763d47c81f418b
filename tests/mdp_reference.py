"""An independent reference for small MDPs, written with plain loops and no shieldlang code.

It knows nothing of worklists or value iteration: `Pmin` is the minimum, over every memoryless
deterministic policy, of that policy's reachability probability, each found by solving the
policy's linear system with `numpy.linalg.solve`. For minimum reachability such a policy is
optimal in every state at once (a standard result), so the element-wise minimum is `Pmin`.

Conventions, as docs/design.md and shieldlang.synthesis.probabilistic fix them: `bad` states have value 1;
terminal states outside `bad` value 0 (the episode is over); a non-terminal state with no
allowed action value 1 (no policy obeys the rules there).

Also the qualitative shield of docs/design.md (winning region, full shield), by naive iteration.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np


@dataclass
class SmallMDP:
    """Plain lists: succ[s][a] = [(next, prob), ...] (zero-probability entries dropped)."""

    n_states: int
    n_actions: int
    succ: list[list[list[tuple[int, float]]]]
    terminal: list[bool]

    @staticmethod
    def from_arrays(next_state: np.ndarray, probability: np.ndarray, terminal: np.ndarray) -> SmallMDP:
        n_states, n_actions, n_slots = next_state.shape
        succ: list[list[list[tuple[int, float]]]] = []
        for s in range(n_states):
            row = []
            for a in range(n_actions):
                outs = []
                for k in range(n_slots):
                    p = float(probability[s, a, k])
                    if p > 0:
                        outs.append((int(next_state[s, a, k]), p))
                row.append(outs)
            succ.append(row)
        return SmallMDP(n_states, n_actions, succ, [bool(t) for t in terminal])


def allowed_actions(mdp: SmallMDP, allowed: np.ndarray, s: int) -> list[int]:
    return [a for a in range(mdp.n_actions) if allowed[s][a]]


def policy_reach(mdp: SmallMDP, bad: list[bool], choice: dict[int, int]) -> list[float]:
    """Reachability of `bad` when state s plays choice[s]; states absent from `choice` are fixed."""
    n = mdp.n_states
    fixed: dict[int, float] = {}
    for s in range(n):
        if bad[s]:
            fixed[s] = 1.0
        elif mdp.terminal[s]:
            fixed[s] = 0.0
        elif s not in choice:
            fixed[s] = 1.0  # no allowed action: nothing can be guaranteed
    # States of the chain that can reach a state fixed at 1 (plain search, repeated to a fixpoint).
    reaches = {s for s, v in fixed.items() if v == 1.0}
    changed = True
    while changed:
        changed = False
        for s in range(n):
            if s in reaches or s in fixed:
                continue
            if any(t in reaches for t, _ in mdp.succ[s][choice[s]]):
                reaches.add(s)
                changed = True
    free = [s for s in range(n) if s not in fixed and s in reaches]
    value = [0.0] * n
    for s, v in fixed.items():
        value[s] = v
    if free:
        index = {s: i for i, s in enumerate(free)}
        m = np.eye(len(free))
        b = np.zeros(len(free))
        for s in free:
            for t, p in mdp.succ[s][choice[s]]:
                if t in index:
                    m[index[s], index[t]] -= p
                else:
                    b[index[s]] += p * value[t]
        x = np.linalg.solve(m, b)
        for s in free:
            value[s] = float(x[index[s]])
    return value


def pmin_by_enumeration(mdp: SmallMDP, bad: list[bool], allowed: np.ndarray) -> list[float]:
    """Element-wise minimum over all memoryless deterministic policies of allowed actions."""
    choosers = [s for s in range(mdp.n_states) if not bad[s] and not mdp.terminal[s] and allowed_actions(mdp, allowed, s)]
    options = [allowed_actions(mdp, allowed, s) for s in choosers]
    best = [float("inf")] * mdp.n_states
    for combo in itertools.product(*options):
        value = policy_reach(mdp, bad, dict(zip(choosers, combo)))
        best = [min(x, y) for x, y in zip(best, value)]
    return best


def zero_set_naive(mdp: SmallMDP, bad: list[bool], allowed: np.ndarray) -> list[bool]:
    """Greatest set outside `bad` where every non-terminal state has an allowed action that stays."""
    inside = [not b for b in bad]
    changed = True
    while changed:
        changed = False
        for s in range(mdp.n_states):
            if not inside[s] or mdp.terminal[s]:
                continue
            if not any(all(inside[t] for t, _ in mdp.succ[s][a]) for a in allowed_actions(mdp, allowed, s)):
                inside[s] = False
                changed = True
    return inside


def qualitative_shield(mdp: SmallMDP, bad: list[bool], forbidden: np.ndarray) -> tuple[list[bool], list[list[bool]]]:
    """docs/design.md's full shield: the winning region W and safe[s][a].

    In W: safe when not forbidden and every successor is in W. Outside W: the one-step safe
    actions (not forbidden, no successor in `bad`).
    """
    allowed = ~np.asarray(forbidden, dtype=bool)
    winning = zero_set_naive(mdp, bad, allowed)
    safe = []
    for s in range(mdp.n_states):
        row = []
        for a in range(mdp.n_actions):
            if not allowed[s][a]:
                row.append(False)
            elif winning[s]:
                row.append(all(winning[t] for t, _ in mdp.succ[s][a]))
            else:
                row.append(not any(bad[t] for t, _ in mdp.succ[s][a]))
        safe.append(row)
    return winning, safe


def risk_naive(mdp: SmallMDP, pmin: list[float]) -> list[list[float]]:
    return [[sum(p * pmin[t] for t, p in mdp.succ[s][a]) for a in range(mdp.n_actions)] for s in range(mdp.n_states)]


def pmin_value_iteration_naive(mdp: SmallMDP, bad: list[bool], allowed: np.ndarray, tol: float = 1e-13) -> list[float]:
    """`Pmin` for MDPs too big to enumerate: the naive zero set, then Gauss-Seidel plain loops."""
    zero = zero_set_naive(mdp, bad, allowed)
    value = [1.0 if bad[s] else 0.0 for s in range(mdp.n_states)]
    live = []
    for s in range(mdp.n_states):
        if bad[s] or zero[s] or mdp.terminal[s]:
            continue
        if not allowed_actions(mdp, allowed, s):
            value[s] = 1.0
            continue
        live.append(s)
    for s in live:
        value[s] = 1.0  # from above: the zero set is exact, so the iteration has one fixed point
    while True:
        change = 0.0
        for s in live:
            best = min(sum(p * value[t] for t, p in mdp.succ[s][a]) for a in allowed_actions(mdp, allowed, s))
            change = max(change, abs(best - value[s]))
            value[s] = best
        if change < tol:
            return value


def small_mdp_from_gym_table(P: dict, n_states: int, n_actions: int, terminal: list[bool]) -> SmallMDP:
    """A SmallMDP read straight from a toy-text `P` (no shieldlang code in between)."""
    succ = []
    for s in range(n_states):
        row = []
        for a in range(n_actions):
            merged: dict[int, float] = {}
            for prob, nxt, _reward, _done in P[s][a]:
                if prob > 0:
                    merged[int(nxt)] = merged.get(int(nxt), 0.0) + float(prob)
            row.append(sorted(merged.items()))
        succ.append(row)
    return SmallMDP(n_states, n_actions, succ, terminal)
