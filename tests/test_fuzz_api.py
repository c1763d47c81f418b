"""The public API's inputs and the command line under fuzzing: each input works or gives the
project's own error (DataError, SpecError; exit 1 with a message, or exit 2 with a usage
message), never a traceback, never a silently accepted nonsense value.

Categories (each its own test): `decide` (state, proposal, Q-values of any type), `decider`
(the Q-value source and the step's inputs), `decide_batch` (arrays of any dtype and shape),
the state queries (`safe_actions`, `action_mask`), the shield's switches (`compile`, `Shield`,
`with_options`), `ShieldWrapper` (actions, observations, reset options), the grid env (reset
options, actions, `make_env` arguments), and the command line (every core command with
arguments drawn from its own parser's options and hostile values).

Short in `make test` (the dev profile); long with `make fuzz` (`HYPOTHESIS_PROFILE=fuzz`,
`FUZZ_EXAMPLES` inputs per category). With `-s` each category prints what happened to its
inputs: docs/robustness.md records the figures.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import shutil
import sys
from collections import Counter
from collections.abc import Callable, Iterator
from decimal import Decimal
from fractions import Fraction
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import shieldlang
from shieldlang.errors import DataError, SpecError
from shieldlang.runtime.shield import Decision, Shield

pytestmark = pytest.mark.fuzz

ROOT = Path(__file__).resolve().parent.parent
SPEC = shieldlang.load(ROOT / "specs" / "paper_clockwise.shield")
SHIELD = shieldlang.compile(SPEC, seed=0)
N_STATES, N_ACTIONS = SHIELD.n_states, SHIELD.n_actions
OUTCOMES: dict[str, Counter[str]] = {}


@pytest.fixture(scope="module", autouse=True)
def _report() -> Iterator[None]:
    yield
    for category, counts in sorted(OUTCOMES.items()):
        shown = ", ".join(f"{outcome} {n:,}" for outcome, n in sorted(counts.items()))
        print(f"\nfuzz api {category}: {sum(counts.values()):,} inputs: {shown}", file=sys.stderr)


def _count(category: str, outcome: str) -> None:
    OUTCOMES.setdefault(category, Counter())[outcome] += 1


def _attempt(category: str, call: Callable[[], Any]) -> Any:
    """Run `call`: its value, or None after the project's own error (counted); anything else
    propagates and fails the test (that is a traceback a user would see)."""
    try:
        value = call()
    except DataError as error:
        assert str(error).strip() and "Traceback" not in str(error)
        _count(category, "DataError")
        return None
    except SpecError:
        _count(category, "SpecError")
        return None
    _count(category, "ok")
    return value


# ------------------------------------------------------------------ hostile values


def _numpy_scalars() -> st.SearchStrategy[Any]:
    types = [np.int8, np.int16, np.int64, np.uint8, np.uint64, np.float16, np.float32, np.float64, np.bool_, np.complex128]
    return st.tuples(st.sampled_from(types), st.integers(0, 40)).map(lambda t: t[0](t[1]))


def _array(dtype: str, shape: tuple[int, ...], fill: int) -> np.ndarray:
    """An array of `dtype` filled with one value that dtype can hold (fill picks which)."""
    kind = np.dtype(dtype).kind
    choices: dict[str, list[Any]] = {
        "i": [0, 1, -1, 3],
        "u": [0, 1, 2, 3],
        "f": [0.5, np.nan, np.inf, -1.0],
        "b": [True, False, True, False],
        "c": [1j, 0j, 1 + 1j, 2],
        "U": ["1", "a", "", "0"],
        "S": [b"1", b"a", b"", b"0"],
        "O": [Fraction(1, 2), None, "a", 1],
    }
    return np.full(shape, choices[kind][fill], dtype=dtype)


def _arrays() -> st.SearchStrategy[Any]:
    dtypes = ["int64", "int8", "uint16", "float64", "float32", "float16", "bool", "complex128", "U3", "S2", "O", ">f8"]
    shapes = st.sampled_from([(), (0,), (1,), (N_ACTIONS,), (N_ACTIONS + 1,), (2, N_ACTIONS), (N_ACTIONS, 1), (3,)])
    return st.builds(_array, st.sampled_from(dtypes), shapes, st.integers(0, 3))


SCALARS = st.one_of(
    st.integers(-3, N_STATES + 3),
    st.integers(-(2**70), 2**70),
    st.booleans(),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, 1.0, 3.0, 24.0, 1.5, -0.0, math.nan, math.inf]),
    st.fractions(max_denominator=3),
    st.sampled_from([Decimal("1"), Decimal("NaN"), Decimal("2.5")]),
    st.complex_numbers(max_magnitude=5),
    st.text(max_size=4),
    st.binary(max_size=3),
    st.none(),
    _numpy_scalars(),
)
VALUES = st.one_of(
    SCALARS,
    _arrays(),
    st.lists(SCALARS, max_size=6),
    st.tuples(SCALARS, SCALARS),
    st.dictionaries(st.text(max_size=3), SCALARS, max_size=2),
    st.just(object()),
    st.just(lambda s: np.zeros(N_ACTIONS)),
)
VALID_Q = st.lists(st.sampled_from([0.0, 0.5, 1.0, -1.0]), min_size=N_ACTIONS, max_size=N_ACTIONS)
Q_VALUES = st.one_of(
    st.none(),
    VALID_Q.map(np.array),
    VALID_Q,
    VALUES,
    st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=N_ACTIONS, max_size=N_ACTIONS),
    st.lists(st.floats(-5, 5), min_size=N_ACTIONS, max_size=N_ACTIONS).map(np.array),
    st.lists(st.one_of(st.floats(), st.text(max_size=2), st.integers(), st.complex_numbers()), min_size=N_ACTIONS, max_size=N_ACTIONS),
)
STATES = st.one_of(st.integers(0, N_STATES - 1), SCALARS)
ACTIONS = st.one_of(st.integers(0, N_ACTIONS - 1), SCALARS)


def _valid_decision(decision: Any, state: Any) -> None:
    """A decision that came out is a real one: an action of the shield, safe where one is."""
    assert isinstance(decision, Decision)
    assert 0 <= decision.action < N_ACTIONS and decision.action.__class__ is int
    s = int(state)
    assert s == state and not isinstance(state, (bool, np.bool_))
    if SHIELD.safe[s].any():
        assert SHIELD.safe[s, decision.action]
    assert decision.explanation is None or decision.explanation.strip()  # renders


# ------------------------------------------------------------------ the runtime


@given(STATES, ACTIONS, Q_VALUES)
@settings(suppress_health_check=[HealthCheck.too_slow])
def test_decide(state: Any, proposed: Any, q: Any) -> None:
    decision = _attempt("decide", lambda: SHIELD.decide(state, proposed, q))
    if decision is not None:
        _valid_decision(decision, state)


@given(st.one_of(VALUES, Q_VALUES.map(lambda q: lambda s: q)), STATES, ACTIONS)
def test_decider(source: Any, state: Any, proposed: Any) -> None:
    decide = _attempt("decider", lambda: SHIELD.decider(source))
    if decide is not None:
        decision = _attempt("decider", lambda: decide(state, proposed))
        if decision is not None:
            _valid_decision(decision, state)


@given(st.one_of(VALUES, st.lists(STATES, max_size=5)), st.one_of(VALUES, st.lists(ACTIONS, max_size=5)), st.one_of(st.none(), VALUES))
def test_decide_batch(states: Any, proposed: Any, q: Any) -> None:
    batch = _attempt("decide_batch", lambda: SHIELD.decide_batch(states, proposed, q))
    if batch is not None:
        s = np.asarray(batch.state)
        assert np.issubdtype(s.dtype, np.integer) or s.size == 0
        for i in range(len(batch)):
            row = s[i]
            if SHIELD.safe[row].any():
                assert SHIELD.safe[row, int(batch.action[i])]


@given(STATES)
def test_state_queries(state: Any) -> None:
    actions = _attempt("state queries", lambda: SHIELD.safe_actions(state))
    if actions is not None:
        assert int(state) == state and not isinstance(state, (bool, np.bool_))
    mask = _attempt("state queries", lambda: SHIELD.action_mask(state))
    if mask is not None:
        assert mask.shape == (N_ACTIONS,)


@given(VALUES, VALUES, VALUES)
def test_switches(seed: Any, preferences: Any, explanations: Any) -> None:
    _attempt("switches", lambda: shieldlang.compile(SPEC, seed=seed))
    _attempt("switches", lambda: Shield(SHIELD.tables, preferences=preferences, explanations=explanations, seed=seed))
    _attempt("switches", lambda: SHIELD.with_options(seed=seed))
    _attempt("switches", lambda: SHIELD.reseed(seed) if seed is None or isinstance(seed, int) else SHIELD.with_options(seed=seed))
    SHIELD.reseed(0)


# ------------------------------------------------------------------ environments


class _Observing(gymnasium.Wrapper):  # type: ignore[type-arg]
    def __init__(self, env: Any, value: Any) -> None:
        super().__init__(env)
        self.value = value

    def reset(self, **kwargs: Any) -> Any:
        self.env.reset(**kwargs)
        return self.value, {}

    def step(self, action: Any) -> Any:
        observation, reward, terminated, truncated, info = self.env.step(action)
        return self.value, reward, terminated, truncated, info


@given(
    st.one_of(st.none(), VALUES),
    st.one_of(st.none(), VALUES, st.dictionaries(st.sampled_from(["start", "strat", "seed"]), VALUES, max_size=2)),
    ACTIONS,
)
def test_wrapper(observation: Any, options: Any, action: Any) -> None:
    env = shieldlang.make_env(SPEC)
    inner = env if observation is None else _Observing(env, observation)
    wrapper = shieldlang.ShieldWrapper(inner, SHIELD, seed=0)
    reset = _attempt("wrapper", lambda: wrapper.reset(seed=0, options=options))
    if reset is None:
        return
    assert 0 <= int(reset[0]) < N_STATES and reset[0] == int(reset[0])
    before = wrapper.state
    stepped = _attempt("wrapper", lambda: wrapper.step(action))
    if stepped is None:
        assert wrapper.state == before  # a refused step changes nothing
    else:
        decision = stepped[4]["shield"]
        assert decision.proposed == action and not isinstance(action, (bool, np.bool_, float))
        _valid_decision(decision, before)


@given(st.one_of(st.none(), VALUES, st.dictionaries(st.sampled_from(["start", "strat"]), VALUES, max_size=2)), ACTIONS, VALUES, VALUES)
def test_grid_env(options: Any, action: Any, max_steps: Any, render_mode: Any) -> None:
    _attempt("grid env", lambda: shieldlang.make_env(SPEC, max_steps=max_steps, render_mode=render_mode))
    env = shieldlang.make_env(SPEC)
    reset = _attempt("grid env", lambda: env.reset(options=options))
    if reset is not None:
        state = reset[0]
        row, col = divmod(state, 6)
        assert state.__class__ is int and not SPEC.world.obstacles[row, col]  # type: ignore[union-attr]
    stepped = _attempt("grid env", lambda: env.step(action))
    if stepped is not None:
        assert int(action) == action and not isinstance(action, (bool, np.bool_))


# ------------------------------------------------------------------ the command line

#: The core commands; `studio` serves a web page until stopped, `sweep` and `report` work on
#: sweep files (their own tests fuzz them).
COMMANDS = ("check", "fmt", "compile", "show", "run", "experiment", "verify")
#: Small bounds put first, so that a drawn value of the same option overrides them.
BOUNDS = {
    "run": ["--episodes", "3"],
    "experiment": ["--seeds", "1", "--episodes", "4", "--jobs", "1", "--compare", "none,L3"],
    "verify": ["--examples", "5"],
}


def _options(command: str) -> list[str]:
    from shieldlang.cli.app import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    options = sub.choices[command]._actions
    return sorted({flag for action in options for flag in action.option_strings if flag not in ("-h", "--help")})


OPTIONS = {command: _options(command) for command in COMMANDS}


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Copies of the specs and an artifact, so that `fmt --write` and `-o` touch only copies."""
    folder = tmp_path_factory.mktemp("cli-fuzz")
    for name in ("paper_clockwise.shield", "household.shield", "frozenlake_4x4.shield"):
        shutil.copy(ROOT / "specs" / name, folder / name)
    SHIELD.save(folder / "paper.npz")
    (folder / "broken.shield").write_text("world grid 2 by 2 { start (0, 0) }\n")
    (folder / "dir").mkdir()
    return folder


