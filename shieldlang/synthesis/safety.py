"""Safety: bad states, forbidden pairs, the winning region and the violation table.

docs/design.md, "Safety". From the rules of a `safety` block:

- bad states `B`: `never enter L`, `never come within K of L` (Manhattan distance <= K),
  `never come within K moves of L` (walking distance <= K, around obstacles);
- forbidden pairs `F`: `never leave grid` (a move some outcome of which bumps), `never go D
  in L`, `never take L` (pairs with a positive-probability transition carrying transition label
  L), `never enter L [except] going D` (a move of action D (or not D) some outcome of which
  ends in L from a state outside L);
- a pair is one-step unsafe when it is in `F` or can reach `B`;
- the winning region `W` is the greatest fixed point (`graph.winning_region`, the one home of
  that search: the probabilistic pass's zero set is the same fixed point), found by a
  backward worklist over a predecessor index (CSR), a whole frontier of removed states per
  numpy step, so the work is linear in the transitions and no pass sweeps all states twice;
- `lookahead 1`: `W` is everything outside `B` and safe is "not one-step unsafe".

Probabilistic rules (`never enter L with probability above p`) are delegated to
`shieldlang.synthesis.probabilistic` and intersected with the qualitative shield.
"""

from __future__ import annotations

from collections.abc import Sequence
from collections.abc import Set as AbstractSet
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from shieldlang.errors import SpecError, diagnostic_at
from shieldlang.lang.syntax import (
    NeverComeWithin,
    NeverEnter,
    NeverEnterGoing,
    NeverGo,
    NeverLeaveGrid,
    NeverTake,
    SafetyRule,
)
from shieldlang.synthesis.monitors import is_temporal, temporal_consequence, temporal_hazard
from shieldlang.synthesis.oriented import going_pairs
from shieldlang.tables.compiled import LEAVES_WINNING, NO_VIOLATION, RISK_ONLY
from shieldlang.worlds.graph import BLOCK, FORCED_NEVER, possible_slots, safety_game, slots_all, slots_any
from shieldlang.worlds.model import WorldModel

#: Tolerance when comparing a risk with a probabilistic rule's bound.
RISK_TOLERANCE = 1e-12


@dataclass(frozen=True, eq=False)
class SafetyResult:
    """What the safety pass computes; the compiler copies most of it into `CompiledTables`."""

    safe: np.ndarray  # bool [S, A]
    winning: np.ndarray  # bool [S]
    bad: np.ndarray  # bool [S], union of the qualitative bad-state rules
    forbidden: np.ndarray  # bool [S, A], union of the forbidden-pair rules
    one_step_safe: np.ndarray  # bool [S, A]
    violation: np.ndarray  # int16 [S, A]
    violation_state: np.ndarray  # int32 [S, A]
    consequences: tuple[str, ...]
    winning_consequence: str
    #: rule index -> Pmin [S] of each probabilistic rule
    pmin: dict[int, np.ndarray] = field(default_factory=dict)
    #: int32 [S]: -1 winning, 0 bad, k moves within which a violation can be forced, -2 risk only
    forced_in: np.ndarray | None = None
    #: int16 [S] / int32 [S]: the witness's robot move from each state with forced_in >= 1
    #: (the one that survives longest) and the successor the world picks (-1 elsewhere)
    witness_action: np.ndarray | None = None
    witness_next: np.ndarray | None = None


class HistoryRules(Protocol):
    """The rules a product world decides itself (`synthesis/product.py`, `ProductRules`)."""

    def handles(self, rule: SafetyRule) -> bool: ...

    def bad_states(self, index: int, rule: SafetyRule, ctx: _Context) -> np.ndarray: ...


class _Context:
    """Where rule errors point (spec source), and which labels are regions (for wording)."""

    def __init__(self, source: str = "", filename: str = "<spec>", regions: AbstractSet[str] = frozenset()) -> None:
        self.source = source
        self.filename = filename
        self.regions = regions

    def error(self, rule: SafetyRule, message: str, hint: str | None = None) -> SpecError:
        return SpecError(diagnostic_at(self.source, self.filename, rule.span, message, hint))


