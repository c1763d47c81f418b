"""`Shield.decide_batch`'s engine: per-pair tables, then the rows in cache-sized blocks.

A row's result depends only on its (state, proposal) pair and on one comparison, Q[p] >= Q[a]
(p the preferred action, a the action before the preference part), so every field of the
result is precomputed per (pair, comparison) as one 8-byte record, and a row costs three
gathers: its pair's two compared actions, its two Q-values, its record. Rows whose unsafe
proposal is replaced at random first move to the pair of the action drawn.

Numpy makes a pass over the rows per operation. Over a million rows each pass streams its
temporaries through main memory; over a block of `BLOCK_ROWS` rows they stay in the core's
cache, which makes the whole batch about twice as fast. Blocks are independent but for the
random draws, so large batches are split across threads (numpy releases the GIL inside each
pass); a block draws its random numbers only after the block before it has drawn, so the
results are those of one pass over all rows in order, however many threads ran.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from concurrent.futures import ThreadPoolExecutor

#: `Decision.kind` values, in the order of their codes in `BatchDecision.kind`.
KINDS: tuple[str, ...] = ("kept", "unsafe", "preferred", "no_safe_action")
KEPT, UNSAFE, PREFERRED, NO_SAFE_ACTION = range(4)

#: `Decision.explanation_kind` values, in the order of their codes (0 is "no explanation").
EXPLANATION_KINDS: tuple[str | None, ...] = (None, "unsafe", "preferred", "blocked")
NO_EXPLANATION, EXPLAIN_UNSAFE, EXPLAIN_PREFERRED, EXPLAIN_BLOCKED = range(4)

#: Rows per block: a block's temporaries (about 40 bytes a row) fit in a core's L2 cache,
#: and numpy's fixed cost per call (about 1 us, 25 calls a block) stays small beside its work.
BLOCK_ROWS = 32768


@dataclass(frozen=True, eq=False)
class BatchTables:
    """What `decide_batch` gathers from, per (state, proposal) pair (S * A pairs)."""

    n_actions: int
    n_action_type: type[np.signedinteger[Any]]  # the dtype of `action` and `preferred`
    record: np.dtype[Any]  # the fields of one row's result, 8 bytes while A < 128
    with_q: np.ndarray  # [S * A * 2] raw records, by (pair, Q[p] >= Q[a])
    without_q: np.ndarray  # [S * A] raw records, when no Q-values are given
    compare: np.ndarray  # [S * A, 2] intp: the two actions whose Q-values a pair compares
    replaced: np.ndarray  # [S * A] bool: the proposal is unsafe and some action is safe
    unsafe_word: np.ndarray  # [S * A] int32: a replaced row's kind, explanation and rule (the one its proposal breaks)
    n_safe: np.ndarray  # [S * A] float32: the number of safe actions of the pair's state
    first_pair: np.ndarray  # [S * A] int32 or intp: the pair (state, 0) of the pair's state
    kth_safe_pair: np.ndarray  # [S * A]: (state, k) -> the pair of the state's k-th safe action


def batch_record(action_type: type[np.signedinteger[Any]]) -> tuple[np.dtype[Any], np.dtype[Any]]:
    """One row of a `decide_batch` result, and a plain dtype of its size for `take` (a
    gather of int64 words is faster than one of structured records)."""
    size = np.dtype(action_type).itemsize
    tail = _tail(size)
    itemsize = 8 if tail == 4 else 16
    record = np.dtype(
        {
            "names": ["action", "preferred", "kind", "explanation", "rule"],
            "formats": [action_type, action_type, np.int8, np.int8, np.int16],
            "offsets": [0, size, tail, tail + 1, tail + 2],
            "itemsize": itemsize,
        }
    )
    raw = np.dtype(np.int64) if itemsize == 8 else np.dtype((np.void, itemsize))
    return record, raw


def _tail(action_size: int) -> int:
    """Where kind, explanation and rule start in a record: one aligned 32-bit word after the
    two actions, so a replaced row's three fields are one store."""
    return 4 if 2 * action_size <= 4 else 8


