"""Property-based testing of shields: hypothesis strategies and checks, for your own specs too.

A property test of your own shield takes a few lines::

    from hypothesis import given
    import shieldlang
    from shieldlang.testing import check_decision, decision_inputs

    shield = shieldlang.compile(shieldlang.load("specs/household.shield"))

    @given(decision_inputs(shield))
    def test_household_shield(inputs):
        state, proposed, q_values = inputs
        check_decision(shield, state, proposed, q_values)

The checks judge a decision against an independently compiled **reference** of the same spec
(not against the shield's own tables), so a shield whose tables or runtime were tampered with is
caught. `verify(spec)` runs every standard property of docs/design.md; `shieldlang verify FILE` prints
its report.

A shield with rules over time decides over product states; its runs are checked too::

    from shieldlang.testing import check_run, reference, run_inputs

    spec = shieldlang.load("specs/household_over_time.shield")
    shield = shieldlang.compile(spec)

    @given(run_inputs(shield))
    def test_household_runs(inputs):
        start, proposals, q_values, seed = inputs
        check_run(shield, reference(spec), start, proposals, q_values, seed)
"""

from __future__ import annotations

import os
import re
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from random import Random
from typing import TYPE_CHECKING, Any

import numpy as np
from hypothesis import Phase, find, settings
from hypothesis import strategies as st
from hypothesis.errors import NoSuchExample

from shieldlang.lang.spec import PLACEHOLDERS
from shieldlang.lang.syntax import Direction
from shieldlang.tables.compiled import LEAVES_WINNING, NO_VIOLATION

if TYPE_CHECKING:
    from shieldlang.lang.spec import Spec
    from shieldlang.runtime.shield import Decision, Shield
    from shieldlang.synthesis.compiler import CompileResult

# ------------------------------------------------------------------ strategies: worlds and specs

DEFAULT_LABELS = ("human", "kitchen")


@st.composite
def grid_maps(
    draw: st.DrawFn,
    min_side: int = 2,
    max_side: int = 7,
    obstacle_probability: float = 0.2,
    labels: Sequence[str] = DEFAULT_LABELS,
) -> str:
    """A `world grid { map ... }` block: one start, at least one goal, random obstacles, and
    cells carrying `labels` (declared with `legend`, letters H, K, ... in order).

    Each cell's draw shrinks towards a free cell (obstacles, extra goals and labels are the
    exception, drawn from the top of the range), so a shrunk counterexample is the emptiest
    map that still fails, not a wall of obstacles."""
    rows = draw(st.integers(min_side, max_side))
    cols = draw(st.integers(min_side, max_side))
    n = rows * cols
    cells = draw(st.permutations(range(n)))
    start, goal = cells[0], cells[1]
    letters = ["." for _ in range(n)]
    letters[start], letters[goal] = "S", "G"
    legend_letters = [chr(ord("H") + i) if chr(ord("H") + i) not in "SG" else chr(ord("a") + i) for i in range(len(labels))]
    # The bands of one roll, from the top: obstacle, extra goal, label; the rest (the bottom,
    # where hypothesis shrinks to) is free.
    obstacle_from = 1.0 - obstacle_probability
    goal_from = obstacle_from - 0.05
    label_from = goal_from - (0.1 if labels else 0.0)
    for index in cells[2:]:
        roll = draw(st.floats(0, 1, exclude_max=True))
        if roll >= obstacle_from:
            letters[index] = "#"
        elif roll >= goal_from:
            letters[index] = "G" if draw(st.booleans()) else "."
        elif roll >= label_from:
            letters[index] = draw(st.sampled_from(legend_letters))
    lines = [" ".join(letters[r * cols : (r + 1) * cols]) for r in range(rows)]
    legend = [f"  legend {letter} = {label}" for letter, label in zip(legend_letters, labels)]
    return 'world grid {\n  map """\n' + "\n".join("    " + line for line in lines) + '\n  """\n' + "\n".join(legend) + "\n}\n"


