"""Every artifact format this version reads loads to exactly the tables a fresh compile gives,
and `shieldlang/3` (what it writes) round-trips every spec and random tables exactly and refuses
every tampered member.

The fixtures in tests/fixtures/ were written by earlier versions and are never rewritten:
`paper_v1.npz` (`shieldlang/1`), `paper_v2.npz` and `household_over_time_v2.npz` (`shieldlang/2`,
the second with a product map and signed with `V2_KEY`), written by the code of the commit that
added them, before the format changed again; `paper_v3.npz` and `household_over_time_v3.npz`
(`shieldlang/3`) pin its encoding: a change to it that old files would not survive fails here.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldlang.errors import DataError
from shieldlang.lang.loading import load
from shieldlang.lang.spec import Spec
from shieldlang.synthesis.compiler import compile_tables
from shieldlang.tables.artifact import (
    ARRAYS,
    PRODUCT_ARRAYS,
    SIZES_KEY,
    WITNESS_ARRAYS,
    _sizes_of,
    compare_tables,
    decode_members,
    encode_members,
    load_tables,
    members_checksum,
    save_tables,
)
from shieldlang.tables.compiled import CHECKSUM_KEY, HMAC_KEY, CompiledTables
from shieldlang.testing import specs

ROOT = Path(__file__).resolve().parent.parent


def _any(members: dict[str, Any]) -> dict[str, Any]:
    """`members` as numpy's `savez` types its keyword arguments."""
    return members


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
        ("paper_v3.npz", "paper_clockwise", "shieldlang/3", None),
        ("household_over_time_v3.npz", "household_over_time", "shieldlang/3", V2_KEY),
    ],
)
def test_an_old_artifact_loads_to_identical_tables(fixture: str, spec: str, fmt: str, key: bytes | None) -> None:
    path = FIXTURES / fixture
    with np.load(path, allow_pickle=False) as data:
        meta = data["meta"]
        assert json.loads(meta.tobytes() if meta.dtype == np.uint8 else str(meta))["format"] == fmt
    fresh = compile_tables(load(ROOT / "specs" / f"{spec}.shield")).tables
    loaded = load_tables(path, key=key)
    assert loaded.meta.format == fmt
    assert_identical(loaded, fresh)
    assert_identical(load_tables(path, load(ROOT / "specs" / f"{spec}.shield"), key=key), fresh)


def test_a_signed_old_artifact_is_refused_with_another_key() -> None:
    with pytest.raises(DataError, match="signature does not match"):
        load_tables(FIXTURES / "household_over_time_v2.npz", key=b"another key, not the fixture's")


# ---------------------------------------------------------------- shieldlang/3: round trips

SPECS = sorted((ROOT / "specs").glob("*.shield"))


@pytest.mark.parametrize("spec_path", SPECS, ids=lambda p: p.stem)
def test_every_spec_round_trips_to_identical_tables(spec_path: Path, tmp_path: Path) -> None:
    spec = load(spec_path)
    fresh = compile_tables(spec).tables
    path = tmp_path / "shield.npz"
    save_tables(fresh, path, key=b"a key of sixteen bytes+")
    loaded = load_tables(path, spec, key=b"a key of sixteen bytes+")
    assert loaded.meta.format == "shieldlang/3" and SIZES_KEY not in loaded.meta
    assert_identical(loaded, fresh)
    assert dict(loaded.meta) | {"format": None, CHECKSUM_KEY: None, HMAC_KEY: None} == dict(fresh.meta) | {
        "format": None,
        CHECKSUM_KEY: None,
        HMAC_KEY: None,
    }