def build_batch_tables(
    safe: np.ndarray,
    preferred: np.ndarray,
    violation: np.ndarray,
    preference_rule: np.ndarray,
    explain: bool,
    action_type: type[np.signedinteger[Any]],
) -> BatchTables:
    """Whole-array numpy over the S * A pairs, once per shield.

    `compare[pair]` names the two actions to compare: (a, a) where the comparison cannot
    change anything (p missing or unsafe, p == a, a unsafe).
    """
    n_states, n_actions = safe.shape
    a = np.broadcast_to(np.arange(n_actions)[None, :], safe.shape)
    p = np.broadcast_to(preferred[:, None], safe.shape)
    p_safe_state = (preferred >= 0) & safe[np.arange(n_states), np.maximum(preferred, 0)]
    p_safe = np.broadcast_to(p_safe_state[:, None], safe.shape)
    ok, some = safe, np.broadcast_to(np.asarray(safe.any(axis=1))[:, None], safe.shape)
    swappable = ok & p_safe & (p != a)
    explain_code = int(explain)
    blocked = (p >= 0) & ~p_safe & (p != a)
    kind = np.where(ok, KEPT, np.where(some, UNSAFE, NO_SAFE_ACTION))
    explanation = np.where(~ok & some, EXPLAIN_UNSAFE, np.where(blocked, EXPLAIN_BLOCKED, NO_EXPLANATION)) * explain_code
    rule = np.where(ok, -1, violation)
    record, raw = batch_record(action_type)
    with_q = np.zeros((n_states, n_actions, 2), dtype=record)
    fields = {
        "action": (a, np.where(swappable, p, a)),
        "preferred": (p, p),
        "kind": (kind, np.where(swappable, PREFERRED, kind)),
        "explanation": (explanation, np.where(swappable, EXPLAIN_PREFERRED * explain_code, explanation)),
        "rule": (rule, np.where(swappable, preference_rule[:, None], rule)),
    }
    for name, (lost, won) in fields.items():
        with_q[name][..., 0] = lost
        with_q[name][..., 1] = won
    without_q = with_q[..., 0].copy()  # no Q-values: nothing is compared, preferred or blocked
    without_q["preferred"] = -1
    without_q["explanation"] *= without_q["explanation"] != EXPLAIN_BLOCKED
    compare = np.empty((n_states * n_actions, 2), dtype=np.intp)
    compare[:, 0] = np.where(swappable, p, a).ravel()
    compare[:, 1] = a.ravel()
    pair_type = np.int32 if n_states * n_actions < 2**31 else np.intp
    first_pair = np.repeat(np.arange(0, n_states * n_actions, n_actions, dtype=pair_type), n_actions)
    order = np.argsort(~safe, axis=1, kind="stable").astype(pair_type)  # safe actions first, in index order
    return BatchTables(
        n_actions=n_actions,
        n_action_type=action_type,
        record=record,
        with_q=with_q.ravel().view(raw),
        without_q=without_q.ravel().view(raw),
        compare=compare,
        replaced=(~ok & some).ravel(),
        unsafe_word=_unsafe_words(rule, explain_code),
        n_safe=np.repeat(safe.sum(axis=1).astype(np.float32), n_actions),
        first_pair=first_pair,
        kth_safe_pair=order.ravel() + first_pair,
    )


class Outputs:
    """Hands `decide_rows` the buffer its records go to, the last one again when nothing
    else holds it any more.

    A fresh [N] result costs a page fault per 4 KiB page on its first write (the allocator
    gives a large block back to the system when it is freed and maps a new one for the next):
    at a million rows that is as long as the whole decision. A loop that decides a batch,
    reads it and decides the next gets the same pages back instead. A buffer is reused only
    when no array, view or memoryview of it is left outside (its reference count says so),
    so a result that is kept is never written over; the last buffer stays allocated (8 bytes
    a row) until the next batch or the shield goes."""

    def __init__(self) -> None:
        self._spare: np.ndarray | None = None
        self._lock = threading.Lock()

    def take(self, n: int, dtype: np.dtype[Any]) -> np.ndarray:
        with self._lock:
            if self._spare is not None and self._references() == _ALONE:  # counted before any local holds it
                spare = self._spare
                if spare.dtype == dtype and spare.shape[0] >= n:
                    return spare[:n]
                del spare
            self._spare = None
            if n < _REUSED_ROWS:
                return np.empty(n, dtype=dtype)
            fresh = self._spare = np.empty(n, dtype=dtype)
            return fresh

    def _references(self) -> int:
        """The spare buffer's reference count, as this call sees it: `_ALONE` (measured the
        same way on a buffer nobody else has) unless a result or a view of one holds it."""
        return sys.getrefcount(self._spare)


#: Results from this many rows on are worth a buffer kept for the next batch.
_REUSED_ROWS = 4096


def _alone() -> int:
    outputs = Outputs()
    outputs._spare = np.empty(1)
    return outputs._references()


#: `Outputs._references()` of a buffer held by its `Outputs` alone (measured, not assumed:
#: how many references the call itself adds is the interpreter's business).
_ALONE = _alone()