DIRECTION_WORDS = tuple(d.compass for d in Direction.cardinal())


def safety_rules(labels: Sequence[str] = DEFAULT_LABELS) -> st.SearchStrategy[str]:
    """One line of a safety block, any grid form of the language."""
    label = st.sampled_from(["obstacle", *labels])
    return st.one_of(
        label.map(lambda name: f"never enter {name}"),
        st.just("never leave grid"),
        st.tuples(st.sampled_from(DIRECTION_WORDS), label).map(lambda t: f"never go {t[0]} in {t[1]}"),
        st.tuples(st.integers(0, 2), st.sampled_from(list(labels) or ["obstacle"])).map(lambda t: f"never come within {t[0]} of {t[1]}"),
    )


def preference_rules(labels: Sequence[str] = DEFAULT_LABELS) -> st.SearchStrategy[str]:
    """One line of a preferences block, any form of the language, sometimes scoped."""
    scope = st.one_of(st.just(""), st.sampled_from(["free", *labels]).map(lambda name: f" in {name}"))
    body = st.one_of(
        st.sampled_from(DIRECTION_WORDS).map(lambda d: f"prefer going {d}"),
        st.sampled_from(["clockwise", "anticlockwise"]).map(lambda r: f"prefer avoiding obstacles {r}"),
        st.just("prefer going towards goal"),
        st.sampled_from(["obstacle", *labels]).map(lambda name: f"prefer staying away from {name}"),
    )
    return st.tuples(body, scope).map(lambda t: t[0] + t[1])


@st.composite
def spec_texts(
    draw: st.DrawFn,
    worlds: st.SearchStrategy[str] | None = None,
    max_safety: int = 4,
    max_preferences: int = 3,
    labels: Sequence[str] = DEFAULT_LABELS,
) -> str:
    """A whole spec in the language: a random grid, safety rules, preferences, maybe lookahead 1."""
    world = draw(worlds if worlds is not None else grid_maps(labels=labels))
    safety = draw(st.lists(safety_rules(labels), min_size=0, max_size=max_safety, unique=True))
    preferences = draw(st.lists(preference_rules(labels), min_size=0, max_size=max_preferences))
    lookahead = ["lookahead 1"] if draw(st.booleans()) and safety else []
    text = world
    if safety:
        text += "\nsafety {\n" + "".join(f"  {line}\n" for line in lookahead + safety) + "}\n"
    if preferences:
        text += "\npreferences {\n" + "".join(f"  {line}\n" for line in preferences) + "}\n"
    return text


def specs(**options: Any) -> st.SearchStrategy[Spec]:
    """Checked `Spec` objects drawn through the language itself (see `spec_texts`)."""
    from shieldlang.lang.loading import loads

    return spec_texts(**options).map(lambda text: loads(text, "<hypothesis>"))


# ------------------------------------------------------------------ strategies: agents' inputs


def q_values(n_actions: int, ties: bool = True) -> st.SearchStrategy[np.ndarray]:
    """Q-value vectors; with `ties`, drawn from a few values so equal Q-values are common
    (the shield's `>=` matters exactly there)."""
    element = st.sampled_from([-1.0, 0.0, 0.5, 1.0]) if ties else st.floats(-100, 100, allow_nan=False)
    return st.lists(element, min_size=n_actions, max_size=n_actions).map(lambda v: np.array(v, dtype=float))


def q_tables(n_states: int, n_actions: int, ties: bool = True) -> st.SearchStrategy[np.ndarray]:
    element = st.sampled_from([-1.0, 0.0, 0.5, 1.0]) if ties else st.floats(-100, 100, allow_nan=False)
    return st.lists(element, min_size=n_states * n_actions, max_size=n_states * n_actions).map(
        lambda v: np.array(v, dtype=float).reshape(n_states, n_actions)
    )


