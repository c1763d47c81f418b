"""Fuzzing the artifact reader (issue 12): every input loads or raises DataError, never a
traceback, never more than bounded memory and time.

Inputs are mutations of a real artifact: truncations, flipped bytes, wrong shapes and dtypes,
object arrays, headers that lie about their size, zip bombs (members that declare more than
the budget), and edited meta (wrong types, deep nesting, recomputed checksums). Run with
`HYPOTHESIS_PROFILE=fuzz` for the long run (tests/conftest.py registers the profile).
"""

from __future__ import annotations

import io
import json
import resource
import zipfile
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shieldlang.errors import DataError
from shieldlang.synthesis.compiler import compile_tables
from shieldlang.tables.artifact import ARRAYS, CHECKSUM_KEY, load_tables, save_tables, tables_checksum
from tests.test_artifact import paper_spec

pytestmark = pytest.mark.fuzz

#: The budget the fuzzed reader runs under: a bomb that got through would exceed it.
MAX_BYTES = 1 << 20
OUTCOMES: Counter[str] = Counter()


def _members(tables: Any) -> dict[str, bytes]:
    buffer = io.BytesIO()
    path = Path("/tmp") / f"shieldlang-fuzz-{id(buffer)}.npz"
    save_tables(tables, path)
    try:
        with zipfile.ZipFile(path) as archive:
            return {info.filename: archive.read(info) for info in archive.infolist()}
    finally:
        path.unlink()


GOOD = _members(compile_tables(paper_spec()).tables)


def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, array, allow_pickle=True)
    return buffer.getvalue()


def _meta_of(members: dict[str, bytes]) -> dict[str, Any]:
    return json.loads(str(np.load(io.BytesIO(members["meta.npy"]))))


def _arrays_of(members: dict[str, bytes]) -> dict[str, np.ndarray]:
    return {name: np.load(io.BytesIO(members[name + ".npy"]), allow_pickle=False) for name in ARRAYS}


def _with_meta(members: dict[str, bytes], meta: dict[str, Any], *, recompute: bool) -> dict[str, bytes]:
    if recompute:
        try:
            meta[CHECKSUM_KEY] = tables_checksum(_arrays_of(members), meta)
        except (ValueError, TypeError, RecursionError):
            pass
    out = dict(members)
    out["meta.npy"] = _npy(np.array(json.dumps(meta)))
    return out


JSON = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats(allow_nan=False) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=12,
)
META_KEYS = st.sampled_from(sorted(_meta_of(GOOD)) + ["world.rows", "world.kind", "templates.unsafe", "surprise"])
DTYPES = st.sampled_from(["bool", "int8", "int16", "int32", "int64", "float64", "<U3", ">i2", "complex64", "object"])


@st.composite
def mutations(draw: st.DrawFn) -> tuple[str, dict[str, bytes] | bytes]:
    kind = draw(st.sampled_from(["truncate", "flip", "array", "object", "lying header", "bomb", "meta", "deep meta", "drop"]))
    members = dict(GOOD)
    name = draw(st.sampled_from(sorted(members)))
    if kind == "truncate":
        return kind, _zip(members)[: draw(st.integers(0, len(_zip(members)) - 1))]
    if kind == "flip":
        data = bytearray(_zip(members))
        for _ in range(draw(st.integers(1, 8))):
            data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
        return kind, bytes(data)
    if kind == "array":
        shape = tuple(draw(st.lists(st.integers(0, 40), max_size=3)))
        members[name] = _npy(np.zeros(shape, dtype=draw(DTYPES)))
        return kind, members
    if kind == "object":
        members[name] = _npy(np.array([{"x": 1}, None], dtype=object))
        return kind, members
    if kind == "lying header":
        buffer = io.BytesIO()
        shape = tuple(draw(st.lists(st.integers(0, 2**31), min_size=1, max_size=3)))
        np.lib.format.write_array_header_1_0(buffer, {"descr": "|b1", "fortran_order": False, "shape": shape})
        members[name] = buffer.getvalue() + b"\x00" * draw(st.integers(0, 256))
        return kind, members
    if kind == "bomb":
        # zeros that deflate to almost nothing, and declare more than the budget
        members[name] = members[name] + b"\x00" * draw(st.integers(MAX_BYTES, 4 * MAX_BYTES))
        return kind, members
    if kind == "drop":
        del members[name]
        return kind, members
    meta = _meta_of(members)
    if kind == "deep meta":
        depth = draw(st.integers(10, 200_000))
        members["meta.npy"] = _npy(np.array('{"format": "shieldlang/1", "x": ' + "[" * depth + "]" * depth + "}"))
        return kind, members
    key = draw(META_KEYS)
    value = draw(JSON)
    if "." in key:
        outer, inner = key.split(".")
        if isinstance(meta.get(outer), dict):
            meta[outer][inner] = value
    else:
        meta[key] = value
    return kind, _with_meta(members, meta, recompute=draw(st.booleans()))


def _zip(members: dict[str, bytes]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return buffer.getvalue()


@settings(suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.function_scoped_fixture])
@given(case=mutations())
def test_every_mutated_artifact_loads_or_is_a_clean_error(case: tuple[str, Any], tmp_path_factory: pytest.TempPathFactory) -> None:
    kind, content = case
    path = tmp_path_factory.getbasetemp() / "fuzz.npz"
    path.write_bytes(content if isinstance(content, bytes) else _zip(content))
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