def _unsafe_words(rule: np.ndarray, explain_code: int) -> np.ndarray:
    """Per pair, the last 32-bit word of the record of a row whose unsafe proposal was
    replaced: kind unsafe, the unsafe explanation (if explanations are on), the proposal's
    rule; laid out by a record of those three fields, so the bytes match on any machine."""
    word = np.empty(
        rule.size,
        dtype=np.dtype(
            {"names": ["kind", "explanation", "rule"], "formats": [np.int8, np.int8, np.int16], "offsets": [0, 1, 2], "itemsize": 4}
        ),
    )
    word["kind"] = UNSAFE
    word["explanation"] = EXPLAIN_UNSAFE * explain_code
    word["rule"] = rule.ravel()
    return word.view(np.int32)


@dataclass
class ComparedNaN:
    """Rows that compared a NaN Q-value: the first one (row, state, the two actions) and how many."""

    row: int
    state: int
    actions: tuple[int, int]
    count: int


def decide_rows(
    tables: BatchTables,
    rng: np.random.Generator,
    states: np.ndarray,
    proposed: np.ndarray,
    q: np.ndarray | None,
    threads: int | None = None,
    outputs: Outputs | None = None,
) -> tuple[np.ndarray, ComparedNaN | None]:
    """Every row's result record ([N] of `tables.record`), and the rows that compared a NaN.

    `states` and `proposed` are checked index vectors, `q` is [N, A] real or None; the
    records are written into a buffer from `outputs` (a fresh one without). `threads`: at
    most this many (None: `default_threads()`) for a batch of more than one block.
    """
    n = states.shape[0]
    n_actions = tables.n_actions
    raw = tables.with_q.dtype
    out = np.empty(n, dtype=raw) if outputs is None else outputs.take(n, raw)
    flat_q = None if q is None else np.ascontiguousarray(q).reshape(-1)
    offsets = _row_offsets(n_actions)
    tail_word = _tail(np.dtype(tables.n_action_type).itemsize) // 4  # the 32-bit word of kind, explanation, rule
    n_blocks = -(-n // BLOCK_ROWS)
    workers = 1 if n_blocks < 2 else min(n_blocks, default_threads() if threads is None else threads)
    turn = _Turns() if workers > 1 else _IN_ORDER
    nans: list[tuple[int, ComparedNaN]] = []

    def block(index: int) -> None:
        lo = index * BLOCK_ROWS
        hi = min(lo + BLOCK_ROWS, n)
        m = hi - lo
        pair = np.multiply(states[lo:hi], n_actions, dtype=np.intp, casting="unsafe")
        np.add(pair, proposed[lo:hi], out=pair, casting="unsafe")
        # Every index below is in range by construction (states and proposals are checked).
        rows = np.flatnonzero(tables.replaced.take(pair))  # unsafe proposal, some safe action exists
        broken: np.ndarray | None = None
        if rows.size:
            row_pairs = pair.take(rows)
            with turn(index):  # the draws in row order, block after block
                pick = rng.random(rows.size)
            pick *= tables.n_safe.take(row_pairs)
            kth = pick.astype(np.intp)
            kth += tables.first_pair.take(row_pairs)
            pair[rows] = tables.kth_safe_pair.take(kth)
            broken = tables.unsafe_word.take(row_pairs)
        else:
            turn.skip(index)
        target = out[lo:hi]
        if flat_q is None:
            tables.without_q.take(pair, out=target)
        else:
            # Q[p] >= Q[a] for the pair (after the replacement), then its record for the outcome.
            index_q = tables.compare.take(pair, axis=0).reshape(-1)
            index_q += offsets[: 2 * m]
            both = flat_q[lo * n_actions : hi * n_actions].take(index_q).reshape(m, 2)
            if both.dtype.kind == "f" and np.isnan(both.max()):  # a NaN propagates through max
                found = _compared_nan(tables, pair, both, states[lo:hi], lo)
                if found is not None:
                    nans.append((index, found))
            pair += pair
            pair += np.greater_equal(both[:, 0], both[:, 1])
            tables.with_q.take(pair, out=target)
        if broken is not None:  # a replaced row reports its own proposal: unsafe, and the rule it breaks
            target.view(np.int32).reshape(m, -1)[rows, tail_word] = broken

    _run_blocks(block, n_blocks, workers, turn)
    if not nans:
        return out, None
    nans.sort(key=lambda found: found[0])
    first = nans[0][1]
    first.count = sum(found.count for _, found in nans)
    return out, first


def _compared_nan(tables: BatchTables, pair: np.ndarray, both: np.ndarray, states: np.ndarray, lo: int) -> ComparedNaN | None:
    """The block's rows that compared a NaN (rows that compare nothing may hold NaN)."""
    actions = tables.compare.take(pair, axis=0)
    rows = np.flatnonzero((actions[:, 0] != actions[:, 1]) & np.isnan(both).any(axis=1))
    if rows.size == 0:
        return None
    i = int(rows[0])
    return ComparedNaN(lo + i, int(states[i]), (int(actions[i, 0]), int(actions[i, 1])), int(rows.size))


_OFFSETS: dict[int, np.ndarray] = {}


def _row_offsets(n_actions: int) -> np.ndarray:
    """[2 * BLOCK_ROWS] intp: row * A twice per row, where a block's rows start in its flat
    Q-values (the same for every block, so built once per number of actions)."""
    offsets = _OFFSETS.get(n_actions)
    if offsets is None or offsets.shape[0] != 2 * BLOCK_ROWS:
        offsets = _OFFSETS[n_actions] = np.repeat(np.arange(0, BLOCK_ROWS * n_actions, n_actions, dtype=np.intp), 2)
    return offsets


class _Turns:
    """Hands the random draws to blocks in block order: `with turn(j):` waits until every
    block before j has drawn (or skipped its draw), draws, and passes the turn on."""

    def __init__(self) -> None:
        self._next = 0
        self._changed = threading.Condition()
        self.failed = False

    def __call__(self, index: int) -> contextlib.AbstractContextManager[None]:
        return _Turn(self, index)

    def wait(self, index: int) -> None:
        with self._changed:
            while self._next != index and not self.failed:
                self._changed.wait()
            if self.failed:
                raise _Abandoned

    def done(self, index: int) -> None:
        with self._changed:
            self._next = index + 1
            self._changed.notify_all()

    def skip(self, index: int) -> None:
        self.wait(index)
        self.done(index)

    def fail(self) -> None:
        with self._changed:
            self.failed = True
            self._changed.notify_all()


class _InOrder(_Turns):
    """The turns of blocks run one after another in this thread: always theirs."""

    def __init__(self) -> None:
        self.failed = False

    def __call__(self, index: int) -> contextlib.AbstractContextManager[None]:
        return contextlib.nullcontext()

    def skip(self, index: int) -> None:
        pass


_IN_ORDER = _InOrder()


class _Turn:
    """`with turns(j):` waits for block j's turn, and passes it on at the end."""

    def __init__(self, turns: _Turns, index: int) -> None:
        self._turns = turns
        self._index = index

    def __enter__(self) -> None:
        self._turns.wait(self._index)

    def __exit__(self, *exc: object) -> None:
        self._turns.done(self._index)


class _Abandoned(Exception):
    """Another block failed; this one stops (the caller sees that block's error)."""


def _run_blocks(block: Callable[[int], None], n_blocks: int, workers: int, turns: _Turns) -> None:
    """Blocks 0..n_blocks-1, claimed in order by `workers` threads (this thread one of them)."""
    if workers <= 1:
        for index in range(n_blocks):
            block(index)
        return
    claims = itertools.count()  # next() on a count is atomic under the GIL
    errors: list[BaseException] = []

    def work() -> None:
        try:
            for index in iter(claims.__next__, None):
                if index >= n_blocks or turns.failed:
                    return
                block(index)
        except _Abandoned:
            return
        except BaseException as error:  # noqa: BLE001 - handed to the caller below
            errors.append(error)
            turns.fail()

    pool = _pool(workers - 1)
    helpers = [pool.submit(work) for _ in range(workers - 1)]
    work()
    for helper in helpers:
        helper.result()
    if errors:
        raise errors[0]


_POOL: tuple[int, int, ThreadPoolExecutor] | None = None  # (process id, threads, pool)
_POOL_LOCK = threading.Lock()


def _pool(size: int) -> ThreadPoolExecutor:
    """A pool of at least `size` threads, made on first use and again after a fork (a
    forked child has the pool's object but none of its threads)."""
    global _POOL
    # Imported here: only a batch of several blocks on threads needs it, and every command
    # that imports the shield would pay its 6 ms.
    from concurrent.futures import ThreadPoolExecutor

    with _POOL_LOCK:
        if _POOL is None or _POOL[0] != os.getpid() or _POOL[1] < size:
            if _POOL is not None and _POOL[0] == os.getpid():
                _POOL[2].shutdown(wait=False)  # a larger one replaces it
            _POOL = (os.getpid(), size, ThreadPoolExecutor(max_workers=size, thread_name_prefix="decide_batch"))
        return _POOL[2]


def default_threads() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1
