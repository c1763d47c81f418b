"""One violation detector for every world kind: which transitions break which safety rule.

Both environments (`GridWorldEnv`, and a gym world's `ViolationWrapper`) report through it,
so a step is judged the same way whatever the world:

    info["violation"]       True when the step broke a safety rule of the spec, or crashed
    info["violation_rule"]  index of the first rule it broke (spec order), -1 for none

A transition `(s, a, k)` breaks
- `never enter L` (with or without a probability) when it ends in an L state;
- `never come within K of L` when it ends within distance K of an L state (the world's own
  distance: Manhattan on a grid, fewest moves elsewhere, as the compiler uses);
  `never come within K moves of L` when it ends within K of the world's moves of an L state,
  walking around obstacles;
- `never leave grid` when the outcome bumps the edge: it stays in its cell on a move of which
  some outcome leaves the grid (on a slippery floor only the outcome that bumps is one; gym
  worlds have no bumps);
- `never enter L going D` when it is action D from a state outside L to one in L (`except
  going D`: any other action);
- `never go D in L` when it is action D taken in an L state;
- `never take L` when it carries transition label L (`reward below N`: a reward below N).
A move into a crash state (a grid's obstacle) is a violation even when no rule names it; its
`violation_rule` is then -1. Terminal states make no moves, so none of their transitions is a
violation. The table is computed from the rules directly, not from the compiled shield, so the
shield's claims can be checked against it. A move that merely leaves the winning region is not
a violation.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from shieldlang.errors import DataError
from shieldlang.lang.spec import Spec
from shieldlang.lang.syntax import (
    NeverComeWithin,
    NeverEnter,
    NeverEnterGoing,
    NeverGo,
    NeverLeaveGrid,
    NeverTake,
    SafetyRule,
)
from shieldlang.synthesis.compiler import world_model
from shieldlang.synthesis.oriented import going_pairs
from shieldlang.worlds.model import WorldModel

#: Code of a transition that breaks no rule.
NO_RULE = -1

#: Code of a crash that no rule names: a violation, reported with `violation_rule` -1.
CRASH = -2


@dataclass(frozen=True, eq=False)
class ViolationTable:
    """The first rule each transition breaks: `code[s, a, k]` is a rule index, `NO_RULE`, or
    `CRASH`. Built once per environment, whole-array; a step is a lookup."""

    code: np.ndarray  # int16 [S, A, K]
    next_state: np.ndarray  # [S, A, K], the world's
    reward: np.ndarray  # float64 [S, A, K], the world's
    possible: np.ndarray  # bool [S, A, K]

    @classmethod
    def of(cls, world: WorldModel, rules: Sequence[SafetyRule]) -> ViolationTable:
        """The table of `rules` over `world` (DataError for a label the world does not have)."""
        shape = world.next_state.shape
        possible = world.possible
        next_state = world.next_state
        code = np.full(shape, NO_RULE, dtype=np.int16)
        from shieldlang.synthesis.monitors import is_temporal

        for index, rule in enumerate(rules):
            if is_temporal(rule):
                continue  # a rule over time is judged by its monitor (envs/product_env.py)
            hit = _breaks(world, rule, next_state)
            if hit is None:
                continue
            code[possible & hit & (code == NO_RULE)] = index
        if world.crash is not None:
            crashed = np.asarray(world.crash, dtype=bool)[next_state]
            code[possible & crashed & (code == NO_RULE)] = CRASH
        code[np.asarray(world.terminal, dtype=bool)] = NO_RULE
        return cls(code=code, next_state=next_state, reward=np.asarray(world.reward), possible=possible)

    def pairs(self) -> np.ndarray:
        """bool [S, A]: some possible outcome of the move is a violation."""
        return np.asarray((self.code != NO_RULE).any(axis=2))

    def lists(self) -> tuple[list[list[list[int]]], list[list[list[float]]], list[list[list[int]]]]:
        """Next states (-1 for impossible slots), rewards and codes as nested lists: what a
        step looks up, without a numpy scalar per move."""
        targets = np.where(self.possible, self.next_state, -1)
        return targets.tolist(), self.reward.tolist(), self.code.tolist()


def step_code(targets: Sequence[int], rewards: Sequence[float], codes: Sequence[int], next_state: int, reward: float) -> int:
    """The code of the outcome a step took, from one pair's slots: the slot with this next
    state and reward (else the first with this next state; `NO_RULE` when there is none)."""
    fallback = NO_RULE
    found = False
    for target, value, code in zip(targets, rewards, codes):
        if target == next_state:
            if value == reward:
                return code
            if not found:
                fallback, found = code, True
    return fallback


def violation_table(spec: Spec, world: WorldModel | None = None) -> np.ndarray:
    """bool [S, A]: the move `(s, a)` of `spec`'s world may break a safety rule or crash
    (some possible outcome does); `world` saves building the world model again."""
    if world is None:
        world = world_model(spec)
    return ViolationTable.of(world, spec.safety_rules).pairs()


def report(code: int) -> dict[str, bool | int]:
    """The `info` entries of a step with this code."""
    return {"violation": code != NO_RULE, "violation_rule": code if code >= 0 else NO_RULE}


def _breaks(world: WorldModel, rule: SafetyRule, next_state: np.ndarray) -> np.ndarray | None:
    """bool [S, A, K] (or broadcastable): the transitions `rule` forbids; None when the rule
    has nothing to forbid in this world (no such action, no transition labels)."""
    if isinstance(rule, NeverEnter):
        entered = _label(world, rule.label)[next_state]
        moved_into = world.transition_labels.get(rule.label)  # an agent's cell, before it moves
        return entered if moved_into is None else entered | np.asarray(moved_into, dtype=bool)
    if isinstance(rule, NeverComeWithin) and not rule.walking:
        near = world.distance_to(_label(world, rule.label)) <= rule.distance
        return near[next_state]
    if isinstance(rule, NeverComeWithin) and rule.walking:
        near = world.walking_distance_to(_label(world, rule.label), limit=rule.distance) <= rule.distance
        return near[next_state]
    if isinstance(rule, NeverLeaveGrid):
        return bump_slots(world)
    if isinstance(rule, NeverEnterGoing):
        zone = _label(world, rule.label)
        oriented = going_pairs(world, rule.direction)  # MiniGrid: forward while facing D
        if oriented is not None:
            return zone[next_state] & ~zone[:, None, None] & (~oriented if rule.exception else oriented)[:, :, None]
        action = world.action_of(rule.direction)
        if action is None:
            return None
        chosen = np.zeros(world.n_actions, dtype=bool)
        chosen[action] = True
        if rule.exception:
            chosen = ~chosen
        return zone[next_state] & ~zone[:, None, None] & chosen[None, :, None]
    if isinstance(rule, NeverGo):
        oriented = going_pairs(world, rule.direction)
        if oriented is not None:
            return (oriented & _label(world, rule.label)[:, None])[:, :, None]
        action = world.action_of(rule.direction)
        if action is None:
            return None
        pairs = np.zeros((world.n_states, world.n_actions, 1), dtype=bool)
        pairs[:, action, 0] = _label(world, rule.label)
        return pairs
    if isinstance(rule, NeverTake):
        label = world.transition_labels.get(rule.label)
        return None if label is None else np.asarray(label, dtype=bool)
    raise TypeError(f"not a safety rule: {rule!r}")


def bump_slots(world: WorldModel) -> np.ndarray | None:
    """bool [S, A, K]: the transitions that bump the edge: a move some outcome of which leaves
    the grid (`world.bump`), in the outcome that stays in the robot's cell. None without bumps."""
    if world.bump is None:
        return None
    bump = np.asarray(world.bump, dtype=bool)[:, :, None]
    if world.n_successors == 1:
        return bump
    cells = world.cells()
    return bump & (cells[world.next_state] == cells[:, None, None])


def _label(world: WorldModel, name: str) -> np.ndarray:
    mask = world.state_labels.get(name)
    if mask is None:
        raise DataError(f"the spec's safety rules use a label `{name}` its world does not have")
    return np.asarray(mask, dtype=bool)
