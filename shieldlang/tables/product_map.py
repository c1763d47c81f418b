"""The product map: how the states of a shield with history relate to the world's own states.

A spec with rules over time (or `once` rewards, or `until/after visiting` preferences) is
compiled over the product of the world and its monitors (docs/design.md, "Shields over time").
Its tables are indexed by product states `0..S'-1`; this map, stored in the artifact, is what a
runtime needs to follow a run without the spec:

    world_state   int32 [S']       the world state of each product state
    monitor_state int32 [S']       its monitor state, 0..M-1
    letter        int32 [S]        what the monitors read of each world state: world states with the
                                   same letter carry the same labels the monitors care about
    update        int32 [M, L, A]  the monitor state after action `a` from monitor state `m` into a
                                   world state of letter `l`
    initial       int32 [L]        the monitor state at a run's first position, by its state's letter
    index         int32 [S, M]     the product state of `(world state, monitor state)`, -1 where that
                                   pair is not in the product (the product holds only what runs reach)
    violated      int16 [M]        the safety rule a position in this monitor state violates, -1 none
    monitor_names tuple[str, ...]  a short description of each monitor state, for `show` and
                                   explanations ("charger not visited yet, doorway entered 1 time")

How the compiler builds it (synthesis/product.py, docs/compiling.md "Rules over time: the
product"): the product holds the pairs runs reach from *every* world state with its initial
monitor, numbered breadth first with those initial pairs first, so product state `s < S` is world
state `s` at a run's first position (`start(s) == s`). A terminal world state's product states
loop on themselves. `violated[m]` is the lowest rule whose condition holds at a position in
monitor state `m`, at every position of a run (not only its first violation), so a run that
went on after breaking a rule is still tracked, and guarded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class ProductMap:
    """Product states <-> (world state, monitor state), and the monitors' update table."""

    world_state: np.ndarray
    monitor_state: np.ndarray
    letter: np.ndarray
    update: np.ndarray
    initial: np.ndarray
    index: np.ndarray
    violated: np.ndarray
    monitor_names: tuple[str, ...] = ()

    @property
    def n_states(self) -> int:
        """S': the number of product states."""
        return int(self.world_state.shape[0])

    @property
    def n_world_states(self) -> int:
        return int(self.letter.shape[0])

    @property
    def n_monitor_states(self) -> int:
        return int(self.update.shape[0])

    def start(self, world_state: int) -> int:
        """The product state of a run that starts in `world_state`."""
        monitor = int(self.initial[self.letter[world_state]])
        return int(self.index[world_state, monitor])

    def step(self, product_state: int, action: int, next_world_state: int) -> int:
        """The product state after `action` from `product_state` lands in `next_world_state`."""
        monitor = int(self.update[self.monitor_state[product_state], self.letter[next_world_state], action])
        return int(self.index[next_world_state, monitor])
