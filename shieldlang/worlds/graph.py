"""Graph searches over a world model's transition arrays, shared by every pass.

The compiler's hot paths: a predecessor index (compressed sparse rows, built by a counting
sort), level-synchronous backward search, forward reachability. Each is linear in the
transitions, one numpy step per level, never a Python loop per state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Distance of a state from which the target cannot be reached.
UNREACHED = np.int64(1 << 40)


@dataclass(frozen=True, eq=False)
class PredecessorIndex:
    """Incoming transition slots of every state, compressed-sparse-row.

    `pair[indptr[t]:indptr[t + 1]]` are the flat pair indices `s * A + a` with a slot leading
    to `t`. Built once by a counting sort (linear); each lookup touches only the slots asked
    for.
    """

    indptr: np.ndarray  # int64 [S + 1]
    pair: np.ndarray  # int64 [m]
    n_actions: int

    @classmethod
    def build(cls, next_state: np.ndarray, mask: np.ndarray) -> PredecessorIndex:
        """The index of the slots `(s, a, k)` where `mask` holds, self-loops left out (no
        fixed point or shortest path needs them)."""
        n_states, n_actions, n_succ = next_state.shape
        counts = np.zeros(n_states, dtype=np.int64)
        state = np.arange(n_states, dtype=next_state.dtype)
        blocks: list[tuple[int, np.ndarray, np.ndarray, np.ndarray | None]] = []
        # One block per (action, slot): a loop over actions, each block whole-array. In a
        # block the sources are increasing; when the targets are too (a grid's moves), each
        # target occurs once and its position is just the next free one.
        for a in range(n_actions):
            for k in range(n_succ):
                sources = np.flatnonzero(mask[:, a, k] & (next_state[:, a, k] != state))
                targets = next_state[sources, a, k].astype(np.int64)
                if targets.size < 2 or bool((targets[1:] > targets[:-1]).all()):
                    counts[targets] += 1
                    blocks.append((a, sources, targets, None))
                else:
                    block = np.bincount(targets, minlength=n_states)
                    counts += block
                    blocks.append((a, sources, targets, block))
        indptr = np.zeros(n_states + 1, dtype=np.int64)
        np.cumsum(counts, out=indptr[1:])
        pair = np.empty(int(indptr[-1]), dtype=np.int64)
        fill = indptr[:-1].copy()
        for a, sources, targets, block_counts in blocks:
            if sources.size == 0:
                continue
            if block_counts is None:
                pair[fill[targets]] = sources * n_actions + a
                fill[targets] += 1
                continue
            # Several sources into one target: rank them by a (stable) sort of the block.
            order = np.argsort(targets, kind="stable")
            sources, targets = sources[order], targets[order]
            first = np.flatnonzero(np.r_[True, targets[1:] != targets[:-1]])
            run = np.repeat(first, np.diff(np.r_[first, targets.size]))
            pair[fill[targets] + (np.arange(targets.size) - run)] = sources * n_actions + a
            fill += block_counts
        return cls(indptr=indptr, pair=pair, n_actions=n_actions)

    def pairs_into(self, states: np.ndarray) -> np.ndarray:
        """Flat pair indices of every slot into any of `states` (with repeats)."""
        starts = self.indptr[states]
        lengths = self.indptr[states + 1] - starts
        total = int(lengths.sum())
        if total == 0:
            return np.empty(0, dtype=np.int64)
        offsets = np.cumsum(lengths) - lengths
        index = np.repeat(starts - offsets, lengths) + np.arange(total, dtype=np.int64)
        return self.pair[index]

    def sources_of(self, states: np.ndarray) -> np.ndarray:
        return self.pairs_into(states) // self.n_actions


class Deduper:
    """Drop repeats from small index arrays in O(length), with a scratch array of size S
    (np.unique sorts; this is what keeps a long chain of tiny frontiers cheap)."""

    def __init__(self, size: int) -> None:
        self.scratch = np.zeros(size, dtype=np.int64)

    def __call__(self, values: np.ndarray) -> np.ndarray:
        if values.size < 2:
            return values
        rank = np.arange(values.size, dtype=np.int64)
        self.scratch[values] = rank
        return values[self.scratch[values] == rank]


def backward_levels(preds: PredecessorIndex, sources: np.ndarray, n_states: int) -> np.ndarray:
    """int64 [S]: fewest steps from each state to `sources` along the index's slots
    (level-synchronous BFS, one numpy step per level, each slot looked at once); `UNREACHED`
    where there is no path."""
    distance = np.full(n_states, UNREACHED, dtype=np.int64)
    frontier = np.flatnonzero(sources)
    distance[frontier] = 0
    dedupe = Deduper(n_states)
    level = 0
    while frontier.size:
        level += 1
        found = preds.sources_of(frontier)
        found = dedupe(found[distance[found] == UNREACHED])
        distance[found] = level
        frontier = found
    return distance


def forward_reachable(next_state: np.ndarray, step: np.ndarray, start: np.ndarray) -> np.ndarray:
    """bool [S]: states reachable from `start` through the slots where `step` holds."""
    n_states = next_state.shape[0]
    successors = np.where(step, next_state, -1).reshape(n_states, -1)
    seen = np.zeros(n_states, dtype=bool)
    frontier = np.unique(np.asarray(start, dtype=np.int64))
    seen[frontier] = True
    dedupe = Deduper(n_states)
    while frontier.size:
        found = successors[frontier].reshape(-1)
        found = found[found >= 0]
        found = dedupe(found[~seen[found]])
        seen[found] = True
        frontier = found
    return seen
