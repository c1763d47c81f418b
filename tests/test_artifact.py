"""The .npz artifact: round trip, plain numpy readability, and every way a file can be wrong."""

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
from shieldlang.lang import syntax as ast
from shieldlang.synthesis.compiler import compile_tables
from shieldlang.tables.artifact import ARRAYS, CHECKSUM_KEY, WITNESS_ARRAYS, load_tables, save_tables
from shieldlang.tables.compiled import CompiledTables
from tests.reference import grid_from_rows, make_spec

ROOT = Path(__file__).resolve().parent.parent


def _any(members: dict[str, Any]) -> dict[str, Any]:
    """`members` as numpy's `savez` types its keyword arguments."""
    return members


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


def as_plain(path: Path) -> None:
    """Turn a `shieldlang/3` artifact into the `shieldlang/2` artifact of the same tables (every
    array as it is, the meta a string, the checksum over the arrays; an HMAC is kept as it was,
    so it no longer matches): the hostile-file tests below edit what `shieldlang/2` stores,
    which this version must still refuse. test_artifact_formats.py edits `shieldlang/3` members."""
    from shieldlang.tables.artifact import SIZES_KEY, decode_members, tables_checksum

    with np.load(path, allow_pickle=False) as data:
        members = {name: data[name] for name in data.files}
    if members["meta"].dtype != np.uint8:
        return
    meta = json.loads(members.pop("meta").tobytes())
    arrays = decode_members(members, meta.pop(SIZES_KEY))
    meta["format"] = "shieldlang/2"
    meta[CHECKSUM_KEY] = tables_checksum(arrays, meta)
    np.savez_compressed(path, **_any({"meta": np.array(json.dumps(meta)), **arrays}))


def rewrite(path: Path, change) -> None:  # type: ignore[no-untyped-def]
    """Load every member (of the artifact as `shieldlang/2` stores it) with plain numpy, let
    `change` edit the dict, write it back."""
    as_plain(path)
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
    """What docs/compiling.md shows: the members are plain `.npy` arrays, decoded in a line each."""
    from shieldlang.tables.artifact import member_names

    path, tables = saved
    with np.load(path, allow_pickle=False) as data:
        assert set(data.files) == {"meta", *member_names((*ARRAYS, *WITNESS_ARRAYS))}
        meta = json.loads(data["meta"].tobytes())
        n_states, n_actions = meta["sizes"]["S"], meta["sizes"]["A"]
        safe = np.unpackbits(data["safe"], count=n_states * n_actions).reshape(n_states, n_actions).astype(bool)
        unsafe = np.unpackbits(data["violation.mask"] ^ data["safe"], count=n_states * n_actions).astype(bool)
        violation = np.full(n_states * n_actions, -1, dtype=np.int16)
        violation[unsafe] = data["violation.values"]
    assert meta["format"] == "shieldlang/3" and (n_states, n_actions) == tables.safe.shape
    assert np.array_equal(safe, tables.safe) and np.array_equal(violation.reshape(n_states, n_actions), tables.violation)
    assert zipfile.is_zipfile(path)


def test_save_does_not_leave_temporary_files(saved) -> None:  # type: ignore[no-untyped-def]
    path, _ = saved
    assert [p.name for p in path.parent.iterdir()] == ["paper.npz"]


def test_missing_file_and_directory(tmp_path: Path) -> None:
    assert "no such file" in error_of(tmp_path / "nope.npz").message
    assert "folder" in error_of(tmp_path).message


