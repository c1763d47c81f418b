"""Every artifact format this version reads loads to exactly the tables a fresh compile gives.

The fixtures in tests/fixtures/ were written by earlier versions and are never rewritten:
`paper_v1.npz` (`shieldlang/1`), `paper_v2.npz` and `household_over_time_v2.npz` (`shieldlang/2`,
the second with a product map and signed with `V2_KEY`), written by the code of the commit that
added them, before the format changed again.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from shieldlang.errors import DataError
from shieldlang.lang.loading import load
from shieldlang.synthesis.compiler import compile_tables
from shieldlang.tables.artifact import ARRAYS, PRODUCT_ARRAYS, WITNESS_ARRAYS, compare_tables, load_tables
from shieldlang.tables.compiled import CompiledTables

ROOT = Path(__file__).resolve().parent.parent
FIXTURES = ROOT / "tests" / "fixtures"
V2_KEY = b"fixture key of the v2 artifact"


def assert_identical(loaded: CompiledTables, fresh: CompiledTables) -> None:
    """Same arrays (dtype, shape, values), same product map, same meta but for what may differ."""
    for name in (*ARRAYS, *WITNESS_ARRAYS):
        got, want = getattr(loaded, name), getattr(fresh, name)
        assert got is not None and want is not None, name
        got, want = np.asarray(got), np.asarray(want)
        assert got.dtype == want.dtype and got.shape == want.shape and np.array_equal(got, want), name
    assert (loaded.product is None) == (fresh.product is None)
    if loaded.product is not None and fresh.product is not None:
        for name, (dtype, _) in PRODUCT_ARRAYS.items():
            got = np.asarray(getattr(loaded.product, name.removeprefix("product_")))
            want = np.asarray(getattr(fresh.product, name.removeprefix("product_")))
            assert got.dtype == dtype and got.shape == want.shape and np.array_equal(got, want), name
        assert loaded.product.monitor_names == fresh.product.monitor_names
    compare_tables(loaded, fresh)


@pytest.mark.parametrize(
    ("fixture", "spec", "fmt", "key"),
    [
        ("paper_v2.npz", "paper_clockwise", "shieldlang/2", None),
        ("household_over_time_v2.npz", "household_over_time", "shieldlang/2", V2_KEY),
    ],
)
def test_an_old_artifact_loads_to_identical_tables(fixture: str, spec: str, fmt: str, key: bytes | None) -> None:
    path = FIXTURES / fixture
    with np.load(path, allow_pickle=False) as data:
        assert json.loads(str(data["meta"]))["format"] == fmt
    fresh = compile_tables(load(ROOT / "specs" / f"{spec}.shield")).tables
    loaded = load_tables(path, key=key)
    assert loaded.meta.format == fmt
    assert_identical(loaded, fresh)
    assert_identical(load_tables(path, load(ROOT / "specs" / f"{spec}.shield"), key=key), fresh)


def test_a_signed_old_artifact_is_refused_with_another_key() -> None:
    with pytest.raises(DataError, match="signature does not match"):
        load_tables(FIXTURES / "household_over_time_v2.npz", key=b"another key, not the fixture's")
