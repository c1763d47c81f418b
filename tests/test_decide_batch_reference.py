"""`decide_batch` against the reference in `tests/batch_reference.py`: exactly the same arrays
from the same seed, on random tables, Q-values with ties, integer Q-values and both switches,
cut into blocks and run on threads."""

from __future__ import annotations

import multiprocessing
import weakref
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldlang.errors import DataError
from shieldlang.runtime import batch
from shieldlang.runtime.shield import Shield
from shieldlang.tables.compiled import CompiledTables
from tests.batch_reference import reference_decide_batch
from tests.strategies import random_tables
from tests.test_shield import corridor


@settings(max_examples=80)
@given(random_tables(), st.data())
def test_decide_batch_is_the_reference(tables: CompiledTables, data: st.DataObject) -> None:
    n = data.draw(st.integers(0, 40))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    states = rng.integers(0, tables.n_states, n)
    proposed = rng.integers(0, tables.n_actions, n)
    q_kind = data.draw(st.sampled_from(["float", "ties", "int", "none"]))
    q: np.ndarray | None
    if q_kind == "float":
        q = rng.standard_normal((n, tables.n_actions))
    elif q_kind == "ties":
        q = rng.integers(-1, 2, (n, tables.n_actions)).astype(np.float32)
    elif q_kind == "int":
        q = rng.integers(-3, 3, (n, tables.n_actions)).astype(np.int16)
    else:
        q = None
    prefs, expl, seed = data.draw(st.booleans()), data.draw(st.booleans()), data.draw(st.integers(0, 99))
    fast = Shield(tables, preferences=prefs, explanations=expl, seed=seed)
    slow = Shield(tables, preferences=prefs, explanations=expl, seed=seed)
    for _ in range(2):  # twice: the second batch draws where the first left the generator
        batch = fast.decide_batch(states, proposed, q)
        expected = reference_decide_batch(slow, states, proposed, q)
        for name, values in expected.items():
            got = getattr(batch, name)
            assert got.shape == (n,), name
            assert np.array_equal(got, values), name
        assert batch.action.dtype == batch.preferred.dtype == np.int8
        assert (batch.kind.dtype, batch.rule.dtype, batch.explanation.dtype) == (np.int8, np.int16, np.int8)


@settings(max_examples=60)
@given(random_tables(), st.data())
def test_blocks_and_threads_change_nothing(tables: CompiledTables, data: st.DataObject) -> None:
    """Cut into tiny blocks and run on several threads, a batch is still the reference, row
    for row: the random draws are handed to the blocks in order (`batch._Turns`)."""
    n = data.draw(st.integers(0, 120))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    states = rng.integers(0, tables.n_states, n)
    proposed = rng.integers(0, tables.n_actions, n)
    q = rng.integers(-1, 2, (n, tables.n_actions)).astype(np.float64) if data.draw(st.booleans()) else None
    block_rows = data.draw(st.sampled_from([1, 3, 7, 32]))
    threads = data.draw(st.integers(1, 4))
    seed = data.draw(st.integers(0, 99))
    fast = Shield(tables, seed=seed)
    slow = Shield(tables, seed=seed)
    saved = batch.BLOCK_ROWS
    batch.BLOCK_ROWS = block_rows
    try:
        for _ in range(2):
            got = fast.decide_batch(states, proposed, q, threads=threads)
            expected = reference_decide_batch(slow, states, proposed, q)
            for name, values in expected.items():
                assert np.array_equal(getattr(got, name), values), name
    finally:
        batch.BLOCK_ROWS = saved


def test_the_first_compared_nan_of_any_block_is_the_one_reported(monkeypatch: pytest.MonkeyPatch) -> None:
    """Blocks finish in any order on threads; the error names the batch's first NaN row and
    counts them all."""
    shield = Shield(corridor())  # state 1 compares the preferred right with the proposed stay
    monkeypatch.setattr(batch, "BLOCK_ROWS", 4)
    n = 40
    q = np.zeros((n, shield.n_actions))
    q[[9, 17, 30], :] = np.nan
    for threads in (1, 2, 3):
        with pytest.raises(DataError, match=r"row 9: .*NaN \(3 rows like it\)"):
            shield.decide_batch(np.ones(n, dtype=np.int64), np.full(n, 2), q, threads=threads)


@pytest.mark.parametrize("threads", [0, -1, 1.5, True, "2"])
def test_threads_must_be_a_positive_integer(threads: object) -> None:
    shield = Shield(corridor())
    with pytest.raises(DataError, match="threads must be a positive integer"):
        shield.decide_batch([0], [0], threads=threads)  # type: ignore[arg-type]


