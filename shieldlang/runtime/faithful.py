"""Faithfulness: every claim a `Why` makes, checked against the world model itself.

`check_why` knows nothing of how a witness is built (no `witness_action`, no
`violation_state`): it replays the path in the world model, move by move, and asks the rules
directly (`bad_states`, `forbidden_pairs`) whether the last move breaks the rule the answer
names. Verdicts are checked against tables compiled from the spec (`verify` passes a fresh
compile, so tampered tables are caught too). docs/explanations.md, "Checked for faithfulness".

Over a product (a spec with rules over time; `world` is then the product world), a rule over
time is broken by entering a product state whose monitor state violates it (the product map's
`violated`): the monitor is the rule's own reading of the trace, not the shield's tables.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from shieldlang.lang.printer import format_safety_rule
from shieldlang.lang.syntax import (
    Always,
    NeverComeWithin,
    NeverEnter,
    NeverEnterMoreThan,
    NeverEnterVisiting,
    NeverStayFor,
    ReachWithin,
    SafetyRule,
)
from shieldlang.runtime.why import Why
from shieldlang.synthesis.safety import bad_states, forbidden_pairs, moving_into
from shieldlang.tables.compiled import CompiledTables
from shieldlang.worlds.model import WorldModel


class Unfaithful(AssertionError):
    """An explanation claims something the world model or the tables do not bear out."""


def _fail(why: Why, world: WorldModel, message: str) -> None:
    raise Unfaithful(f"why({world.state_name(why.state)}, {world.action_names[why.action]}): {message}; it said: {why.text!r}")


def check_why(why: Why, tables: CompiledTables, world: WorldModel, rules: Sequence[SafetyRule]) -> None:
    """Raise `Unfaithful` unless `why` tells the truth about its pair (module docstring)."""
    state, action = why.state, why.action
    safe = np.asarray(tables.safe, dtype=bool)
    preferred = int(tables.preferred[state])
    if len(why.path) != len(why.actions) + 1 or why.path[0] != state:
        _fail(why, world, f"a path of {len(why.path)} states for {len(why.actions)} moves, from {why.path[:1]}")
    if why.verdict in ("unsafe", "blocked"):
        if safe[state, action]:
            _fail(why, world, f"calls a safe move {why.verdict}")
        if (why.verdict == "blocked") != (action == preferred):
            _fail(why, world, f"says {why.verdict}, but the preferred action is {preferred}")
        if world.available is not None and not world.available[state, action]:
            return  # an action the state does not offer (a PRISM model's): no move to replay
        _check_witness(why, tables, world, rules)
    elif why.verdict == "preferred":
        if not safe[state, action] or action != preferred:
            _fail(why, world, "calls preferred a move the tables do not prefer (or that is unsafe)")
        rule = int(tables.preference_rule[state])
        if why.rule != rule:
            _fail(why, world, f"names preference rule {why.rule}, the tables chose by rule {rule}")
        texts = tables.meta.preference_rules
        if 0 <= rule < len(texts) and why.rule_text != texts[rule]:
            _fail(why, world, f"names the rule {why.rule_text!r}, not {texts[rule]!r}")
    elif why.verdict == "safe":
        if not safe[state, action] or action == preferred:
            _fail(why, world, "calls plainly safe a move that is unsafe or preferred")
    else:
        _fail(why, world, f"has no verdict of the four ({why.verdict!r})")


def _check_witness(why: Why, tables: CompiledTables, world: WorldModel, rules: Sequence[SafetyRule]) -> None:
    """The path follows possible moves, avoids every rule until its last move, and that move
    breaks the named rule; its length is 1 or 1 + forced_in of the second state."""
    if not why.actions or why.actions[0] != why.action:
        _fail(why, world, "the witness does not start with the move asked about")
    if not 0 <= why.rule < len(rules):
        if tables.has_witnesses and not _risk_only(tables, why):
            _fail(why, world, f"the witness names no safety rule (rule {why.rule})")
        return
    possible = world.probability > 0
    bad = np.zeros(world.n_states, dtype=bool)
    forbidden = np.zeros((world.n_states, world.n_actions), dtype=bool)
    over_time = _over_time(tables, world)
    if over_time is not None:
        bad |= over_time >= 0
    for rule in rules:
        if isinstance(rule, _TEMPORAL):
            continue
        if isinstance(rule, NeverComeWithin) or (isinstance(rule, NeverEnter) and rule.probability is None):
            bad |= bad_states(world, rule)
            into = moving_into(world, rule)  # a moving agent: moving into its cell counts too
            if into is not None:
                forbidden |= into.any(axis=2)
        elif not isinstance(rule, NeverEnter):
            forbidden |= forbidden_pairs(world, rule)
    last = len(why.actions) - 1
    for i, (here, move) in enumerate(zip(why.path, why.actions)):
        there = why.path[i + 1]
        successors = world.next_state[here, move][possible[here, move]]
        if i < last:
            if there not in successors:
                _fail(why, world, f"move {i + 1} goes to {world.state_name(there)}, which {world.action_names[move]} cannot reach")
            if forbidden[here, move] or bad[successors].any():
                _fail(why, world, f"move {i + 1} can already break a rule, before the last")
    here, move, there = why.path[-2], why.actions[-1], why.path[-1]
    rule = rules[why.rule]
    successors = world.next_state[here, move][possible[here, move]]
    if isinstance(rule, NeverEnter) and rule.probability is not None:
        return  # a risk, not a forced event: the tables' violation is checked by `verify`'s runtime property
    if isinstance(rule, _TEMPORAL):
        if over_time is None or there not in successors or int(over_time[there]) != why.rule:
            _fail(why, world, f"the last move does not reach a position where `{format_safety_rule(rule)}` is broken")
    elif isinstance(rule, (NeverEnter, NeverComeWithin)):
        into = moving_into(world, rule)
        moved_into = into is not None and bool(into[here, move][world.next_state[here, move] == there].any())
        if there not in successors or not (bad_states(world, rule)[there] or moved_into):
            _fail(why, world, f"the last move does not enter a state `{format_safety_rule(rule)}` forbids")
    elif not forbidden_pairs(world, rule)[here, move]:
        _fail(why, world, f"the last move is not one `{format_safety_rule(rule)}` forbids")
    if tables.has_witnesses and len(why.actions) > 1:
        forced_in = int(tables.forced_in[why.path[1]])  # type: ignore[index]
        if len(why.actions) != 1 + forced_in:
            _fail(why, world, f"a witness of {len(why.actions)} moves, but a violation is forced within {forced_in} after the first")


#: The rules over time: judged by the product's monitor states.
_TEMPORAL = (NeverEnterVisiting, NeverEnterMoreThan, NeverStayFor, ReachWithin, Always)


def _over_time(tables: CompiledTables, world: WorldModel) -> np.ndarray | None:
    """int [S']: per product state, the rule over time its position breaks (-1 none); None
    when the tables are not over a product of this world."""
    product = tables.product
    if product is None or product.n_states != world.n_states:
        return None
    return np.asarray(product.violated, dtype=np.int64)[np.asarray(product.monitor_state)]


def _risk_only(tables: CompiledTables, why: Why) -> bool:
    """The pair only leads out of the winning region through a probabilistic rule's risk."""
    return len(why.path) > 1 and tables.forced_in is not None and int(tables.forced_in[why.path[1]]) < 0
