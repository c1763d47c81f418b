"""Environments and wrappers over a shield with history (the hand-built kitchen product of
tests/product_helpers.py): `ProductEnv` observing product states, `ShieldWrapper` tracking the
monitor over an env of world states, agents training on either, explanations naming cells."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import agents
from shieldlang.envs import product_env
from shieldlang.envs.grid_env import GridWorldEnv
from shieldlang.envs.product_env import ProductEnv, has_history, with_history
from shieldlang.envs.wrapper import ShieldWrapper
from shieldlang.errors import DataError
from shieldlang.runtime.shield import Shield
from tests.product_helpers import cell, kitchen_spec, product_tables

KITCHEN_RULE = 2  # the hand-built rule's index among the safety rules


@pytest.fixture(scope="module")
def built():  # type: ignore[no-untyped-def]
    return product_tables()


def world_env() -> GridWorldEnv:
    return GridWorldEnv(kitchen_spec())


def test_product_env_observes_product_states(built) -> None:  # type: ignore[no-untyped-def]
    tables, _, product = built
    spec = kitchen_spec()
    env = ProductEnv(world_env(), product)
    assert int(env.observation_space.n) == product.n_states  # type: ignore[attr-defined]
    state, info = env.reset(options={"start": (0, 2)})
    assert state == product.start(cell(spec, 0, 2)) and info["world_state"] == cell(spec, 0, 2)
    assert info["monitor"] == "charger not visited yet"
    state, _, _, _, info = env.step(2)  # down, into the kitchen before the charger
    assert info["world_state"] == cell(spec, 1, 2) and info["monitor_state"] == 2
    assert info["violation"] is True and info["violation_rule"] == KITCHEN_RULE
    state, _, _, _, info = env.step(0)  # out again: the run was violated once, at that position
    assert info["violation"] is False and info["monitor_state"] == 2
    assert state == product.index[cell(spec, 0, 2), 2]


def test_product_env_does_not_count_the_kitchen_after_the_charger(built) -> None:  # type: ignore[no-untyped-def]
    _, _, product = built
    env = ProductEnv(world_env(), product)
    env.reset(options={"start": (2, 0)})  # on the charger
    for action in (1, 1):  # right, right: (2, 2)
        _, _, _, _, info = env.step(action)
    _, _, _, _, info = env.step(0)  # up into the kitchen at (1, 2)
    assert info["world_state"] == 6 and info["violation"] is False and info["monitor"] == "charger visited"


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_the_wrapper_tracking_the_monitor_never_breaks_the_rule(seed: int) -> None:
    """Random proposals, shielded over an env of world states: the monitor (run by the env
    layer, not the shield's tables) never reaches the violated state."""
    tables, _, product = product_tables()
    shield = Shield(tables, seed=seed)
    wrapped = ShieldWrapper(ProductEnv(world_env(), product), shield, seed=seed)
    tracking = ShieldWrapper(world_env(), shield, seed=seed)
    assert tracking.tracks_monitor and not wrapped.tracks_monitor
    rng = np.random.default_rng(seed)
    obs_p, _ = wrapped.reset(seed=seed)
    obs_w, info = tracking.reset(seed=seed)
    assert info["product_state"] == obs_p and obs_w == product.world_state[obs_p]
    for _ in range(40):
        action = int(rng.integers(4))
        assert (tracking.action_masks() == wrapped.action_masks()).all()
        obs_p, _, done_p, trunc_p, info_p = wrapped.step(action)
        obs_w, _, done_w, trunc_w, info_w = tracking.step(action)
        assert info_p["shield"] is info_w["shield"] or info_p["shield"].action == info_w["shield"].action
        assert tracking.state == obs_p and obs_w == info_p["world_state"]
        assert info_w["monitor_state"] == info_p["monitor_state"] != 2
        assert not info_p["violation"]
        if done_p or trunc_p:
            break


def test_the_wrapper_refuses_an_env_of_the_wrong_size(built) -> None:  # type: ignore[no-untyped-def]
    tables, _, _ = built
    from shieldlang.lang.loading import load_builtin

    with pytest.raises(DataError, match="world states"):
        ShieldWrapper(GridWorldEnv(load_builtin("paper")), Shield(tables))


def test_the_wrapper_reads_q_values_of_the_observation(built) -> None:  # type: ignore[no-untyped-def]
    tables, _, _ = built
    seen: list[int] = []

    def q(state: int) -> np.ndarray:
        seen.append(state)
        return np.zeros(4)

    env = ShieldWrapper(world_env(), Shield(tables), q_values=q)
    env.reset()
    env.step(1)
    env.step(1)
    assert seen and all(0 <= s < 12 for s in seen)


def test_an_agent_learns_on_the_product_env(built) -> None:  # type: ignore[no-untyped-def]
    tables, _, product = built
    shield = Shield(tables, seed=0)
    env = ProductEnv(world_env(), product)
    agent = agents.QLearning(int(env.observation_space.n), 4, seed=0)  # type: ignore[attr-defined]
    result = agents.train(env, agent, shield, episodes=60, seed=0)
    assert sum(e.violations for e in result.episodes) == 0
    assert result.episodes[-1].reward > 0  # reaches the goal


def test_with_history_wraps_only_specs_with_history(monkeypatch: pytest.MonkeyPatch, built) -> None:  # type: ignore[no-untyped-def]
    _, _, product = built
    spec = kitchen_spec()
    assert not has_history(spec)
    env = world_env()
    assert with_history(spec, env) is env
    monkeypatch.setattr(product_env, "has_history", lambda spec: True)
    monkeypatch.setattr(product_env, "product_of", lambda spec: (product, None, None))
    wrapped = with_history(spec, env)
    assert isinstance(wrapped, ProductEnv) and int(wrapped.observation_space.n) == product.n_states  # type: ignore[attr-defined]


def test_explanations_of_a_product_shield_name_cells(built) -> None:  # type: ignore[no-untyped-def]
    tables, _, product = built
    shield = Shield(tables, seed=0)
    spec = kitchen_spec()
    state = product.start(cell(spec, 0, 2))
    assert state != cell(spec, 0, 2) or product.n_states > 12
    d = shield.decide(state, 2)
    assert d.explanation is not None and "(1, 2)" in d.explanation
    why = shield.why(state, 2)
    assert "(1, 2)" in why.text and f"state {why.path[-1]}" not in why.text
    for s in range(shield.n_states):
        for a in range(shield.n_actions):
            text = shield.why(s, a).text
            assert "state " not in text, text


# ---------------------------------------------------------------- the command line


@pytest.fixture
def kitchen_npz(tmp_path):  # type: ignore[no-untyped-def]
    from shieldlang.tables.artifact import save_tables

    tables, _, _ = product_tables()
    path = tmp_path / "kitchen.npz"
    save_tables(tables, path)
    return path


def test_show_draws_each_monitor_state(kitchen_npz) -> None:  # type: ignore[no-untyped-def]
    from tests.conftest import assert_no_traceback, run_shieldlang

    result = run_shieldlang("show", str(kitchen_npz))
    assert_no_traceback(result)
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert "monitor state 0 (charger not visited yet)" in out and "monitor state 1 (charger visited)" in out
    assert "monitor state 2" not in out  # the rule is broken there: not drawn unless asked for
    assert "(0, 2): up would leave the grid; down would enter the kitchen at (1, 2) before visiting the charger" in out
    assert "state 1" not in out.replace("monitor state 1", "")


def test_show_history_and_monitor(kitchen_npz, tmp_path) -> None:  # type: ignore[no-untyped-def]
    from tests.conftest import assert_no_traceback, run_shieldlang

    after = run_shieldlang("show", str(kitchen_npz), "--history", "down,down,up,up,right,right")
    assert after.returncode == 0, after.stderr
    assert "monitor state 1 (charger visited), after down, down, up, up, right, right: at (0, 2)" in after.stdout
    assert "(0, 2): up would leave the grid\n" in after.stdout  # down into the kitchen is safe now
    one = run_shieldlang("show", str(kitchen_npz), "--monitor", "2")
    assert one.returncode == 0 and "kitchen entered before the charger" in one.stdout
    for bad, words in ((("--monitor", "3"), "out of range"), (("--history", "rihgt"), "did you mean `right`")):
        result = run_shieldlang("show", str(kitchen_npz), *bad)
        assert_no_traceback(result)
        assert result.returncode == 1 and words in result.stderr
    plain = run_shieldlang("show", "specs/paper_clockwise.shield", "--history", "up")
    assert plain.returncode == 1 and "no rules over time" in plain.stderr
    png = run_shieldlang("show", str(kitchen_npz), "--png", str(tmp_path / "k.png"))
    assert png.returncode == 0, png.stderr
    assert (tmp_path / "k-m0.png").exists() and (tmp_path / "k-m1.png").exists()


def test_explain_names_cells_of_a_product_shield(kitchen_npz) -> None:  # type: ignore[no-untyped-def]
    import json

    from tests.conftest import run_shieldlang

    result = run_shieldlang("explain", str(kitchen_npz), "--at", "(0, 2)", "--action", "down", "--json")
    assert result.returncode == 0, result.stderr
    (answer,) = json.loads(result.stdout)
    assert answer["verdict"] == "unsafe" and answer["rule_text"] == "never enter kitchen before visiting charger"
    assert answer["cells"] == ["(0, 2)", "(1, 2)"]
    assert "before visiting the charger" in answer["text"]


# ---------------------------------------------------------------- verify and the testing kit


def _reference(built):  # type: ignore[no-untyped-def]
    from shieldlang.synthesis.compiler import CompileResult

    tables, lifted, _ = built
    return CompileResult(tables=tables, world=lifted)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 11), st.lists(st.integers(0, 3), max_size=30), st.integers(0, 2**32 - 1))
