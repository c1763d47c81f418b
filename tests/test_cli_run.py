"""`shieldlang run` as a user runs it: a subprocess, its output, its summary, its exit codes."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import ROOT, assert_no_traceback, run_shieldlang

KEYS = {"episodes", "steps", "total_reward", "violations", "overrides", "explanations"}
LINE = re.compile(r"^episode +(\d+), step +(\d+): (.+)$")


def summary_of(tmp_path: Path, *args: str) -> tuple[Any, dict[str, Any]]:
    out = tmp_path / "summary.json"
    result = run_shieldlang("run", *args, "--summary-json", str(out))
    assert_no_traceback(result)
    assert result.returncode == 0, result.stderr
    return result, json.loads(out.read_text())


def test_default_run_is_the_paper_scenario_under_l3(tmp_path: Path) -> None:
    result, summary = summary_of(tmp_path, "--episodes", "40")
    assert KEYS <= set(summary)
    assert summary["episodes"] == 40 and summary["condition"] == "L3" and summary["spec"] == "paper"
    assert summary["violations"] == 0  # every cell of the paper's map has a safe move
    assert summary["explanations"] > 0 and summary["overrides"]["total"] > 0
    assert summary["overrides"]["total"] == sum(summary["overrides"]["by_rule"].values())
    assert set(summary["overrides"]["by_rule"]) <= {
        "never enter obstacle",
        "never leave grid",
        "prefer avoiding obstacles clockwise",
    }
    assert "summary: paper, condition L3" in result.stdout
    assert "final greedy episode" in result.stdout


def test_explanations_are_printed_once_per_episode(tmp_path: Path) -> None:
    result, summary = summary_of(tmp_path, "--episodes", "15", "--seed", "4", "--explain", "episode")
    training = [LINE.match(line) for line in result.stdout.splitlines()]
    matches = [m for m in training if m]
    assert matches, result.stdout
    seen: set[tuple[str, str]] = set()
    for m in matches:
        key = (m.group(1), m.group(3))
        assert key not in seen, f"explanation repeated within episode {m.group(1)}: {m.group(3)}"
        seen.add(key)
        assert "{" not in m.group(3)
    assert len(matches) <= summary["explanations"]
    assert "... and" not in result.stdout.split("final greedy episode")[0]  # no cap in this mode


def test_the_default_output_is_readable_on_the_papers_map(tmp_path: Path) -> None:
    """Issue 12: the default printed about 970 lines here. Now each distinct explanation once,
    at most EXPLANATION_CAP of them, then how many more; the final episode the same."""
    from shieldlang.cli.run import EXPLANATION_CAP

    result, summary = summary_of(tmp_path)
    lines = result.stdout.splitlines()
    texts = [m.group(3) for m in map(LINE.match, lines) if m]
    assert 0 < len(texts) <= EXPLANATION_CAP and len(set(texts)) == len(texts)
    assert len(texts) == EXPLANATION_CAP  # the paper's map gives more distinct ones than that
    more = [line for line in lines if re.match(r"^\.\.\. and \d+ more distinct explanations? \(--explain episode", line)]
    assert len(more) == 1
    final = result.stdout.split("final greedy episode (no exploration, no learning):")[1]
    printed = [line.split(": ", 1)[1] for line in final.splitlines() if re.match(r"^  step +\d+: ", line)]
    assert len(set(printed)) == len(printed) <= min(EXPLANATION_CAP, summary["final"]["explanations"])
    assert len(lines) < 80, len(lines)


def test_explain_first_prints_each_text_once_per_run() -> None:
    result = run_shieldlang("run", "--episodes", "30", "--explain", "first", "--no-final")
    texts = [m.group(3) for m in (LINE.match(line) for line in result.stdout.splitlines()) if m]
    assert texts and len(texts) == len(set(texts))


@pytest.mark.parametrize("condition", ["L1", "L2", "l4", "none"])
def test_conditions(tmp_path: Path, condition: str) -> None:
    result, summary = summary_of(tmp_path, "--condition", condition, "--episodes", "20", "--seed", "1")
    by_kind = summary["overrides"]["by_kind"]
    if condition == "none":
        assert summary["overrides"]["total"] == 0 and summary["explanations"] == 0
        assert summary["violations"] > 0  # random exploration without a shield
    else:
        assert summary["violations"] == 0 and by_kind["unsafe"] > 0
    if condition in ("L1", "L2", "none"):
        assert summary["explanations"] == 0 and not any(LINE.match(line) for line in result.stdout.splitlines())
    else:
        assert summary["explanations"] > 0
    if condition in ("L2", "l4", "none"):
        assert by_kind["preferred"] == 0
    assert summary["condition"] == {"l4": "L4"}.get(condition, condition)


@pytest.mark.parametrize("agent", ["q-learning", "sarsa", "expected-sarsa", "double-q"])
def test_agents(tmp_path: Path, agent: str) -> None:
    _, summary = summary_of(tmp_path, "--agent", agent, "--episodes", "10", "--quiet")
    assert summary["agent"] == agent and summary["episodes"] == 10


def test_quiet_prints_only_the_summary() -> None:
    result = run_shieldlang("run", "--episodes", "10", "--quiet")
    assert result.returncode == 0 and result.stderr == ""
    assert result.stdout.startswith("summary: ")


def test_a_spec_file_and_options(tmp_path: Path) -> None:
    spec = ROOT / "specs" / "paper_north.shield"
    _, summary = summary_of(tmp_path, str(spec), "--episodes", "10", "--max-steps", "15", "--param", "learning_rate=0.5", "--quiet")
    assert summary["episodes"] == 10 and summary["steps"] <= 150


def test_the_same_seed_gives_the_same_run(tmp_path: Path) -> None:
    _, first = summary_of(tmp_path, "--episodes", "25", "--seed", "9", "--quiet")
    _, second = summary_of(tmp_path, "--episodes", "25", "--seed", "9", "--quiet")
    assert first == second


@pytest.mark.parametrize(
    ("args", "code", "words"),
    [
        (["--condition", "L5"], 2, "unknown condition 'L5'"),
        (["--agent", "ppo"], 2, "invalid choice"),
        (["--episodes", "0"], 2, "must be at least 1"),
        (["--param", "nonsense"], 2, "expected NAME=VALUE"),
        (["--param", "learning_rat=0.1"], 1, "did you mean `learning_rate`"),
        (["--param", "learning_rate=fast"], 2, "learning_rate must be a number, got 'fast'"),
        (["--param", "gamma=abc"], 2, "gamma must be a number"),
        (["--param", "initial_q=x"], 2, "initial_q must be a number"),
        (["--param", "initial_q=nan"], 2, "initial_q must be a finite number"),
        (["--param", "gamma="], 2, "gamma must be a number, got ''"),
        (["--param", "epsilon_decay_episodes=1.5"], 2, "epsilon_decay_episodes must be a whole number"),
        (["--param", "learning=fast"], 2, "unknown learning 'fast'"),
        (["--unsafe-penalty", "nan"], 2, "'nan' is not a finite number"),
        (["--unsafe-penalty=-inf"], 2, "'-inf' is not a finite number"),
        (["--learning", "greedy"], 2, "invalid choice"),
        (["no/such/file.shield"], 1, "no such file"),
    ],
)
def test_bad_input(args: list[str], code: int, words: str) -> None:
    result = run_shieldlang("run", *args, "--episodes", "1") if "--episodes" not in args else run_shieldlang("run", *args)
    assert_no_traceback(result)
    assert result.returncode == code
    assert words in result.stderr


def test_a_spec_with_errors(tmp_path: Path) -> None:
    bad = tmp_path / "bad.shield"
    bad.write_text('world grid {\n  map """\n    S . G\n  """\n}\nsafety {\n  never enter obstacel\n}\n')
    result = run_shieldlang("run", str(bad), "--episodes", "1")
    assert_no_traceback(result)
    assert result.returncode == 1 and "bad.shield:7:" in result.stderr


def test_an_unwritable_summary_path(tmp_path: Path) -> None:
    result = run_shieldlang("run", "--episodes", "1", "--quiet", "--summary-json", str(tmp_path / "no" / "dir.json"))
    assert_no_traceback(result)
    assert result.returncode == 1 and "cannot write the summary" in result.stderr


def test_help() -> None:
    result = run_shieldlang("run", "--help")
    assert result.returncode == 0 and "--condition" in result.stdout and "exit codes" in result.stdout


def test_unsafe_penalty_and_silence(tmp_path: Path) -> None:
    """The penalty acts in the paper's learning mode (with `safe` the unsafe values it teaches
    are never read, so it changes nothing)."""
    paper = ("--episodes", "60", "--learning", "paper")
    result, summary = summary_of(tmp_path, *paper, "--unsafe-penalty", "-10", "--explain", "off")
    assert not any(LINE.match(line) for line in result.stdout.splitlines())
    assert summary["explanations"] > 0  # given, just not printed
    _, plain = summary_of(tmp_path, *paper, "--quiet")
    assert summary["overrides"]["by_kind"]["unsafe"] < plain["overrides"]["by_kind"]["unsafe"]
    assert summary["learning"] == "paper"


def test_the_final_episode_line_counts_in_words() -> None:
    from shieldlang.cli.run import format_summary

    summary = {
        "spec": "paper",
        "condition": "L3",
        "agent": "q-learning",
        "seed": 0,
        "episodes": 1,
        "steps": 9,
        "total_reward": 1.0,
        "violations": 0,
        "explanations": 1,
        "overrides": {"total": 1, "by_kind": {"unsafe": 1}, "by_rule": {"never leave grid": 1}},
        "final": {"reward": 1.0, "steps": 1, "reached_terminal": True, "violations": 2, "overrides": 1},
    }
    text = format_summary(summary, "preferences and explanations", [1.0])
    assert "reward 1.0 in 1 step, ended in a terminal state, 2 violations, 1 override" in text