def compile_safety(
    world: WorldModel,
    rules: Sequence[SafetyRule],
    lookahead: int | None = None,
    *,
    regions: AbstractSet[str] | None = None,
    source: str = "",
    filename: str = "<spec>",
    history: HistoryRules | None = None,
) -> SafetyResult:
    """The safe table, winning region and violation tables of `rules` over `world`
    (`regions`, the labels worded as areas, default to the world's own). Over a product
    world (`synthesis/product.py`), `history` gives the bad states of the rules it handles:
    the rules over time, and those that need the world's geometry."""
    regions = world.regions if regions is None else regions
    agents = frozenset(getattr(world, "agent_names", ()))  # a grid's moving agents (worlds.agents)
    ctx = _Context(source, filename, regions)
    n_states, n_actions = world.n_states, world.n_actions
    next_state = world.next_state
    possible = possible_slots(world.probability)

    bad = np.zeros(n_states, dtype=bool)
    forbidden = np.zeros((n_states, n_actions), dtype=bool)
    # Per rule: its bad states (state rules) or forbidden pairs (pair rules, given twice).
    rule_hits: list[tuple[int, np.ndarray, np.ndarray | None]] = []
    prob_rules: list[tuple[int, NeverEnter, np.ndarray]] = []
    # Entry rules: forbidden pairs whose violation happens in the entered state.
    entry_hits: list[tuple[int, np.ndarray, np.ndarray]] = []
    for index, rule in enumerate(rules):
        if history is not None and history.handles(rule):
            states = history.bad_states(index, rule, ctx)
            bad |= states
            rule_hits.append((index, states, None))
        elif isinstance(rule, NeverEnter) and rule.probability is not None:
            prob_rules.append((index, rule, _state_label(world, rule.label, rule, ctx)))
        elif isinstance(rule, (NeverEnter, NeverComeWithin)):
            states = bad_states(world, rule, ctx)
            bad |= states
            rule_hits.append((index, states, None))
            slots = moving_into(world, rule)
            if slots is not None:  # an agent's name: also the moves into its cell (a swap)
                into = np.asarray(slots.any(axis=2))
                forbidden |= into
                entry_hits.append((index, into, _first_slot(next_state, slots)))
        elif isinstance(rule, NeverEnterGoing):
            slots = entry_slots(world, rule, ctx)
            pairs = np.asarray(slots.any(axis=2))
            forbidden |= pairs
            entry_hits.append((index, pairs, _first_slot(next_state, slots)))
        else:
            # `never leave grid`: the world's own bump table, read only here (no 40 MB copy at 10M)
            pairs = (
                np.asarray(world.bump, dtype=bool)
                if isinstance(rule, NeverLeaveGrid) and world.bump is not None
                else forbidden_pairs(world, rule, ctx)
            )
            forbidden |= pairs
            rule_hits.append((index, pairs, pairs))

    if world.available is not None:
        # An action the state does not offer (a PRISM model's) is never safe: as a forbidden pair.
        forbidden |= ~np.asarray(world.available, dtype=bool)
    reaches_bad = slots_any(bad, next_state, possible)
    one_step_safe = forbidden | reaches_bad
    np.logical_not(one_step_safe, out=one_step_safe)

    if lookahead == 1:
        winning = ~bad
        safe = one_step_safe.copy()
        forced_in = np.where(bad, 0, FORCED_NEVER).astype(np.int32)
    else:
        winning, forced_in, good = safety_game(next_state, possible, world.terminal, bad, forbidden, one_step_safe)
        # In W a pair is safe when it is not forbidden and every successor stays in W (the
        # worklist's own pairs, when it kept them exact); W holds no bad state, so that is
        # one-step safe as well. Outside W: one-step safe.
        losing = np.flatnonzero(~winning)
        if good is not None:
            safe = good
            safe[losing] = one_step_safe[losing]
        else:
            safe = slots_all(winning, next_state, possible)
            safe[losing] = True
            safe &= one_step_safe
    witness_action, witness_next = _witness_moves(next_state, possible, forbidden, forced_in, world.available)

    pmin: dict[int, np.ndarray] = {}
    prob_masks: list[tuple[int, np.ndarray, np.ndarray]] = []
    if prob_rules:
        safe, winning, prob_masks, pmin = _apply_probabilistic(world, prob_rules, safe, winning)
        forced_in[~winning & (forced_in == FORCED_NEVER)] = RISK_ONLY

    violation = np.full((n_states, n_actions), NO_VIOLATION, dtype=np.int16)
    violation_state = np.full((n_states, n_actions), -1, dtype=np.int32)
    # (rule index, the pairs that break it, where the violation happens: None for the state itself)
    entries: list[tuple[int, np.ndarray, np.ndarray | None]] = []
    # With one state rule, `bad` is its states: its pairs are the ones that reach `bad`.
    one_state_rule = sum(rule_pairs is None for _, _, rule_pairs in rule_hits) == 1
    for index, rule_mask, rule_pairs in rule_hits:
        if rule_pairs is not None:
            entries.append((index, rule_pairs, None))
        elif next_state.shape[2] == 1:  # one slot: it is the first where the rule is hit
            entries.append((index, reaches_bad if one_state_rule else slots_any(rule_mask, next_state, possible), next_state[:, :, 0]))
        else:
            hit = possible & rule_mask[next_state]
            entries.append((index, hit.any(axis=2), _first_slot(next_state, hit)))
    entries.extend(entry_hits)
    entries.extend(prob_masks)
    # Each unsafe pair gets the first rule (in the spec's order) it breaks; a safe pair explains
    # nothing, even one that a fallback allowed, so it keeps NO_VIOLATION and -1.
    # Block by block of states: at 10 million states every [S, A] temporary would be 40 MB of
    # fresh pages; a block's stay in the cache.
    unexplained = ~safe
    ordered = sorted(entries, key=lambda entry: entry[0])
    # A block's own states, one per pair (a copy against an [B, 1] column of them would run an
    # inner loop of A pairs per state: a third slower), made only when a rule needs them.
    rows: np.ndarray | None = None
    if any(where is None for _, _, where in ordered):
        rows = np.repeat(np.arange(BLOCK, dtype=np.int32), n_actions).reshape(BLOCK, n_actions)
    for low in range(0, n_states, BLOCK):
        high = min(low + BLOCK, n_states)
        still = unexplained[low:high]
        if not still.any():
            continue
        here = None if rows is None else rows[: high - low] + np.int32(low)
        for index, mask, where in ordered:
            fresh = mask[low:high] & still
            np.copyto(violation[low:high], index, where=fresh)
            if where is None:
                assert here is not None  # made above whenever a rule has no `where`
                happens = here
            else:
                happens = where[low:high]
            np.copyto(violation_state[low:high], happens, where=fresh, casting="unsafe")
            still ^= fresh  # still & ~mask: fresh is the part of mask in it
    leaves = unexplained
    if leaves.any():
        violation[leaves] = LEAVES_WINNING
        violation_state[leaves] = _worst_successors(next_state, possible, winning, forced_in, leaves)
    if world.available is not None:
        # An action the state does not offer (a PRISM model's): no rule, no successor. The
        # runtime reads LEAVES_WINNING with no state as "not possible here".
        unoffered = ~np.asarray(world.available, dtype=bool)
        violation[unoffered] = LEAVES_WINNING
        violation_state[unoffered] = -1
    # A witness's last move is the violation: it ends where the violation happens.
    last = np.flatnonzero(forced_in == 1)
    if last.size:
        witness_next[last] = violation_state[last, witness_action[last]]

    return SafetyResult(
        safe=safe,
        winning=winning,
        bad=bad,
        forbidden=forbidden,
        one_step_safe=one_step_safe,
        violation=violation,
        violation_state=violation_state,
        consequences=tuple(consequence(rule, regions, agents) for rule in rules),
        winning_consequence=winning_consequence(rules, regions | agents),
        pmin=pmin,
        forced_in=forced_in,
        witness_action=witness_action,
        witness_next=witness_next,
    )


