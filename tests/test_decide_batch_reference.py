"""`decide_batch` against the reference in `tests/batch_reference.py`: exactly the same arrays
from the same seed, on random tables, Q-values with ties, integer Q-values and both switches."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldlang.runtime.shield import Shield
from shieldlang.tables.compiled import CompiledTables
from tests.batch_reference import reference_decide_batch
from tests.strategies import random_tables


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
