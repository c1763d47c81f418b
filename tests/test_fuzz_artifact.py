"""Fuzzing the artifact reader (issue 12): every input loads or raises DataError, never a
traceback, never more than bounded memory and time.

Inputs are mutations of a real artifact: truncations, flipped bytes, wrong shapes and dtypes,
object arrays, headers that lie about their size, zip bombs (members that declare more than
the budget), and edited meta (wrong types, deep nesting, recomputed checksums). Run with
`HYPOTHESIS_PROFILE=fuzz` for the long run (tests/conftest.py registers the profile).
"""

from __future__ import annotations

import resource
import zipfile
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings

from shieldlang.errors import DataError
from shieldlang.tables.artifact import load_tables
from tests.strategies import GOOD, MAX_BYTES, mutations, zip_artifact

pytestmark = pytest.mark.fuzz

OUTCOMES: Counter[str] = Counter()


@settings(suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.function_scoped_fixture])
@given(case=mutations())
def test_every_mutated_artifact_loads_or_is_a_clean_error(case: tuple[str, Any], tmp_path_factory: pytest.TempPathFactory) -> None:
    kind, content = case
    path = tmp_path_factory.getbasetemp() / "fuzz.npz"
    path.write_bytes(content if isinstance(content, bytes) else zip_artifact(content))
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    try:
        tables = load_tables(path, max_bytes=MAX_BYTES)
    except DataError as error:
        text = str(error)
        assert "Traceback" not in text and text.startswith(str(path)), text
        OUTCOMES[f"{kind}: clean error"] += 1
    else:
        assert tables.safe.shape[0] >= 1
        OUTCOMES[f"{kind}: loaded"] += 1
    # no input makes the reader hold much more than the budget (maxrss is in KiB on Linux)
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 8 * MAX_BYTES // 1024 + 65536


@pytest.mark.slow
def test_a_real_zip_bomb_is_refused_before_it_inflates(tmp_path: Path) -> None:
    """2 GiB of zeros in a few MB: refused from the declared size, without inflating it."""
    members = dict(GOOD)
    path = tmp_path / "bomb.npz"
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
        for name, data in members.items():
            if name != "safe.npy":
                archive.writestr(name, data)
        with archive.open("safe.npy", "w", force_zip64=True) as member:
            chunk = b"\x00" * (1 << 24)
            for _ in range(128):
                member.write(chunk)
    assert path.stat().st_size < 16 << 20
    with pytest.raises(DataError, match="declares 2,147,"):
        load_tables(path)


def teardown_module() -> None:
    if OUTCOMES:
        print("\nartifact fuzz outcomes:", dict(sorted(OUTCOMES.items())))