def _values(folder: Path) -> st.SearchStrategy[str]:
    return st.one_of(
        st.sampled_from(
            ["0", "1", "2", "3", "-1", "1.5", "nan", "inf", "-inf", "", "x", "1e3", "0x10", " 2", "L3", "none", "L9", "q-learning"]
        ),
        st.sampled_from(["sarsa", "north,south", "spec", "learning_rate=fast", "gamma=0.9", "initial_q=nan", "epsilon=2", "=", "a=b=c"]),
        st.sampled_from(["first", "episode", "off", "paper", "safe", "se", "iqr"]),
        st.sampled_from(
            [str(folder / n) for n in ("paper_clockwise.shield", "household.shield", "frozenlake_4x4.shield", "broken.shield")]
        ),
        st.sampled_from([str(folder / n) for n in ("paper.npz", "dir", "missing.shield", "out.csv", "out.png", "out.json", "out")]),
        st.sampled_from(["/dev/null", "/nonexistent/x.csv", "x" * 300, "-", "--", "\x1b[2J", "é"]),
        # What a shell can pass: no NUL, and surrogates only as the escapes of undecodable bytes.
        st.text(st.characters(blacklist_categories=["Cs"], blacklist_characters="\x00"), max_size=6),
        st.sampled_from(["\udcff", "a\udc80"]),
    )