def _random_arrays(draw: Any) -> dict[str, np.ndarray]:
    """Tables of any values their dtypes hold where an encoding could lose them: states far from
    their row (RELATIVE), -1 everywhere or nowhere (SPARSE), jumps of any size (DELTA)."""
    n_states, n_actions = draw(st.integers(1, 40)), draw(st.integers(1, 5))
    sizes = {"S": n_states, "A": n_actions, "W": draw(st.integers(1, 9)), "M": draw(st.integers(1, 4)), "L": draw(st.integers(1, 3))}
    arrays: dict[str, np.ndarray] = {}
    groups = [ARRAYS, WITNESS_ARRAYS] if draw(st.booleans()) else [ARRAYS]
    if draw(st.booleans()):
        groups.append(PRODUCT_ARRAYS)
    for group in groups:
        for name, (dtype, dims) in group.items():
            shape = tuple(sizes[d] for d in dims)
            count = int(np.prod(shape))
            if dtype.kind == "b":
                arrays[name] = np.array(draw(st.lists(st.booleans(), min_size=count, max_size=count)), dtype=bool).reshape(shape)
                continue
            info = np.iinfo(dtype)
            minus_one = draw(st.floats(0, 1))
            values = st.one_of(st.just(-1), st.integers(int(info.min), int(info.max)), st.integers(-3, 3))
            drawn = draw(st.lists(values, min_size=count, max_size=count))
            arrays[name] = np.array([-1 if i < minus_one * count else v for i, v in enumerate(drawn)], dtype=dtype).reshape(shape)
    if "product_index" in arrays:  # the inverse of the product states' pairs, as the compiler builds it
        pairs = draw(st.permutations(range(sizes["W"] * sizes["M"])))[: min(n_states, sizes["W"] * sizes["M"])]
        n_states = len(pairs)
        for name in arrays:
            if name in ARRAYS or name in WITNESS_ARRAYS:
                arrays[name] = arrays[name][:n_states]
        world, monitor = np.divmod(np.array(pairs, dtype=np.int32), sizes["M"])
        arrays["product_world_state"], arrays["product_monitor_state"] = world.astype(np.int32), monitor.astype(np.int32)
        index = np.full((sizes["W"], sizes["M"]), -1, dtype=np.int32)
        index[world, monitor] = np.arange(n_states, dtype=np.int32)
        arrays["product_index"] = index
    return arrays


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_encoding_random_tables_round_trips_exactly(data: st.DataObject) -> None:
    arrays = _random_arrays(data.draw)
    members = encode_members(arrays)
    assert all(member.ndim == 1 for member in members.values())
    sizes = _sizes_of(arrays)
    decoded = decode_members(members, sizes)
    assert set(decoded) == set(arrays)
    for name, array in arrays.items():
        assert decoded[name].dtype == array.dtype and decoded[name].shape == array.shape and np.array_equal(decoded[name], array), name


@settings(max_examples=30, deadline=None)
@given(specs())
def test_random_worlds_round_trip_through_the_file(tmp_path_factory: pytest.TempPathFactory, spec: Spec) -> None:
    fresh = compile_tables(spec).tables
    path = tmp_path_factory.mktemp("random") / "shield.npz"
    save_tables(fresh, path)
    assert_identical(load_tables(path, spec), fresh)


def test_the_encoded_artifact_is_smaller_than_the_tables(tmp_path: Path) -> None:
    from tests.test_artifact import paper_spec

    tables = compile_tables(paper_spec()).tables
    members = encode_members({name: getattr(tables, name) for name in (*ARRAYS, *WITNESS_ARRAYS)})
    plain = sum(np.asarray(getattr(tables, name)).nbytes for name in (*ARRAYS, *WITNESS_ARRAYS))
    assert sum(m.nbytes for m in members.values()) < plain / 3


# ---------------------------------------------------------------- shieldlang/3: hostile files


def _members_of(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    with np.load(path, allow_pickle=False) as data:
        members = {name: data[name] for name in data.files}
    return json.loads(members.pop("meta").tobytes()), members


def _write(path: Path, meta: dict[str, Any], members: dict[str, np.ndarray], *, resign: bool = True) -> None:
    """Write members back, the checksum recomputed when `resign` (as anyone can)."""
    if resign:
        meta = {k: v for k, v in meta.items() if k != CHECKSUM_KEY}  # an HMAC stays: only the key holder can redo it
        meta[CHECKSUM_KEY] = members_checksum(members, meta)
    np.savez_compressed(path, **_any({"meta": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8), **members}))


def _error(path: Path, **options: Any) -> str:
    with pytest.raises(DataError) as info:
        load_tables(path, **options)
    assert info.value.where == str(path) and "Traceback" not in str(info.value)
    return info.value.message


@pytest.fixture
def encoded(tmp_path: Path) -> Path:
    path = tmp_path / "household.npz"
    save_tables(compile_tables(load(ROOT / "specs" / "household_over_time.shield")).tables, path)
    return path


def _change(meta: dict[str, Any], members: dict[str, np.ndarray], name: str, value: Any) -> None:
    if name.startswith("sizes."):
        meta["sizes"][name.removeprefix("sizes.")] = value
    elif value is None:
        del members[name]
    else:
        members[name] = value(members[name]) if callable(value) else value


