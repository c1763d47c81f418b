"""`shieldlang explain`, run as a user runs it (a subprocess)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.conftest import assert_no_traceback, run_shieldlang
from tests.test_why import LANE


@pytest.fixture()
def lane(tmp_path: Path) -> str:
    path = tmp_path / "lane.shield"
    path.write_text(LANE)
    return str(path)


def test_every_move_of_a_state(lane: str) -> None:
    result = run_shieldlang("explain", lane, "--at", "(1, 2)")
    assert result.returncode == 0, result.stderr
    assert "down at (1, 2): unsafe (`never go north in lane`)" in result.stdout
    assert "  witness: (1, 2) -down-> (2, 2) -down-> (3, 2) -up-> (3, 2)" in result.stdout
    assert result.stdout.count(" at (1, 2): ") == 4


def test_one_move_as_json_with_q_values(lane: str) -> None:
    result = run_shieldlang("explain", lane, "--at", "1,1", "--action", "up", "--q", "1,0,0,0", "--json")
    assert result.returncode == 0, result.stderr
    (answer,) = json.loads(result.stdout)
    assert answer["verdict"] == "safe" and answer["action"] == "up" and answer["cells"] == ["(1, 1)"]
    assert "its Q-value 1 beats the preferred right's 0" in answer["text"]
    down = json.loads(run_shieldlang("explain", lane, "--at", "(1, 2)", "--action", "down", "--json").stdout)[0]
    assert down["path"] == [7, 12, 17, 17] and down["actions"] == ["down", "down", "up"] and down["rule"] == 2


def test_png_draws_the_witness(lane: str, tmp_path: Path) -> None:
    out = tmp_path / "why"
    result = run_shieldlang("explain", lane, "--at", "(1, 2)", "--action", "down", "--png", str(out))
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "why.png").read_bytes().startswith(b"\x89PNG")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--at", "(9, 2)"], "cell (9, 2) is outside the 5 x 5 grid"),
        (["--at", "(1, 2)", "--action", "dwn"], "did you mean `down`?"),
        (["--at", "(1, 2)", "--q", "1,2"], "--q gives 2 numbers, this world has 4 actions"),
        (["--at", "here"], "is neither a cell"),
        (["--at", "(1, 2)", "--q", "1,nan,0,0"], "not a finite number"),
    ],
)
def test_usage_errors_exit_2(lane: str, args: list[str], message: str) -> None:
    result = run_shieldlang("explain", lane, *args)
    assert result.returncode == 2
    assert_no_traceback(result)
    assert message in result.stderr


def test_spec_errors_point_at_the_spec(tmp_path: Path) -> None:
    bad = tmp_path / "bad.shield"
    bad.write_text(LANE.replace("never leave grid", "never leave gird"))
    result = run_shieldlang("explain", str(bad), "--at", "(0, 0)")
    assert result.returncode == 1
    assert_no_traceback(result)
    assert f"{bad}:" in result.stderr and ": error: " in result.stderr


def test_a_world_without_a_map_takes_a_state_number() -> None:
    result = run_shieldlang("explain", "specs/taxi.shield", "--at", "state 314", "--action", "0")
    assert result.returncode == 0, result.stderr
    assert "state 314" in result.stdout or "row 3" in result.stdout
    assert run_shieldlang("explain", "specs/taxi.shield", "--at", "(1, 1)").returncode == 2