def decision_inputs(shield: Shield, states: st.SearchStrategy[int] | None = None) -> st.SearchStrategy[tuple[int, int, np.ndarray]]:
    """(state, proposal, Q-values) for `shield`: any state, any action, tie-heavy Q-values."""
    state = states if states is not None else st.integers(0, shield.n_states - 1)
    return st.tuples(state, st.integers(0, shield.n_actions - 1), q_values(shield.n_actions))


def run_inputs(shield: Shield, max_moves: int = 40) -> st.SearchStrategy[tuple[int, list[int], np.ndarray, int]]:
    """(start world state, proposals, Q-values, seed) for `check_run`: a run of `shield` from
    any world state (a shield with history starts in that state's product state)."""
    return st.tuples(
        st.integers(0, shield.n_world_states - 1),
        st.lists(st.integers(0, shield.n_actions - 1), max_size=max_moves),
        q_values(shield.n_actions),
        st.integers(0, 2**32 - 1),
    )


# ------------------------------------------------------------------ the reference


_REFERENCES: weakref.WeakKeyDictionary[Spec, CompileResult] = weakref.WeakKeyDictionary()


def reference(spec: Spec) -> CompileResult:
    """The spec compiled afresh: tables and world model the checks judge against."""
    from shieldlang.synthesis.compiler import compile_tables

    found = _REFERENCES.get(spec)
    if found is None:
        found = _REFERENCES[spec] = compile_tables(spec)
    return found


# ------------------------------------------------------------------ checks


_PLACEHOLDER = re.compile(r"\{(" + "|".join(PLACEHOLDERS) + r")\}")


class PropertyFailure(AssertionError):
    """A property of docs/design.md does not hold; the message says which and where."""


def _fail(message: str) -> None:
    raise PropertyFailure(message)


def check_decision(
    shield: Shield,
    state: int,
    proposed: int,
    q_values: np.ndarray | Sequence[float],
    decision: Decision | None = None,
    ref: CompileResult | None = None,
) -> Decision:
    """Check one decision against docs/design.md's runtime rules; return it.

    `ref` is the reference compilation (`reference(spec)`); without it the shield's own tables
    are the reference, which checks the runtime but not the tables.
    """
    if decision is None:
        decision = shield.decide(state, proposed, q_values)
    safe = ref.tables.safe if ref is not None else shield.safe
    names = shield.action_names
    q = np.asarray(q_values, dtype=float)
    action = decision.action
    where = f"state {state}, proposed {names[proposed]}, q_values {q.tolist()}"
    if decision.proposed != proposed or decision.state != state:
        _fail(f"the decision does not record its inputs ({where})")

    # 1. never an unsafe action while a safe one exists
    if safe[state].any() and not safe[state, action]:
        _fail(f"executed {names[action]}, which is unsafe, although safe actions exist ({where})")
    if not safe[state].any() and action != proposed:
        _fail(f"no action is safe, so the proposal should be executed, not {names[action]} ({where})")

    # 2. kind
    proposal_safe = bool(shield.safe[state, proposed])
    if not shield.safe[state].any():
        expected_kind = "no_safe_action"
    elif not proposal_safe:
        expected_kind = "unsafe"
    elif action != proposed:
        expected_kind = "preferred"
    else:
        expected_kind = "kept"
    if decision.kind != expected_kind:
        _fail(f"kind is {decision.kind!r}, expected {expected_kind!r} ({where})")

    # 3. the preferred action: executed exactly when safe and Q at least the current choice's
    preferred = int(shield.preferred[state]) if shield.preferences else -1
    p_safe = preferred >= 0 and bool(shield.safe[state, preferred])
    if not shield.preferences and decision.kind == "preferred":
        _fail(f"preferences are off, yet the preferred action replaced the proposal ({where})")
    if p_safe and proposal_safe:
        should = q[preferred] >= q[proposed]
        if should and action != preferred:
            _fail(
                f"the preferred {names[preferred]} is safe with Q {q[preferred]} >= {q[proposed]}, yet {names[action]} was executed ({where})"
            )
        if not should and action != proposed:
            _fail(f"the preferred {names[preferred]} has lower Q than the proposal, yet {names[action]} was executed ({where})")
    elif p_safe and not proposal_safe and action != preferred and q[preferred] >= q[action]:
        _fail(f"the preferred {names[preferred]} is safe with Q >= that of the replacement {names[action]}, yet was not taken ({where})")
    elif preferred >= 0 and not p_safe and action == preferred and shield.safe[state].any():
        _fail(f"the preferred {names[preferred]} is unsafe, yet was executed ({where})")

    # 4. explanations: exactly when due, fully rendered, naming both actions
    due: str | None = None
    if action != proposed:
        due = "preferred" if proposal_safe else "unsafe"
    elif preferred >= 0 and preferred != action and not p_safe:
        due = "blocked"
    text = decision.explanation
    if not shield.explanations:
        if text is not None:
            _fail(f"explanations are off, yet one was given: {text!r} ({where})")
        return decision
    if (text is None) != (due is None):
        _fail(f"explanation {'missing' if text is None else 'given'} where {'one is' if due else 'none is'} due: {text!r} ({where})")
    if text is not None and due is not None:
        if decision.explanation_kind != due:
            _fail(f"explanation kind {decision.explanation_kind!r}, expected {due!r} ({where})")
        if _PLACEHOLDER.search(text):
            _fail(f"explanation not fully rendered: {text!r} ({where})")
        template = _templates(shield).get(due, "")
        contrasted = (("{chosen}", action), ("{proposed}", proposed)) if due != "blocked" else (("{preferred}", preferred),)
        for placeholder, named in contrasted:
            if placeholder in template and not _names_action(shield, named, text):
                _fail(f"explanation {text!r} does not name {names[named]} ({where})")
    return decision


