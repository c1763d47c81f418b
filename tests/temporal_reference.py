"""The rules over time read straight off a trace, with no monitor: the tests' reference.

A trace is a list of positions `(labels, action)`: the labels of `s_t` and the action `a_{t-1}`
that led there (None at position 0). Every function here is the table of the language's
"safety over time" (and its formula definitions) written as plain loops over the positions,
so it shares nothing with `synthesis/monitors.py`.

Brute-force shields over histories (`safe_first_moves`) walk a small deterministic world: a
history is winning when some continuation never breaks a rule, ending in a terminal state or
going on for ever; for a finite world that is decided by a search over (history summary) that
is exact because each rule's violation at a position depends only on the history, and the
search explores histories up to a depth where every rule's memory has repeated (see there).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence

from shieldlang.lang.syntax import (
    Always,
    Formula,
    FormulaBinary,
    FormulaConst,
    FormulaDid,
    FormulaIn,
    FormulaNot,
    FormulaUnary,
    NeverEnterMoreThan,
    NeverEnterVisiting,
    NeverStayFor,
    ReachWithin,
)

Position = tuple[frozenset[str], int | None]
Trace = Sequence[Position]


def holds(formula: Formula, trace: Trace, t: int, action_of: Callable[[object], int]) -> bool:
    """The formula at position t, by its definition (recursion over positions)."""
    if isinstance(formula, FormulaConst):
        return formula.value
    if isinstance(formula, FormulaIn):
        return formula.label in trace[t][0]
    if isinstance(formula, FormulaDid):
        return t > 0 and trace[t][1] == action_of(formula.direction)
    if isinstance(formula, FormulaNot):
        return not holds(formula.operand, trace, t, action_of)
    if isinstance(formula, FormulaBinary):
        left = lambda u: holds(formula.left, trace, u, action_of)  # noqa: E731
        right = lambda u: holds(formula.right, trace, u, action_of)  # noqa: E731
        if formula.op == "and":
            return left(t) and right(t)
        if formula.op == "or":
            return left(t) or right(t)
        if formula.op == "implies":
            return (not left(t)) or right(t)
        if formula.op == "since":
            return any(right(u) and all(left(v) for v in range(u + 1, t + 1)) for u in range(t + 1))
        raise ValueError(formula.op)
    if isinstance(formula, FormulaUnary):
        inner = lambda u: holds(formula.operand, trace, u, action_of)  # noqa: E731
        low = 0 if formula.within is None else max(0, t - formula.within)
        if formula.op == "previously":
            return t > 0 and inner(t - 1)
        if formula.op == "once":
            return any(inner(u) for u in range(low, t + 1))
        if formula.op == "historically":
            return all(inner(u) for u in range(low, t + 1))
        raise ValueError(formula.op)
    raise TypeError(formula)


def _in(label: str, trace: Trace, t: int) -> bool:
    return label in trace[t][0]


def _entry(label: str, trace: Trace, t: int) -> bool:
    return _in(label, trace, t) and (t == 0 or not _in(label, trace, t - 1))


def violated_at(rule: object, trace: Trace, t: int, action_of: Callable[[object], int]) -> bool:
    """The table's condition "violated at position t when ..." (not only the first time)."""
    if isinstance(rule, NeverEnterVisiting):
        if rule.after:
            return _in(rule.label, trace, t) and any(_in(rule.visited, trace, u) for u in range(t))
        return _in(rule.label, trace, t) and not any(_in(rule.visited, trace, u) for u in range(t + 1))
    if isinstance(rule, NeverEnterMoreThan):
        entries = sum(_entry(rule.label, trace, u) for u in range(t + 1))
        return _entry(rule.label, trace, t) and entries == rule.times + 1
    if isinstance(rule, NeverStayFor):
        k = rule.steps
        return t >= k and all(_in(rule.label, trace, u) for u in range(t - k, t + 1))
    if isinstance(rule, ReachWithin):
        u = t - rule.steps
        return u >= 0 and _in(rule.trigger, trace, u) and not any(_in(rule.target, trace, v) for v in range(u, t + 1))
    if isinstance(rule, Always):
        return not holds(rule.formula, trace, t, action_of)
    raise TypeError(rule)


def first_violation(rule: object, trace: Trace, action_of: Callable[[object], int]) -> int | None:
    """The first position where the rule is false (None: not violated on this trace)."""
    for t in range(len(trace)):
        if violated_at(rule, trace, t, action_of):
            return t
    return None


def flags_at(rule: object, trace: Trace, t: int, action_of: Callable[[object], int]) -> bool:
    """What the monitors promise to flag at every position (module docstring of monitors.py):
    the table's condition, except that `more than N times` flags every entry after the N-th."""
    if isinstance(rule, NeverEnterMoreThan):
        entries = sum(_entry(rule.label, trace, u) for u in range(t + 1))
        return _entry(rule.label, trace, t) and entries >= rule.times + 1
    return violated_at(rule, trace, t, action_of)


# ---------------------------------------------------------------- brute-force shields


def _subformulas(formula: Formula) -> list[Formula]:
    out: list[Formula] = [formula]
    if isinstance(formula, (FormulaNot, FormulaUnary)):
        out += _subformulas(formula.operand)
    elif isinstance(formula, FormulaBinary):
        out += _subformulas(formula.left) + _subformulas(formula.right)
    return out


