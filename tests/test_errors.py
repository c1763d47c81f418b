"""Golden-text tests of what a user reads for each mistake (tests/errors/NAME.shield -> NAME.expected).

Set UPDATE_GOLDEN=1 to rewrite the expected files after an intended change; the diff then shows
exactly how the messages changed.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from shieldlang.errors import DataError, SpecError
from shieldlang.lang.loading import load, loads

HERE = Path(__file__).resolve().parent / "errors"
CASES = sorted(HERE.glob("*.shield"))


def _report(path: Path) -> str:
    try:
        load(path.relative_to(HERE.parent.parent))
    except SpecError as error:
        return str(error) + "\n"
    raise AssertionError(f"{path.name} should not be a valid spec")


@pytest.mark.parametrize("path", CASES, ids=lambda p: p.stem)
def test_golden_error_text(path: Path) -> None:
    old = os.getcwd()
    os.chdir(HERE.parent.parent)
    try:
        report = _report(path)
    finally:
        os.chdir(old)
    expected = path.with_suffix(".expected")
    if os.environ.get("UPDATE_GOLDEN"):
        expected.write_text(report)
    assert expected.exists(), f"no golden text for {path.name}: run with UPDATE_GOLDEN=1 and review it"
    assert report == expected.read_text()


def test_every_error_has_position_and_points_into_the_file() -> None:
    for path in CASES:
        try:
            load(path)
        except SpecError as error:
            lines = path.read_bytes().split(b"\n")
            for diagnostic in error.diagnostics:
                assert diagnostic.line >= 1 and diagnostic.column >= 1
                assert diagnostic.line <= max(1, len(lines)), (path.name, diagnostic)
                assert diagnostic.filename == str(path)


def test_specerror_fields() -> None:
    with pytest.raises(SpecError) as info:
        loads('world grid {\n  map """\n  S . G\n  """\n}\nsafety {\n  never enter lava\n}\n', "mine.shield")
    error = info.value
    assert (error.filename, error.line, error.column) == ("mine.shield", 7, 15)
    assert error.message == "unknown label `lava`"
    assert error.hint is not None
    assert str(error).startswith("mine.shield:7:15: error: unknown label `lava`\n")


def test_several_errors_are_all_reported_in_order() -> None:
    with pytest.raises(SpecError) as info:
        load(HERE / "several_errors.shield")
    lines = [d.line for d in info.value.diagnostics]
    assert len(lines) == 4 and lines == sorted(lines)


def test_missing_file_and_directory_are_data_errors(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="no such file"):
        load(tmp_path / "nope.shield")
    with pytest.raises(DataError, match="directory"):
        load(tmp_path)


def test_binary_file_is_a_positioned_error(tmp_path: Path) -> None:
    path = tmp_path / "model.npz"
    path.write_bytes(b"PK\x03\x04\xff\xfe\x00garbage")
    with pytest.raises(SpecError) as info:
        load(path)
    assert "not a text file" in info.value.message