def test_check_run_holds_for_the_product_shield(start: int, proposals: list[int], seed: int) -> None:
    from shieldlang.testing import check_run

    built = product_tables()
    shield = Shield(built[0], seed=seed)
    check_run(shield, _reference(built), start, proposals, np.zeros(4), seed)


def test_check_run_catches_a_run_that_loses_track(built) -> None:  # type: ignore[no-untyped-def]
    from shieldlang.testing import PropertyFailure, check_run

    shield = Shield(built[0], seed=0)
    lists = shield._product_lists()
    assert lists is not None
    lists.update[:] = [0] * len(lists.update)  # a runtime that forgets the charger
    with pytest.raises(PropertyFailure, match="run.step (gives product state|refused)"):
        for start in range(12):
            check_run(shield, _reference(built), start, [3, 2, 2, 0, 0, 1, 1, 2] * 3, np.zeros(4), 0)


def test_check_run_catches_tables_that_let_the_rule_break(built) -> None:  # type: ignore[no-untyped-def]
    import dataclasses

    from shieldlang.testing import PropertyFailure, check_run

    tables, lifted, product = built
    spec = kitchen_spec()
    lax = tables.safe.copy()
    lax[product.start(cell(spec, 0, 2)), 2] = True  # down into the kitchen, before the charger
    edited = dataclasses.replace(tables, safe=lax)
    shield = Shield(edited, seed=0)
    down_wins = np.array([0.0, 0.0, 1.0, 0.0])
    with pytest.raises(PropertyFailure, match="unsafe"):  # against the true tables
        check_run(shield, _reference(built), cell(spec, 0, 2), [2], down_wins, 0)
    # against the edited tables themselves, the monitor still sees the rule broken
    with pytest.raises(PropertyFailure, match="broke a rule over time"):
        check_run(shield, _reference((edited, lifted, product)), cell(spec, 0, 2), [2], down_wins, 0)