@pytest.mark.parametrize(
    ("name", "value", "words"),
    [
        ("safe", lambda a: a[:-1], "`safe` holds"),
        ("safe", lambda a: a.astype(np.int16), "`safe` has dtype int16, expected uint8"),
        ("violation.values", lambda a: a.astype(np.float32), "expected int8 or int16 or int32 or int64"),
        ("violation.values", lambda a: a[:-1], "`violation.values` holds"),
        ("violation.mask", lambda a: a ^ np.uint8(1), "its mask marks"),
        ("violation_state.values", lambda a: a.astype(np.int64) + 10**6, "`violation_state` holds a state index outside"),
        ("preferred.values", lambda a: np.full_like(a, 9), "`preferred` holds an action index outside"),
        ("forced_in.values", lambda a: np.full(a.shape, 2**40, dtype=np.int64), "`forced_in.values` holds a value outside int32"),
        ("product_world_state", lambda a: a.astype(np.int64) + 10**6, "`product_world_state` holds an index outside"),
        ("product_monitor_state", lambda a: np.zeros_like(a), "disagree"),
        ("product_letter", lambda a: a[:-1], "`product_letter` holds"),
        ("witness_next.mask", None, "lacks `witness_next.mask`"),
        ("product_update", None, "lacks `product_update`"),
        ("violation_state.values", None, "lacks `violation_state.values`"),
        ("sizes.S", 10**6, "`safe` holds"),
        ("sizes.S", 0, "meta `sizes.S` must be a whole number >= 1"),
        ("sizes.A", "4", "meta `sizes.A` must be a whole number >= 1"),
        ("sizes.W", 2**39, "refused before decoding"),
    ],
)
def test_a_tampered_member_is_refused(encoded: Path, name: str, value: Any, words: str) -> None:
    meta, members = _members_of(encoded)
    _change(meta, members, name, value)
    _write(encoded, meta, members)
    assert words in _error(encoded)


def test_an_edited_member_fails_the_checksum_and_the_signature(tmp_path: Path) -> None:
    path = tmp_path / "signed.npz"
    save_tables(compile_tables(load(ROOT / "specs" / "household_over_time.shield")).tables, path, key=b"a key of sixteen bytes+")
    meta, members = _members_of(path)
    members["preferred.values"] = np.zeros_like(members["preferred.values"])  # still valid actions
    _write(path, meta, members, resign=False)
    assert "checksum" in _error(path)
    _write(path, meta, members)  # a careful tamperer recomputes the checksum, but has no key
    assert load_tables(path).safe.shape[0] > 0
    assert "signature does not match" in _error(path, key=b"a key of sixteen bytes+")


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (lambda meta: meta.pop("sizes"), "meta `sizes` must give exactly S, A, W, M, L"),
        (lambda meta: meta.update(sizes={"S": 1, "A": 1}), "meta `sizes` must give exactly S, A, W, M, L"),
        (lambda meta: meta.update(format="shieldlang/2"), "stores its meta as a string, not as UTF-8 bytes"),
        (lambda meta: meta.update(format="shieldlang/4"), "unsupported artifact format `shieldlang/4`"),
        (lambda meta: meta.pop(CHECKSUM_KEY), "no checksum"),
    ],
)
def test_a_tampered_meta_is_refused(encoded: Path, edit: Any, words: str) -> None:
    meta, members = _members_of(encoded)
    edit(meta)
    _write(encoded, meta, members, resign=CHECKSUM_KEY in meta)
    assert words in _error(encoded)


def test_a_meta_that_is_not_utf8_is_refused(encoded: Path) -> None:
    _, members = _members_of(encoded)
    np.savez(encoded, **_any({"meta": np.frombuffer(b'{"format": "\xff"}', dtype=np.uint8), **members}))
    assert "not UTF-8 text" in _error(encoded)


def test_a_string_meta_saying_shieldlang_3_is_refused(encoded: Path) -> None:
    meta, members = _members_of(encoded)
    np.savez(encoded, **_any({"meta": np.array(json.dumps(meta)), **members}))
    message = _error(encoded)
    assert "lacks" in message or "stores its meta as UTF-8 bytes" in message


