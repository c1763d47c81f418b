"""The .npz artifact: round trip, plain numpy readability, and every way a file can be wrong."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from shieldlang.errors import DataError
from shieldlang.lang import syntax as ast
from shieldlang.synthesis.compiler import compile_tables
from shieldlang.tables.artifact import ARRAYS, CHECKSUM_KEY, load_tables, save_tables
from shieldlang.tables.compiled import CompiledTables
from tests.reference import grid_from_rows, make_spec

RULES = (ast.NeverEnter("obstacle"), ast.NeverLeaveGrid())
PREFS = (ast.PreferAvoiding(ast.Rotation.CLOCKWISE),)


def paper_spec():  # type: ignore[no-untyped-def]
    grid = grid_from_rows([".....G", "..##..", "..#...", "....#.", "S....."])
    return make_spec(grid, RULES, None, PREFS, name="paper")


@pytest.fixture
def saved(tmp_path: Path) -> tuple[Path, CompiledTables]:
    tables = compile_tables(paper_spec()).tables
    path = tmp_path / "paper.npz"
    save_tables(tables, path)
    return path, tables


def rewrite(path: Path, change) -> None:  # type: ignore[no-untyped-def]
    """Load every member with plain numpy, let `change` edit the dict, write it back."""
    with np.load(path, allow_pickle=False) as data:
        arrays = {name: data[name] for name in data.files}
    change(arrays)
    np.savez(path, **arrays)


def error_of(path: Path, spec=None) -> DataError:  # type: ignore[no-untyped-def]
    with pytest.raises(DataError) as info:
        load_tables(path, spec)
    error = info.value
    assert error.where == str(path)
    assert "Traceback" not in str(error)
    return error


def test_round_trip(saved) -> None:  # type: ignore[no-untyped-def]
    path, tables = saved
    loaded = load_tables(path, paper_spec())
    for name in ARRAYS:
        got, want = getattr(loaded, name), getattr(tables, name)
        assert got.dtype == want.dtype and got.shape == want.shape
        assert (got == want).all()
    meta = dict(loaded.meta)
    assert isinstance(meta.pop(CHECKSUM_KEY), str)
    assert meta == tables.meta


def test_plain_numpy_reads_it(saved) -> None:  # type: ignore[no-untyped-def]
    path, tables = saved
    with np.load(path, allow_pickle=False) as data:
        assert set(data.files) == {"meta", *ARRAYS}
        assert data["safe"].dtype == bool and data["violation"].dtype == np.int16
        assert data["violation_state"].dtype == np.int32
        meta = json.loads(str(data["meta"]))
    assert meta["format"] == "shieldlang/1"
    assert zipfile.is_zipfile(path)


def test_save_does_not_leave_temporary_files(saved) -> None:  # type: ignore[no-untyped-def]
    path, _ = saved
    assert [p.name for p in path.parent.iterdir()] == ["paper.npz"]


def test_missing_file_and_directory(tmp_path: Path) -> None:
    assert "no such file" in error_of(tmp_path / "nope.npz").message
    assert "directory" in error_of(tmp_path).message


@pytest.mark.parametrize(
    "content, words",
    [
        (b"", "empty"),
        (b'shield "x"\nworld grid {}\n', "not an .npz"),
        (b"PK\x03\x04garbage that is no zip", "not a readable"),
    ],
)
def test_not_an_artifact(tmp_path: Path, content: bytes, words: str) -> None:
    path = tmp_path / "bad.npz"
    path.write_bytes(content)
    assert words in error_of(path).message
    assert error_of(path).hint


def test_truncated(saved) -> None:  # type: ignore[no-untyped-def]
    path, _ = saved
    data = path.read_bytes()
    for cut in (len(data) // 2, len(data) - 30, 40):
        path.write_bytes(data[:cut])
        error_of(path)


def test_corrupted_member(saved) -> None:  # type: ignore[no-untyped-def]
    path, _ = saved
    data = bytearray(path.read_bytes())
    middle = len(data) // 3
    data[middle : middle + 16] = b"\xff" * 16
    path.write_bytes(bytes(data))
    error_of(path)


def test_single_npy_array(tmp_path: Path) -> None:
    path = tmp_path / "one.npz"
    with open(path, "wb") as f:
        np.save(f, np.zeros(3))
    assert "single numpy array" in error_of(path).message


def test_missing_array(saved) -> None:  # type: ignore[no-untyped-def]
    path, _ = saved
    rewrite(path, lambda a: a.pop("winning"))
    assert "`winning`" in error_of(path).message


@pytest.mark.parametrize(
    "name, value, words",
    [
        ("preferred", lambda a: a["preferred"].astype(np.int64), "dtype"),
        ("safe", lambda a: a["safe"][:-1], "shape"),
        ("violation", lambda a: a["violation"][:, :2], "shape"),
        ("safe", lambda a: a["safe"].reshape(-1), "2-d"),
        ("meta", lambda a: np.array(b"{}"), "JSON string"),
        ("meta", lambda a: np.array("{not json"), "not valid JSON"),
        ("meta", lambda a: np.array("[1, 2]"), "not a JSON object"),
    ],
)
def test_wrong_arrays_and_meta(saved, name, value, words) -> None:  # type: ignore[no-untyped-def]
    path, _ = saved

    def change(arrays):  # type: ignore[no-untyped-def]
        arrays[name] = value(arrays)

    rewrite(path, change)
    assert words in error_of(path).message


def test_wrong_format_version(saved) -> None:  # type: ignore[no-untyped-def]
    path, _ = saved

    def change(arrays):  # type: ignore[no-untyped-def]
        meta = json.loads(str(arrays["meta"]))
        meta["format"] = "shieldlang/99"
        arrays["meta"] = np.array(json.dumps(meta))

    rewrite(path, change)
    error = error_of(path)
    assert "shieldlang/99" in error.message and "shieldlang/1" in error.message


def test_edited_tables_fail_the_checksum(saved) -> None:  # type: ignore[no-untyped-def]
    path, _ = saved

    def change(arrays):  # type: ignore[no-untyped-def]
        arrays["safe"] = np.ones_like(arrays["safe"])  # "everything is safe now"

    rewrite(path, change)
    assert "checksum" in error_of(path).message


def test_edited_meta_fails_the_checksum(saved) -> None:  # type: ignore[no-untyped-def]
    path, _ = saved

    def change(arrays):  # type: ignore[no-untyped-def]
        meta = json.loads(str(arrays["meta"]))
        meta["consequences"][0] = "be fine"
        arrays["meta"] = np.array(json.dumps(meta))

    rewrite(path, change)
    assert "checksum" in error_of(path).message


def test_missing_checksum(saved) -> None:  # type: ignore[no-untyped-def]
    path, _ = saved

    def change(arrays):  # type: ignore[no-untyped-def]
        meta = json.loads(str(arrays["meta"]))
        del meta[CHECKSUM_KEY]
        arrays["meta"] = np.array(json.dumps(meta))

    rewrite(path, change)
    assert "no checksum" in error_of(path).message


def test_spec_mismatch(saved) -> None:  # type: ignore[no-untyped-def]
    path, _ = saved
    other_world = make_spec(grid_from_rows(["S.", ".G"]), RULES)
    assert "5 x 6 grid" in error_of(path, other_world).message
    same_world = make_spec(grid_from_rows([".....G", "..##..", "..#...", "....#.", "S....."]), RULES)
    object.__setattr__(same_world, "source", "never enter obstacle\n")  # another version of the text
    assert "compiled from the spec `paper`, not from" in error_of(path, same_world).message
    object.__setattr__(same_world, "name", "paper")
    assert "different version" in error_of(path, same_world).message


def test_write_errors(tmp_path: Path) -> None:
    tables = compile_tables(paper_spec()).tables
    with pytest.raises(DataError, match="does not exist"):
        save_tables(tables, tmp_path / "no" / "such" / "dir.npz")
    (tmp_path / "d.npz").mkdir()
    with pytest.raises(DataError, match="directory"):
        save_tables(tables, tmp_path / "d.npz")


def test_world_model_mismatch(saved) -> None:  # type: ignore[no-untyped-def]
    from shieldlang.worlds.grid import grid_world_model

    path, _ = saved
    same = grid_world_model(paper_spec().world)
    assert load_tables(path, same).n_states == 30
    other = grid_world_model(make_spec(grid_from_rows(["S.", ".G"])).world)
    assert "30 states" in error_of(path, other).message
