"""Why and why not: a structured answer for any state-action pair (docs/explanations.md).

`Shield.why(state, action, q_values=None)` returns a frozen `Why`:

    verdict   "unsafe" | "blocked" | "preferred" | "safe"
    rule      the safety rule the witness ends in ("unsafe", "blocked"; -2 when the tables
              cannot name one), the preference rule that chose the action ("preferred"), -1
    rule_text its canonical text, or None
    text      one sentence a person can check
    path      states, starting with `state`; for unsafe pairs the witness, else `(state,)`
    actions   one fewer than `path`: the witness's moves, the first being `action`

The witness is read from the compiled tables, never searched for: the first move goes to
`violation_state` (the successor the world picks: a bad one, or for a move that only leaves
the winning region the one with the lowest `forced_in`), then each state's `witness_action`
and `witness_next` (the robot's move that survives longest and the world's reply) until the
violation, so `len(actions)` is 1 or `1 + forced_in[path[1]]`. The tables are turned into
plain lists on the first call; every call after that is a few list lookups.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from shieldlang.tables.compiled import LEAVES_WINNING, CompiledTables

if TYPE_CHECKING:
    from shieldlang.runtime.explain import Explainer

#: `Why.verdict` values.
VERDICTS: tuple[str, ...] = ("unsafe", "blocked", "preferred", "safe")


@dataclass(frozen=True, slots=True)
class Why:
    """The shield's answer to "why (not) `action` in `state`?" (module docstring)."""

    state: int
    action: int
    verdict: str
    rule: int
    rule_text: str | None
    text: str
    path: tuple[int, ...]
    actions: tuple[int, ...]

    def to_dict(self, action_names: tuple[str, ...] | None = None) -> dict[str, Any]:
        """A JSON-able record; actions by name when `action_names` are given."""

        def name(a: int) -> Any:
            return action_names[a] if action_names is not None else a

        return {
            "state": self.state,
            "action": name(self.action),
            "verdict": self.verdict,
            "rule": self.rule,
            "rule_text": self.rule_text,
            "text": self.text,
            "path": list(self.path),
            "actions": [name(a) for a in self.actions],
        }