def _window(rule: object) -> int:
    if isinstance(rule, (NeverStayFor, ReachWithin)):
        return rule.steps + 1
    if isinstance(rule, Always):
        return 1 + max((f.within or 0 for f in _subformulas(rule.formula) if isinstance(f, FormulaUnary)), default=0)
    return 1


def history_key(rules: Sequence[object], trace: Trace, action_of: Callable[[object], int]) -> tuple[object, ...]:
    """What of a history decides every rule's future violations, read off the trace by the
    definitions: the labels and actions of the last few positions, which labels were ever
    visited, entry counts (capped past the bound), and every subformula's value over the last
    positions a bounded operator can look back at. Two histories with equal keys have equal
    futures: the brute force below merges them, so its search is finite."""
    t = len(trace) - 1
    key: list[object] = []
    for rule in rules:
        w = _window(rule)
        recent = tuple(trace[max(0, t - w + 1) : t + 1])
        if isinstance(rule, NeverEnterVisiting):
            key.append((any(_in(rule.visited, trace, u) for u in range(t + 1)), recent[-1][0]))
        elif isinstance(rule, NeverEnterMoreThan):
            entries = sum(_entry(rule.label, trace, u) for u in range(t + 1))
            key.append((min(entries, rule.times + 1), _in(rule.label, trace, t)))
        elif isinstance(rule, (NeverStayFor, ReachWithin)):
            labels = (rule.label,) if isinstance(rule, NeverStayFor) else (rule.trigger, rule.target)
            key.append((t >= w - 1, tuple(tuple(lab in p[0] for lab in labels) for p in recent)))
        elif isinstance(rule, Always):
            subs = _subformulas(rule.formula)
            key.append(
                (
                    min(t, w),
                    tuple(tuple(holds(f, trace, u, action_of) for f in subs) for u in range(max(0, t - w + 1), t + 1)),
                )
            )
        else:
            raise TypeError(rule)
        key.append(violated_at(rule, trace, t, action_of))  # the history's own verdict
    return tuple(key)


class ReferenceGame:
    """The safety game over histories of a small deterministic world, solved by brute force.

    Nodes are histories up to `history_key` (each kept as one representative trace); a move
    leads to the extended history, or is a violation when a rule is false at the new position
    (`violated_at`, on the whole trace). `winning` is the greatest fixed point: a node is
    winning when it is terminal, or some move avoids a violation and leads to a winning node.
    """

    def __init__(
        self,
        next_state: Callable[[int, int], int],
        n_actions: int,
        labels_of: Callable[[int], frozenset[str]],
        terminal: Callable[[int], bool],
        starts: Sequence[int],
        rules: Sequence[object],
        action_of: Callable[[object], int],
        limit: int = 20_000,
    ) -> None:
        self.next_state, self.n_actions, self.labels_of = next_state, n_actions, labels_of
        self.terminal, self.rules, self.action_of = terminal, rules, action_of
        self.ids: dict[tuple[object, ...], int] = {}
        self.traces: list[list[Position]] = []
        self.states: list[int] = []
        self.bad: list[bool] = []
        self.moves: list[list[int]] = []
        work: deque[int] = deque()
        for s in starts:
            work.append(self.node([(labels_of(s), None)], s))
        while work:  # breadth first: each node's trace is a shortest history to it
            n = work.popleft()
            if len(self.moves[n]) or self.terminal(self.states[n]):
                continue
            row = []
            for a in range(n_actions):
                nxt = next_state(self.states[n], a)
                before = len(self.traces)
                m = self.node([*self.traces[n], (labels_of(nxt), a)], nxt)
                if len(self.traces) > before:
                    work.append(m)
                row.append(m)
            self.moves[n] = row
            if len(self.traces) > limit:
                raise RuntimeError("reference game too large")
        self.winning = [not b for b in self.bad]
        changed = True
        while changed:
            changed = False
            for n in range(len(self.traces)):
                if not self.winning[n] or self.terminal(self.states[n]):
                    continue
                if not any(self.winning[m] for m in self.moves[n]):
                    self.winning[n] = False
                    changed = True

    def node(self, trace: list[Position], state: int) -> int:
        key = (state, history_key(self.rules, trace, self.action_of))
        found = self.ids.get(key)
        if found is not None:
            return found
        t = len(trace) - 1
        self.ids[key] = len(self.traces)
        self.traces.append(list(trace))
        self.states.append(state)
        self.bad.append(any(violated_at(r, trace, t, self.action_of) for r in self.rules))
        self.moves.append([])
        return len(self.traces) - 1

    def of(self, trace: list[Position], state: int) -> int:
        """The node of a history (the search met every history from every start)."""
        found = self.ids.get((state, history_key(self.rules, trace, self.action_of)))
        assert found is not None, "a history the search did not meet"
        return found

    def safe(self, n: int) -> set[int]:
        """The full shield at node n: moves into winning nodes (where n is winning), else the
        moves that break no rule at once."""
        if not self.moves[n]:
            return set(range(self.n_actions))
        if self.winning[n]:
            return {a for a, m in enumerate(self.moves[n]) if self.winning[m]}
        return {a for a, m in enumerate(self.moves[n]) if not self.bad[m]}
