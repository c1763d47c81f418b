"""`shieldlang experiment`, run as a user runs it (a subprocess), with tiny budgets."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import pytest

from tests.conftest import ROOT, assert_no_traceback, run_shieldlang

PNG = b"\x89PNG\r\n\x1a\n"


def test_the_paper_comparison_writes_csv_and_png(tmp_path: Path) -> None:
    out_csv, out_png = tmp_path / "out.csv", tmp_path / "out.png"
    result = run_shieldlang(
        "experiment", "--compare", "none,north,south,clockwise,anticlockwise",
        "--seeds", "2", "--episodes", "4", "--csv", str(out_csv), "--plot", str(out_png), "--jobs", "2",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert_no_traceback(result)
    with open(out_csv, newline="") as handle:
        rows = list(csv.reader(handle))
    assert rows[0] == ["condition", "seed", "episode", "reward", "cumulative_reward", "violations"]
    assert len(rows) == 1 + 5 * 2 * 4
    assert {row[0] for row in rows[1:]} == {"none", "north", "south", "clockwise", "anticlockwise"}
    assert out_png.read_bytes()[:8] == PNG
    out = result.stdout
    assert "experiment: paper, q-learning (learning safe), 2 seeds x 4 episodes" in out
    for word in ("final accumulated reward", "violations", "crashes", "greedy policy on a shortest path from", "at the end", "(se "):
        assert word in out
    assert "greedy reaches goal after" not in out and "never" not in out
    assert f"wrote {out_csv} (40 rows)" in out and f"wrote {out_png}" in out


def test_a_file_of_ones_own_with_its_own_rules_and_presets(tmp_path: Path) -> None:
    out_csv = tmp_path / "household.csv"
    result = run_shieldlang(
        "experiment", "specs/household.shield", "--compare", "none,spec,L2,l4",
        "--seeds", "1", "--first-seed", "7", "--episodes", "3", "--csv", str(out_csv), "--jobs", "1", "-q",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    with open(out_csv, newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [(r["condition"], r["seed"], r["episode"]) for r in rows][:4] == [
        ("none", "7", "1"), ("none", "7", "2"), ("none", "7", "3"), ("spec", "7", "1"),
    ]  # fmt: skip
    assert "experiment: household" in result.stdout
    # L2 and L4 differ only in explanations, which never change an action.
    l2 = [r["reward"] for r in rows if r["condition"] == "L2"]
    l4 = [r["reward"] for r in rows if r["condition"] == "L4"]
    assert l2 == l4 and len(l2) == 3


def test_the_same_seed_gives_the_same_csv_whatever_the_jobs(tmp_path: Path) -> None:
    texts = []
    for jobs in ("1", "2"):
        path = tmp_path / f"jobs{jobs}.csv"
        result = run_shieldlang(
            "experiment", "--compare", "none,clockwise", "--seeds", "2", "--episodes", "8",
            "--csv", str(path), "--jobs", jobs, "-q",
        )  # fmt: skip
        assert result.returncode == 0, result.stderr
        texts.append(path.read_text())
    assert texts[0] == texts[1]


def test_an_unknown_condition_is_reported_with_the_valid_ones() -> None:
    result = run_shieldlang("experiment", "--compare", "none,nort", "--seeds", "1", "--episodes", "1")
    assert result.returncode == 1
    assert_no_traceback(result)
    assert "error: unknown condition 'nort'" in result.stderr
    assert "did you mean `north`?" in result.stderr
    assert "none, north, south, clockwise, anticlockwise, spec, L1, L2, L3, L4" in result.stderr


def test_data_errors_exit_1_before_any_run(tmp_path: Path) -> None:
    missing = run_shieldlang("experiment", str(tmp_path / "missing.shield"), "--episodes", "1", "--seeds", "1")
    assert missing.returncode == 1 and "no such file" in missing.stderr
    folder = run_shieldlang("experiment", "--csv", str(tmp_path / "no" / "out.csv"), "--episodes", "1", "--seeds", "1")
    assert folder.returncode == 1 and "no such folder" in folder.stderr
    directory = run_shieldlang("experiment", "--plot", str(tmp_path), "--episodes", "1", "--seeds", "1")
    assert directory.returncode == 1 and "is a directory" in directory.stderr
    param = run_shieldlang("experiment", "--param", "learning_rat=0.1", "--episodes", "1", "--seeds", "1")
    assert param.returncode == 1 and "did you mean `learning_rate`?" in param.stderr
    for result in (missing, folder, directory, param):
        assert_no_traceback(result)
        assert result.stdout == ""


def test_a_broken_spec_is_reported_with_its_position(tmp_path: Path) -> None:
    spec = tmp_path / "broken.shield"
    spec.write_text((ROOT / "specs" / "paper_north.shield").read_text().replace("never enter obstacle", "never enter obstacel"))
    result = run_shieldlang("experiment", str(spec), "--episodes", "1", "--seeds", "1")
    assert result.returncode == 1
    assert_no_traceback(result)
    assert f"{spec}:" in result.stderr and "obstacel" in result.stderr


@pytest.mark.parametrize("arguments", [["--seeds", "0"], ["--episodes", "x"], ["--band", "wide"], ["--jobs", "0"]])
def test_usage_errors_exit_2(arguments: list[str]) -> None:
    result = run_shieldlang("experiment", *arguments)
    assert result.returncode == 2
    assert_no_traceback(result)


def test_help_lists_the_conditions_and_examples() -> None:
    result = run_shieldlang("experiment", "--help")
    assert result.returncode == 0
    for word in ("anticlockwise", "L1 .. L4", "examples:", "--compare", "--jobs", "exit codes"):
        assert word in result.stdout


def test_a_missing_matplotlib_names_the_extra_and_runs_nothing(tmp_path: Path) -> None:
    # In a child interpreter whose `import matplotlib` fails.
    import subprocess

    code = (
        "import sys; sys.modules['matplotlib'] = None\n"
        "from shieldlang.cli.app import main\n"
        f"sys.exit(main(['experiment', '--seeds', '1', '--episodes', '1', '--plot', {str(tmp_path / 'p.png')!r}]))\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env={"PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 1
    assert "pip install 'shieldlang[plot]'" in result.stderr
    assert result.stdout == ""