class WhyExplainer:
    """Answers `why` from one set of tables (built lazily by the shield on its first `why`)."""

    def __init__(self, tables: CompiledTables, explainer: Explainer, preferred: np.ndarray) -> None:
        self._explainer = explainer
        self._safe: list[list[bool]] = np.asarray(tables.safe, dtype=bool).tolist()
        self._preferred: list[int] = np.asarray(preferred, dtype=np.int64).tolist()
        self._preference_rule: list[int] = np.asarray(tables.preference_rule, dtype=np.int64).tolist()
        self._violation: list[list[int]] = np.asarray(tables.violation, dtype=np.int64).tolist()
        self._violation_state: list[list[int]] = np.asarray(tables.violation_state, dtype=np.int64).tolist()
        self.has_witnesses = tables.has_witnesses
        if tables.has_witnesses:
            self._forced_in: list[int] = np.asarray(tables.forced_in, dtype=np.int64).tolist()
            self._witness_action: list[int] = np.asarray(tables.witness_action, dtype=np.int64).tolist()
            self._witness_next: list[int] = np.asarray(tables.witness_next, dtype=np.int64).tolist()
        meta = tables.meta
        self._safety_rules = meta.safety_rules
        self._preference_rules = meta.preference_rules
        agents = tables.agents  # a grid with moving agents: its world states are cells x placements
        self._geometry = _Geometry(meta.cells, tables.world_shape if agents is None else agents.shape)

    # ------------------------------------------------------------ the witness

    def witness(self, state: int, action: int) -> tuple[tuple[int, ...], tuple[int, ...], int]:
        """`(path, actions, rule)` of an unsafe pair: the run the world can force into a
        violation of `rule` (-2 when the tables hold no witness past the first move)."""
        first = self._violation_state[state][action]
        rule = self._violation[state][action]
        nxt = first if first >= 0 else state
        path = [state, nxt]
        actions = [action]
        if rule != LEAVES_WINNING or not self.has_witnesses or self._explainer.unoffered(state, action):
            return tuple(path), tuple(actions), rule
        forced_in, moves, replies = self._forced_in, self._witness_action, self._witness_next
        here = nxt
        # At most forced_in[nxt] moves, whatever the tables hold: edited tables whose levels
        # do not fall by one a move give a short witness (which `check_why` refuses), never
        # an endless walk.
        for _ in range(max(forced_in[here], 0)):
            move = moves[here]
            if move < 0:
                break
            if forced_in[here] == 1:
                rule = self._violation[here][move]
                path.append(replies[here])
                actions.append(move)
                break
            here = replies[here]
            path.append(here)
            actions.append(move)
            if here < 0:
                break
        return tuple(path), tuple(actions), rule

    def consequence(self, state: int, action: int) -> str:
        """The phrase after "would" for an unsafe pair, naming its witness."""
        path, actions, rule = self.witness(state, action)
        return self._consequence(path, actions, rule, self._violation[state][action])

    # ------------------------------------------------------------ the answer

    def why(self, state: int, action: int, q_values: np.ndarray | None) -> Why:
        names = self._explainer
        safe = self._safe[state]
        preferred = self._preferred[state]
        going = names.action_phrase(action)
        if not safe[action]:
            path, actions, rule = self.witness(state, action)
            if names.unoffered(state, action):  # not a move of this state: nothing to witness
                consequence = names.consequence(state, action)
            else:
                consequence = self._consequence(path, actions, rule, self._violation[state][action])
            if action == preferred:
                phrase = names.preference(state, preferred)
                text = f"{going} is preferred ({phrase}) but blocked: it would {consequence}"
                verdict = "blocked"
            else:
                text = f"{going} is unsafe: it would {consequence}"
                verdict = "unsafe"
            if not any(safe):
                text += "; no action is safe here, so the shield lets the agent's choice through"
            return Why(state, action, verdict, rule, self._safety_text(rule), text, path, actions)
        if action == preferred:
            rule = self._preference_rule[state]
            phrase = names.preference(state, preferred)
            text = f"{going} is preferred: {phrase}" + self._geometry.around(names.world_state(state), phrase)
            return Why(state, action, "preferred", rule, self._preference_text(rule), text, (state,), ())
        text = f"{going} is safe"
        if preferred >= 0 and safe[preferred]:
            text += self._lost(state, action, preferred, q_values)
        elif preferred >= 0:
            text += f"; the preferred {names.action_name(preferred)} is blocked"
        return Why(state, action, "safe", -1, None, text, (state,), ())

    def _lost(self, state: int, action: int, preferred: int, q_values: np.ndarray | None) -> str:
        """Why the preference did not (or would) replace a safe `action`."""
        names = self._explainer
        other = names.action_name(preferred)
        mine = names.action_name(action)
        phrase = names.preference(state, preferred)
        if q_values is None:
            return f"; the preferred action is {other} ({phrase}), which the shield picks instead whenever its Q-value is at least {mine}'s"
        q_pref, q_mine = float(q_values[preferred]), float(q_values[action])
        if q_pref >= q_mine:
            return f", but the shield would go {other} instead ({phrase}): its Q-value {q_pref:.4g} is at least {mine}'s {q_mine:.4g}"
        return f" and kept: its Q-value {q_mine:.4g} beats the preferred {other}'s {q_pref:.4g} ({phrase})"

    def _consequence(self, path: tuple[int, ...], actions: tuple[int, ...], rule: int, first_rule: int) -> str:
        """The phrase after "it would": at once, or "lead to X, from where every way on ..."."""
        names = self._explainer
        if first_rule != LEAVES_WINNING:
            return names.consequence_of(first_rule, path[-1])
        if len(actions) < 2:
            return f"lead to {names.state_name(path[1])}, from where " + names.winning_consequence.removeprefix("lead to a place where ")
        steps = len(actions) - 1
        hazard = names.consequence_of(rule, path[-1], place=False)
        moves = [f"{names.action_name(a)} to {names.state_name(s)}" for a, s in zip(actions[1:-1], path[2:-1])]
        end = "at" if path[-1] == path[-2] else "into"
        moves.append(f"{names.action_name(actions[-1])} {end} {names.state_name(path[-1])}")
        plural = "move" if steps == 1 else "moves"
        return (
            f"lead to {names.state_name(path[1])}, from where every way on would, within {steps} {plural}, {hazard} "
            f"(for example: {', then '.join(moves)})"
        )

    def _safety_text(self, rule: int) -> str | None:
        if 0 <= rule < len(self._safety_rules):
            return self._safety_rules[rule]
        return "leaves the winning region" if rule == LEAVES_WINNING else None

    def _preference_text(self, rule: int) -> str | None:
        return self._preference_rules[rule] if 0 <= rule < len(self._preference_rules) else None


class _Geometry:
    """What a preference's phrase refers to on the map: the nearest obstacle it circles, the
    nearest goal it heads for (worlds with `cells` in their meta)."""

    def __init__(self, cells: tuple[str, ...] | None, shape: tuple[int, int] | None) -> None:
        self._shape = shape
        self._places: dict[str, np.ndarray] = {}
        if cells is None or shape is None:
            return
        grid = np.array([list(row) for row in cells])
        for word, letter in (("obstacle", "#"), ("goal", "G")):
            self._places[word] = np.argwhere(grid == letter)

    def around(self, state: int, phrase: str) -> str:
        if self._shape is None:
            return ""
        row, col = divmod(state % (self._shape[0] * self._shape[1]), self._shape[1])
        for word, verb in (("obstacle", "circling the obstacle at"), ("goal", "heading for the goal at")):
            places = self._places.get(word)
            if word in phrase and places is not None and places.size:
                distance = np.abs(places - (row, col)).sum(axis=1)
                r, c = places[int(distance.argmin())]
                return f", {verb} ({int(r)}, {int(c)})"
        return ""
