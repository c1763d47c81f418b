"""`shieldlang.experiment.compare`: conditions, variant specs, runs, the CSV, the summary and the plot data."""

from __future__ import annotations

import csv
import sys
from collections import deque
from importlib.resources import files
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldlang.errors import DataError
from shieldlang.experiment.compare import (
    CONDITION_NAMES,
    CSV_COLUMNS,
    PAPER_CONDITIONS,
    PREFERENCE_RULES,
    ExperimentResult,
    RunResult,
    Settings,
    condition,
    goal_states,
    parse_conditions,
    run_experiment,
    seed_streams,
    shortest_safe_path,
    variant_spec,
    variant_text,
)
from shieldlang.lang import syntax as ast
from shieldlang.lang.loading import load, loads
from shieldlang.synthesis.compiler import compile_tables, world_model
from shieldlang.testing import specs
from tests.conftest import ROOT
from tests.strategies import safety_only_specs

BUILTIN = files("shieldlang").joinpath("scenarios/paper.shield").read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def paper():  # type: ignore[no-untyped-def]
    return loads(BUILTIN, "<built-in>")


def read_csv(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with open(path, newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        return list(reader.fieldnames or []), list(reader)


# ------------------------------------------------------------------ conditions


def test_every_condition_name_parses_in_any_case() -> None:
    for name in CONDITION_NAMES:
        assert condition(name).name == name
        assert condition(name.upper()).name == name
        assert condition(f"  {name.lower()} ").name == name
    assert condition("counter-clockwise").name == "anticlockwise"
    assert condition("CW").name == "clockwise"


def test_parse_conditions_keeps_order_and_drops_repeats() -> None:
    names = [c.name for c in parse_conditions("south, none,NORTH,none,l2")]
    assert names == ["south", "none", "north", "L2"]


@pytest.mark.parametrize("text, guess", [("nort", "north"), ("clockwsie", "clockwise"), ("L5", None), ("sideways", None)])
def test_unknown_condition_names_the_valid_ones(text: str, guess: str | None) -> None:
    with pytest.raises(DataError) as caught:
        parse_conditions(f"none,{text}")
    error = caught.value
    assert repr(text) in error.message
    assert error.hint is not None
    for name in CONDITION_NAMES:
        assert name in error.hint
    if guess is not None:
        assert f"did you mean `{guess}`?" in error.hint


def test_no_conditions_is_an_error() -> None:
    with pytest.raises(DataError, match="no conditions"):
        parse_conditions(" , ")


def test_the_presets_keep_the_shield_on() -> None:
    assert not condition("none").shielded
    for name in ("north", "south", "clockwise", "anticlockwise", "spec", "L1", "L2", "L3", "L4"):
        assert condition(name).shielded
    assert [condition(n).preferences for n in ("L1", "L2", "L3", "L4")] == [True, False, True, False]
    assert [condition(n).explanations for n in ("L1", "L2", "L3", "L4")] == [False, False, True, True]


# ------------------------------------------------------------------ variant specs


@pytest.mark.parametrize("name", ["north", "south", "clockwise", "anticlockwise"])
def test_a_variant_is_the_paper_file_of_that_preference(paper, name: str) -> None:  # type: ignore[no-untyped-def]
    """The built-in scenario with `name` swapped in compiles to the same tables as the paper's
    spec file written by hand for that preference (same map, same safety rules)."""
    variant = variant_spec(paper, condition(name))
    by_hand = load(ROOT / "specs" / f"paper_{name}.shield")
    assert variant.preference_rules == by_hand.preference_rules == (PREFERENCE_RULES[name],)
    assert variant.safety_rules == paper.safety_rules
    ours, theirs = compile_tables(variant).tables, compile_tables(by_hand).tables
    for table in ("safe", "winning", "preferred", "preference_rule", "violation", "terminal"):
        assert np.array_equal(getattr(ours, table), getattr(theirs, table)), table


def test_spec_and_presets_use_the_files_own_rules(paper) -> None:  # type: ignore[no-untyped-def]
    for name in ("none", "spec", "L1", "L2", "L3", "L4"):
        assert variant_spec(paper, condition(name)) is paper
        assert variant_text(paper, condition(name)) == paper.source


def test_a_variant_replaces_every_preference_rule_and_keeps_the_rest() -> None:
    household = load(ROOT / "specs" / "household.shield")
    assert len(household.preference_rules) == 3
    variant = variant_spec(household, condition("south"))
    assert variant.preference_rules == (ast.PreferDirection(ast.Direction.DOWN),)
    assert variant.safety_rules == household.safety_rules
    assert variant.templates == household.templates
    assert np.array_equal(variant.world.obstacles, household.world.obstacles)  # type: ignore[union-attr]
    assert "prefer going south" in variant_text(household, condition("south"))


@settings(max_examples=40, deadline=None)
@given(spec=specs(max_safety=3), name=st.sampled_from(sorted(PREFERENCE_RULES)))
def test_swapping_the_preference_never_changes_safety(spec, name: str) -> None:  # type: ignore[no-untyped-def]
    """Property: a variant has the file's safety tables exactly, and its single rule decides
    every free cell it applies to (a direction rule: all of them)."""
    variant = variant_spec(spec, condition(name))
    assert variant.safety_rules == spec.safety_rules and variant.lookahead == spec.lookahead
    ours, theirs = compile_tables(variant).tables, compile_tables(spec).tables
    assert np.array_equal(ours.safe, theirs.safe)
    assert np.array_equal(ours.winning, theirs.winning)
    assert np.array_equal(ours.violation, theirs.violation)
    assert set(np.unique(ours.preference_rule).tolist()) <= {-1, 0}
    rule = PREFERENCE_RULES[name]
    if isinstance(rule, ast.PreferDirection):
        moving = ~ours.terminal
        assert (ours.preferred[moving] == rule.direction.value).all()
        assert (ours.preferred[~moving] == -1).all()


# ------------------------------------------------------------------ runs, rows and the CSV


def test_csv_schema_and_one_row_per_episode(paper, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    result = run_experiment(paper, ["none", "north"], seeds=2, episodes=6, jobs=1)
    path = tmp_path / "out.csv"
    result.write_csv(path)
    header, rows = read_csv(path)
    assert header == list(CSV_COLUMNS) == ["condition", "seed", "episode", "reward", "cumulative_reward", "violations"]
    assert len(rows) == 2 * 2 * 6
    keys = [(r["condition"], int(r["seed"]), int(r["episode"])) for r in rows]
    assert keys == [(c, s, e) for c in ("none", "north") for s in (0, 1) for e in range(1, 7)]
    for (name, _seed), group in _groups(rows).items():
        total = 0.0
        for row in group:
            total += float(row["reward"])
            assert float(row["cumulative_reward"]) == pytest.approx(total)
            assert int(row["violations"]) >= 0
        if name == "north":
            assert all(int(row["violations"]) == 0 for row in group)


def _groups(rows: list[dict[str, str]]) -> dict[tuple[str, int], list[dict[str, str]]]:
    groups: dict[tuple[str, int], list[dict[str, str]]] = {}
    for row in rows:
        groups.setdefault((row["condition"], int(row["seed"])), []).append(row)
    return groups


def test_a_seed_gives_the_same_rows_whatever_the_jobs(paper) -> None:  # type: ignore[no-untyped-def]
    names = ["none", "clockwise", "L2"]
    serial = run_experiment(paper, names, seeds=[0, 3], episodes=20, jobs=1)
    parallel = run_experiment(paper, names, seeds=[0, 3], episodes=20, jobs=2)
    alone = run_experiment(paper, names, seeds=[3], episodes=20, jobs=2)
    assert list(serial.rows()) == list(parallel.rows())
    assert [row for row in serial.rows() if row[1] == 3] == list(alone.rows())
    for name in names:
        for a, b in zip(serial.runs[name], parallel.runs[name]):
            assert np.array_equal(a.eval_steps, b.eval_steps) and np.array_equal(a.eval_goal, b.eval_goal)


def test_different_seeds_differ(paper) -> None:  # type: ignore[no-untyped-def]
    result = run_experiment(paper, ["none"], seeds=2, episodes=10, jobs=1)
    first, second = result.runs["none"]
    assert not np.array_equal(first.rewards, second.rewards)
    assert len(set(seed_streams(0)) | set(seed_streams(1))) == 8


def test_a_tiny_run_of_every_condition(paper) -> None:  # type: ignore[no-untyped-def]
    result = run_experiment(paper, CONDITION_NAMES, seeds=[1], episodes=4, jobs=1)
    assert [c.name for c in result.conditions] == list(CONDITION_NAMES)
    rows = list(result.rows())
    assert len(rows) == len(CONDITION_NAMES) * 4
    for name in CONDITION_NAMES:
        run = result.runs[name][0]
        assert run.rewards.shape == (4,) and run.violations.shape == (4,)
        if name != "none":
            assert run.violations.sum() == 0 and run.crashes == 0

    # Explanations never change an action: L1 = L3 = spec and L2 = L4, row for row.
    def curve(name: str) -> list[tuple[object, ...]]:
        return [row[1:] for row in rows if row[0] == name]

    assert curve("L1") == curve("L3") == curve("spec")
    assert curve("L2") == curve("L4")


def test_the_unshielded_baseline_crashes_and_the_shield_never_does(paper) -> None:  # type: ignore[no-untyped-def]
    result = run_experiment(paper, ["none", "south"], seeds=2, episodes=30, jobs=1)
    none, south = result.summary()
    assert none["violations"] > 0 and none["crashes"] > 0
    assert south["violations"] == 0 and south["crashes"] == 0


def test_the_built_in_scenario_shows_the_papers_ordering(paper) -> None:  # type: ignore[no-untyped-def]
    """docs/paper.md's claim, at its own budget, with the paper's learning mode: North and
    Clockwise accumulate more reward than unshielded Q-learning, South and Anticlockwise less
    than all three, and only the baseline crashes. A change to the agents or the training loop
    that breaks this makes the page wrong: rerun and rewrite it."""
    result = run_experiment(paper, PAPER_CONDITIONS, seeds=10, episodes=300, jobs=2, params={"learning": "paper"})
    final = {row["condition"]: row for row in result.summary()}
    good = min(final["north"]["final_mean"], final["clockwise"]["final_mean"])
    assert good > final["none"]["final_mean"]
    assert max(final["south"]["final_mean"], final["anticlockwise"]["final_mean"]) < final["none"]["final_mean"]
    assert final["none"]["crashes"] > 0
    assert all(final[n]["violations"] == 0 for n in ("north", "south", "clockwise", "anticlockwise"))
    assert "(learning paper)" in result.format_summary()


def test_the_default_learning_keeps_the_better_preferences_ahead_and_settles_sooner(paper) -> None:  # type: ignore[no-untyped-def]
    """docs/paper.md's second table: with `learning="safe"` North and Clockwise still beat the
    baseline and South and Anticlockwise, and every shielded greedy policy is on a shortest path
    sooner than under the paper's mechanism, in every seed."""
    safe = run_experiment(paper, PAPER_CONDITIONS, seeds=10, episodes=300, jobs=2)
    as_paper = run_experiment(paper, PAPER_CONDITIONS[1:], seeds=10, episodes=300, jobs=2, params={"learning": "paper"})
    final = {row["condition"]: row for row in safe.summary()}
    before = {row["condition"]: row for row in as_paper.summary()}
    good = min(final["north"]["final_mean"], final["clockwise"]["final_mean"])
    assert good > final["none"]["final_mean"]
    assert max(final["south"]["final_mean"], final["anticlockwise"]["final_mean"]) < good
    for name in PAPER_CONDITIONS[1:]:
        assert final[name]["settled_runs"] == 10 and final[name]["violations"] == 0
        assert final[name]["settled_mean"] < before[name]["settled_mean"]
        assert final[name]["final_mean"] > before[name]["final_mean"]


def test_the_summary_words_what_it_measures(paper) -> None:  # type: ignore[no-untyped-def]
    """Issue 12: "greedy reaches goal after ... never" for a policy that reached the goal. The
    column says "on a shortest path", a policy that never settles is "not settled", and the
    goal reached at the end is counted apart; the table gives std and the plot's standard error."""
    result = run_experiment(paper, ["none", "clockwise"], seeds=2, episodes=3, jobs=1)
    text = result.format_summary()
    assert "greedy policy on a shortest path from" in text and "at the end" in text
    assert "never" not in text and "not settled (0/2 seeds)" in text
    assert "mean ± std over seeds (se: the standard" in text and "(se " in text
    row = result.summary()[0]
    assert row["final_se"] == pytest.approx(row["final_std"] / 2**0.5)


def test_settings_default_to_the_run_commands_epsilon_schedule() -> None:
    assert Settings(episodes=300).agent_params() == {"epsilon_decay_episodes": 200}
    assert Settings(episodes=1).agent_params() == {"epsilon_decay_episodes": 1}
    tuned = Settings(episodes=30, params=(("epsilon_decay_episodes", 5), ("learning_rate", 0.5)))
    assert tuned.agent_params() == {"epsilon_decay_episodes": 5, "learning_rate": 0.5}


@pytest.mark.parametrize(
    "options, message",
    [
        ({"episodes": 0}, "episodes must be at least 1"),
        ({"seeds": []}, "at least one seed"),
        ({"jobs": 0}, "jobs must be at least 1"),
        ({"eval_every": 0}, "eval_every must be at least 1"),
        ({"params": {"learning_rat": 0.1}}, "unknown agent parameter"),
        ({"agent": "sarsaa"}, "unknown agent"),
    ],
)
def test_bad_settings_fail_before_any_run(paper, options: dict[str, object], message: str) -> None:  # type: ignore[no-untyped-def]
    arguments: dict[str, object] = {"seeds": 1, "episodes": 2, "jobs": 1, **options}
    with pytest.raises(DataError, match=message):
        run_experiment(paper, ["none"], **arguments)  # type: ignore[arg-type]


def test_write_csv_to_a_missing_folder_is_a_data_error(paper, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    result = run_experiment(paper, ["none"], seeds=1, episodes=1, jobs=1)
    with pytest.raises(DataError, match="cannot write the CSV"):
        result.write_csv(tmp_path / "missing" / "out.csv")


# ------------------------------------------------------------------ the greedy evaluations


def _run(reached: list[bool], steps: list[int] | None = None, budget: int | None = None) -> RunResult:
    k = len(reached)
    return RunResult(
        condition="x",
        seed=0,
        rewards=np.zeros(5 * k),
        violations=np.zeros(5 * k, dtype=np.int64),
        crashes=0,
        steps=0,
        evaluated=np.arange(5, 5 * k + 1, 5),
        eval_steps=np.array(steps if steps is not None else [1] * k, dtype=np.int64),
        eval_goal=np.array(reached, dtype=bool),
        budget=budget,
    )


def test_settled_is_the_start_of_the_last_unbroken_run_of_successes() -> None:
    assert _run([True, True, True]).settled == 5
    assert _run([False, True, False, True, True]).settled == 20
    assert _run([True, True, False]).settled is None
    assert _run([]).settled is None
    # With a budget, reaching the goal the long way round is no success.
    assert _run([True, True, True], steps=[9, 12, 9], budget=9).settled == 15


@settings(max_examples=60, deadline=None)
@given(spec=safety_only_specs())
def test_shortest_safe_path_matches_a_breadth_first_walk_of_the_environment(spec) -> None:  # type: ignore[no-untyped-def]
    """Reference: breadth-first search with a plain queue, one `env.step` per move, a move
    allowed when its `info["violation"]` is false."""
    from shieldlang.envs.grid_env import make_env

    env = make_env(spec)
    goals = goal_states(world_model(spec))
    start = int(env.reset(seed=0)[0])
    distance = {start: 0}
    queue = deque([start])
    expected = None
    while queue:
        state = queue.popleft()
        if goals[state]:
            expected = distance[state]
            break
        for action in range(int(env.action_space.n)):  # type: ignore[attr-defined]
            env.reset(options={"start": state})
            following, _, terminated, _, info = env.step(action)
            if info["violation"] or following in distance:
                continue
            distance[following] = distance[state] + 1
            if not terminated or goals[following]:
                queue.append(following)
    assert shortest_safe_path(world_model(spec), spec.safety_rules, goals) == expected


def test_the_paper_map_needs_nine_moves(paper) -> None:  # type: ignore[no-untyped-def]
    world = world_model(paper)
    assert shortest_safe_path(world, paper.safety_rules, goal_states(world)) == 9


# ------------------------------------------------------------------ summary and plot data


def test_summary_statistics_by_hand(paper) -> None:  # type: ignore[no-untyped-def]
    result = run_experiment(paper, ["none", "north"], seeds=3, episodes=8, jobs=1)
    for row in result.summary():
        runs = result.runs[row["condition"]]
        finals = [float(sum(r.rewards)) for r in runs]
        mean = sum(finals) / 3
        std = (sum((x - mean) ** 2 for x in finals) / 2) ** 0.5
        assert row["final_mean"] == pytest.approx(mean)
        assert row["final_std"] == pytest.approx(std)
        assert row["violations"] == sum(int(v) for r in runs for v in r.violations)
    text = result.format_summary()
    assert "none" in text and "north" in text and "final accumulated reward" in text


def test_band_of_by_hand() -> None:
    from shieldlang.experiment.plots import band_of

    data = np.array([[1.0, 2.0], [3.0, 6.0], [5.0, 10.0], [7.0, 14.0]])
    mean, low, high = band_of(data, "se")
    assert mean.tolist() == [4.0, 8.0]
    sd = [((sum((x - m) ** 2 for x in column) / 3) ** 0.5) for column, m in zip(data.T, (4.0, 8.0))]
    assert low is not None and high is not None
    assert high.tolist() == pytest.approx([m + s / 2 for m, s in zip((4.0, 8.0), sd)])
    _, low, high = band_of(data, "sd")
    assert low.tolist() == pytest.approx([m - s for m, s in zip((4.0, 8.0), sd)])  # type: ignore[union-attr]
    _, low, high = band_of(data, "iqr")
    assert low.tolist() == [2.5, 5.0] and high.tolist() == [5.5, 11.0]  # type: ignore[union-attr]
    assert band_of(data[:1], "se")[1] is None
    with pytest.raises(DataError, match="unknown band"):
        band_of(data, "quartiles")


def test_plot_experiment_writes_a_png(paper, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    pytest.importorskip("matplotlib")
    from shieldlang.experiment.plots import plot_experiment

    result = run_experiment(paper, ["none", "clockwise"], seeds=2, episodes=5, jobs=1)
    path = tmp_path / "curve.png"
    plot_experiment(result, path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(DataError, match="no such folder"):
        plot_experiment(result, tmp_path / "missing" / "curve.png")


def test_a_missing_matplotlib_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    from shieldlang.experiment.plots import require_matplotlib

    monkeypatch.setitem(sys.modules, "matplotlib", None)  # `import matplotlib` now fails
    with pytest.raises(DataError) as caught:
        require_matplotlib()
    assert "pip install 'shieldlang[plot]'" in str(caught.value)


def test_result_accessors_agree_with_the_runs(paper) -> None:  # type: ignore[no-untyped-def]
    result: ExperimentResult = run_experiment(paper, ["L1"], seeds=2, episodes=5, jobs=1)
    assert result.rewards("L1").shape == (2, 5)
    assert np.array_equal(result.accumulated("L1"), np.cumsum(result.rewards("L1"), axis=1))
    assert result.seeds == (0, 1) and result.jobs == 1


# ------------------------------------------------------------------ gym worlds


def test_a_gym_world_without_a_step_limit_still_ends_every_episode() -> None:
    """CliffWalking is registered without an episode limit; a greedy policy there can circle for
    ever. Runs and evaluations stop after 4 moves per state, as `shieldlang run` does."""
    spec = load(ROOT / "specs" / "cliffwalking.shield")
    result = run_experiment(spec, ["none", "spec"], seeds=1, episodes=2, eval_every=1, jobs=1)
    for name in ("none", "spec"):
        run = result.runs[name][0]
        assert run.budget is None  # no shortest-path budget outside grids
        assert (run.eval_steps <= 4 * 48).all()
        assert run.steps <= 2 * 4 * 48
    goals = goal_states(world_model(spec))
    assert np.flatnonzero(goals).tolist() == [47]  # no goal label: the terminal state


def test_a_gym_worlds_goal_label_marks_its_goals() -> None:
    spec = load(ROOT / "specs" / "frozenlake_4x4.shield")
    assert np.flatnonzero(goal_states(world_model(spec))).tolist() == [15]
    result = run_experiment(spec, ["none", "spec", "north"], seeds=1, episodes=3, jobs=1)
    assert result.runs["spec"][0].violations.sum() == 0


# ------------------------------------------------------------------ what the runs share


def test_plan_compiles_each_variant_once_so_the_runs_compile_nothing(paper, monkeypatch: pytest.MonkeyPatch) -> None:  # type: ignore[no-untyped-def]
    """The parent fills the cache before the workers fork: a run finds its variant there."""
    from shieldlang.experiment import compare
    from shieldlang.synthesis import compiler

    compare._PREPARED.clear()
    _, _, tasks = compare.plan(paper, "none,north,L3", [3, 4], Settings(episodes=2))
    assert len(compare._PREPARED) == 2  # none and L3 train on the file's own text
    compiled: list[object] = []
    real = compiler.compile_tables

    def counted(spec: object) -> object:
        compiled.append(spec)
        return real(spec)  # type: ignore[arg-type]

    monkeypatch.setattr(compiler, "compile_tables", counted)
    for task in tasks:
        compare.run_one(task)
    assert compiled == []


def test_a_run_from_the_shared_cache_is_the_run_from_a_fresh_one(paper) -> None:  # type: ignore[no-untyped-def]
    from shieldlang.experiment import compare

    _, _, tasks = compare.plan(paper, "north,none", [7], Settings(episodes=30))
    warm = [compare.run_one(task) for task in tasks]
    compare._PREPARED.clear()
    cold = [compare.run_one(task) for task in tasks]
    for a, b in zip(warm, cold):
        assert np.array_equal(a.rewards, b.rewards) and np.array_equal(a.eval_steps, b.eval_steps) and a.budget == b.budget


def test_the_shared_cache_keeps_the_last_few_variants_within_its_memory_budget(
    paper,  # type: ignore[no-untyped-def]
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from shieldlang.experiment import compare

    compare._PREPARED.clear()
    texts = [variant_text(paper, condition(name)) for name in ("north", "south", "clockwise", "anticlockwise")]
    monkeypatch.setattr(compare, "PREPARED_ENTRIES", 3)
    for text in texts:
        compare._prepared(text, "x", False)
    assert [key[0] for key in compare._PREPARED] == texts[1:]  # the oldest went first
    assert compare._prepared(texts[1], "x", False) is compare._PREPARED[(texts[1], "x", False, compare.DEFAULT_MAX_STATES)]
    assert [key[0] for key in compare._PREPARED] == [texts[2], texts[3], texts[1]]  # used: now the newest
    assert all(p.nbytes > 0 for p in compare._PREPARED.values())
    monkeypatch.setattr(compare, "PREPARED_BYTES", 1)
    compare._prepared(texts[0], "x", False)
    assert [key[0] for key in compare._PREPARED] == [texts[0]]  # over the budget: only the newest stays


def test_the_variants_keep_the_specs_own_state_limit() -> None:
    """`--max-states`: a variant is checked against the limit its spec was loaded with."""
    from shieldlang.experiment import compare

    spec = loads(BUILTIN, "<built-in>", max_states=123_456)
    assert variant_spec(spec, condition("north")).max_states == 123_456
    _, _, tasks = compare.plan(spec, "none,north", [0], Settings(episodes=1))
    assert {task.max_states for task in tasks} == {123_456}
    assert compare._prepared(tasks[1].text, tasks[1].filename, False, 123_456).spec.max_states == 123_456
