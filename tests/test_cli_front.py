"""`shieldlang check` and `shieldlang fmt`, run as a user runs them (a subprocess)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.conftest import ROOT, assert_no_traceback, run_shieldlang

SPECS = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "specs").glob("*.shield"))
ERRORS = sorted((ROOT / "tests" / "errors").glob("*.shield"))


def test_check_every_example_spec() -> None:
    result = run_shieldlang("check", *SPECS)
    assert result.returncode == 0, result.stderr
    assert f"{len(SPECS)} of {len(SPECS)} files ok" in result.stdout


@pytest.mark.parametrize("path", ERRORS, ids=lambda p: p.stem)
def test_check_reports_each_malformed_input_with_position(path: Path) -> None:
    relative = str(path.relative_to(ROOT))
    result = run_shieldlang("check", relative)
    golden = path.with_suffix(".expected").read_text()
    expected = golden[: golden.rindex("[codes: ")]  # the codes line is for tests, not printed
    assert result.returncode == (0 if ": warning: " in expected.split("\n", 1)[0] else 1)
    assert_no_traceback(result)
    assert result.stderr == expected


def test_check_reports_every_file_and_fails_if_any_fails(tmp_path: Path) -> None:
    result = run_shieldlang("check", SPECS[0], str(ERRORS[0].relative_to(ROOT)), str(tmp_path / "missing.shield"), str(tmp_path))
    assert result.returncode == 1
    assert_no_traceback(result)
    assert f"{SPECS[0]}: ok" in result.stdout
    assert "missing.shield: error: no such file" in result.stderr
    assert f"{tmp_path}: error: this is a directory" in result.stderr
    assert "1 of 4 files ok" in result.stdout


def test_check_binary_garbage(tmp_path: Path) -> None:
    path = tmp_path / "garbage.shield"
    path.write_bytes(bytes(range(256)) * 4)
    result = run_shieldlang("check", str(path))
    assert result.returncode == 1
    assert_no_traceback(result)
    assert f"{path}:1:1: error: this is not a text file" in result.stderr


def test_usage_errors_exit_2() -> None:
    assert run_shieldlang("check").returncode == 2
    assert run_shieldlang("frobnicate").returncode == 2
    assert run_shieldlang().returncode == 2


def test_help_teaches_by_example() -> None:
    result = run_shieldlang("--help")
    assert result.returncode == 0 and "examples:" in result.stdout and "check" in result.stdout
    for command in ("check", "fmt"):
        sub = run_shieldlang(command, "--help")
        assert sub.returncode == 0 and "examples:" in sub.stdout


def test_fmt_prints_canonical_text_that_checks(tmp_path: Path) -> None:
    source = ROOT / "specs" / "household.shield"
    result = run_shieldlang("fmt", str(source))
    assert result.returncode == 0
    out = tmp_path / "canonical.shield"
    out.write_text(result.stdout)
    assert run_shieldlang("check", str(out)).returncode == 0
    assert run_shieldlang("fmt", "--check", str(out)).returncode == 0


def test_fmt_check_and_write(tmp_path: Path) -> None:
    path = tmp_path / "messy.shield"
    path.write_text('world grid {map """\n S.G\n"""}\nsafety {never enter  the obstacles}\n')
    check = run_shieldlang("fmt", "--check", str(path))
    assert check.returncode == 1 and "not in canonical layout" in check.stderr
    write = run_shieldlang("fmt", "--write", str(path))
    assert write.returncode == 0
    assert "never enter obstacles" in path.read_text()
    assert run_shieldlang("fmt", "--check", str(path)).returncode == 0


def test_fmt_of_a_malformed_file_is_an_error_not_a_traceback(tmp_path: Path) -> None:
    path = tmp_path / "bad.shield"
    path.write_text("world grid {\n")
    result = run_shieldlang("fmt", str(path))
    assert result.returncode == 1
    assert_no_traceback(result)
    assert f"{path}:1:13: error:" in result.stderr


@pytest.mark.parametrize(
    "args",
    [
        ["run", "--seed", "-1"],
        ["run", "--episodes", "many"],
        ["verify", "specs/paper_north.shield", "--examples", "0"],
        ["verify", "specs/paper_north.shield", "--seed", "-3"],
        ["experiment", "--seeds", "0"],
        ["experiment", "--first-seed", "-1"],
        ["compile"],
        ["show"],
    ],
    ids=lambda a: " ".join(a),
)
def test_bad_arguments_are_usage_errors_naming_the_option(args: list[str]) -> None:
    result = run_shieldlang(*args)
    assert result.returncode == 2
    assert_no_traceback(result)
    assert "error:" in result.stderr
