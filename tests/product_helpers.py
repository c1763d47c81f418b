"""Product shields built by hand, for the runtime's tests: a 3-state monitor of
"never enter kitchen before visiting charger" over a small grid, composed with the world by a
plain worklist (no numpy cleverness: this is the reference the runtime is checked against).

Monitor states: 0 charger not visited yet, 1 charger visited, 2 violated (entered the kitchen
first; a sink). Letters: 0 neither, 1 charger, 2 kitchen (a cell in both reads as charger).
The tables are compiled by the ordinary safety pass over the product world, with the violated
product states as a label `bad` that one more `never enter` rule forbids.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from typing import Any

import numpy as np

from shieldlang.lang import syntax as ast
from shieldlang.lang.loading import loads
from shieldlang.lang.spec import Spec
from shieldlang.synthesis.compiler import build_meta, compile_tables, world_model
from shieldlang.synthesis.preferences import compile_preferences
from shieldlang.synthesis.safety import compile_safety
from shieldlang.tables.compiled import CompiledTables
from shieldlang.tables.product_map import ProductMap
from shieldlang.worlds.model import WorldModel

KITCHEN_TEXT = '''shield "kitchen"

world grid {
  map """
    S . . .
    . # K .
    C . . G
  """
  legend K = kitchen
  legend C = charger
  reward goal 10
  reward step -1
}

safety {
  never enter obstacle
  never leave grid
}

preferences {
  prefer going towards goal
}
'''

RULE_TEXT = "never enter kitchen before visiting charger"
CONSEQUENCE = "enter the kitchen at {cell} before visiting the charger"
MONITOR_NAMES = ("charger not visited yet", "charger visited", "kitchen entered before the charger")


def kitchen_spec() -> Spec:
    return loads(KITCHEN_TEXT, filename="kitchen.shield")


def monitor_tables(n_actions: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(update [M, L, A], initial [L], violated [M]) of the monitor, rule index 2."""
    update = np.zeros((3, 3, n_actions), dtype=np.int32)
    for m in range(3):
        for letter in range(3):
            if m == 2:
                nxt = 2
            elif letter == 1:
                nxt = 1
            elif letter == 2 and m == 0:
                nxt = 2
            else:
                nxt = m
            update[m, letter, :] = nxt
    initial = np.array([0, 1, 2], dtype=np.int32)
    violated = np.array([-1, -1, 2], dtype=np.int16)
    return update, initial, violated


def build_product(world: WorldModel) -> tuple[ProductMap, WorldModel]:
    """The reachable product of `world` and the monitor, from every world state."""
    kitchen = np.asarray(world.state_labels["kitchen"], dtype=bool)
    charger = np.asarray(world.state_labels["charger"], dtype=bool)
    letter = np.where(charger, 1, np.where(kitchen, 2, 0)).astype(np.int32)
    n_world, n_actions, n_slots = world.next_state.shape
    update, initial, violated = monitor_tables(n_actions)
    index = np.full((n_world, 3), -1, dtype=np.int32)
    pairs: list[tuple[int, int]] = []
    queue: deque[tuple[int, int]] = deque()

    def add(s: int, m: int) -> int:
        if index[s, m] < 0:
            index[s, m] = len(pairs)
            pairs.append((s, m))
            queue.append((s, m))
        return int(index[s, m])

    for s in range(n_world):
        add(s, int(initial[letter[s]]))
    while queue:
        s, m = queue.popleft()
        for a in range(n_actions):
            for k in range(n_slots):
                if world.probability[s, a, k] > 0:
                    t = int(world.next_state[s, a, k])
                    add(t, int(update[m, letter[t], a]))
    world_state = np.array([s for s, _ in pairs], dtype=np.int32)
    monitor_state = np.array([m for _, m in pairs], dtype=np.int32)
    product = ProductMap(world_state, monitor_state, letter, update, initial, index, violated, MONITOR_NAMES)
    nxt_world = world.next_state[world_state]  # [P, A, K]
    monitors = update[monitor_state[:, None, None], letter[nxt_world], np.arange(n_actions)[None, :, None]]
    next_state = index[nxt_world, monitors]
    assert (next_state >= 0).all()
    labels = {name: np.asarray(mask)[world_state] for name, mask in world.state_labels.items()}
    labels["bad"] = violated[monitor_state] >= 0
    lifted = dataclasses.replace(
        world,
        next_state=next_state.astype(np.int32),
        probability=world.probability[world_state],
        reward=world.reward[world_state],
        terminal=np.asarray(world.terminal)[world_state] | labels["bad"],
        start=index[np.asarray(world.start), initial[letter[np.asarray(world.start)]]].astype(np.int64),
        state_labels=labels,
        transition_labels={},
        bump=np.asarray(world.bump)[world_state],
        crash=None if world.crash is None else np.asarray(world.crash)[world_state],
        cell_of=world_state.astype(np.int64),
        display=world.display,
    )
    return product, lifted


def product_tables(spec: Spec | None = None) -> tuple[CompiledTables, WorldModel, ProductMap]:
    """The compiled product tables of `spec` (default: the kitchen spec) with the kitchen rule."""
    spec = spec or kitchen_spec()
    world = world_model(spec)
    product, lifted = build_product(world)
    rules = (*spec.safety_rules, ast.NeverEnter("bad"))
    safety = compile_safety(lifted, rules, spec.lookahead)
    prefs = compile_preferences(lifted, spec.preference_rules, safety.safe)
    meta = build_meta(spec, lifted, safety)
    meta = meta.replace(
        safety_rules=(*meta.safety_rules, RULE_TEXT),
        consequences=(*meta.consequences[:-1], CONSEQUENCE),
        start=tuple(int(s) for s in lifted.start),
    )
    tables = CompiledTables(
        safe=safety.safe,
        winning=safety.winning,
        preferred=prefs.preferred,
        preference_rule=prefs.preference_rule,
        violation=safety.violation,
        violation_state=safety.violation_state,
        terminal=np.asarray(lifted.terminal, dtype=bool).copy(),
        meta=meta,
        forced_in=safety.forced_in,
        witness_action=safety.witness_action,
        witness_next=safety.witness_next,
        product=product,
    )
    return tables, lifted, product


def world_tables(spec: Spec | None = None) -> CompiledTables:
    return compile_tables(spec or kitchen_spec()).tables


def cell(spec: Spec, row: int, col: int) -> int:
    world: Any = spec.world
    return row * int(world.cols) + col
