"""`shieldlang compile` and `shieldlang show` run as a user runs them, in a subprocess."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import ROOT, assert_no_traceback, run_shieldlang

PAPER = ROOT / "specs" / "paper_clockwise.shield"
TRAP = '''shield "trap"
world grid {
  map """
    S . #
    # # G
  """
}
safety {
  never enter obstacle
  never leave grid
  never go left in free
}
'''


@pytest.fixture
def paper(tmp_path: Path) -> Path:
    path = tmp_path / "paper.shield"
    shutil.copy(PAPER, path)
    return path


def test_compile_writes_next_to_the_spec_and_summarises(paper: Path) -> None:
    result = run_shieldlang("compile", str(paper))
    assert result.returncode == 0, result.stderr
    out = paper.with_suffix(".npz")
    assert out.exists()
    for word in ("states", "actions", "unsafe pairs", "winning", "preferences", "time", "30 (5 x 6 grid"):
        assert word in result.stdout
    with np.load(out, allow_pickle=False) as data:
        assert data["safe"].shape == (30, 4)


def test_compile_output_option_and_warnings_on_stderr(tmp_path: Path) -> None:
    spec = tmp_path / "trap.shield"
    spec.write_text(TRAP)
    out = tmp_path / "out" / "t.npz"
    out.parent.mkdir()
    result = run_shieldlang("compile", str(spec), "-o", str(out))
    assert result.returncode == 0, result.stderr
    assert out.exists()
    assert f"{spec}:9:3: warning:" in result.stderr
    assert "no safe action" in result.stderr and "^" in result.stderr
    assert ": warning:" not in result.stdout


def test_strict_fails_on_warnings(tmp_path: Path) -> None:
    spec = tmp_path / "trap.shield"
    spec.write_text(TRAP)
    result = run_shieldlang("compile", str(spec), "--strict")
    assert result.returncode == 1
    assert ": error:" in result.stderr
    assert not spec.with_suffix(".npz").exists()
    assert_no_traceback(result)


def test_compile_errors_are_reported_without_traceback(tmp_path: Path) -> None:
    missing = run_shieldlang("compile", str(tmp_path / "nope.shield"))
    assert missing.returncode == 1 and "no such file" in missing.stderr
    assert_no_traceback(missing)
    bad = tmp_path / "bad.shield"
    bad.write_text('shield "x"\nworld grid {\n  map """\n    S . Q\n  """\n}\n')
    result = run_shieldlang("compile", str(bad))
    assert result.returncode == 1 and "error" in result.stderr
    assert_no_traceback(result)
    unwritable = run_shieldlang("compile", str(PAPER), "-o", str(tmp_path / "no" / "dir" / "x.npz"))
    assert unwritable.returncode == 1
    assert_no_traceback(unwritable)


def test_show_a_spec_and_an_artifact_alike(paper: Path) -> None:
    from_spec = run_shieldlang("show", str(paper))
    assert from_spec.returncode == 0, from_spec.stderr
    assert run_shieldlang("compile", str(paper), "-q").returncode == 0
    from_artifact = run_shieldlang("show", str(paper.with_suffix(".npz")))
    assert from_artifact.returncode == 0, from_artifact.stderr
    assert from_spec.stdout == from_artifact.stdout
    text = from_spec.stdout
    for mark in ("#", "S", "G", "legend", "→", "unsafe moves", "leave the grid", "enter an obstacle at"):
        assert mark in text
    rows = [line for line in text.splitlines() if line[:1].isdigit()]
    assert rows[0].split()[1:] == ["·", "→", "→", "→", "↓", "G"]  # (0, 0) touches no obstacle


def test_show_png(paper: Path, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    picture = tmp_path / "paper.png"
    result = run_shieldlang("show", str(paper), "--png", str(picture))
    assert result.returncode == 0, result.stderr
    assert picture.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_show_a_damaged_artifact(tmp_path: Path) -> None:
    broken = tmp_path / "broken.npz"
    broken.write_bytes(b"PK\x03\x04 not really")
    result = run_shieldlang("show", str(broken))
    assert result.returncode == 1 and "error" in result.stderr
    assert_no_traceback(result)


def test_help_teaches_by_example() -> None:
    for command in ("compile", "show"):
        result = run_shieldlang(command, "--help")
        assert result.returncode == 0
        assert "examples:" in result.stdout and f"shieldlang {command} specs/" in result.stdout


def test_show_marks_labelled_cells_but_not_regions(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from tests.conftest import run_shieldlang

    result = run_shieldlang("show", "specs/household.shield", "--limit", "0")
    assert result.returncode == 0, result.stderr
    assert "labels: human: (3, 6)" in result.stdout
    assert "kitchen: (1, 1), (1, 2), (2, 1)" in result.stdout
    assert "doorway" not in result.stdout.split("labels:")[1]  # a region, not a thing
    artifact = tmp_path / "household.npz"
    assert run_shieldlang("compile", "specs/household.shield", "-o", str(artifact), "-q").returncode == 0
    from_artifact = run_shieldlang("show", str(artifact), "--limit", "0")
    assert "labels: human: (3, 6)" in from_artifact.stdout