@pytest.mark.parametrize("n_actions", [127, 128, 300])
def test_many_actions_take_the_wide_record(n_actions: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """From 128 actions on, actions are int16 and a row's record is 16 bytes: the replaced
    rows' fix-up writes the same 16-bit words there."""
    rng = np.random.default_rng(n_actions)
    n_states = 5
    safe = rng.random((n_states, n_actions)) < 0.5
    safe[0] = False  # a state with no safe action
    preferred = rng.integers(-1, n_actions, n_states).astype(np.int16)
    meta = {
        "format": "shieldlang/1",
        "name": "wide",
        "world": {"kind": "gym", "id": "Test-v0", "options": {}},
        "actions": [f"a{i}" for i in range(n_actions)],
        "safety_rules": ["never rule 0", "never rule 1"],
        "consequences": ["break rule 0", "break rule 1"],
        "preference_rules": ["prefer thing"],
        "preference_phrases": ["thing"],
    }
    tables = CompiledTables(
        safe=safe,
        winning=np.ones(n_states, dtype=bool),
        preferred=preferred,
        preference_rule=np.where(preferred >= 0, 0, -1).astype(np.int16),
        violation=np.where(safe, -1, rng.integers(0, 2, safe.shape)).astype(np.int16),
        violation_state=np.full(safe.shape, -1, dtype=np.int32),
        terminal=np.zeros(n_states, dtype=bool),
        meta=meta,
    )
    monkeypatch.setattr(batch, "BLOCK_ROWS", 16)
    n = 100
    states = rng.integers(0, n_states, n)
    proposed = rng.integers(0, n_actions, n)
    q = rng.integers(-1, 2, (n, n_actions)).astype(np.float64)
    got = Shield(tables, seed=5).decide_batch(states, proposed, q, threads=2)
    expected = reference_decide_batch(Shield(tables, seed=5), states, proposed, q)
    for name, values in expected.items():
        assert np.array_equal(getattr(got, name), values), name
    assert got.action.dtype == (np.int8 if n_actions < 128 else np.int16)


def _decide_in_child(shield: Shield, states: np.ndarray, proposed: np.ndarray, q: np.ndarray, out: Any) -> None:
    out.put(shield.decide_batch(states, proposed, q, threads=2).action.tolist())


def test_a_forked_child_decides_on_threads_of_its_own(monkeypatch: pytest.MonkeyPatch) -> None:
    """The thread pool made in the parent has no threads in a forked child: the child makes
    its own instead of waiting forever on the parent's."""
    monkeypatch.setattr(batch, "BLOCK_ROWS", 8)
    shield = Shield(corridor(), seed=1)
    rng = np.random.default_rng(0)
    states, proposed = rng.integers(0, 4, 100), rng.integers(0, 3, 100)
    q = rng.standard_normal((100, 3))
    shield.decide_batch(states, proposed, q, threads=2)  # the parent's pool exists now
    context = multiprocessing.get_context("fork")
    out = context.Queue()
    child = context.Process(target=_decide_in_child, args=(shield, states, proposed, q, out))
    child.start()
    try:
        child.join(timeout=60)
        assert child.exitcode == 0
    finally:
        if child.is_alive():
            child.kill()
    assert len(out.get(timeout=5)) == 100


def test_a_result_still_held_is_never_written_over_and_a_released_one_is_reused() -> None:
    """decide_batch writes into the last result's buffer only when nothing outside holds it
    (a field, a view of one, a memoryview): the pages are then warm, and no kept result changes.
    The buffers are watched through weak references, which do not hold them."""
    shield = Shield(corridor(), seed=0)
    rng = np.random.default_rng(0)
    n = 10_000

    def batch() -> Any:
        return shield.decide_batch(rng.integers(0, 4, n), rng.integers(0, 3, n), rng.standard_normal((n, 3)))

    def buffer(result: Any) -> weakref.ref[np.ndarray]:
        return weakref.ref(result.action.base)

    first = batch()
    kept = first.action.copy(), first.kind.copy(), first.rule.copy()
    second = batch()  # `first` is held: a buffer of its own
    assert second.action.base is not buffer(first)()
    assert all(np.array_equal(got, want) for got, want in zip((first.action, first.kind, first.rule), kept))
    released = buffer(second)
    del first, second
    third = batch()  # `second` released: its buffer again, written over
    assert third.action.base is released()
    for piece in (lambda r: r.kind[::2], lambda r: memoryview(r.rule), lambda r: r.action):
        held, before, watched = piece(third), np.array(piece(third)), buffer(third)
        del third
        third = batch()  # one piece of the last result is enough to keep its buffer out of reuse
        assert third.action.base is not watched()
        assert np.array_equal(np.asarray(held), before)
        del held