@given(st.data())
@settings(suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture, HealthCheck.nested_given], deadline=None)
def test_command_line(workspace: Path, monkeypatch: pytest.MonkeyPatch, data: st.DataObject) -> None:
    from shieldlang.cli.app import main

    monkeypatch.chdir(workspace)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    command = data.draw(st.sampled_from(COMMANDS), label="command")
    option, value = st.sampled_from(OPTIONS[command]), _values(workspace)
    # An option with a value, a lone option (a flag, or one missing its value), a lone value.
    pieces = st.one_of(st.tuples(option, value).map(list), option.map(lambda o: [o]), value.map(lambda v: [v]))
    tokens = [t for piece in data.draw(st.lists(pieces, max_size=4), label="arguments") for t in piece]
    argv = [command, *BOUNDS.get(command, []), *tokens]
    if command in ("check", "fmt", "compile", "show", "verify") and data.draw(st.booleans(), label="with a file"):
        argv.insert(1, str(workspace / data.draw(st.sampled_from(["paper_clockwise.shield", "household.shield", "frozenlake_4x4.shield"]))))
    out, err = io.StringIO(), io.StringIO()
    code: int | str | None
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exit_:
            code = exit_.code
    outcome = {0: "exit 0", 1: "exit 1", 2: "exit 2"}.get(code if isinstance(code, int) else -1)
    assert outcome is not None, f"{argv}: exit {code!r}\n{err.getvalue()}"
    _count(f"command line ({command})", outcome)
    _count("command line", outcome)
    assert "Traceback" not in err.getvalue(), (argv, err.getvalue())
    if code == 2:
        assert "usage:" in err.getvalue() or "usage:" in out.getvalue(), (argv, err.getvalue())
    if code == 1:  # an error, or `fmt --check` saying a file is not in canonical layout
        assert err.getvalue().strip(), (argv, out.getvalue())