def _templates(shield: Any) -> dict[str, str]:
    """The templates a shield renders (the spec's, or the defaults): what its explanations name."""
    explainer = getattr(shield, "explainer", None)
    return dict(getattr(explainer, "templates", None) or {})


#: What each explanation kind contrasts: the placeholders its template must hold for
#: "naming both actions" to be true of it.
_CONTRASTED: dict[str, tuple[str, ...]] = {
    "unsafe": ("{chosen}", "{proposed}"),
    "preferred": ("{chosen}", "{proposed}"),
    "blocked": ("{preferred}",),
}


def _names_action(shield: Any, action: int, text: str) -> bool:
    """Whether `text` names `action`: by its name, or by a phrase its world gives it
    (MiniGrid's "turned right", "moving forward", "move forward")."""
    names = shield.action_names
    extra = getattr(shield.meta, "extra", {})
    words = [names[action]]
    for key in ("action_phrases", "action_past", "action_base"):
        phrases = extra.get(key)
        if isinstance(phrases, list) and len(phrases) == len(names):
            words.append(str(phrases[action]))
    return any(word in text for word in words)


def _silent_templates(shield: Any) -> list[str]:
    """The explanation kinds whose template does not name every action it contrasts."""
    templates = _templates(shield)
    return [kind for kind, needed in _CONTRASTED.items() if kind in templates and not all(p in templates[kind] for p in needed)]


def check_winning_region(shield: Shield, ref: CompileResult, state: int, action: int) -> None:
    """From a winning state, the executed action keeps the robot in the winning region."""
    world = ref.world
    winning = ref.tables.winning
    if not winning[state] or world.terminal[state]:
        return
    successors = world.next_state[state, action][world.probability[state, action] > 0]
    outside = [int(s) for s in successors if not winning[s]]
    if outside:
        _fail(
            f"from winning state {world.state_name(state)}, {shield.action_names[action]} can lead out of the "
            f"winning region, to {', '.join(world.state_name(s) for s in outside)}"
        )