def test_why_answers_over_time_are_faithful_to_the_monitor(built) -> None:  # type: ignore[no-untyped-def]
    """The kitchen rule as the rule over time it is (not the hand product's `never enter bad`):
    check_why judges its witnesses by the product's monitor states."""
    from shieldlang.lang import syntax as ast
    from shieldlang.runtime.faithful import Unfaithful, check_why

    tables, lifted, _ = built
    shield = Shield(tables)
    rules = (*kitchen_spec().safety_rules, ast.NeverEnterVisiting("kitchen", "charger"))
    answers = [shield.why(s, a) for s in range(shield.n_states) for a in range(shield.n_actions)]
    for why in answers:
        check_why(why, tables, lifted, rules)
    over_time = [w for w in answers if w.rule == KITCHEN_RULE]
    assert over_time
    import dataclasses

    lying = dataclasses.replace(over_time[0], rule=0)  # blames the obstacle rule
    with pytest.raises(Unfaithful):
        check_why(lying, tables, lifted, rules)


# ---------------------------------------------------------------- a real spec with rules over time

HOUSEHOLD = "specs/household_over_time.shield"


def test_the_household_spec_runs_end_to_end(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """compile, show --history, explain, run and experiment on the how-to's spec, as a user."""
    import json

    from tests.conftest import assert_no_traceback, run_shieldlang

    artifact = tmp_path / "hh.npz"
    for args in (
        ("compile", HOUSEHOLD, "-o", str(artifact)),
        ("show", str(artifact), "--history", "left,right,right,right,up,up,right"),
        ("explain", str(artifact), "--at", "(2, 3)", "--action", "left"),
        ("run", HOUSEHOLD, "--episodes", "60", "--seed", "0", "--explain", "off", "--summary-json", str(tmp_path / "s.json")),
        ("run", HOUSEHOLD, "--condition", "none", "--episodes", "60", "--seed", "0", "--summary-json", str(tmp_path / "n.json")),
        ("experiment", HOUSEHOLD, "--compare", "none,spec", "--seeds", "1", "--episodes", "30", "--csv", str(tmp_path / "e.csv")),
    ):
        result = run_shieldlang(*args)
        assert_no_traceback(result)
        assert result.returncode == 0, (args, result.stderr)
        if args[0] == "show":
            assert "doorway entered once" in result.stdout
        if args[0] == "explain":
            assert "unsafe" in result.stdout and "(2, 2)" in result.stdout
    shielded = json.loads((tmp_path / "s.json").read_text())
    unshielded = json.loads((tmp_path / "n.json").read_text())
    assert shielded["violations"] == 0 and unshielded["violations"] > 0
    assert (tmp_path / "e.csv").read_text().count("\n") == 61


def test_make_env_and_the_artifact_of_the_household_spec(tmp_path) -> None:  # type: ignore[no-untyped-def]
    import shieldlang

    spec = shieldlang.load(HOUSEHOLD)
    shield = shieldlang.compile(spec, seed=0)
    product = shield.product
    assert product is not None and shield.n_world_states == 40
    env = shieldlang.make_env(spec)
    assert isinstance(env, ProductEnv) and int(env.observation_space.n) == shield.n_states  # type: ignore[attr-defined]
    shield.save(tmp_path / "hh.npz")
    loaded = Shield.load(tmp_path / "hh.npz", spec=spec)
    assert loaded.product is not None and np.array_equal(loaded.product.update, product.update)
    # the charger pays once: its first entry, then only the step cost
    state, _ = env.reset(options={"start": (4, 1)})
    left, right = shield.action_names.index("left"), shield.action_names.index("right")
    rewards = [env.step(a)[1] for a in (left, right, left)]
    assert rewards == [4.0, -1.0, -1.0]
    # a wrapper over the world env tracks the monitor: the same masks as the product env's
    tracking = ShieldWrapper(GridWorldEnv(spec), shield, seed=0)
    through = ShieldWrapper(shieldlang.make_env(spec), shield, seed=0)
    tracking.reset(seed=0)
    through.reset(seed=0)
    for action in (left, right, right, right, 0, 0, right):
        assert (tracking.action_masks() == through.action_masks()).all()
        _, _, _, _, a = tracking.step(action)
        _, _, _, _, b = through.step(action)
        assert a["product_state"] == through.state and not b["violation"]


def test_verify_covers_the_household_spec() -> None:
    from tests.conftest import run_shieldlang

    result = run_shieldlang("verify", HOUSEHOLD, "--examples", "60")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "ok   runs:" in result.stdout


def test_explain_in_a_monitor_state() -> None:
    import shieldlang
    from tests.conftest import assert_no_traceback, run_shieldlang

    shield = shieldlang.compile(shieldlang.load(HOUSEHOLD))
    product = shield.product
    assert product is not None
    charged = int(product.monitor_state[product.start(4 * 8 + 0)])  # a run that starts on the charger
    assert product.index[2 * 8 + 3, charged] >= 0
    after = run_shieldlang("explain", HOUSEHOLD, "--at", "(2, 3)", "--monitor", str(charged), "--action", "left")
    assert after.returncode == 0, after.stderr
    assert "left at (2, 3): safe" in after.stdout  # charged: the kitchen is open
    before = run_shieldlang("explain", HOUSEHOLD, "--at", "(2, 3)", "--action", "left")
    assert "left at (2, 3): unsafe" in before.stdout
    for bad in ("99", "1"):
        result = run_shieldlang("explain", HOUSEHOLD, "--at", "(2, 3)", "--monitor", bad)
        assert_no_traceback(result)
        assert result.returncode == 2
        assert "monitor state" in result.stderr or "out of range" in result.stderr
    plain = run_shieldlang("explain", "specs/paper_clockwise.shield", "--at", "(3, 1)", "--monitor", "0")
    assert plain.returncode == 2 and "no" in plain.stderr


def test_the_studio_draws_world_cells_of_a_spec_with_history() -> None:
    import shieldlang
    from shieldlang.studio.training import TrainingRequest, run_training

    spec = shieldlang.load(HOUSEHOLD)
    events: list[dict] = []  # type: ignore[type-arg]
    summary = run_training(TrainingRequest(spec, episodes=15), events.append)
    paths = [event["path"] for event in events if "path" in event]
    assert paths and all(0 <= s < 40 for path in paths for s in path)  # cells, not product states
    assert summary["violations"] == 0


def _first_breaks(trace: list[int], kitchen: np.ndarray, charger: np.ndarray, doorway: np.ndarray, wet: np.ndarray) -> dict[int, int]:
    """Per rule over time of the household spec (2 kitchen before charger, 3 doorway more than
    twice, 4 wet for more than 1 step), the first position where it is false, read directly
    on the trace (docs/language.md's table, no monitor)."""
    first: dict[int, int] = {}
    visited = False
    entries = 0
    for t, s in enumerate(trace):
        visited = visited or bool(charger[s])
        if kitchen[s] and not visited:
            first.setdefault(2, t)
        if doorway[s] and (t == 0 or not doorway[trace[t - 1]]):
            entries += 1
            if entries == 3:
                first.setdefault(3, t)
        if t >= 1 and wet[s] and wet[trace[t - 1]]:
            first.setdefault(4, t)
    return first


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 39), st.lists(st.integers(0, 3), min_size=1, max_size=60))
def test_the_env_reports_each_rule_over_time_where_the_trace_first_breaks_it(start: int, actions: list[int]) -> None:
    """Unshielded random walks in make_env's env of the household spec: the first step the env
    reports for each rule over time is the first position where the trace breaks it."""
    import shieldlang

    spec = shieldlang.load(HOUSEHOLD)
    layout = spec.world
    masks = {name: np.asarray(layout.labels[name]).reshape(-1) for name in ("kitchen", "charger", "doorway", "wet")}  # type: ignore[union-attr]
    obstacles = np.asarray(layout.obstacles).reshape(-1)  # type: ignore[union-attr]
    if obstacles[start] or np.asarray(layout.goals).reshape(-1)[start]:  # type: ignore[union-attr]
        return
    env = shieldlang.make_env(spec)
    _, info = env.reset(options={"start": start})
    trace = [info["world_state"]]
    reported: dict[int, int] = {}
    if info.get("violation"):
        reported[info["violation_rule"]] = 0
    for action in actions:
        _, _, terminated, truncated, info = env.step(action)
        trace.append(info["world_state"])
        if info["violation"] and info["violation_rule"] >= 2:
            reported.setdefault(info["violation_rule"], len(trace) - 1)
        if terminated or truncated:
            break
    expected = _first_breaks(trace, masks["kitchen"], masks["charger"], masks["doorway"], masks["wet"])
    # a position that also crashes reports the crash's rule first: only compare the others
    crashes = {t for t, s in enumerate(trace) if obstacles[s]}
    for rule, t in expected.items():
        if t not in crashes:
            assert reported.get(rule) == t, (rule, trace, reported, expected)
    for rule, t in reported.items():
        assert rule in expected and expected[rule] <= t


def test_the_tracking_wrapper_reports_rules_over_time(built) -> None:  # type: ignore[no-untyped-def]
    """A shield whose tables were loosened lets the run into the kitchen: the tracking wrapper
    reports it from the monitor (the world env knows nothing of the rule)."""
    import dataclasses

    tables, _, product = built
    spec = kitchen_spec()
    lax = tables.safe.copy()
    lax[product.start(cell(spec, 0, 2)), 2] = True
    wrapper = ShieldWrapper(world_env(), Shield(dataclasses.replace(tables, safe=lax)), seed=0)
    wrapper.reset(options={"start": (0, 2)})
    _, _, _, _, info = wrapper.step(2)
    assert info["violation"] is True and info["violation_rule"] == KITCHEN_RULE
    _, _, _, _, info = wrapper.step(0)
    assert info["violation"] is False


def test_the_product_env_passes_gymnasiums_checker() -> None:
    import warnings

    from gymnasium.utils.env_checker import check_env

    import shieldlang

    env = shieldlang.make_env(shieldlang.load(HOUSEHOLD), render_mode="ansi")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "different from the unwrapped version": it is a wrapper
        check_env(env)
    env.reset(seed=0)
    assert "R" in env.render()  # the world env draws the robot
