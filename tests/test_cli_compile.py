"""`shieldlang compile` and `shieldlang show` run as a user runs them, in a subprocess."""

from __future__ import annotations

import json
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
    with np.load(out, allow_pickle=False) as data:  # shieldlang/3: the meta says the tables' sizes
        assert json.loads(data["meta"].tobytes())["sizes"] == {"S": 30, "A": 4}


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


# ---------------------------------------------------------------- issue 12: targets and pictures


def test_compile_into_a_folder(paper: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    result = run_shieldlang("compile", str(paper), "-o", str(out))
    assert result.returncode == 0, result.stderr
    assert (out / "paper.npz").exists() and f"-> {out / 'paper.npz'}" in result.stdout


@pytest.mark.parametrize(("target", "words"), [("/dev/null", "a character device"), ("fifo", "a FIFO"), ("link", "symbolic link")])
def test_compile_refuses_targets_that_are_not_plain_files(paper: Path, tmp_path: Path, target: str, words: str) -> None:
    import os

    if target == "fifo":
        os.mkfifo(tmp_path / "fifo")
    if target == "link":
        (tmp_path / "real.npz").write_bytes(b"keep me")
        (tmp_path / "link").symlink_to(tmp_path / "real.npz")
    path = target if target.startswith("/") else str(tmp_path / target)
    result = run_shieldlang("compile", str(paper), "-o", path)
    assert result.returncode == 1 and words in result.stderr, result.stderr
    assert_no_traceback(result)
    if target == "link":
        assert (tmp_path / "real.npz").read_bytes() == b"keep me"


def test_compile_refuses_a_read_only_file(paper: Path, tmp_path: Path) -> None:
    target = tmp_path / "locked.npz"
    target.write_bytes(b"old")
    target.chmod(0o444)
    result = run_shieldlang("compile", str(paper), "-o", str(target))
    assert result.returncode == 1 and "read-only" in result.stderr
    assert target.read_bytes() == b"old"


def test_signed_artifacts_from_the_command_line(paper: Path, tmp_path: Path) -> None:
    import os

    key = tmp_path / "shield.key"
    key.write_text("correct horse battery staple\n")
    signed = tmp_path / "signed.npz"
    result = run_shieldlang("compile", str(paper), "-o", str(signed), "--key-file", str(key))
    assert result.returncode == 0 and "signed        yes" in result.stdout, result.stdout
    unsigned = tmp_path / "unsigned.npz"
    assert run_shieldlang("compile", str(paper), "-o", str(unsigned), "-q").returncode == 0
    os.environ["SHIELDLANG_KEY"] = "correct horse battery staple"
    try:
        assert run_shieldlang("show", str(signed), "--limit", "0").returncode == 0
        refused = run_shieldlang("show", str(unsigned), "--limit", "0")
        assert refused.returncode == 1 and "not signed" in refused.stderr
    finally:
        del os.environ["SHIELDLANG_KEY"]


def test_show_png_without_an_extension_says_what_it_wrote(paper: Path, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    result = run_shieldlang("show", str(paper), "--png", str(tmp_path / "picture"))
    assert result.returncode == 0, result.stderr
    assert f"wrote {tmp_path / 'picture.png'}" in result.stdout
    assert (tmp_path / "picture.png").read_bytes()[:4] == b"\x89PNG"
    assert not (tmp_path / "picture").exists()
    wrong = run_shieldlang("show", str(paper), "--png", str(tmp_path / "picture.jpg"))
    assert wrong.returncode == 1 and "writes a PNG" in wrong.stderr


def test_show_png_reports_a_failed_write() -> None:
    pytest.importorskip("matplotlib")
    result = run_shieldlang("show", str(PAPER), "--png", "/dev/full")
    assert result.returncode == 1 and "cannot write the picture: No space left on device" in result.stderr
    assert "wrote" not in result.stdout
    assert_no_traceback(result)


def test_show_lists_regions_and_marks_holes() -> None:
    house = run_shieldlang("show", "specs/household.shield", "--limit", "0")
    assert "regions: doorway: (0, 3), (1, 3)" in house.stdout
    lake = run_shieldlang("show", "specs/frozenlake_4x4.shield", "--limit", "0")
    assert lake.returncode == 0, lake.stderr
    assert "1  ↓  H  ↓  H" in lake.stdout and "labels: hole: (1, 1)" in lake.stdout