#: A level above any `forced_in`: what a successor in the winning region counts as.
_NEVER_FORCED = np.int64(1 << 40)


def _successor_levels(next_state: np.ndarray, possible: np.ndarray, forced_in: np.ndarray) -> np.ndarray:
    """int64 [..., K]: `forced_in` of each possible successor, winning ones (and impossible
    slots) as `_NEVER_FORCED`, so the world's worst choice for the robot is the argmin."""
    level = forced_in[next_state].astype(np.int64)
    return np.where(possible & (level >= 0), level, _NEVER_FORCED)


def _witness_moves(
    next_state: np.ndarray, possible: np.ndarray, forbidden: np.ndarray, forced_in: np.ndarray, available: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The witness's continuation, per state with `forced_in >= 1`: the robot's move that
    survives longest (a forbidden move lasts 1, any other 1 + the worst successor's level;
    ties go to the lowest action) and that worst successor. Only the losing states are
    looked at, so this costs nothing where the winning region is everything."""
    n_states = next_state.shape[0]
    witness_action = np.full(n_states, -1, dtype=np.int16)
    witness_next = np.full(n_states, -1, dtype=np.int32)
    losing = np.flatnonzero(forced_in > 0)
    if losing.size == 0:
        return witness_action, witness_next
    successors = next_state[losing]
    level = _successor_levels(successors, possible[losing], forced_in)
    slot = level.argmin(axis=2)
    worst = np.take_along_axis(level, slot[:, :, None], axis=2)[:, :, 0]
    lasts = np.where(forbidden[losing], 1, 1 + worst)
    if available is not None:
        lasts = np.where(np.asarray(available, dtype=bool)[losing], lasts, -1)  # not a move the robot has
    best = lasts.argmax(axis=1)
    rows = np.arange(losing.size)
    witness_action[losing] = best
    witness_next[losing] = np.take_along_axis(successors, slot[:, :, None], axis=2)[rows, best, 0]
    return witness_action, witness_next


def _worst_successors(
    next_state: np.ndarray, possible: np.ndarray, winning: np.ndarray, forced_in: np.ndarray, pairs: np.ndarray
) -> np.ndarray:
    """int [n]: for each pair where `pairs` holds (each leaves the winning region), the
    successor outside it the world would pick: the lowest `forced_in`, else (only a
    probabilistic rule's risk) the first slot outside the winning region."""
    states, actions = np.nonzero(pairs)
    successors = next_state[states, actions]
    can = possible[states, actions]
    level = _successor_levels(successors, can, forced_in)
    leaving = can & ~winning[successors]
    level = np.where(leaving & (level == _NEVER_FORCED), _NEVER_FORCED - 1, level)
    level = np.where(leaving, level, _NEVER_FORCED)
    slot = level.argmin(axis=1)
    return np.take_along_axis(successors, slot[:, None], axis=1)[:, 0]


def _first_slot(next_state: np.ndarray, hit: np.ndarray) -> np.ndarray:
    """int [S, A]: the successor in the first slot where `hit` holds (slot 0 if none)."""
    if next_state.shape[2] == 1:
        return next_state[:, :, 0]
    first = hit.argmax(axis=2)
    return np.take_along_axis(next_state, first[:, :, None], axis=2)[:, :, 0]


# ---------------------------------------------------------------- the rules


def bad_states(world: WorldModel, rule: NeverEnter | NeverComeWithin, ctx: _Context | None = None) -> np.ndarray:
    """bool [S]: the states `rule` forbids entering."""
    ctx = ctx or _Context()
    label = _state_label(world, rule.label, rule, ctx)
    if isinstance(rule, NeverEnter):
        return label.copy()
    if rule.walking:
        return world.walking_distance_to(label, limit=rule.distance) <= rule.distance
    return world.distance_to(label) <= rule.distance


def moving_into(world: WorldModel, rule: SafetyRule) -> np.ndarray | None:
    """bool [S, A, K]: the possible transitions that enter moving agent `rule.label` without
    ending in its cell (the robot's move ends where the agent is before the agent moves: it
    moved into it, or they swap; `worlds.agents`); None for rules and labels of other kinds.
    `never enter NAME` forbids these as well as the states it names."""
    if not isinstance(rule, NeverEnter) or rule.probability is not None:
        return None
    label = world.transition_labels.get(rule.label)
    if label is None or rule.label not in world.state_labels:
        return None
    return np.asarray(label, dtype=bool) & (world.probability > 0)


def forbidden_pairs(world: WorldModel, rule: SafetyRule, ctx: _Context | None = None) -> np.ndarray:
    """bool [S, A]: the pairs `rule` forbids taking."""
    ctx = ctx or _Context()
    n_states, n_actions = world.n_states, world.n_actions
    if isinstance(rule, NeverLeaveGrid):
        if world.bump is None:
            return np.zeros((n_states, n_actions), dtype=bool)
        return np.asarray(world.bump, dtype=bool).copy()
    if isinstance(rule, NeverGo):
        oriented = going_pairs(world, rule.direction)  # MiniGrid: forward while facing D
        if oriented is not None:
            return oriented & _state_label(world, rule.label, rule, ctx)[:, None]
        action = world.action_of(rule.direction)
        if action is None:
            raise ctx.error(
                rule,
                f"this world has no action called `{rule.direction.word}`",
                hint="its actions are " + ", ".join(f"`{a}`" for a in world.action_names),
            )
        pairs = np.zeros((n_states, n_actions), dtype=bool)
        pairs[:, action] = _state_label(world, rule.label, rule, ctx)
        return pairs
    if isinstance(rule, NeverEnterGoing):
        return np.asarray(entry_slots(world, rule, ctx).any(axis=2))
    if isinstance(rule, NeverTake):
        label = world.transition_labels.get(rule.label)
        if label is None:
            raise ctx.error(
                rule,
                f"`{rule.label}` is not a transition label of this world",
                hint="`never take` needs a label defined as `label NAME = reward below N`",
            )
        taken = np.asarray((np.asarray(label, dtype=bool) & (world.probability > 0)).any(axis=2))
        return taken
    raise TypeError(f"not a forbidden-pair rule: {rule!r}")


def entry_slots(world: WorldModel, rule: NeverEnterGoing, ctx: _Context | None = None) -> np.ndarray:
    """bool [S, A, K]: the possible transitions that enter `rule.label` (end in it from a state
    outside it) with the action the rule speaks of: action D for `going D`, any other for
    `except going D`. Under slip a move is judged by every outcome: going north and slipping
    east into the zone still enters it going north."""
    ctx = ctx or _Context()
    label = _state_label(world, rule.label, rule, ctx)
    oriented = going_pairs(world, rule.direction)  # MiniGrid: forward while facing D
    if oriented is not None:
        entering = (world.probability > 0) & label[world.next_state] & ~label[:, None, None]
        return entering & (~oriented if rule.exception else oriented)[:, :, None]
    action = world.action_of(rule.direction)
    if action is None:
        raise ctx.error(
            rule,
            f"this world has no action called `{rule.direction.word}`",
            hint="its actions are " + ", ".join(f"`{a}`" for a in world.action_names),
        )
    entering = (world.probability > 0) & label[world.next_state] & ~label[:, None, None]
    chosen = np.zeros(world.n_actions, dtype=bool)
    chosen[action] = True
    if rule.exception:
        chosen = ~chosen
    return entering & chosen[None, :, None]


def _state_label(world: WorldModel, name: str, rule: SafetyRule, ctx: _Context) -> np.ndarray:
    label = world.state_labels.get(name)
    if label is None:
        known = ", ".join(f"`{n}`" for n in sorted(world.state_labels))
        raise ctx.error(rule, f"`{name}` is not a label of this world", hint=f"labels: {known}" if known else None)
    return np.asarray(label, dtype=bool)


# ---------------------------------------------------------------- probabilistic rules


def _apply_probabilistic(
    world: WorldModel,
    prob_rules: list[tuple[int, NeverEnter, np.ndarray]],
    safe: np.ndarray,
    winning: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, list[tuple[int, np.ndarray, np.ndarray]], dict[int, np.ndarray]]:
    """Intersect the qualitative shield with each probabilistic rule's shield.

    Each rule's shield is computed over the pairs the qualitative shield allows (so `Pmin`
    ranges over the policies the combined shield can follow). Where the intersection leaves a
    non-terminal state with nothing that it had before, its least risky qualitative actions
    are kept and the state leaves the winning region (docs/design.md).
    """
    # Imported here: only a spec with a probabilistic rule needs it (the module is compiled
    # from source on every run where bytecode is not cached, 10 ms).
    from shieldlang.synthesis.probabilistic import probabilistic_shield

    qualitative = safe
    safe = safe.copy()
    winning = winning.copy()
    next_state = world.next_state
    terminal = np.asarray(world.terminal, dtype=bool)
    masks: list[tuple[int, np.ndarray, np.ndarray]] = []
    pmins: dict[int, np.ndarray] = {}
    n_states = world.n_states
    risks: list[tuple[int, float, np.ndarray, np.ndarray]] = []
    for index, rule, label in prob_rules:
        threshold = float(rule.probability)  # type: ignore[arg-type]
        rule_world, rule_label, allowed = _with_collisions(world, rule, label, qualitative)
        result = probabilistic_shield(rule_world, rule_label, allowed, threshold)
        full = np.asarray(result.pmin, dtype=np.float64)
        slot_pmin = full[rule_world.next_state[:n_states]]  # per slot: a collision counts as 1
        pmin = full[:n_states]
        pmins[index] = pmin
        risk = (world.probability * slot_pmin).sum(axis=2)
        risks.append((index, threshold, risk, slot_pmin))
        combined = safe & np.asarray(result.safe, dtype=bool)[:n_states]
        # A terminal state of the label has been entered already: nothing is safe there, as
        # under `never enter`. Elsewhere a state the rule empties keeps its least risky moves.
        combined[terminal & label] = False
        emptied = ~combined.any(axis=1) & safe.any(axis=1) & ~terminal
        if emptied.any():
            scored = np.where(safe, risk, np.inf)
            least = safe & (scored <= scored.min(axis=1, keepdims=True) + RISK_TOLERANCE)
            combined[emptied] = least[emptied]
        winning &= np.asarray(result.winning, dtype=bool)[:n_states] & ~emptied
        safe = combined
    for index, threshold, risk, slot_pmin in risks:
        over = (risk > threshold + RISK_TOLERANCE) & ~safe
        riskiest = np.where(world.probability > 0, slot_pmin, -1.0).argmax(axis=2)
        where = np.take_along_axis(next_state, riskiest[:, :, None], axis=2)[:, :, 0]
        masks.append((index, over, where))
    return safe, winning, masks, pmins


def _with_collisions(
    world: WorldModel, rule: NeverEnter, label: np.ndarray, allowed: np.ndarray
) -> tuple[WorldModel, np.ndarray, np.ndarray]:
    """The world a probabilistic rule about a moving agent is judged in: its moves into the
    agent's cell (`moving_into`, which do not end in the agent's cell) lead to one extra,
    terminal state of the label, so the risk counts them as `never enter NAME` does. The world,
    label and allowed pairs themselves for every other rule (a copy of `allowed`)."""
    slots = moving_into(world, NeverEnter(rule.label))
    if slots is None or not slots.any():
        return world, label, allowed.copy()
    n_states, n_actions, n_slots = world.next_state.shape
    sink = np.full((1, n_actions, n_slots), n_states, dtype=np.int64)
    sink_probability = np.zeros((1, n_actions, n_slots))
    sink_probability[:, :, 0] = 1.0
    next_state = np.concatenate([np.where(slots, n_states, world.next_state), sink])
    probability = np.concatenate([np.asarray(world.probability, dtype=np.float64), sink_probability])
    judged = WorldModel(
        next_state=next_state,
        probability=probability,
        reward=np.broadcast_to(np.float64(0.0), next_state.shape),
        terminal=np.append(np.asarray(world.terminal, dtype=bool), True),
        start=np.asarray(world.start),
        action_names=world.action_names,
    )
    return judged, np.append(label, True), np.concatenate([allowed, np.ones((1, n_actions), dtype=bool)])


# ---------------------------------------------------------------- consequences


def label_phrase(name: str, regions: AbstractSet[str] = frozenset()) -> str:
    """How a label reads in a sentence: "the kitchen" for a region, "an obstacle" otherwise."""
    words = name.replace("_", " ").replace("-", " ")
    if name in regions:
        return f"the {words}"
    article = "an" if words[:1].lower() in "aeiou" else "a"
    return f"{article} {words}"


def consequence(rule: SafetyRule, regions: AbstractSet[str] = frozenset(), agents: AbstractSet[str] = frozenset()) -> str:
    """The phrase after "would" that explains breaking `rule`; `{cell}` names the place, and
    `{at:NAME}` where agent NAME may be after the step (`agents`: the moving agents' names)."""
    if isinstance(rule, (NeverEnter, NeverComeWithin)) and rule.label in agents and getattr(rule, "probability", None) is None:
        who = label_phrase(rule.label, agents)
        if isinstance(rule, NeverEnter):
            return f"run into {who} at {{cell}}"
        unit = (" move" if rule.distance == 1 else " moves") if rule.walking else ""
        return f"come within {rule.distance}{unit} of {who}, who may step to {{at:{rule.label}}}"
    if is_temporal(rule):
        return temporal_consequence(rule, frozenset(regions))  # type: ignore[arg-type]
    if isinstance(rule, NeverEnter):
        if rule.probability is not None:
            return f"risk entering {label_phrase(rule.label, regions)} with probability above {rule.probability:g}"
        return f"enter {label_phrase(rule.label, regions)} at {{cell}}"
    if isinstance(rule, NeverComeWithin):
        unit = (" move" if rule.distance == 1 else " moves") if rule.walking else ""
        return f"come within {rule.distance}{unit} of {label_phrase(rule.label, regions)} at {{cell}}"
    if isinstance(rule, NeverEnterGoing):
        where = label_phrase(rule.label, regions)
        if rule.exception:
            return f"enter {where} at {{cell}} other than going {rule.direction.compass}"
        return f"enter {where} at {{cell}} going {rule.direction.compass}"
    if isinstance(rule, NeverLeaveGrid):
        return "leave the grid"
    if isinstance(rule, NeverGo):
        where = label_phrase(rule.label, regions)
        place = where if rule.label in regions else f"{where} cell"
        return f"go {rule.direction.word} in {place}"
    if isinstance(rule, NeverTake):
        return f"risk {label_phrase(rule.label)} transition at {{cell}}"
    raise TypeError(f"not a safety rule: {rule!r}")


def winning_consequence(rules: Sequence[SafetyRule], regions: AbstractSet[str] = frozenset()) -> str:
    """The phrase for -2: name the hazards of the bad-state rules."""
    hazards: list[str] = []
    for rule in rules:
        if isinstance(rule, (NeverEnter, NeverComeWithin)):
            phrase = label_phrase(rule.label, regions)
            if phrase not in hazards:
                hazards.append(phrase)
        elif is_temporal(rule):
            hazards.append(temporal_hazard(rule, frozenset(regions)))  # type: ignore[arg-type]
    if not hazards:
        return "lead to a place where breaking a safety rule can no longer be avoided"
    if len(hazards) == 1:
        named = hazards[0]
    else:
        named = ", ".join(hazards[:-1]) + " or " + hazards[-1]
    return f"lead to a place where {named} can no longer be avoided"
