"""`world prism`: a PRISM model read through stormpy as the world (shieldlang.worlds.prism).

The world model is checked against Storm's own parsed model (state by state through the
valuations), against a brute-force reading of small random PRISM programs written here, and
end to end through the command line (check, compile, export, verify --storm, run). Skipped,
loudly, where stormpy cannot be imported.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldlang.cli.app import main
from shieldlang.errors import SpecError
from shieldlang.lang.loading import load, loads

try:
    import stormpy  # noqa: F401

    HAVE_STORMPY = True
except ImportError:  # pragma: no cover - the storm extra is part of `make test`
    HAVE_STORMPY = False

pytestmark = pytest.mark.skipif(not HAVE_STORMPY, reason="STORMPY IS NOT INSTALLED: `pip install 'shieldlang[storm]'` to test world prism")

ROOT = Path(__file__).resolve().parent.parent
ROBOT_SPEC = ROOT / "specs" / "prism_robot.shield"

LINE = """\
mdp
const int N;
module walker
  x : [0..N] init 0;
  [east] x < N -> 0.8 : (x'=x+1) + 0.2 : true;
  [west] x > 0 -> (x'=x-1);
endmodule
label "cliff" = x = 2;
rewards "cost"
  [east] true : -1;
  x = N : 5;
endrewards
"""


def spec_with(tmp_path: Path, model: str, block: str, rest: str = "") -> str:
    (tmp_path / "model.prism").write_text(model)
    spec = tmp_path / "world.shield"
    spec.write_text(f'shield "prism-test"\nworld prism "model.prism" {{\n{block}\n}}\n{rest}')
    return str(spec)


# ---------------------------------------------------------------- the world model


def test_the_robot_world_matches_storms_model() -> None:
    from shieldlang.synthesis.compiler import world_model
    from shieldlang.worlds.prism import prism_table

    spec = load(str(ROBOT_SPEC))
    world = world_model(spec)
    table = prism_table(spec.world, spec.filename)  # type: ignore[arg-type]
    assert world.action_names == ("east", "north", "west", "south", "charge")
    assert world.kind == "prism" and world.shape is None and world.available is not None
    start = int(world.start[0])
    assert table.valuation(start) == "x=0 & y=0 & battery=6"
    # The charger offers `charge` only where the battery is not full, nowhere else.
    charger = np.asarray(world.state_labels["charger"])
    battery = table.variables["battery"]
    assert (world.available[:, 4] == (charger & (battery < 6) & ~world.terminal)).all()
    # Rows of possible slots sum to 1; unavailable pairs are self-loops.
    assert np.allclose(world.probability.sum(axis=2), 1.0)
    unavailable = ~world.available
    assert (world.next_state[unavailable][:, 0] == np.nonzero(unavailable)[0]).all()
    # A move east from the start: 0.9 one cell east with one unit less, 0.1 stays.
    east = {int(t): float(p) for t, p in zip(world.next_state[start, 0], world.probability[start, 0]) if p > 0}
    assert sorted((table.valuation(t), p) for t, p in east.items()) == [("x=0 & y=0 & battery=6", 0.1), ("x=1 & y=0 & battery=5", 0.9)]
    # Terminal: deadlocks (an empty battery away from the charger) and the goal.
    flat = np.asarray(world.state_labels["flat"])
    goal = np.asarray(world.state_labels["goal"])
    assert (world.terminal == (flat | goal)).all()


def test_the_shield_makes_the_robot_charge_first() -> None:
    from shieldlang.synthesis.compiler import compile_tables
    from shieldlang.worlds.prism import prism_table

    spec = load(str(ROBOT_SPEC))
    result = compile_tables(spec)
    tables, world = result.tables, result.world
    table = prism_table(spec.world, spec.filename)  # type: ignore[arg-type]
    state, seen = int(world.start[0]), []
    for _ in range(20):
        action = int(tables.preferred[state])
        if action < 0 or world.terminal[state]:
            break
        assert tables.safe[state, action]
        seen.append(world.action_names[action])
        state = int(world.next_state[state, action, np.argmax(world.probability[state, action])])
    assert seen == ["north"] * 3 + ["charge"] + ["east"] * 5
    assert table.valuation(state) == "x=5 & y=3 & battery=1" and world.terminal[state]
    assert not result.diagnostics, [d.format() for d in result.diagnostics]
    described = tables.meta.world
    assert described is not None and described.kind == "prism" and described.id == "../examples/robot.prism"


def test_unavailable_actions_are_never_safe(tmp_path: Path) -> None:
    from shieldlang.synthesis.compiler import compile_tables

    spec = loads(Path(spec_with(tmp_path, LINE, "constant N 4")).read_text(), str(tmp_path / "world.shield"))
    result = compile_tables(spec)
    assert result.world.available is not None
    assert not (result.tables.safe & ~result.world.available).any()
    # west at x=0 is not offered: the shield never allows it, whatever the Q-values
    x0 = int(result.world.start[0])
    assert not result.world.available[x0, 1] and not result.tables.safe[x0, 1]


def test_expression_labels_and_model_labels_and_regions(tmp_path: Path) -> None:
    from shieldlang.synthesis.compiler import world_model
    from shieldlang.worlds.prism import prism_table

    text = 'constant N 4\n  label cliff = "cliff"\n  label far = "x >= 3"\n  region edge = cliff or far'
    spec = load(spec_with(tmp_path, LINE, text))
    world = world_model(spec)
    x = prism_table(spec.world, spec.filename).variables["x"]  # type: ignore[arg-type]
    assert (np.asarray(world.state_labels["cliff"]) == (x == 2)).all()
    assert (np.asarray(world.state_labels["far"]) == (x >= 3)).all()
    assert (np.asarray(world.state_labels["edge"]) == ((x == 2) | (x >= 3))).all()


def test_rewards_actions_on_taking_states_on_entering(tmp_path: Path) -> None:
    from shieldlang.synthesis.compiler import world_model
    from shieldlang.worlds.prism import prism_table

    spec = load(spec_with(tmp_path, LINE, 'constant N 2\n  label goal = "x = N"'))
    world = world_model(spec)
    x = prism_table(spec.world, spec.filename).variables["x"]  # type: ignore[arg-type]
    s1 = int(np.flatnonzero(x == 1)[0])
    into_goal = {int(t): float(r) for t, r, p in zip(world.next_state[s1, 0], world.reward[s1, 0], world.probability[s1, 0]) if p > 0}
    goal = int(np.flatnonzero(x == 2)[0])
    assert into_goal == {goal: -1.0 + 5.0, s1: -1.0}
    assert world.terminal[goal]


def test_a_dtmc_has_one_action(tmp_path: Path) -> None:
    from shieldlang.synthesis.compiler import world_model

    model = "dtmc\nmodule m\n  x : [0..2] init 0;\n  [] x < 2 -> 0.5 : (x'=x+1) + 0.5 : true;\n  [] x = 2 -> true;\nendmodule\n"
    world = world_model(load(spec_with(tmp_path, model, "")))
    assert world.action_names == ("step",) and world.n_states == 3 and world.available is None


def test_a_model_with_row_and_col_is_a_grid(tmp_path: Path) -> None:
    """The states of a model over exactly `row` and `col`, covering the rectangle, are its cells."""
    from shieldlang.synthesis.compiler import world_model

    model = (
        "mdp\nmodule m\n  row : [0..1] init 1;\n  col : [0..2] init 0;\n"
        "  [up] row > 0 -> (row'=row-1);\n  [right] col < 2 -> (col'=col+1);\n"
        "  [down] row < 1 -> (row'=row+1);\n  [left] col > 0 -> (col'=col-1);\nendmodule\n"
        'label "goal" = row = 0 & col = 2;\n'
    )
    world = world_model(load(spec_with(tmp_path, model, '  label goal = "goal"')))
    assert world.shape == (2, 3) and list(world.start) == [3]
    assert int(world.next_state[3, 1, 0]) == 4 and int(world.next_state[4, 0, 0]) == 1
    assert world.has_geometry


def test_geometry_preferences_say_the_model_has_none(tmp_path: Path) -> None:
    from shieldlang.synthesis.compiler import compile_tables

    path = spec_with(
        tmp_path, LINE, 'constant N 4\n  label obstacle = "cliff"', "preferences {\n  prefer avoiding obstacles clockwise\n}\n"
    )
    with pytest.raises(SpecError) as info:
        compile_tables(load(path))
    assert "grid" in str(info.value) or "geometry" in str(info.value)


def test_prefer_going_towards_a_label_works_without_geometry(tmp_path: Path) -> None:
    from shieldlang.synthesis.compiler import compile_tables

    path = spec_with(
        tmp_path, LINE, 'constant N 4\n  label cliff = "cliff"\n  label goal = "x = N"', "preferences {\n  prefer going towards goal\n}\n"
    )
    result = compile_tables(load(path))
    start = int(result.world.start[0])
    assert result.world.action_names[int(result.tables.preferred[start])] == "east"


def test_an_edited_model_makes_the_artifact_stale(tmp_path: Path) -> None:
    from shieldlang.tables.artifact import spec_blocks

    path = spec_with(tmp_path, LINE, "constant N 4")
    before = spec_blocks(load(path))["world"]
    (tmp_path / "model.prism").write_text(LINE.replace("0.8 : (x'=x+1) + 0.2", "0.7 : (x'=x+1) + 0.3"))
    after = spec_blocks(load(path))["world"]
    assert before != after


# ---------------------------------------------------------------- against a brute force


def _line_model(n: int, p: float, cliff: int) -> str:
    return LINE.replace("0.8 : (x'=x+1) + 0.2", f"{p} : (x'=x+1) + {1 - p!r}").replace('"cliff" = x = 2', f'"cliff" = x = {cliff}')


@settings(max_examples=25, deadline=None)
@given(st.integers(2, 9), st.sampled_from([0.5, 0.75, 0.9, 1.0]), st.integers(0, 9))
def test_random_walkers_against_a_plain_reading(n: int, p: float, cliff: int) -> None:
    """A walker on 0..N: the model's arrays, read back through the valuations, are the
    transitions written in the file."""
    import tempfile

    from shieldlang.synthesis.compiler import world_model
    from shieldlang.worlds.prism import prism_table

    cliff = min(cliff, n)
    with tempfile.TemporaryDirectory() as tmp:
        spec = load(spec_with(Path(tmp), _line_model(n, p, cliff), f'constant N {n}\n  label cliff = "cliff"'))
        world = world_model(spec)
        x = prism_table(spec.world, spec.filename).variables["x"]  # type: ignore[arg-type]
    assert sorted(x.tolist()) == list(range(n + 1))
    state_of = {int(v): s for s, v in enumerate(x)}
    for s, v in enumerate(x.tolist()):
        for a, name in enumerate(world.action_names):
            offered = (name == "east" and v < n) or (name == "west" and v > 0)
            assert bool(world.available is None or world.available[s, a]) == offered
            if not offered:
                continue
            got: dict[int, float] = {}
            for t, q in zip(world.next_state[s, a], world.probability[s, a]):
                if q > 0:
                    got[int(t)] = got.get(int(t), 0.0) + float(q)
            if name == "east":
                want = {state_of[v + 1]: p} if p == 1.0 else {state_of[v + 1]: p, s: 1 - p}
            else:
                want = {state_of[v - 1]: 1.0}
            assert got.keys() == want.keys() and all(abs(got[k] - want[k]) < 1e-12 for k in got)
    assert (np.asarray(world.state_labels["cliff"]) == (x == cliff)).all()


# ---------------------------------------------------------------- the environment


def test_the_environment_samples_the_model() -> None:
    from shieldlang.envs.grid_env import make_env

    spec = load(str(ROBOT_SPEC))
    env = make_env(spec, render_mode="ansi")
    state, info = env.reset(seed=3)
    assert env.render() == "x=0 & y=0 & battery=6\n"
    # west is not offered at the start: nothing happens, and the step says so
    following, reward, terminated, truncated, info = env.step(2)
    assert following == state and reward == 0.0 and info["unavailable"] and not info["violation"]
    moves = 0
    for _ in range(200):
        following, reward, terminated, truncated, info = env.step(1)  # north until it cannot
        moves += 1
        if terminated or truncated or info["unavailable"]:
            break
    assert "y=3" in str(env.render()) or terminated


def test_a_shielded_agent_never_breaks_a_rule() -> None:
    from shieldlang.envs.grid_env import make_env
    from shieldlang.envs.wrapper import ShieldWrapper
    from shieldlang.runtime.build import compile as compile_shield

    spec = load(str(ROBOT_SPEC))
    shield = compile_shield(spec)
    env = ShieldWrapper(make_env(spec), shield)
    rng = np.random.default_rng(0)
    violations = 0
    spec_actions = shield.tables.n_actions
    for episode in range(30):
        env.reset(seed=episode)
        for _ in range(60):
            _, _, terminated, truncated, info = env.step(int(rng.integers(spec_actions)))
            violations += int(info.get("violation", False))
            if terminated or truncated:
                break
    assert violations == 0


# ---------------------------------------------------------------- the command line


@pytest.fixture
def robot_copy(tmp_path: Path) -> Path:
    (tmp_path / "specs").mkdir()
    (tmp_path / "examples").mkdir()
    shutil.copy(ROBOT_SPEC, tmp_path / "specs" / "prism_robot.shield")
    shutil.copy(ROOT / "examples" / "robot.prism", tmp_path / "examples" / "robot.prism")
    return tmp_path / "specs" / "prism_robot.shield"


def test_cli_check_compile_show(robot_copy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(robot_copy)]) == 0
    assert "prism ../examples/robot.prism" in capsys.readouterr().out
    artifact = tmp_path / "robot.npz"
    assert main(["compile", str(robot_copy), "-o", str(artifact)]) == 0
    out = capsys.readouterr().out
    assert "actions       5: east, north, west, south, charge" in out and "warnings      0" in out
    meta = json.loads(np.load(artifact, allow_pickle=False)["meta"].tobytes())
    assert meta["world"]["kind"] == "prism" and meta["world"]["options"]["constants"] == {"W": 6}
    assert main(["show", str(robot_copy)]) == 0
    assert "charge" in capsys.readouterr().out


def test_cli_export_writes_the_models_own_variables(robot_copy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    drn, prism = tmp_path / "robot.drn", tmp_path / "robot.prism"
    assert main(["export", str(robot_copy), "--drn", str(drn), "--prism", str(prism)]) == 0
    text = prism.read_text()
    assert "  x : [0..5];\n  y : [0..3];\n  battery : [0..6];\n" in text
    assert "init (x=0 & y=0 & battery=6) endinit" in text
    assert "//[x=0 & y=0 & battery=6]" in drn.read_text()
    # The exported PRISM file builds in Storm with the same number of states.
    import stormpy

    built = stormpy.build_model(stormpy.parse_prism_program(str(prism)))
    assert built.nr_states == 84


def test_cli_verify_storm_agrees(robot_copy: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["verify", str(robot_copy), "--storm", "--examples", "30"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "Storm agrees" in out and "winning region: agrees on all 84 states" in out


def test_cli_run_trains_on_the_model(robot_copy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    summary = tmp_path / "summary.json"
    code = main(["run", str(robot_copy), "--episodes", "60", "--seed", "0", "--summary-json", str(summary), "--explain", "off"])
    assert code == 0, capsys.readouterr()
    data = json.loads(summary.read_text())
    assert data["episodes"] == 60 and data["violations"] == 0


def test_cli_errors_point_at_the_spec_and_the_model(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = spec_with(tmp_path, LINE.replace("(x'=x-1);", "(x'=x-1;"), "constant N 4")
    assert main(["check", path]) == 1
    err = capsys.readouterr().err
    assert "model.prism:6:" in err and "PRISM syntax" in err and "Traceback" not in err
    assert "ERROR (" not in err  # Storm's own log line is not shown


def test_a_model_too_large_is_refused_before_storm_builds_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = spec_with(tmp_path, LINE, "constant N 99999999")
    assert main(["check", path]) == 1
    err = capsys.readouterr().err
    assert "100,000,000 valuations" in err and "--max-states" in err


def test_storms_binary_export_reads_as_its_matrix_row_by_row() -> None:
    """The transition matrix comes from Storm's binary export (UMB) as whole arrays; it is the
    matrix Storm's Python API gives row by row."""
    import stormpy

    from shieldlang.worlds import prism

    program = stormpy.parse_prism_program(str(ROOT / "tests" / "errors" / "prism" / "lift.prism"))
    program = program.define_undefined_constants({program.get_constant("F").expression_variable: program.expression_manager.integer(7)})
    model = stormpy.build_model(program, options=stormpy.BuilderOptions(build_full=True))
    fast = prism._matrix_from_umb(stormpy, model)
    slow = prism._matrix_from_rows(model)
    assert all(np.array_equal(a, b) for a, b in zip(fast, slow))


def test_a_grid_exported_to_prism_reads_back_as_the_same_grid(tmp_path: Path) -> None:
    """The round trip: a grid's PRISM export (row, col, no sink) imported as a `world prism`
    is the same grid, cell for cell, and its shield has the same winning region."""
    from shieldlang.interop.export import prism_bytes, spec_model
    from shieldlang.synthesis.compiler import compile_tables

    grid = 'shield "round"\nworld grid {\n  map """\n    S . . #\n    . # . .\n    . . . G\n  """\n}\nsafety {\n  never enter obstacle\n}\n'
    original = loads(grid, str(tmp_path / "grid.shield"))
    (tmp_path / "grid.prism").write_bytes(prism_bytes(spec_model(original)))
    imported = loads(
        'world prism "grid.prism" {\n  label obstacle = "obstacle"\n  label goal = "goal"\n}\nsafety {\n  never enter obstacle\n}\n',
        str(tmp_path / "imported.shield"),
    )
    ours, theirs = compile_tables(original), compile_tables(imported)
    assert theirs.world.shape == (3, 4) and theirs.world.action_names == ("up", "right", "down", "left")
    assert (theirs.world.next_state == ours.world.next_state).all()
    assert (theirs.tables.winning == ours.tables.winning).all()


def test_an_action_the_state_does_not_offer_is_explained_as_such() -> None:
    from shieldlang.runtime.build import compile as compile_shield

    spec = load(str(ROBOT_SPEC))
    shield = compile_shield(spec)
    start = int(shield.tables.meta.start[0])
    answer = shield.why(start, 2)  # west, at the west wall: no command offers it
    assert answer.verdict == "unsafe" and "this state offers no west" in answer.text
    assert "lead to" not in answer.text


def test_cli_verify_an_artifact_of_a_prism_world(robot_copy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    artifact = tmp_path / "robot.npz"
    assert main(["compile", str(robot_copy), "-o", str(artifact), "-q"]) == 0
    assert main(["verify", str(robot_copy), "--artifact", str(artifact), "--examples", "20"]) == 0, capsys.readouterr()
    # an edited model makes the artifact stale
    model = robot_copy.parent.parent / "examples" / "robot.prism"
    model.write_text(model.read_text().replace("const int B = 6;", "const int B = 7;"))
    capsys.readouterr()
    assert main(["verify", str(robot_copy), "--artifact", str(artifact), "--examples", "20"]) == 1
    assert "world" in capsys.readouterr().err