@pytest.mark.parametrize(
    "content, words",
    [
        (b"", "empty"),
        (b'shield "x"\nworld grid {}\n', "this is a spec (.shield), not a compiled artifact"),
        (b"\x00\x01binary", "not an .npz"),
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
    fewer_rules = make_spec(grid_from_rows([".....G", "..##..", "..#...", "....#.", "S....."]), RULES[:1], None, PREFS, name="paper")
    message = error_of(path, fewer_rules).message
    assert "stale" in message and "`safety` block has changed" in message
    renamed = make_spec(grid_from_rows([".....G", "..##..", "..#...", "....#.", "S....."]), RULES, None, (), name="other")
    message = error_of(path, renamed).message
    assert "compiled from the spec `paper`, not from" in message and "`preferences` block" in message


def test_write_errors(tmp_path: Path) -> None:
    tables = compile_tables(paper_spec()).tables
    with pytest.raises(DataError, match="does not exist"):
        save_tables(tables, tmp_path / "no" / "such" / "dir.npz")
    (tmp_path / "d.npz").mkdir()
    with pytest.raises(DataError, match="this is a folder"):
        save_tables(tables, tmp_path / "d.npz")


def test_world_model_mismatch(saved) -> None:  # type: ignore[no-untyped-def]
    from shieldlang.worlds.grid import grid_world_model

    path, _ = saved
    same = grid_world_model(paper_spec().world)
    assert load_tables(path, same).n_states == 30
    other = grid_world_model(make_spec(grid_from_rows(["S.", ".G"])).world)
    assert "30 states" in error_of(path, other).message


# ---------------------------------------------------------------- issue 12: hostile files


def rewrite_meta(path: Path, change) -> None:  # type: ignore[no-untyped-def]
    """Edit the meta JSON and recompute the plain checksum, as anyone can."""
    from shieldlang.tables.artifact import tables_checksum

    def edit(arrays):  # type: ignore[no-untyped-def]
        meta = json.loads(str(arrays["meta"]))
        change(meta)
        meta[CHECKSUM_KEY] = tables_checksum(arrays, meta)
        arrays["meta"] = np.array(json.dumps(meta))

    rewrite(path, edit)


def rewrite_tables(path: Path, change) -> None:  # type: ignore[no-untyped-def]
    """Edit the arrays and recompute the plain checksum: a tampered file that still checks out."""
    from shieldlang.tables.artifact import tables_checksum

    def edit(arrays):  # type: ignore[no-untyped-def]
        change(arrays)
        meta = json.loads(str(arrays["meta"]))
        meta[CHECKSUM_KEY] = tables_checksum(arrays, meta)
        arrays["meta"] = np.array(json.dumps(meta))

    rewrite(path, edit)


@pytest.mark.parametrize(
    ("field", "value", "words"),
    [
        ("consequences", 5, "meta `consequences` must be a list of strings, not a number"),
        ("actions", [{"name": "up"}], "meta `actions` must be a list of strings, not a list holding an object"),
        ("world", "grid", "meta `world` must be a JSON object, not a string"),
        ("world", {"kind": "grid", "rows": "5", "cols": 6}, "meta `world.rows` must be a whole number"),
        ("templates", {"praise": "well done"}, "unknown kind 'praise'"),
        ("templates", {"unsafe": 3}, "meta `templates.unsafe` must be a string"),
        ("start", [1.5], "meta `start` must be a list of state numbers"),
        ("start", [999], "meta `start` holds state 999"),
        ("labels", {"human": [1, "x"]}, "meta `labels.human` must be a list of state numbers"),
        ("lookahead", -1, "meta `lookahead` must be a whole number >= 0"),
        ("name", None, "meta `name` is missing"),
        ("cells", ["...."], "meta `cells` does not have one string per row"),
        ("surprise", json.loads("[" * 20 + "]" * 20), "meta `surprise` nests deeper than 16"),
    ],
)
def test_wrong_types_in_meta_name_the_field(saved, field, value, words) -> None:  # type: ignore[no-untyped-def]
    path, _ = saved
    rewrite_meta(path, lambda meta: meta.__setitem__(field, value))
    assert words in error_of(path).message


def test_meta_nested_very_deep(saved) -> None:  # type: ignore[no-untyped-def]
    path, _ = saved
    as_plain(path)
    with np.load(path, allow_pickle=False) as data:
        arrays = {name: data[name] for name in data.files}
    arrays["meta"] = np.array('{"format": "shieldlang/1", "x": ' + "[" * 100_000 + "]" * 100_000 + "}")
    np.savez(path, **arrays)
    assert "nests too deeply" in error_of(path).message


def test_a_member_of_raw_bytes(saved) -> None:  # type: ignore[no-untyped-def]
    path, _ = saved
    with zipfile.ZipFile(path) as archive:
        members = {info.filename: archive.read(info) for info in archive.infolist()}
    members["safe.npy"] = b"raw bytes, not an npy header at all"
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    assert "damaged (`safe`)" in error_of(path).message


def test_object_arrays_are_refused_unread(saved) -> None:  # type: ignore[no-untyped-def]
    path, _ = saved
    with np.load(path, allow_pickle=False) as data:
        arrays = {name: data[name] for name in data.files}
    arrays["safe"] = np.array([object()] * 4, dtype=object)
    np.savez(path, **arrays, allow_pickle=True)
    assert "holds Python objects" in error_of(path).message


def test_a_header_that_lies_about_its_size(saved) -> None:  # type: ignore[no-untyped-def]
    """A tiny member whose header claims 2**40 elements: refused before numpy allocates."""
    path, _ = saved
    with zipfile.ZipFile(path) as archive:
        members = {info.filename: archive.read(info) for info in archive.infolist()}
    header = {"descr": "|u1", "fortran_order": False, "shape": (2**40,)}
    import io

    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, header)
    members["safe.npy"] = buffer.getvalue() + b"\x01" * 64
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    assert "says it holds (1099511627776,)" in error_of(path).message


def test_declared_sizes_are_checked_before_reading(saved) -> None:  # type: ignore[no-untyped-def]
    path, _ = saved
    as_plain(path)  # deflated members: the file is smaller than what they declare (test_artifact_formats.py: shieldlang/3)
    size = path.stat().st_size
    with pytest.raises(DataError, match=f"declares .* bytes uncompressed, more than the {size:,} allowed"):
        load_tables(path, max_bytes=size)


def test_a_spec_given_as_artifact(tmp_path: Path) -> None:
    from shieldlang.runtime.shield import Shield

    with pytest.raises(DataError) as info:
        Shield.load(ROOT / "specs" / "paper_clockwise.shield")
    assert "this is a spec (.shield), not a compiled artifact" in info.value.message
    assert info.value.hint is not None and "shieldlang compile" in info.value.hint


def test_non_regular_inputs(tmp_path: Path) -> None:
    import os

    fifo = tmp_path / "pipe.npz"
    os.mkfifo(fifo)
    assert "FIFO" in error_of(fifo).message


def test_tables_and_meta_round_trip_through_json(saved) -> None:  # type: ignore[no-untyped-def]
    from shieldlang.tables.compiled import Meta

    path, tables = saved
    loaded = load_tables(path)
    assert isinstance(loaded.meta, Meta)
    assert Meta.from_json(loaded.meta.to_json()) == loaded.meta
    assert loaded.meta.replace(tables_sha256=None) == tables.meta
    assert loaded.meta.actions == ("up", "right", "down", "left") and loaded.meta.world is not None
    assert loaded.meta.world.shape == (5, 6) and loaded.shape == (5, 6)


# ---------------------------------------------------------------- what the hash covers


PAPER_TEXT = (ROOT / "specs" / "paper_clockwise.shield").read_text()


def _compiled(tmp_path: Path, text: str):  # type: ignore[no-untyped-def]
    import shieldlang

    spec_path = tmp_path / "paper.shield"
    spec_path.write_text(text)
    spec = shieldlang.load(spec_path)
    save_tables(compile_tables(spec).tables, tmp_path / "paper.npz")
    return tmp_path / "paper.npz"


def test_edits_the_shield_cannot_depend_on_keep_the_artifact_current(tmp_path: Path) -> None:
    import shieldlang

    path = _compiled(tmp_path, PAPER_TEXT)
    for edit in (
        "# a comment the shield cannot see\n" + PAPER_TEXT,
        PAPER_TEXT.replace("reward step -1", "reward step -5").replace("reward goal 10", "reward goal 99"),
        PAPER_TEXT.replace('shield "paper-clockwise"', 'shield "renamed"'),
    ):
        assert edit != PAPER_TEXT
        shield = shieldlang.Shield.load(path, spec=shieldlang.loads(edit, filename="paper.shield"))
        assert shield.n_states == 30


def test_a_stale_artifact_says_what_changed(tmp_path: Path) -> None:
    import shieldlang

    path = _compiled(tmp_path, PAPER_TEXT)
    changed = PAPER_TEXT.replace("prefer avoiding obstacles clockwise", "prefer going towards goal")
    assert changed != PAPER_TEXT
    with pytest.raises(DataError, match="stale.*`preferences` block has changed"):
        shieldlang.Shield.load(path, spec=shieldlang.loads(changed, filename="paper.shield"))


# ---------------------------------------------------------------- tampering and signing


def test_a_tampered_artifact_loads_without_a_spec_but_not_with_one(tmp_path: Path) -> None:
    """The plain checksum can be recomputed: only the spec (or a key) catches the edit."""
    import shieldlang

    path = _compiled(tmp_path, PAPER_TEXT)
    rewrite_tables(path, lambda arrays: arrays["safe"].fill(True))
    assert load_tables(path).safe.all()  # what the docs say: the checksum does not protect this
    with pytest.raises(DataError, match="tables differ from what paper.shield compiles to: `safe` differs"):
        shieldlang.Shield.load(path, spec=shieldlang.loads(PAPER_TEXT, filename="paper.shield"))


def test_signed_artifacts(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from shieldlang.runtime.shield import Shield

    monkeypatch.delenv("SHIELDLANG_KEY", raising=False)
    tables = compile_tables(paper_spec()).tables
    signed, unsigned = tmp_path / "signed.npz", tmp_path / "unsigned.npz"
    save_tables(tables, signed, key=b"a secret of sixteen+ bytes")
    save_tables(tables, unsigned)
    assert Shield.load(signed, key=b"a secret of sixteen+ bytes").n_states == 30
    assert Shield.load(signed).n_states == 30  # no key in effect: the signature is not checked
    with pytest.raises(DataError, match="not signed"):
        load_tables(unsigned, key="a secret of sixteen+ bytes")
    with pytest.raises(DataError, match="signature does not match"):
        load_tables(signed, key="another key")
    rewrite_tables(signed, lambda arrays: arrays["safe"].fill(True))
    with pytest.raises(DataError, match="signature does not match"):
        load_tables(signed, key="a secret of sixteen+ bytes")
    monkeypatch.setenv("SHIELDLANG_KEY", "from the environment")
    with pytest.raises(DataError, match="not signed"):
        Shield.load(unsigned)


# ---------------------------------------------------------------- writing


def test_targets_that_are_not_plain_files_are_refused(tmp_path: Path) -> None:
    import os
    import stat

    tables = compile_tables(paper_spec()).tables
    os.mkfifo(tmp_path / "pipe.npz")
    with pytest.raises(DataError, match="a FIFO"):
        save_tables(tables, tmp_path / "pipe.npz")
    with pytest.raises(DataError, match="a character device"):
        save_tables(tables, "/dev/null")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)  # untouched
    real = tmp_path / "real.npz"
    real.write_bytes(b"x")
    (tmp_path / "link.npz").symlink_to(real)
    with pytest.raises(DataError, match="symbolic link"):
        save_tables(tables, tmp_path / "link.npz")
    assert real.read_bytes() == b"x"
    real.chmod(0o444)
    with pytest.raises(DataError, match="read-only"):
        save_tables(tables, real)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.npz", "pipe.npz", "real.npz"]


def test_an_interrupted_write_removes_its_temporary_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from shieldlang.tables import artifact

    def interrupted(file, arrays):  # type: ignore[no-untyped-def]
        file.write(b"half")
        raise KeyboardInterrupt

    monkeypatch.setattr(artifact, "_write_npz", interrupted)
    with pytest.raises(KeyboardInterrupt):
        save_tables(compile_tables(paper_spec()).tables, tmp_path / "x.npz")
    assert list(tmp_path.iterdir()) == []


def test_sigterm_while_writing_removes_the_temporary_file(tmp_path: Path) -> None:
    import os
    import signal
    import subprocess
    import sys
    import time

    script = f"""
import sys, time
sys.path.insert(0, {str(ROOT)!r})
from shieldlang.tables import artifact
from tests.test_artifact import paper_spec
from shieldlang.synthesis.compiler import compile_tables
def slow(file, arrays):
    file.write(b"half")
    print("writing", flush=True)
    time.sleep(30)
artifact._write_npz = slow
artifact.save_tables(compile_tables(paper_spec()).tables, {str(tmp_path / "x.npz")!r})
"""
    process = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    assert process.stdout is not None and process.stdout.readline().strip() == "writing"
    assert any(p.name.startswith(".shieldlang-") for p in tmp_path.iterdir())
    os.kill(process.pid, signal.SIGTERM)
    assert process.wait(timeout=30) == 128 + signal.SIGTERM
    time.sleep(0.1)
    assert list(tmp_path.iterdir()) == []


def test_a_negative_seed_is_a_clean_error() -> None:
    import shieldlang

    with pytest.raises(DataError, match="seed must be a whole number >= 0"):
        shieldlang.compile(paper_spec(), seed=-1)


# ---------------------------------------------------------------- shieldlang/2: the product map


def product_saved(tmp_path: Path) -> tuple[Path, CompiledTables]:
    from tests.product_helpers import product_tables

    tables, _, _ = product_tables()
    path = tmp_path / "kitchen.npz"
    save_tables(tables, path)
    return path, tables


def test_a_product_round_trips(tmp_path: Path) -> None:
    from shieldlang.tables.artifact import PRODUCT_ARRAYS, member_names

    path, tables = product_saved(tmp_path)
    with np.load(path, allow_pickle=False) as data:
        assert set(data.files) == {"meta", *member_names((*ARRAYS, *WITNESS_ARRAYS, *PRODUCT_ARRAYS))}
        assert "product_index" not in data.files  # rebuilt on load from the product states' pairs
        meta = json.loads(data["meta"].tobytes())
    assert meta["format"] == "shieldlang/3" and meta["monitor_names"][1] == "charger visited"
    loaded = load_tables(path)
    assert loaded.product is not None and tables.product is not None
    for name in PRODUCT_ARRAYS:
        attr = name.removeprefix("product_")
        assert np.array_equal(getattr(loaded.product, attr), getattr(tables.product, attr))
    assert loaded.product.monitor_names == tables.product.monitor_names
    assert "monitor_names" not in loaded.meta  # it lives in the product map, not the meta
    assert loaded.world_shape == (3, 4) and loaded.shape is None


def test_a_spec_without_history_writes_no_product_arrays(saved) -> None:  # type: ignore[no-untyped-def]
    path, _ = saved
    with np.load(path, allow_pickle=False) as data:
        assert not [n for n in data.files if n.startswith("product_")] and "sizes" not in load_tables(path).meta
    assert load_tables(path).product is None


def test_a_shieldlang_1_artifact_still_loads() -> None:
    """tests/fixtures/paper_v1.npz was written by shieldlang before the product map."""
    path = ROOT / "tests" / "fixtures" / "paper_v1.npz"
    with np.load(path, allow_pickle=False) as data:
        assert json.loads(str(data["meta"]))["format"] == "shieldlang/1"
    loaded = load_tables(path)
    fresh = compile_tables(paper_spec()).tables
    assert loaded.product is None and loaded.meta.format == "shieldlang/1"
    assert np.array_equal(loaded.safe, fresh.safe) and np.array_equal(loaded.preferred, fresh.preferred)
    from shieldlang.runtime.shield import Shield

    shield = Shield(loaded, seed=0)
    assert shield.start(24).state == 24
    assert str(shield.decide(24, 3).explanation).endswith("because going left would leave the grid.")


def test_a_shieldlang_1_artifact_with_product_arrays_is_refused(tmp_path: Path) -> None:
    from shieldlang.tables.artifact import tables_checksum

    path, _ = product_saved(tmp_path)

    def downgrade(arrays):  # type: ignore[no-untyped-def]
        meta = json.loads(str(arrays["meta"]))
        meta["format"] = "shieldlang/1"
        meta.pop(CHECKSUM_KEY)
        meta[CHECKSUM_KEY] = tables_checksum(arrays, meta)
        arrays["meta"] = np.array(json.dumps(meta))

    rewrite(path, downgrade)
    assert "cannot hold a product map" in error_of(path).message


def _resigned(path: Path, change) -> None:  # type: ignore[no-untyped-def]
    """Edit the arrays and recompute the checksum: what a careful tamperer would do."""
    from shieldlang.tables.artifact import tables_checksum

    def edit(arrays):  # type: ignore[no-untyped-def]
        change(arrays)
        meta = json.loads(str(arrays["meta"]))
        meta.pop(CHECKSUM_KEY)
        meta[CHECKSUM_KEY] = tables_checksum(arrays, meta)
        arrays["meta"] = np.array(json.dumps(meta))

    rewrite(path, edit)


def _set(name: str, index: tuple[int, ...], value: int):  # type: ignore[no-untyped-def]
    def change(arrays):  # type: ignore[no-untyped-def]
        array = arrays[name].copy()
        array[index] = value
        arrays[name] = array

    return change


@pytest.mark.parametrize(
    ("change", "words"),
    [
        (_set("product_update", (0, 0, 0), 7), "`product_update` holds a monitor state index outside"),
        (_set("product_world_state", (3,), 4), "disagree"),
        (_set("product_index", (0, 2), 0), "disagree"),
        (_set("product_monitor_state", (0,), -1), "outside"),
        (_set("product_letter", (0,), 9), "a letter index outside"),
        (_set("product_violated", (2,), 5), "a safety rule index outside"),
        (_set("product_initial", (0,), 3), "outside"),
        (lambda arrays: arrays.update(product_update=arrays["product_update"][:, :, :2].copy()), "shape"),
        (lambda arrays: arrays.update(product_index=arrays["product_index"][:-1].copy()), "shape"),
        (lambda arrays: arrays.update(product_letter=arrays["product_letter"].astype(np.int64)), "dtype"),
        (lambda arrays: arrays.pop("product_index"), "lacks `product_index`"),
        (
            lambda arrays: arrays.update(meta=np.array(json.dumps({**json.loads(str(arrays["meta"])), "monitor_names": ["a"]}))),
            "`monitor_names` has 1 names for 3",
        ),
    ],
)
def test_a_tampered_product_is_refused(tmp_path: Path, change, words: str) -> None:  # type: ignore[no-untyped-def]
    path, _ = product_saved(tmp_path)
    _resigned(path, change)
    assert words in error_of(path).message


def test_an_edited_product_is_caught_by_the_checksum(tmp_path: Path) -> None:
    path, _ = product_saved(tmp_path)
    rewrite(path, _set("product_update", (0, 1, 0), 0))
    assert "checksum" in error_of(path).message


def test_compare_tables_catches_a_consistent_product_edit(tmp_path: Path) -> None:
    """A product edited so that it still checks out (monitor names swapped) is refused when the
    artifact is compared with a fresh compile."""
    import dataclasses

    from shieldlang.tables.artifact import compare_tables
    from tests.product_helpers import product_tables

    tables, _, product = product_tables()
    edited = dataclasses.replace(tables, product=dataclasses.replace(product, monitor_names=("a", "b", "c")))
    with pytest.raises(DataError, match="monitor_names"):
        compare_tables(edited, tables)
    with pytest.raises(DataError, match="product map"):
        compare_tables(dataclasses.replace(tables, product=None), tables)
    compare_tables(tables, tables)


@settings(max_examples=80, deadline=None)
@given(st.data())
def test_any_product_edit_is_refused_or_caught_against_the_spec(tmp_path_factory, data) -> None:  # type: ignore[no-untyped-def]
    """Edit one entry of one product array and re-sign the checksum: the artifact is refused on
    load, or loads with a product map that is internally sound (`check_product` holds); given
    the spec, `Shield.load` refuses every edit that changed anything."""
    from shieldlang.lang.loading import load
    from shieldlang.runtime.shield import Shield
    from shieldlang.tables.artifact import PRODUCT_ARRAYS, check_product

    spec = load(ROOT / "specs" / "household_over_time.shield")
    path = tmp_path_factory.mktemp("fuzz") / "hh.npz"
    Shield(compile_tables(spec).tables).save(path)
    as_plain(path)
    with np.load(path, allow_pickle=False) as stored:
        name = data.draw(st.sampled_from(sorted(PRODUCT_ARRAYS)))
        array = stored[name]
    position = tuple(data.draw(st.integers(0, side - 1)) for side in array.shape)
    value = data.draw(st.integers(-3, max(int(array.max()) + 3, 3)))
    changed = int(array[position]) != value
    _resigned(path, _set(name, position, value))
    try:
        loaded = load_tables(path)
    except DataError as error:
        assert "Traceback" not in str(error)
        return
    assert loaded.product is not None
    check_product(loaded.product, loaded.n_states, loaded.n_actions, len(loaded.meta.safety_rules))
    if changed:
        with pytest.raises(DataError):
            Shield.load(path, spec=spec)
