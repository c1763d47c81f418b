"""Graph searches over a world model's transition arrays, the one home every pass uses.

The compiler's hot paths: a predecessor index (compressed sparse rows, built by a counting
sort), level-synchronous backward search (distances, reachability), forward reachability and
the greatest fixed point of the safety game (`winning_region`, also the probabilistic pass's
zero set). Each is linear in the transitions, one numpy step per level, never a Python loop
per state.

Off the hot path, `witness_path` gives one concrete shortest path (for docs, tests and
explanations of small worlds) through networkx, where a graph library reads best and speed
does not matter.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from shieldlang.errors import DataError

#: Distance of a state from which the target cannot be reached.
UNREACHED = np.int64(1 << 40)

#: States per block of the blocked gathers below: a block's temporaries (the int32 successors
#: widened to intp by numpy, the gathered flags) stay in the cache instead of being 40 MB
#: arrays at 10 million states, and a whole-array `values[next_state]` with int32 indices is
#: about three times slower than the blocks.
BLOCK = 16384


def gather(values: np.ndarray, index: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """`values[index]` (index of any shape, first axis the states), gathered block by block of
    `BLOCK` rows (`np.take`, the same result as fancy indexing, negative indices included)."""
    values = np.asarray(values)
    if out is None:
        out = np.empty(index.shape + values.shape[1:], dtype=values.dtype)
    for low in range(0, index.shape[0], BLOCK):
        np.take(values, index[low : low + BLOCK], axis=0, out=out[low : low + BLOCK])
    return out


def possible_slots(probability: np.ndarray) -> np.ndarray:
    """bool [S, A, K]: the slots with a positive probability. A read-only broadcast of True
    when `probability` is itself a broadcast of one positive value (a grid without slip: every
    move certain), so the mask costs no memory (40 MB at 10 million states otherwise)."""
    probability = np.asarray(probability)
    if probability.size and not any(probability.strides) and probability.flat[0] > 0:
        return np.broadcast_to(np.True_, probability.shape)  # all_possible reads this back
    return probability > 0


def slots_any(flags: np.ndarray, next_state: np.ndarray, possible: np.ndarray) -> np.ndarray:
    """bool [S, A]: whether some possible slot of the pair leads into a `flags` state;
    `(possible & flags[next_state]).any(axis=2)` without its three [S, A, K] temporaries."""
    return _slots(flags, next_state, possible, every=False)


def slots_all(flags: np.ndarray, next_state: np.ndarray, possible: np.ndarray) -> np.ndarray:
    """bool [S, A]: whether every possible slot of the pair leads into a `flags` state;
    `(~possible | flags[next_state]).all(axis=2)` without its [S, A, K] temporaries."""
    return _slots(flags, next_state, possible, every=True)


def _slots(flags: np.ndarray, next_state: np.ndarray, possible: np.ndarray, every: bool) -> np.ndarray:
    """`slots_all` (every) or `slots_any`, block by block; an impossible slot counts for
    `every` and against `any`."""
    n_states, n_actions, n_slots = next_state.shape
    out = np.empty((n_states, n_actions), dtype=bool)
    flags = np.asarray(flags, dtype=bool)
    certain = all_possible(possible)
    reduce = np.all if every else np.any
    for low in range(0, n_states, BLOCK):
        if certain and n_slots == 1:
            np.take(flags, next_state[low : low + BLOCK, :, 0], out=out[low : low + BLOCK])
            continue
        hit = np.take(flags, next_state[low : low + BLOCK])
        if not certain:
            if every:
                hit |= ~possible[low : low + BLOCK]
            else:
                hit &= possible[low : low + BLOCK]
        reduce(hit, axis=2, out=out[low : low + BLOCK])
    return out


def all_possible(mask: np.ndarray) -> bool:
    """Whether `mask` is `possible_slots`' broadcast of True: every slot possible, known in O(1)
    (a grid without slip), so the passes can leave the mask out."""
    return mask.size > 0 and not any(mask.strides) and bool(mask.flat[0])


def row_any(mask: np.ndarray) -> np.ndarray:
    """bool [S]: whether any entry of each row of a bool [S, A] holds; an OR of its A columns
    (`mask.any(axis=1)` is about ten times slower on rows this short)."""
    n_rows, n_columns = mask.shape
    if n_columns == 0 or n_columns > 64:
        return np.asarray(mask.any(axis=1))
    out = mask[:, 0].copy()
    for column in range(1, n_columns):
        out |= mask[:, column]
    return out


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
            # Several sources into one target: rank them by a sort of the block (unstable:
            # every user reads the slots into a target as a set, and it is 5x faster).
            order = np.argsort(targets)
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
        self.scratch = np.zeros(size, dtype=np.int32)  # ranks: positions in one call's array

    def __call__(self, values: np.ndarray) -> np.ndarray:
        if values.size < 2:
            return values
        if values.size > np.iinfo(np.int32).max:
            return np.unique(values)
        rank = np.arange(values.size, dtype=np.int32)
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


def backward_reachable(next_state: np.ndarray, step: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """bool [S]: states with a path to a `targets` state through the slots where `step` holds
    (targets themselves included)."""
    preds = PredecessorIndex.build(next_state, step)
    return backward_levels(preds, np.asarray(targets, dtype=bool), next_state.shape[0]) < UNREACHED


def forward_reachable(next_state: np.ndarray, step: np.ndarray, start: np.ndarray) -> np.ndarray:
    """bool [S]: states reachable from `start` through the slots where `step` holds.

    Level by level (a grid has a level per step of its diameter, thousands of them), each state
    expanded once. One array `owner` is both the seen set and the dedupe: -1 for a state not
    seen yet; a state found at a level is stamped with a number no other candidate of any
    level gets, so the candidates of a level that read their own stamp back are the new states,
    each once. The frontier's successors are read from `next_state` and `step` rows directly
    (no successor table: it would be 16 bytes per pair, 160 MB at 10 million states)."""
    n_states = next_state.shape[0]
    successors = next_state.reshape(n_states, -1)
    allowed = np.asarray(step, dtype=bool).reshape(n_states, -1)
    wide = n_states * successors.shape[1] >= np.iinfo(np.int32).max
    stamp_type = np.int64 if wide else np.int32
    owner: np.ndarray = np.full(n_states, -1, dtype=stamp_type)
    owner[np.asarray(start, dtype=np.int64)] = 0
    frontier = np.flatnonzero(owner == 0)  # the starts, each once (np.unique would import numpy.ma: 8 ms)
    stamps = np.arange(1, 1 + max(1024, 4 * successors.shape[1] * frontier.size), dtype=stamp_type)
    base = 0
    while frontier.size:
        found = successors.take(frontier, axis=0).reshape(-1)
        fresh = allowed.take(frontier, axis=0).reshape(-1)
        fresh &= owner.take(found) < 0
        found = found[fresh]
        if found.size > stamps.size:
            stamps = np.arange(1, 1 + 2 * found.size, dtype=stamp_type)
        mine = stamps[: found.size] + base
        base += found.size
        owner[found] = mine
        frontier = found[owner.take(found) == mine]
    reached: np.ndarray = owner >= 0
    return reached


#: `forced_in` of a state in the winning region: no violation can be forced from it.
FORCED_NEVER = -1


def forcing_levels(
    next_state: np.ndarray,
    possible: np.ndarray,
    terminal: np.ndarray,
    bad: np.ndarray,
    forbidden: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """`(winning, forced_in)`: the winning region (`winning_region`) and, from the same
    worklist, int32 [S] `forced_in`: -1 in the winning region, 0 on bad states, else the
    number of moves within which the world can force a violation however the robot plays.

    The worklist removes states level by level: a state leaves in round k exactly when every
    action violates at once (round 1) or has a successor that left in a round < k, and one a
    successor that left in round k - 1; that is the max-min definition of docs/design.md, so
    the level is recorded as the state leaves (one store per removed state).
    """
    winning, forced_in, _ = safety_game(next_state, possible, terminal, bad, forbidden)
    return winning, forced_in


def safety_game(
    next_state: np.ndarray,
    possible: np.ndarray,
    terminal: np.ndarray,
    bad: np.ndarray,
    forbidden: np.ndarray,
    one_step_safe: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """`forcing_levels`, and the pairs that keep the game won: bool [S, A], in the winning
    region's rows, whether the pair is not forbidden and all its possible successors stay in
    it (other rows are not kept up to date); None where the worklist could not keep them
    exact (a long cascade, whose index leaves terminal states' pairs out). `one_step_safe`
    (not forbidden, no possible successor in `bad`) is where the worklist starts: it saves a
    pass over every slot."""
    forced_in = np.full(next_state.shape[0], FORCED_NEVER, dtype=np.int32)
    forced_in[np.asarray(bad, dtype=bool)] = 0
    winning, good = _worklist(next_state, possible, terminal, bad, forbidden, forced_in, one_step_safe)
    return winning, forced_in, good


def _row_counts(mask: np.ndarray) -> np.ndarray:
    """int [S]: how many entries of each row of a bool [S, A] hold, int8 when A <= 127 (1
    byte per state, not 8). A sum of its A columns: `np.count_nonzero(axis=1)` is about ten
    times slower on rows this short."""
    n_rows, n_columns = mask.shape
    if n_columns > 127:
        return np.count_nonzero(mask, axis=1)
    counts = np.zeros(n_rows, dtype=np.int8)
    for column in range(n_columns):
        counts += mask[:, column].view(np.int8)
    return counts


def winning_region(
    next_state: np.ndarray,
    possible: np.ndarray,
    terminal: np.ndarray,
    bad: np.ndarray,
    forbidden: np.ndarray,
) -> np.ndarray:
    """bool [S]: the winning region (`forcing_levels` without the levels)."""
    return _worklist(next_state, possible, terminal, bad, forbidden, None)[0]


def _worklist(
    next_state: np.ndarray,
    possible: np.ndarray,
    terminal: np.ndarray,
    bad: np.ndarray,
    forbidden: np.ndarray,
    forced_in: np.ndarray | None,
    one_step_safe: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """The greatest set `W` outside `bad` where every non-terminal state has an action, not
    forbidden, all of whose possible successors are in `W` (terminal states outside `bad`
    always belong).

    Backward worklist: a pair is *good* while it is allowed and all its successors are in
    `W`; a state keeps a count of its good pairs. Removing a frontier of states turns the
    still-good pairs leading into it bad (found through the predecessor index), lowers their
    states' counts, and the states whose count reaches 0 form the next frontier. Every slot is
    looked at once, so the work is linear in the transitions.

    Most worlds lose only a few isolated states whose removal ends the cascade at once, so the
    first frontier is handled by one whole-array pass; only when the cascade goes on is the
    predecessor index built (also linear): at most one pass plus the index, never repeated
    sweeps.
    """
    n_states, n_actions, _ = next_state.shape
    winning = ~np.asarray(bad, dtype=bool)
    if one_step_safe is not None:  # every successor outside `bad`, not forbidden: good in W = ~bad
        pair_good = np.array(one_step_safe, dtype=bool)
    else:
        pair_good = slots_all(winning, next_state, possible)
        np.greater(pair_good, forbidden, out=pair_good)  # pair_good & ~forbidden, in place
    good_count = _row_counts(pair_good)
    removable = winning & ~terminal
    frontier = np.flatnonzero(removable & (good_count == 0))
    if frontier.size == 0:
        return winning, pair_good
    winning[frontier] = False
    if forced_in is not None:
        forced_in[frontier] = 1

    # The first frontier, by one pass: the good pairs with a slot into it become bad.
    into = np.zeros(n_states, dtype=bool)
    into[frontier] = True
    hit = slots_any(into, next_state, possible)
    hit &= pair_good
    np.greater(pair_good, hit, out=pair_good)  # pair_good & ~hit
    good_count -= _row_counts(hit)
    frontier = np.flatnonzero(winning & removable & (good_count == 0))
    if frontier.size == 0:
        return winning, pair_good
    winning[frontier] = False
    if forced_in is not None:
        forced_in[frontier] = 2

    # The cascade goes on: index the slots that can still change a count (from a non-terminal
    # state still in W, through a good pair, into a removable state) and follow it frontier by
    # frontier. Terminal states never leave W, so their pairs need no counting.
    relevant = gather(removable, next_state)
    relevant &= possible
    relevant &= (pair_good & (removable & winning)[:, None])[:, :, None]
    preds = PredecessorIndex.build(next_state, relevant)
    pair_good_flat = pair_good.reshape(-1)
    pair_dedupe = Deduper(n_states * n_actions) if next_state.shape[2] > 1 else None
    state_dedupe = Deduper(n_states)
    level = 2
    while frontier.size:
        level += 1
        pairs = preds.pairs_into(frontier)
        pairs = pairs[pair_good_flat[pairs]]
        if pairs.size == 0:
            break
        if pair_dedupe is not None:
            pairs = pair_dedupe(pairs)  # a pair with two slots into the frontier loses one count
        pair_good_flat[pairs] = False
        sources = pairs // n_actions
        np.subtract.at(good_count, sources, good_count.dtype.type(1))  # its own dtype: numpy's fast path
        frontier = state_dedupe(sources[(good_count[sources] == 0) & winning[sources]])
        winning[frontier] = False
        if forced_in is not None:
            forced_in[frontier] = level
    return winning, None


#: Largest world `witness_path` builds a graph of: it is for explanations, docs and tests.
WITNESS_LIMIT = 100_000


def witness_path(next_state: np.ndarray, step: np.ndarray, source: int, targets: np.ndarray) -> list[int] | None:
    """One shortest path `[source, ..., target]` to a `targets` state through the slots where
    `step` holds (fewest moves, ties broken by networkx's breadth-first order), or None if
    there is none.

    A networkx graph of the world: clear and independent of the numpy searches above (a test
    holds `backward_levels` to it), and meant for small worlds: DataError beyond
    `WITNESS_LIMIT` states.
    """
    import networkx as nx

    n_states = int(next_state.shape[0])
    if n_states > WITNESS_LIMIT:
        raise DataError(
            f"witness_path is for small worlds: this one has {n_states} states (at most {WITNESS_LIMIT})",
            hint="use backward_levels for distances in large worlds",
        )
    goals = np.flatnonzero(np.asarray(targets, dtype=bool))
    if not 0 <= source < n_states or goals.size == 0:
        return None
    sources = np.nonzero(step)[0]
    graph = nx.DiGraph()
    graph.add_nodes_from(range(n_states))
    graph.add_edges_from(zip(sources.tolist(), next_state[step].tolist()))
    # One sink behind every target: a single breadth-first search finds the nearest.
    sink = n_states
    graph.add_edges_from((int(t), sink) for t in goals)
    try:
        path: Sequence[int] = nx.shortest_path(graph, int(source), sink)
    except nx.NetworkXNoPath:
        return None
    return [int(s) for s in path[:-1]]