def test_declared_and_decoded_sizes_are_checked_before_reading(tmp_path: Path) -> None:
    """Members that declare more than the budget are refused unread; tables that would decode
    to more than it are refused before decoding (bits inflate 8 times, sparse tables more)."""
    from shieldlang.lang.loading import loads

    rows = ["." * 79 + "G", *(["." * 80] * 78), "S" + "." * 79]
    text = 'shield "open"\n\nworld grid {\n  map """\n' + "\n".join(rows) + '\n  """\n}\n\nsafety {\n  never leave grid\n}\n'
    path = tmp_path / "big.npz"
    save_tables(compile_tables(loads(text, "open.shield")).tables, path)
    with zipfile.ZipFile(path) as archive:
        declared = sum(info.file_size for info in archive.infolist())
    assert path.stat().st_size < declared
    assert "declares" in _error(path, max_bytes=path.stat().st_size)
    assert "refused before decoding" in _error(path, max_bytes=declared)


def test_a_product_state_pair_held_twice_is_refused(encoded: Path) -> None:
    """`product_index` is rebuilt from the pairs: two product states with one pair would make it
    lose one; the loader refuses them instead of following the wrong monitor state."""
    meta, members = _members_of(encoded)
    world = np.cumsum(members["product_world_state"].astype(np.int64))
    world[1] = world[0]
    monitor = members["product_monitor_state"].copy()
    monitor[1] = monitor[0]
    members["product_world_state"] = np.diff(world, prepend=0).astype(np.int32)
    members["product_monitor_state"] = monitor
    _write(encoded, meta, members)
    assert "disagree" in _error(encoded)


def test_a_few_values_that_do_not_fit_are_stored_apart() -> None:
    """A product's world states step by about a row but jump at a few level changes: int16 with
    the jumps apart, not int32 for all; the jumps are checked on load."""
    from shieldlang.tables.artifact import _narrow_member, _with_exceptions

    values = np.array([1000, -1000] * 500 + [10**6, -(10**6)], dtype=np.int64)
    members = _narrow_member("x", values)
    assert members["x"].dtype == np.int16 and members["x.at"].tolist() == [1000, 1001]
    assert np.array_equal(_with_exceptions(members, "x", np.dtype(np.int32), None), values)
    assert set(_narrow_member("y", values[:1000])) == {"y"}  # nothing apart when all fit
    members["x.at"] = np.array([5000, 1], dtype=np.int16)
    with pytest.raises(DataError, match="do not fit"):
        _with_exceptions(members, "x", np.dtype(np.int32), None)


def test_an_exception_member_without_its_partner_is_refused(encoded: Path) -> None:
    meta, members = _members_of(encoded)
    members["violation.values.at"] = np.zeros(1, dtype=np.int8)
    _write(encoded, meta, members)
    assert "`violation.values.at` but lacks its partner" in _error(encoded)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.integers(-200, 200) | st.integers(-(2**31), 2**31 - 1), max_size=300),
    st.sampled_from([np.int16, np.int32]),
)
def test_narrow_members_round_trip(values: list[int], dtype: Any) -> None:
    from shieldlang.tables.artifact import _narrow_member, _with_exceptions

    info = np.iinfo(dtype)
    array = np.clip(np.array(values, dtype=np.int64), info.min, info.max)
    members = _narrow_member("x", array)
    assert sum(m.nbytes for m in members.values()) <= max(array.astype(dtype).nbytes, 1)
    decoded = _with_exceptions(members, "x", np.dtype(dtype), None)
    assert decoded.dtype == dtype and np.array_equal(decoded, array)


# ---------------------------------------------------------------- as a user runs it


@pytest.mark.parametrize(
    ("spec", "fixtures"),
    [("paper_clockwise", ("paper_v2", "paper_v3")), ("household_over_time", ("household_over_time_v2", "household_over_time_v3"))],
)
def test_show_draws_every_format_as_it_draws_the_spec(spec: str, fixtures: tuple[str, ...], tmp_path: Path) -> None:
    """`shieldlang show` of an artifact of any format draws what it draws for the spec, and so
    does a fresh `shieldlang compile`'s artifact."""
    from tests.conftest import run_shieldlang

    want = run_shieldlang("show", f"specs/{spec}.shield", "--limit", "0")
    assert want.returncode == 0, want.stderr
    fresh = tmp_path / "fresh.npz"
    assert run_shieldlang("compile", f"specs/{spec}.shield", "-o", str(fresh), "-q").returncode == 0
    for artifact in (*(str(FIXTURES / f"{name}.npz") for name in fixtures), str(fresh)):
        got = run_shieldlang("show", artifact, "--limit", "0")
        assert got.returncode == 0, got.stderr
        assert got.stdout == want.stdout, artifact