def check_goal_reachable(shield: Shield, ref: CompileResult, goal_label: str = "goal") -> None:
    """Wherever the goal was reachable safely, it stays reachable under the shield."""
    world = ref.world
    goals = world.state_labels.get(goal_label)
    if goals is None or not goals.any():
        return
    one_step_ok = (ref.tables.violation == NO_VIOLATION) | (ref.tables.violation == LEAVES_WINNING)
    before = _can_reach(world, one_step_ok, goals)
    after = _can_reach(world, np.asarray(shield.safe, dtype=bool), goals)
    lost = np.flatnonzero(before & ~after & ref.tables.winning)
    if lost.size:
        cells = ", ".join(world.state_name(int(s)) for s in lost[:5])
        _fail(f"the goal was reachable safely from {cells}{' ...' if lost.size > 5 else ''} but not under the shield")


def _can_reach(world: Any, allowed: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """States with a path of positive-probability transitions through allowed pairs to a target
    (`graph.backward_reachable`; terminal states other than targets are dead ends)."""
    from shieldlang.worlds.graph import backward_reachable

    step = allowed[:, :, None] & (world.probability > 0) & ~world.terminal[:, None, None]
    return backward_reachable(world.next_state, step, targets)


def check_run(
    shield: Shield,
    ref: CompileResult,
    start: int,
    proposals: Sequence[int],
    q_values: np.ndarray | Sequence[float],
    seed: int = 0,
    *,
    risk: bool = False,
) -> None:
    """A run of a shield with history, checked move by move against the reference's product
    world (`ref.world`, over product states): from world state `start`, each proposal decided
    by `run.decide`, the world's successor drawn (seeded), and `run.step` must land in the
    product state the product world says; an executed move is never unsafe while a safe one
    exists; a run that starts in the winning region never reaches a monitor state in which a
    rule is broken (unless `risk`: a probabilistic rule only bounds the risk). Without a
    product, the same with world states."""
    world = ref.world
    product = ref.tables.product
    run = shield.start(start)
    if product is not None and run.state != product.start(start):
        _fail(f"start({start}) gives product state {run.state}, the product map says {product.start(start)}")
    over_time = None
    if product is not None:
        over_time = np.asarray(product.violated)[np.asarray(product.monitor_state)] >= 0
    winning = bool(ref.tables.winning[run.state])
    rng = np.random.default_rng(seed)
    q = np.asarray(q_values, dtype=float)
    safe = ref.tables.safe
    for i, proposed in enumerate(proposals):
        state = run.state
        if world.terminal[state]:
            return
        decision = run.decide(int(proposed), q)
        action = decision.action
        if decision.state != state:
            _fail(f"move {i + 1}: run.decide decided in state {decision.state}, the run is in {state}")
        if safe[state].any() and not safe[state, action]:
            _fail(f"move {i + 1}: executed {shield.action_names[action]} in {world.state_name(state)}, which is unsafe")
        probability = world.probability[state, action]
        slot = int(rng.choice(probability.shape[0], p=probability / probability.sum()))
        following = int(world.next_state[state, action, slot])
        next_world = int(product.world_state[following]) if product is not None else following
        try:
            got = run.step(action, next_world)
        except Exception as error:  # a DataError: the run lost track of the product
            _fail(f"move {i + 1}: run.step refused a move the product world makes: {error}")
        if got != following:
            _fail(f"move {i + 1}: run.step gives product state {got}, the product world goes to {following}")
        if winning and not risk and over_time is not None and over_time[got]:
            _fail(f"move {i + 1}: a run from the winning region broke a rule over time at {world.state_name(got)}")


def check_roundtrip(spec: Spec) -> None:
    """Printing the parsed spec and parsing it again gives the same spec."""
    from shieldlang.lang.parser import parse
    from shieldlang.lang.printer import format_spec

    again = parse(format_spec(spec.tree), "<fmt>")
    original = parse(spec.source, spec.filename)
    if again != original:
        _fail("printing the spec and parsing it again gives a different spec")


# ------------------------------------------------------------------ verify: the standard properties


@dataclass
class PropertyResult:
    name: str
    description: str
    ok: bool
    examples: int
    message: str | None = None
    counterexample: str | None = None
    skipped: str | None = None


@dataclass
class VerifyReport:
    spec_name: str
    n_states: int
    n_actions: int
    results: list[PropertyResult] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(r.ok for r in self.results)

    def __bool__(self) -> bool:
        """`assert verify(spec)` fails on a failed report (a dataclass is otherwise always true)."""
        return self.ok

    def format(self) -> str:
        lines = [f"verify {self.spec_name}: {self.n_states} states, {self.n_actions} actions"]
        for r in self.results:
            mark = "ok  " if r.ok else "FAIL"
            if r.skipped:
                lines.append(f"  skip {r.name}: {r.skipped}")
                continue
            count = f" ({r.examples} examples)" if r.examples else ""
            lines.append(f"  {mark} {r.name}: {r.description}{count}")
            if not r.ok:
                lines.append(f"       {r.message}")
                if r.counterexample:
                    lines.append(f"       counterexample: {r.counterexample}")
        held = sum(1 for r in self.results if r.ok and not r.skipped)
        failed = sum(1 for r in self.results if not r.ok)
        lines.append(f"{held} properties hold, {failed} fail" if failed else f"all {held} properties hold")
        return "\n".join(lines)


#: Shields of at most this many (state, action) pairs have every pair tried by `verify`.
_EXHAUSTIVE_PAIRS = 5000


def _run_property(
    name: str,
    description: str,
    strategy: st.SearchStrategy[Any],
    body: Callable[..., None],
    examples: int,
    seed: int,
    pairs: tuple[int, int] | None = None,
) -> PropertyResult:
    """Search for a counterexample with `hypothesis.find` (seeded, no example database, so a
    report depends only on its arguments), shrunk to the minimal one; then run the body on it
    again for the failure's message. Any exception of the shield under test is a failure too.

    With `pairs` (states, actions) of a small shield, every (state, proposal) pair is tried
    first, with equal Q-values (so the preferred action wins every tie): a fault in one pair
    of a few hundred is then found for certain, not with the luck of the draw."""

    def fails(args: Any) -> bool:
        try:
            body(*args)
        except Exception:
            return True
        return False

    found: Any = None
    if pairs is not None and pairs[0] * pairs[1] <= _EXHAUSTIVE_PAIRS:
        ties = np.zeros(pairs[1])
        found = next((args for args in ((s, a, ties, seed) for s in range(pairs[0]) for a in range(pairs[1])) if fails(args)), None)
    if found is None:
        try:
            found = find(
                strategy,
                fails,
                settings=settings(max_examples=examples, database=None, deadline=None, phases=[Phase.generate, Phase.shrink]),
                random=Random(seed),
            )
        except NoSuchExample:
            return PropertyResult(name, description, True, examples)
    try:
        body(*found)
        message = "the property failed on this example once, but not when run again (the shield is not deterministic)"
    except PropertyFailure as failure:
        message = str(failure)
    except Exception as error:
        message = f"the shield raised {type(error).__name__}: {error}"
    return PropertyResult(name, description, False, examples, message, _describe_args(found))


def _describe_args(args: Any) -> str:
    parts = []
    for value in args:
        parts.append(repr(value.tolist()) if isinstance(value, np.ndarray) else repr(value))
    return "(" + ", ".join(parts) + ")"


def verify(
    spec: Spec | str | os.PathLike[str],
    *,
    shield: Shield | None = None,
    examples: int = 200,
    seed: int = 0,
) -> VerifyReport:
    """Run the standard properties of docs/design.md on `spec`'s shield (or on `shield`, a shield
    claimed to implement `spec`: then the checks catch tables or a runtime that were tampered
    with). Conditions: preferences and explanations as the shield has them."""
    from shieldlang.lang.loading import load
    from shieldlang.lang.spec import Spec as SpecType
    from shieldlang.runtime.build import compile as compile_shield

    if not isinstance(spec, SpecType):
        spec = load(spec)
    ref = reference(spec)
    if shield is None:
        shield = compile_shield(spec, seed=seed)
    if shield.n_states != ref.tables.n_states or shield.n_actions != ref.tables.n_actions:
        from shieldlang.errors import DataError

        raise DataError(
            f"the shield has {shield.n_states} states and {shield.n_actions} actions, the spec {ref.tables.n_states} and {ref.tables.n_actions}",
            "verify a shield against the spec it was compiled from",
        )
    report = VerifyReport(spec.name, shield.n_states, shield.n_actions)
    under_test: Shield = shield
    probabilistic = any(getattr(rule, "probability", None) is not None for rule in spec.safety_rules)
    inputs = st.tuples(
        _verified_states(ref),
        st.sampled_from(range(shield.n_actions)),
        q_values(shield.n_actions),
        st.integers(0, 2**32 - 1),
    )

    def decide(state: int, proposed: int, q: np.ndarray, rng_seed: int, bound: bool = False) -> Decision:
        """`shield.decide`, or with `bound` the training loop's `shield.decider` form."""
        reseed = getattr(under_test, "reseed", None)
        if reseed is not None:
            reseed(rng_seed)
        if bound:
            return under_test.decider(lambda _: q)(state, proposed)
        return under_test.decide(state, proposed, q)

    def safety(state: int, proposed: int, q: np.ndarray, rng_seed: int) -> None:
        d = decide(state, proposed, q, rng_seed)
        safe = ref.tables.safe
        if safe[state].any() and not safe[state, d.action]:
            _fail(f"executed {under_test.action_names[d.action]} in state {ref.world.state_name(state)}, which is unsafe")

    def winning(state: int, proposed: int, q: np.ndarray, rng_seed: int) -> None:
        d = decide(state, proposed, q, rng_seed)
        check_winning_region(under_test, ref, state, d.action)

    def runtime(state: int, proposed: int, q: np.ndarray, rng_seed: int) -> None:
        check_decision(under_test, state, proposed, q, decide(state, proposed, q, rng_seed), ref)
        if hasattr(under_test, "decider"):  # the per-step form of the training loop, judged the same way
            check_decision(under_test, state, proposed, q, decide(state, proposed, q, rng_seed, bound=True), ref)

    pairs = (shield.n_states, shield.n_actions)
    report.results.append(
        _run_property("safety", "no unsafe action is executed while a safe one exists", inputs, safety, examples, seed, pairs)
    )
    if probabilistic:
        report.results.append(
            PropertyResult("winning", "", True, 0, skipped="a probabilistic shield bounds risk instead of keeping a winning region")
        )
    else:
        report.results.append(
            _run_property(
                "winning", "from a winning state every executed action stays in the winning region", inputs, winning, examples, seed, pairs
            )
        )
    silent = _silent_templates(under_test) if under_test.explanations else []
    naming = (
        "naming both actions"
        if not silent
        else f"naming their actions except the {', '.join(f'`{k}`' for k in silent)} template{'s' if len(silent) > 1 else ''}, which name{'' if len(silent) > 1 else 's'} none or one (not checked)"
    )
    report.results.append(
        _run_property(
            "runtime",
            f"preferred action exactly when safe and Q >= the current choice's; explanations exactly when due, rendered, {naming}",
            inputs,
            runtime,
            examples,
            seed,
            pairs,
        )
    )
    if hasattr(under_test, "why"):
        from shieldlang.runtime.faithful import Unfaithful, check_why

        def explanations(state: int, action: int, q: np.ndarray, rng_seed: int) -> None:
            try:
                check_why(under_test.why(state, action, q), ref.tables, ref.world, spec.safety_rules)
            except Unfaithful as error:
                _fail(str(error))

        report.results.append(
            _run_property(
                "explanations",
                "every why-answer is faithful: verdicts match the tables, witnesses follow possible moves and end in "
                "a violation of the rule they name, forced_in moves after the first",
                inputs,
                explanations,
                examples,
                seed,
                pairs,
            )
        )
    if ref.tables.product is not None and hasattr(under_test, "start") and ref.world.n_states == ref.tables.n_states:
        n_world = ref.tables.product.n_world_states

        def runs(start: int, proposals: list[int], q: np.ndarray, rng_seed: int) -> None:
            reseed = getattr(under_test, "reseed", None)
            if reseed is not None:
                reseed(rng_seed)
            check_run(under_test, ref, start, proposals, q, rng_seed, risk=probabilistic)

        starts = st.integers(0, n_world - 1)
        moves = st.lists(st.sampled_from(range(shield.n_actions)), max_size=40)
        report.results.append(
            _run_property(
                "runs",
                "runs follow the product: run.step lands where the product world goes, executed moves are safe, "
                "runs from the winning region break no rule over time",
                st.tuples(starts, moves, q_values(shield.n_actions), st.integers(0, 2**32 - 1)),
                runs,
                examples,
                seed,
            )
        )
    report.results.append(_goal_property(under_test, ref))
    description = "printing the spec and parsing it again gives the same spec"
    try:
        check_roundtrip(spec)  # type: ignore[arg-type]
        report.results.append(PropertyResult("roundtrip", description, True, 0))
    except PropertyFailure as failure:
        report.results.append(PropertyResult("roundtrip", description, False, 0, str(failure)))
    return report


def _verified_states(ref: CompileResult) -> st.SearchStrategy[int]:
    """Every state about equally often (`sampled_from`: hypothesis's bounded integers favour
    the ends of the range), and the few states where a rarer rule decides (in the reference:
    the preferred action is unsafe, so "blocked" is due; or no action is safe) together about
    a quarter of the time: one such state among hundreds would otherwise be missed."""
    tables = ref.tables
    n_states = int(tables.safe.shape[0])
    preferred = np.asarray(tables.preferred, dtype=np.int64)
    safe = np.asarray(tables.safe, dtype=bool)
    p_unsafe = (preferred >= 0) & ~np.take_along_axis(safe, np.maximum(preferred, 0)[:, None], axis=1)[:, 0]
    rare = np.flatnonzero(p_unsafe | ~safe.any(axis=1)).tolist()
    repeat = max(1, n_states // (3 * len(rare))) if rare else 0
    return st.sampled_from(list(range(n_states)) + rare * repeat)


def _goal_property(shield: Shield, ref: CompileResult) -> PropertyResult:
    """`goal`: kept reachable under the shield; skipped without goal cells, and failed (not
    reported as holding, vacuously) when no goal is reachable safely from the start at all."""
    name, description = "goal", "the goal stays reachable under the shield wherever it was reachable safely"
    world = ref.world
    goals = world.state_labels.get("goal")
    if goals is None or not np.asarray(goals).any():
        return PropertyResult(name, description, True, 0, skipped="the world has no goal cells")
    one_step_ok = (ref.tables.violation == NO_VIOLATION) | (ref.tables.violation == LEAVES_WINNING)
    reachable = _can_reach(world, one_step_ok, np.asarray(goals, dtype=bool))
    starts = np.asarray(world.start, dtype=np.int64)
    if starts.size and not reachable[starts].any():
        where = ", ".join(world.state_name(int(s)) for s in starts[:3])
        return PropertyResult(
            name,
            description,
            False,
            0,
            f"no goal is reachable safely from the start ({where}), even without the shield: "
            "the property would hold only vacuously; check the map and the safety rules",
        )
    try:
        check_goal_reachable(shield, ref)
    except PropertyFailure as failure:
        return PropertyResult(name, description, False, 0, str(failure))
    return PropertyResult(name, description, True, 0)


__all__ = [
    "PropertyFailure",
    "PropertyResult",
    "VerifyReport",
    "check_decision",
    "check_goal_reachable",
    "check_roundtrip",
    "check_run",
    "check_winning_region",
    "decision_inputs",
    "grid_maps",
    "preference_rules",
    "q_tables",
    "q_values",
    "reference",
    "run_inputs",
    "safety_rules",
    "spec_texts",
    "specs",
    "verify",
]
