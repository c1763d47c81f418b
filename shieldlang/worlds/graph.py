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
    combine = np.logical_and if every else np.logical_or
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
        if n_slots == 0 or n_slots > 64:
            (np.all if every else np.any)(hit, axis=2, out=out[low : low + BLOCK])
            continue
        # An AND / OR of the K slot columns: `all` / `any` over a last axis this short runs
        # about four times slower (their inner loop is K elements long).
        block = out[low : low + BLOCK]
        np.copyto(block, hit[:, :, 0])
        for slot in range(1, n_slots):
            combine(block, hit[:, :, slot], out=block)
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


#: Lookups a predecessor index whose slots need a sort answers by a scan of every slot before
#: it sorts them: a scan costs about a ninth of the sort (1.1 against 10 ms on 1.2 M random
#: slots), so a cascade of two or three frontiers (most worlds) never sorts and a long one (a
#: search across the world) pays about a third more than the sort alone.
SCAN_BUDGET = 3

#: States at the head of each (action, slot) block whose targets tell, before any other work,
#: that the block needs a sort (they do not increase), so the index is put off.
HEAD = 1024


class PredecessorIndex:
    """Incoming transition slots of every state, compressed-sparse-row.

    `pair[indptr[t]:indptr[t + 1]]` are the flat pair indices `s * A + a` with a slot leading
    to `t`. Built at once by a counting sort (linear) where each (action, slot) block's
    targets increase (a grid's moves). Otherwise the sort of the slots by target is put off
    until `SCAN_BUDGET` lookups have each scanned every slot instead (the index then reads
    `next_state`, which must not change meanwhile). Each lookup of the built index touches
    only the slots asked for.
    """

    def __init__(
        self,
        n_states: int,
        n_actions: int,
        indptr: np.ndarray | None = None,
        pair: np.ndarray | None = None,
        pending: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        self.n_states = n_states
        self.n_actions = n_actions
        self._indptr = indptr  # int64 [S + 1], None until sorted
        self._pair = pair  # int64 [m]
        self._pending = pending  # (next_state, slots to index without self-loops) until sorted
        self._scans = SCAN_BUDGET if pending is not None else 0

    @property
    def indptr(self) -> np.ndarray:
        return self._sorted()[0]

    @property
    def pair(self) -> np.ndarray:
        return self._sorted()[1]

    @classmethod
    def build(cls, next_state: np.ndarray, mask: np.ndarray) -> PredecessorIndex:
        """The index of the slots `(s, a, k)` where `mask` holds, self-loops left out (no
        fixed point or shortest path needs them)."""
        n_states, n_actions, _ = next_state.shape
        valid = mask & (next_state != np.arange(n_states, dtype=next_state.dtype)[:, None, None])
        if not _heads_increase(next_state, valid):
            return cls(n_states, n_actions, pending=(next_state, valid))
        indptr, pair = _csr(_blocks(next_state, valid), n_states, n_actions)
        return cls(n_states, n_actions, indptr=indptr, pair=pair)

    def _sorted(self) -> tuple[np.ndarray, np.ndarray]:
        """`(indptr, pair)`, sorted from the pending slots the first time."""
        if self._indptr is None or self._pair is None:
            if self._pending is None:
                raise ValueError("a PredecessorIndex needs its arrays or its pending slots")
            next_state, valid = self._pending
            self._indptr, self._pair = _csr(_blocks(next_state, valid), self.n_states, self.n_actions)
            self._pending = None
        return self._indptr, self._pair

    def pairs_into(self, states: np.ndarray) -> np.ndarray:
        """Flat pair indices of every slot into any of `states` (with repeats: a pair once per
        slot, and once more per repeat of its target in `states`; in no particular order)."""
        if self._pending is not None and self._scans > 0:
            self._scans -= 1
            return self._scan(states, *self._pending)
        indptr, pair = self._sorted()
        starts = indptr[states]
        lengths = indptr[states + 1] - starts
        total = int(lengths.sum())
        if total == 0:
            return np.empty(0, dtype=np.int64)
        offsets = np.cumsum(lengths) - lengths
        index = np.repeat(starts - offsets, lengths) + np.arange(total, dtype=np.int64)
        return pair[index]

    def _scan(self, states: np.ndarray, next_state: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """`pairs_into` by one pass over every slot (no index yet)."""
        states = np.asarray(states).reshape(-1)
        flags = np.zeros(self.n_states, dtype=bool)
        flags[states] = True
        hit = gather(flags, next_state)
        hit &= valid
        slots = np.flatnonzero(hit)
        pairs = slots // next_state.shape[2]
        if np.count_nonzero(flags) != states.size:  # a state asked for more than once
            times = np.bincount(states, minlength=self.n_states)
            pairs = np.repeat(pairs, times[next_state.reshape(-1)[slots]])
        return pairs

    def sources_of(self, states: np.ndarray) -> np.ndarray:
        return self.pairs_into(states) // self.n_actions


def _heads_increase(next_state: np.ndarray, valid: np.ndarray) -> bool:
    """Whether the targets of the first `HEAD` states' slots increase in every (action, slot)
    block: false says at once that some block needs a sort (a random world's first block)."""
    head_next, head_valid = next_state[:HEAD], valid[:HEAD]
    for a in range(next_state.shape[1]):
        for k in range(next_state.shape[2]):
            targets = head_next[:, a, k][head_valid[:, a, k]]
            if targets.size > 1 and not bool((targets[1:] > targets[:-1]).all()):
                return False
    return True


def _blocks(next_state: np.ndarray, valid: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, bool]]:
    """`(targets, pairs, targets increasing)` of the valid slots of each (action, slot) block:
    a loop over actions, each block whole-array. In a block the sources are increasing; when
    the targets are too (a grid's moves), each target occurs once."""
    n_actions, n_succ = next_state.shape[1:]
    blocks: list[tuple[np.ndarray, np.ndarray, bool]] = []
    for a in range(n_actions):
        for k in range(n_succ):
            sources = np.flatnonzero(valid[:, a, k])
            targets = next_state[:, a, k].take(sources).astype(np.int64)  # int64: faster indices
            sources *= n_actions
            sources += a
            blocks.append((targets, sources, targets.size < 2 or bool((targets[1:] > targets[:-1]).all())))
    return blocks


def _csr(blocks: list[tuple[np.ndarray, np.ndarray, bool]], n_states: int, n_actions: int) -> tuple[np.ndarray, np.ndarray]:
    """`(indptr, pair)` of the blocks' slots: a block whose targets increase by a counting
    sort (each target once: its position is the next free one), the others by one sort of
    `target << shift | pair` keys (a value sort, about twice as fast as an argsort, ties in
    any order: every user reads the slots into a target as a set)."""
    counts = np.zeros(n_states, dtype=np.int64)
    for targets, _, increasing in blocks:
        if increasing:
            counts[targets] += 1
    targets, pairs = _by_target([(t, p) for t, p, increasing in blocks if not increasing], n_states * n_actions)
    if targets.size:
        counts += np.bincount(targets, minlength=n_states)
    indptr = np.zeros(n_states + 1, dtype=np.int64)
    np.cumsum(counts, out=indptr[1:])
    if all(not increasing for _, _, increasing in blocks):  # the sorted slots are the index itself
        return indptr, pairs
    pair = np.empty(int(indptr[-1]), dtype=np.int64)
    fill = indptr[:-1].copy()
    for block_targets, block_pairs, increasing in blocks:
        if increasing:
            pair[fill[block_targets]] = block_pairs
            fill[block_targets] += 1
    if targets.size:  # after the increasing blocks' slots: its rank in its target's run
        first = np.flatnonzero(np.r_[True, targets[1:] != targets[:-1]])
        run = np.repeat(first, np.diff(np.r_[first, targets.size]))
        pair[fill[targets] + (np.arange(targets.size) - run)] = pairs
    return indptr, pair


def _by_target(blocks: list[tuple[np.ndarray, np.ndarray]], n_pairs: int) -> tuple[np.ndarray, np.ndarray]:
    """`(targets, pairs)` of all the blocks' slots, int64, sorted by target: one in-place sort
    of `target << shift | pair` keys; an argsort only where a key would not fit in 62 bits."""
    if not blocks:
        return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64)
    targets = np.concatenate([block[0] for block in blocks], dtype=np.int64)
    pairs = np.concatenate([block[1] for block in blocks], dtype=np.int64)
    shift = max(1, (n_pairs - 1).bit_length())
    if shift + int(targets.max()).bit_length() > 62:
        order = np.argsort(targets)
        return targets[order], pairs[order]
    targets <<= shift
    targets |= pairs
    targets.sort()
    np.bitwise_and(targets, (1 << shift) - 1, out=pairs)
    targets >>= shift
    return targets, pairs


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
    expanded once. The candidates of a level are filtered on a bool `unseen` array (1 byte per
    state, so the random reads of the thousands of levels mostly hit the cache), and the
    survivors deduplicated by stamping each with its position in `owner`: the last copy of a
    state to write reads its own position back, so every new state is kept once (`owner` is
    only read where this level just wrote, so it needs no initial values). The frontier's
    successors are read from `next_state` and `step` rows directly (no successor table: it
    would be 16 bytes per pair, 160 MB at 10 million states)."""
    n_states = next_state.shape[0]
    successors = next_state.reshape(n_states, -1)
    allowed = np.asarray(step, dtype=bool).reshape(n_states, -1)
    wide = n_states * successors.shape[1] >= np.iinfo(np.int32).max
    stamp_type = np.int64 if wide else np.int32
    unseen = np.ones(n_states, dtype=bool)
    unseen[np.asarray(start, dtype=np.int64)] = False
    frontier = np.flatnonzero(~unseen)  # the starts, each once (np.unique would import numpy.ma: 8 ms)
    owner = np.empty(n_states, dtype=stamp_type)
    stamps = np.arange(max(1024, 4 * successors.shape[1] * frontier.size), dtype=stamp_type)
    while frontier.size:
        found = successors.take(frontier, axis=0).reshape(-1)
        fresh = allowed.take(frontier, axis=0).reshape(-1)
        fresh &= unseen.take(found)
        found = found[fresh].astype(np.intp)  # indexed twice below: widened once, not per call
        if found.size > stamps.size:
            stamps = np.arange(2 * found.size, dtype=stamp_type)
        mine = stamps[: found.size]
        owner[found] = mine
        frontier = found[owner.take(found) == mine]
        unseen[frontier] = False
    reached: np.ndarray = ~unseen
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
