"""The runtime shield: docs/design.md's decision algorithm (the paper's Algorithm 1) over compiled tables.

    safe = table.safe[state]
    action = proposed
    if safe.any() and not safe[proposed]:
        action = random choice among the safe actions       (seeded generator)
    p = table.preferred[state]                              (if preferences are on)
    if p >= 0 and safe[p] and q_values[p] >= q_values[action]:
        action = p
    explanation (if explanations are on):
        action != proposed and proposed was unsafe  -> "unsafe"
        action != proposed otherwise                -> "preferred"
        action == proposed, p >= 0, p != action, p unsafe -> "blocked"

`Shield.decide` is the per-step call: on a state's first visit its decisions are settled
into plain Python lists (a *plan* per proposal, `_plan_row`), and the Decision of each
distinct outcome is built once and reused, so a step costs a few lookups and no allocation.
`Shield.decider` is the same call bound to an agent's Q-values, read only when a step compares
them (what training loops use), and `Shield.step_plans` hands those plans to a loop that
settles them itself without the call (`agents.train`). Explanations are rendered only when
`Decision.explanation` is read. `Shield.decide_batch` is the same algorithm over numpy vectors.

For a spec with history the tables are over product states (world state x monitor state):
`decide` and `decide_batch` take product states, and `Shield.start(world_state)` gives a `Run`
(`shieldlang.runtime.run`) that follows the monitor as the world moves.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from shieldlang.errors import DataError

# The codes of `Decision.kind` and `Decision.explanation_kind` in a `BatchDecision`, kept
# importable from here, where users look for them.
from shieldlang.runtime.batch import EXPLAIN_BLOCKED as EXPLAIN_BLOCKED
from shieldlang.runtime.batch import EXPLAIN_PREFERRED as EXPLAIN_PREFERRED
from shieldlang.runtime.batch import EXPLAIN_UNSAFE as EXPLAIN_UNSAFE
from shieldlang.runtime.batch import EXPLANATION_KINDS as EXPLANATION_KINDS
from shieldlang.runtime.batch import KEPT as KEPT
from shieldlang.runtime.batch import KINDS as KINDS
from shieldlang.runtime.batch import NO_EXPLANATION as NO_EXPLANATION
from shieldlang.runtime.batch import NO_SAFE_ACTION as NO_SAFE_ACTION
from shieldlang.runtime.batch import PREFERRED as PREFERRED
from shieldlang.runtime.batch import UNSAFE as UNSAFE
from shieldlang.runtime.batch import BatchTables, Outputs, build_batch_tables, decide_rows
from shieldlang.runtime.explain import Explainer
from shieldlang.tables.compiled import CompiledTables, Meta

if TYPE_CHECKING:
    from shieldlang.runtime.run import ProductLists, Run
    from shieldlang.runtime.why import Why, WhyExplainer
    from shieldlang.tables.product_map import ProductMap


_RANDOM_BUFFER = 1024

_KEEP: Any = object()


@dataclass(frozen=True, slots=True, eq=False)
class Decision:
    """What the shield did with one proposal.

    Immutable, and compared by identity: a shield builds each distinct outcome once and hands
    the same object out again (so `d1 is d2` for two equal decisions of one shield, and a
    decision hashes fast as a dict key).

    action            the action to execute
    proposed          the agent's proposal
    kind              "kept" | "unsafe" | "preferred" | "no_safe_action" (docs/design.md)
    rule              the rule responsible: for "unsafe" and "no_safe_action" the safety rule
                      the proposal breaks (index into meta["safety_rules"]; -2 when it only
                      leaves the winning region), for "preferred" the preference rule that
                      chose the action (index into meta["preference_rules"]); -1 for "kept"
    preferred         the state's preferred action; -1 when there is none or preferences are off
    state             the state decided in
    explanation_kind  "unsafe" | "preferred" | "blocked" | None: the explanation due; None when
                      none is due or explanations are off

    `explanation` and `consequence` are rendered from the tables when read, not before.
    """

    action: int
    proposed: int
    kind: str
    rule: int
    preferred: int
    state: int
    explanation_kind: str | None
    _shield: Shield = field(repr=False, compare=False)

    @property
    def overridden(self) -> bool:
        """The shield executes something other than the proposal."""
        return self.action != self.proposed

    @property
    def explanation(self) -> str | None:
        """The rendered contrastive explanation, or None when none is due."""
        kind = self.explanation_kind
        if kind is None:
            return None
        return self._shield.explainer.render(kind, self.state, self.action, self.proposed, self.preferred)

    @property
    def consequence(self) -> str | None:
        """The consequence phrase the explanation uses: of the proposal ("unsafe") or of the
        blocked preferred action ("blocked"); None for other explanations."""
        if self.explanation_kind == "unsafe":
            return self._shield.explainer.consequence(self.state, self.proposed)
        if self.explanation_kind == "blocked":
            return self._shield.explainer.consequence(self.state, self.preferred)
        return None

    @property
    def consequence_rule(self) -> int | None:
        """The safety rule behind `consequence` (-2: leaves the winning region), or None."""
        if self.explanation_kind == "unsafe":
            return self._shield.explainer.consequence_rule(self.state, self.proposed)
        if self.explanation_kind == "blocked":
            return self._shield.explainer.consequence_rule(self.state, self.preferred)
        return None

    @property
    def rule_text(self) -> str | None:
        """The canonical text of `rule`, from the tables' meta; None for "kept"."""
        return self._shield.rule_text(self.kind, self.rule)

    def __copy__(self) -> Decision:
        return self

    def __deepcopy__(self, memo: dict[int, Any]) -> Decision:
        # Immutable and shared by design: a copy is the decision itself (libraries copy every
        # step's `info`, e.g. stable-baselines3's vector envs, which would copy the whole shield).
        return self

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        # Across a process boundary (a subprocess vector env's `info`), a decision travels as
        # its `to_dict()` record: the shield it came from stays where it is.
        return (dict, (self.to_dict(),))

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able record for logs, explanation text included; for a shield with history
        also the world state and monitor state of `state` (a product state); on a grid with
        moving agents the robot's `cell` and each agent's (`agents`: name -> [row, col])."""
        names = self._shield.explainer
        record = {
            "state": self.state,
            "proposed": names.action_name(self.proposed),
            "action": names.action_name(self.action),
            "kind": self.kind,
            "rule": self.rule,
            "rule_text": self.rule_text,
            "preferred": names.action_name(self.preferred) if self.preferred >= 0 else None,
            "explanation_kind": self.explanation_kind,
            "consequence": self.consequence,
            "explanation": self.explanation,
        }
        product = self._shield.product
        world_state = self.state
        if product is not None:
            world_state = int(product.world_state[self.state])
            record["world_state"] = world_state
            record["monitor_state"] = int(product.monitor_state[self.state])
        agents = self._shield.tables.agents
        if agents is not None:  # a grid with moving agents: the robot's cell and theirs
            cols = agents.shape[1]
            record["cell"] = list(divmod(agents.cell(world_state), cols))
            record["agents"] = {name: list(divmod(agents.agent_cell(name, world_state), cols)) for name in agents.names}
        return record


@dataclass(frozen=True, eq=False)
class BatchDecision:
    """`decide_batch`'s result: one entry per row, codes as in `KINDS` / `EXPLANATION_KINDS`.

    action       [N]  actions to execute (int8 while A < 128: small dtypes keep it fast)
    proposed     [N]  the proposals, as given
    state        [N]  the states, as given
    kind         int8  [N]  0 kept, 1 unsafe, 2 preferred, 3 no_safe_action
    rule         int16 [N]  as `Decision.rule`
    preferred    [N]  as `Decision.preferred` (the action dtype)
    explanation  int8  [N]  0 none, 1 unsafe, 2 preferred, 3 blocked
    with_q       Q-values were given (the preference part ran)
    """

    action: np.ndarray
    proposed: np.ndarray
    state: np.ndarray
    kind: np.ndarray
    rule: np.ndarray
    preferred: np.ndarray
    explanation: np.ndarray
    shield: Shield = field(repr=False)
    with_q: bool = False

    def __len__(self) -> int:
        return int(self.action.shape[0])

    def __getitem__(self, index: int) -> Decision:
        """Row `index` as a `Decision` (with its lazily rendered explanation)."""
        i = int(index)
        return self.shield._decision(int(self.state[i]), int(self.proposed[i]), int(self.action[i]), self.with_q)

    def explanations(self) -> list[str | None]:
        """Every row's rendered explanation (None where none is due)."""
        return [self[i].explanation if self.explanation[i] else None for i in range(len(self))]


class Shield:
    """Compiled tables plus the decision algorithm; built by `shieldlang.compile` or `Shield.load`.

    `preferences=False` ignores the preferred-action table, `explanations=False` never marks an
    explanation due; the four conditions of the paper are these two switches
    (`shieldlang.runtime.conditions`). `seed` seeds the numpy generator behind random safe replacements.
    """

    def __init__(
        self,
        tables: CompiledTables,
        *,
        preferences: bool = True,
        explanations: bool = True,
        seed: int | None = None,
    ) -> None:
        _check_tables(tables)
        self._tables = tables
        self._preferences = _switch(preferences, "preferences")
        self._explanations = _switch(explanations, "explanations")
        self._seed = seed
        self.explainer = Explainer(tables)
        n_states, n_actions = tables.safe.shape
        self._n_states = int(n_states)
        self._n_actions = int(n_actions)
        self._q_shape = (self._n_actions,)
        safe = np.asarray(tables.safe, dtype=bool)
        preferred = np.asarray(tables.preferred, dtype=np.int64)
        if not self._preferences:
            preferred = np.full(self._n_states, -1, dtype=np.int64)
        self._safe_np = safe
        self._preferred_np = preferred
        self._violation_np = np.asarray(tables.violation, dtype=np.int16)
        self._preference_rule_np = np.asarray(tables.preference_rule, dtype=np.int16)
        # The per-call path reads only Python objects (no numpy scalars): per state, built on
        # first visit, one *plan* per proposal (`_plan_row`), and the Decisions made so far,
        # by outcome (state, proposal, action, Q-values given).
        self._safe_actions: list[tuple[int, ...]] = _safe_action_tuples(safe)
        self._preferred_list: list[int] = preferred.tolist()
        self._plans: list[list[Any] | None] = [None] * self._n_states
        self._plans_without_q: list[list[Any] | None] = [None] * self._n_states
        self._quiet: dict[int, frozenset[int]] = {}  # `quiet_proposals`, per state planned with Q-values
        self._quiet_sets: dict[frozenset[int], frozenset[int]] = {}
        self._steps: dict[int, tuple[Any, ...]] = {}  # `step_plans`, per state planned with Q-values
        self._decisions: dict[int, Decision] = {}
        self._why: WhyExplainer | None = None
        self._lists: ProductLists | None = None
        # For decide_batch: per-pair records (see `_build_batch_tables`).
        act: type[np.signedinteger[Any]] = np.int8 if n_actions < 2**7 else (np.int16 if n_actions < 2**15 else np.int32)
        self._batch_action_type = act
        self._batch: BatchTables | None = None  # built by the first decide_batch
        self._batch_outputs = Outputs()  # its result buffers, reused when released
        self.reseed(seed)

    def _batch_tables(self) -> BatchTables:
        """What `decide_batch` gathers from, built on its first call (seconds for a
        million-state product, which a shield used step by step never needs)."""
        batch = self._batch
        if batch is None:
            batch = self._batch = build_batch_tables(
                self._safe_np,
                self._preferred_np,
                self._violation_np,
                self._preference_rule_np,
                self._explanations,
                self._batch_action_type,
            )
        return batch

    # ------------------------------------------------------------------ tables

    @property
    def tables(self) -> CompiledTables:
        return self._tables

    @property
    def meta(self) -> Meta:
        """The tables' typed meta (also readable as a mapping: `shield.meta["actions"]`)."""
        return self._tables.meta

    @property
    def safe(self) -> np.ndarray:
        return _readonly(self._tables.safe)

    @property
    def winning(self) -> np.ndarray:
        return _readonly(self._tables.winning)

    @property
    def preferred(self) -> np.ndarray:
        """The raw preferred-action table (independent of `preferences`; -1 none)."""
        return _readonly(self._tables.preferred)

    @property
    def terminal(self) -> np.ndarray:
        return _readonly(self._tables.terminal)

    @property
    def forced_in(self) -> np.ndarray | None:
        """int32 [S]: -1 winning, 0 bad, k: a violation can be forced within k moves, -2 only
        risked (a probabilistic rule); None for tables written before witnesses existed."""
        forced = self._tables.forced_in
        return None if forced is None else _readonly(forced)

    def why(self, state: int, action: int, q_values: Sequence[float] | np.ndarray | None = None) -> Why:
        """Why (or why not) `action` in `state`, executed or not: a frozen `Why` with the
        verdict, the rule, a sentence and, for an unsafe pair, the witness path
        (docs/explanations.md). With `q_values`, a safe action the preference did not take
        says how the Q-values compare."""
        s = self._state_index(state)
        a = self._index(action, "action")
        if not 0 <= a < self._n_actions:
            raise DataError(f"action {a} is out of range: this shield has {self._n_actions} actions (0..{self._n_actions - 1})")
        q = None if q_values is None else self._checked_q(q_values)
        answers = self._why
        if answers is None:
            from shieldlang.runtime.why import WhyExplainer

            answers = self._why = WhyExplainer(self._tables, self.explainer, self._preferred_np)
        return answers.why(s, a, q)

    @property
    def n_states(self) -> int:
        """The tables' states: product states for a shield with history, else world states."""
        return self._n_states

    @property
    def product(self) -> ProductMap | None:
        """The product map of a shield with history (tables/product_map.py), else None."""
        return self._tables.product

    @property
    def n_world_states(self) -> int:
        """The world's own states (`n_states` for a shield without history)."""
        product = self._tables.product
        return self._n_states if product is None else product.n_world_states

    def start(self, world_state: int) -> Run:
        """A run from `world_state`: `run.state` is its product state, `run.decide(proposed,
        q_values)` decides there, `run.step(action, next_world_state)` follows the move
        (docs/runtime.md, "Runs"). Without history `run.state` is the world state itself."""
        from shieldlang.runtime.run import Run

        return Run(self, world_state)

    def world_state(self, state: int) -> int:
        """The world state of table state `state` (itself for a shield without history)."""
        s = self._state_index(state)
        product = self._tables.product
        return s if product is None else int(product.world_state[s])

    def monitor_state(self, state: int) -> int:
        """The monitor state of table state `state` (0 for a shield without history)."""
        s = self._state_index(state)
        product = self._tables.product
        return 0 if product is None else int(product.monitor_state[s])

    def _product_lists(self) -> ProductLists | None:
        """The product map as plain lists, built on the first run and shared by all."""
        product = self._tables.product
        if product is None:
            return None
        lists = self._lists
        if lists is None:
            from shieldlang.runtime.run import ProductLists

            lists = self._lists = ProductLists(product)
        return lists

    @property
    def n_actions(self) -> int:
        return self._n_actions

    @property
    def preferences(self) -> bool:
        return self._preferences

    @property
    def explanations(self) -> bool:
        return self._explanations

    @property
    def seed(self) -> int | None:
        return self._seed

    @property
    def action_names(self) -> tuple[str, ...]:
        return self.explainer.action_names

    def safe_actions(self, state: int) -> tuple[int, ...]:
        """The safe actions of `state`, in index order (possibly none)."""
        return self._safe_actions[self._state_index(state)]

    def action_mask(self, state: int) -> np.ndarray:
        """int8 mask of the safe actions of `state`; all ones where no action is safe, because
        the shield then executes the proposal anyway, and an all-zero mask makes
        `Discrete.sample(mask=...)` silently return the first action."""
        s = self._state_index(state)
        if not self._safe_actions[s]:
            return np.ones(self._n_actions, dtype=np.int8)
        return self._safe_np[s].astype(np.int8)

    def rule_text(self, kind: str, rule: int) -> str | None:
        """Canonical text of a rule index as `Decision.rule` reports it."""
        if kind in ("unsafe", "no_safe_action"):
            if rule == -2:
                return "leaves the winning region"
            texts = self.meta.safety_rules
            return str(texts[rule]) if 0 <= rule < len(texts) else (f"safety rule {rule}" if rule >= 0 else None)
        if kind == "preferred":
            texts = self.meta.preference_rules
            return str(texts[rule]) if 0 <= rule < len(texts) else (f"preference rule {rule}" if rule >= 0 else None)
        return None

    # ------------------------------------------------------------------ options

    def reseed(self, seed: int | None) -> None:
        """Restart the generator behind random safe replacements."""
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
            raise DataError(f"seed must be a whole number >= 0, or None, got {seed!r}", hint="e.g. seed=0")
        self._seed = seed
        self._rng = np.random.default_rng(seed)
        self._random: list[float] = []  # uniform draws, buffered; decide pops from the end

    def with_options(
        self,
        *,
        preferences: bool | None = None,
        explanations: bool | None = None,
        seed: int | None = _KEEP,
    ) -> Shield:
        """A new shield on the same tables with some switches changed (None keeps them)."""
        return Shield(
            self._tables,
            preferences=self._preferences if preferences is None else preferences,
            explanations=self._explanations if explanations is None else explanations,
            seed=self._seed if seed is _KEEP else seed,
        )

    def save(self, path: str | os.PathLike[str], *, key: bytes | str | None = None) -> None:
        """Write the tables as a `.npz` artifact (docs/compiling.md, "The artifact"); with
        `key`, signed with it (HMAC-SHA256), so `Shield.load(path, key=key)` can tell the file
        was not edited by anyone without the key."""
        from shieldlang.tables.artifact import save_tables

        save_tables(self._tables, path, key=key)

    @classmethod
    def load(
        cls,
        path: str | os.PathLike[str],
        spec: Any = None,
        *,
        key: bytes | str | None = None,
        preferences: bool = True,
        explanations: bool = True,
        seed: int | None = None,
    ) -> Shield:
        """Read an artifact (docs/compiling.md, "The artifact").

        With `spec` (a Spec or a WorldModel): refuse one compiled for another world; a Spec
        is also compiled again and the artifact refused unless it holds exactly those tables
        (stale, or edited after compiling). With a key (`key`, else the environment variable
        `SHIELDLANG_KEY`): refuse an artifact not signed with it.
        """
        from shieldlang.lang.spec import Spec
        from shieldlang.synthesis.compiler import compile_tables
        from shieldlang.tables.artifact import compare_tables, load_tables

        tables = load_tables(path, spec, key=key)
        if isinstance(spec, Spec):
            compare_tables(tables, compile_tables(spec).tables, os.fspath(path), spec.filename)
        return cls(tables, preferences=preferences, explanations=explanations, seed=seed)

    def __repr__(self) -> str:
        name = self.meta.name or "?"
        product = self._tables.product
        history = "" if product is None else f" ({product.n_world_states} world x {product.n_monitor_states} monitor states)"
        return (
            f"Shield(name={name!r}, states={self._n_states}{history}, actions={self._n_actions}, "
            f"preferences={self._preferences}, explanations={self._explanations})"
        )

    # ------------------------------------------------------------------ deciding

    def decide(self, state: int, proposed: int, q_values: Sequence[float] | np.ndarray | None = None) -> Decision:
        """Decide one step. `q_values` are the agent's Q-values of `state` (length n_actions);
        with None only the safety part runs (no preferred swap, no "blocked" explanation).

        States and actions are integers (Python or numpy; not bools, floats or fractions);
        Q-values a real vector (a numpy array of ints or floats, or a list of numbers). A NaN
        among the two values a step compares is refused, not compared: any comparison with
        NaN is False, which would silently decide the step."""
        if state.__class__ is not int or proposed.__class__ is not int:
            state, proposed = self._indices(state, proposed)
        try:
            if state < 0 or proposed < 0:
                raise IndexError
            if q_values is None:
                row = self._plans_without_q[state] or self._plan_row(state, False)
            else:
                row = self._plans[state] or self._plan_row(state, True)
            plan = row[proposed]
        except (IndexError, TypeError):
            raise self._input_error(state, proposed) from None
        if q_values is not None and (
            q_values.__class__ is not np.ndarray or q_values.dtype is not _FLOAT64 or q_values.shape != self._q_shape  # type: ignore[union-attr]
        ):  # the fast check covers the usual float64 rows; `_checked_q` every other input
            q_values = self._checked_q(q_values)
        if plan.__class__ is list:  # an unsafe proposal: first a random safe action
            plan = plan[int(self.draw() * len(plan))]
        if plan.__class__ is Decision:
            return plan
        preferred, current, swapped, kept = plan  # only rows built with Q-values compare
        better, worse = q_values[preferred], q_values[current]  # type: ignore[index]
        if better >= worse:
            return swapped
        if better < worse:
            return kept
        raise self._nan_error(state, preferred, current)

    def decider(
        self, q_values: Callable[[int], Sequence[float] | np.ndarray], *, float_lists: bool = False
    ) -> Callable[[int, int], Decision]:
        """`decide` bound to an agent's Q-values: `decide(state, proposed)` is
        `shield.decide(state, proposed, q_values(state))`, the same decision from the same
        generator, except that `q_values(state)` is called only in the steps whose outcome
        depends on it (the preferred action is safe and differs from the choice so far).
        The per-step form for training loops (`agents.train` uses it). A subclass that
        overrides `decide` gets its own `decide` here, Q-values read every step.

        `q_values` must be a function of the state (checked here, once: a Q-table passed by
        mistake is refused now, not at the first step that compares). `float_lists=True` says
        it returns a plain list (or tuple) of one float per action (the tabular agents' `row`):
        read as is, without the check and the numpy scalars an array costs (any other value is
        still checked)."""
        if not callable(q_values):
            raise DataError(
                f"decider needs a function q_values(state) -> Q-values, got {_described(q_values)}",
                hint="pass agent.q_values, or for a table: shield.decider(lambda state: q_table[state])",
            )
        if type(self).decide is not Shield.decide:
            overridden = self.decide
            return lambda state, proposed: overridden(state, proposed, q_values(state))
        plans = self._plans
        plan_row = self._plan_row
        draw = self.draw
        indices = self._indices
        input_error = self._input_error
        checked_q = self._checked_q
        nan_error = self._nan_error
        q_shape = self._q_shape
        float64 = _FLOAT64
        ndarray = np.ndarray
        n_actions = self.n_actions
        plain = (list, tuple) if float_lists else ()

        def decide(state: int, proposed: int) -> Decision:
            if state.__class__ is not int or proposed.__class__ is not int:
                state, proposed = indices(state, proposed)
            try:
                if state < 0 or proposed < 0:
                    raise IndexError
                plan = (plans[state] or plan_row(state, True))[proposed]
            except (IndexError, TypeError):
                raise input_error(state, proposed) from None
            if plan.__class__ is Decision:
                return plan
            if plan.__class__ is list:
                plan = plan[int(draw() * len(plan))]
                if plan.__class__ is Decision:
                    return plan
            preferred, current, swapped, kept = plan
            q = q_values(state)
            if q.__class__ in plain and len(q) == n_actions:  # type: ignore[arg-type]
                pass
            elif q.__class__ is not ndarray or q.dtype is not float64 or q.shape != q_shape:  # type: ignore[union-attr]
                q = checked_q(q)
            better, worse = q[preferred], q[current]
            if better >= worse:
                return swapped
            if better < worse:
                return kept
            raise nan_error(state, preferred, current)

        return decide

    def quiet_proposals(self) -> dict[int, frozenset[int]]:
        """Per state decided so far with Q-values, the proposals `decide` keeps with no
        explanation due whatever the Q-values and the generator: for such a pair `decide`
        returns its one cached "kept" Decision and draws nothing, so a loop that records only
        overrides and explanations may execute the proposal without the call (`agents.train`
        does, in most of its steps: the None entries of `step_plans`). Live: filled in as states are first decided; a state not
        in it is one to ask `decide` about. Read it, do not change it. A subclass that
        overrides `decide` gets an empty dict, never filled."""
        if type(self).decide is not Shield.decide:
            return {}
        return self._quiet

    def step_plans(self) -> dict[int, tuple[Any, ...]]:
        """`decide`'s plans (`_plan_row`) for a loop that settles them itself, so that most of
        its steps need no call: per state decided so far with Q-values, a tuple indexed by the
        proposal (a Python int), each entry one of

            None                            keep the proposal, nothing to record
            Decision                        this decision (an override, or an explanation due)
            (p, current, swapped, kept)     `swapped` if q[p] >= q[current], else `kept` (each
                                            None or a Decision, as above); neither (a NaN):
                                            `decide(state, current)` refuses it
            [entry, ...]                    an unsafe proposal: `entry[int(draw() * len)]`,
                                            one per safe action, with `draw` this shield's
                                            (the draw `decide` would make, in its place)
            anything else                   ask `decide` (entries A to 2A - 1, which
                                            proposals -A to -1 read too: out of range)

        The None entries are `quiet_proposals`. Settling these is `decide` (the same decisions,
        the same cached Decision objects, the same draws) without its call, which costs more
        than the rest of the shield's share of a training step (`agents.train` settles them).
        Live, like `quiet_proposals`; read it, do not change it. A subclass that overrides
        `decide` gets an empty dict, never filled."""
        if type(self).decide is not Shield.decide:
            return {}
        return self._steps

    def draw(self) -> float:
        """The next uniform draw in [0, 1) of the generator behind random safe replacements:
        `decide` replaces an unsafe proposal by `safe[int(draw() * len(safe))]`; a loop that
        settles `step_plans` itself draws here in its place (`reseed` restarts the sequence).
        Buffered: numpy per draw is slow."""
        draws = self._random
        if not draws:
            draws = self._random = self._rng.random(_RANDOM_BUFFER).tolist()
        return draws.pop()

    def _plan_row(self, state: int, with_q: bool) -> list[Any]:
        """What `decide` does in `state`, per proposal, with everything but the Q-value
        comparison and the random draw already settled. A plan is one of

            Decision                         the outcome, whatever the Q-values
            (p, current, swapped, kept)      swapped if q[p] >= q[current] else kept
            [plan, ...]                      the proposal is unsafe: one plan per safe action,
                                             in index order, picked at random

        Built on a state's first visit, so a shield of a million states costs nothing until
        the robot gets there, and the per-call work is a few list reads."""
        choices = self._safe_actions[state]
        p = self._preferred_list[state] if with_q else -1
        p_safe = p >= 0 and p in choices

        def settled(proposed: int, action: int) -> Any:
            if p_safe and p != action:
                return (p, action, self._decision(state, proposed, p, with_q), self._decision(state, proposed, action, with_q))
            return self._decision(state, proposed, action, with_q)

        row: list[Any] = []
        for proposed in range(self._n_actions):
            if proposed in choices or not choices:
                row.append(settled(proposed, proposed))
            else:
                row.append([settled(proposed, action) for action in choices])
        (self._plans if with_q else self._plans_without_q)[state] = row
        if with_q:
            steps = tuple(_step_plan(plan) for plan in row)
            quiet = frozenset(proposed for proposed, plan in enumerate(steps) if plan is None)
            self._quiet[state] = self._quiet_sets.setdefault(quiet, quiet)  # one object per distinct set
            self._steps[state] = steps + (_ASK_DECIDE,) * len(steps)  # read by proposals from -A to 2A - 1
        return row

    def _decision(self, state: int, proposed: int, action: int, with_q: bool) -> Decision:
        """The (cached) Decision of one outcome, as `decide` would return it."""
        n = self._n_actions
        outcome = ((state * n + proposed) * n + action) * 2 + int(with_q)
        decision = self._decisions.get(outcome)
        if decision is None:
            decision = self._decisions[outcome] = self._outcome_of(state, proposed, action, with_q)
        return decision

    def _outcome_of(self, state: int, proposed: int, action: int, with_q: bool) -> Decision:
        """The Decision for an executed `action`, with docs/design.md's kind, rule and explanation."""
        safe = self._safe_np[state]
        p = int(self._preferred_np[state]) if with_q else -1
        if not safe.any():
            kind, rule = "no_safe_action", int(self._violation_np[state, proposed])
        elif not safe[proposed]:
            kind, rule = "unsafe", int(self._violation_np[state, proposed])
        elif action != proposed:
            kind, rule = "preferred", int(self._preference_rule_np[state])
        else:
            kind, rule = "kept", -1
        explanation: str | None = None
        if self._explanations:
            if action != proposed:
                explanation = "unsafe" if not safe[proposed] else "preferred"
            elif p >= 0 and p != action and not safe[p]:
                explanation = "blocked"
        return Decision(action, proposed, kind, rule, p, state, explanation, self)

    def decide_batch(
        self,
        states: Sequence[int] | np.ndarray,
        proposed: Sequence[int] | np.ndarray,
        q_values: np.ndarray | None = None,
        *,
        threads: int | None = None,
    ) -> BatchDecision:
        """`decide` for N rows at once: states [N], proposed [N], q_values [N, A] (or None).

        The random replacements come from the same generator as `decide`'s, drawn per batch,
        so a batch does not reproduce the exact draws of N single calls. A batch of more
        than `shieldlang.runtime.batch.BLOCK_ROWS` rows is split across `threads` threads
        (default: every core this process may use; 1 keeps to the calling thread); the
        result is the same for any number.
        """
        if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
            raise DataError(
                f"threads must be a positive integer, got {_described(threads)}", hint="e.g. threads=1 (the calling thread only)"
            )
        s = _as_array(states, "states")
        a = _as_array(proposed, "proposals")
        if s.ndim != 1 or a.shape != s.shape:
            raise DataError(f"decide_batch needs states and proposals as vectors of one length, got shapes {s.shape} and {a.shape}")
        if s.size == 0:  # no rows: `[]` arrives as float64; nothing to read, whatever the dtype
            s = a = np.zeros(0, dtype=np.int64)
        _check_index_vector(s, self._n_states, "state")
        _check_index_vector(a, self._n_actions, "proposed action")
        n = s.shape[0]
        n_actions = self._n_actions
        q: np.ndarray | None = None
        if q_values is not None:
            q = _as_array(q_values, "q_values")
            if q.shape != (n, n_actions):
                raise DataError(f"decide_batch needs q_values of shape ({n}, {n_actions}) (one row per state), got {q.shape}")
            if q.dtype.kind not in _REAL_KINDS:
                raise DataError(
                    f"decide_batch needs real q_values, got {_dtype_words(q.dtype)}",
                    hint="pass one float per action and row, e.g. np.asarray(q, dtype=float)",
                )
        tables = self._batch_tables()
        raw, nan = decide_rows(tables, self._rng, s, a, q, threads, self._batch_outputs)
        if nan is not None:
            error = self._nan_error(nan.state, *nan.actions)
            more = f" ({nan.count} rows like it)" if nan.count > 1 else ""
            raise DataError(f"row {nan.row}: {error.message}{more}", hint=error.hint)
        record = raw.view(tables.record)
        return BatchDecision(
            record["action"],
            a,
            s,
            record["kind"],
            record["rule"],
            record["preferred"],
            record["explanation"],
            self,
            q is not None,
        )

    # ------------------------------------------------------------------ errors

    def _state_index(self, state: Any) -> int:
        """`state` as a list index, refused unless it is an integer state of this shield."""
        if state.__class__ is not int:
            state, _ = self._indices(state, 0)
        if 0 <= state < self._n_states:
            return int(state)
        raise self._input_error(state, 0)

    def _indices(self, state: Any, proposed: Any) -> tuple[int, int]:
        """The slow path of `decide`'s inputs: numpy integers become ints; bools (which Python
        would read as 0 and 1), floats, fractions and anything else are refused."""
        return self._index(state, "state"), self._index(proposed, "proposed action")

    @staticmethod
    def _index(value: Any, what: str) -> int:
        if value.__class__ is int:
            return int(value)
        if isinstance(value, (np.integer, int)) and not isinstance(value, (bool, np.bool_)):
            return int(value)
        raise DataError(
            f"the {what} must be an integer, got {_described(value)}",
            hint="states and actions are integers (an int or a numpy integer); True and 1.0 are not",
        )

    def _input_error(self, state: Any, proposed: Any) -> DataError:
        for value, what, n in ((state, "state", self._n_states), (proposed, "proposed action", self._n_actions)):
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
                return DataError(f"the {what} must be an integer, got {_described(value)}")
            if not 0 <= value < n:
                return DataError(f"{what} {value} is out of range: this shield has {n} {what.split()[-1]}s (0..{n - 1})")
        return DataError(f"cannot decide for state {state!r} and proposed action {proposed!r}")

    def _checked_q(self, q_values: Any) -> np.ndarray:
        """The slow path of the Q-values: anything but a real numpy vector of the right length
        is converted (a list, a tuple, an array-like) and checked, or refused."""
        if isinstance(q_values, (str, bytes)) or (
            q_values.__class__ is not np.ndarray and not hasattr(q_values, "__len__") and not hasattr(q_values, "__array__")
        ):
            raise self._q_error(q_values)
        try:
            array = np.asarray(q_values)
        except (ValueError, TypeError, OverflowError, UnicodeError):  # ragged, or what numpy cannot read
            raise self._q_error(q_values) from None
        if array.ndim != 1 or array.shape[0] != self._n_actions:
            raise self._q_error(q_values)
        if array.dtype.kind not in _REAL_KINDS:
            raise DataError(
                f"q_values must be real numbers, got {_dtype_words(array.dtype)}",
                hint="pass one float per action, e.g. np.asarray(q, dtype=float)",
            )
        return array

    def _nan_error(self, state: int, preferred: int, current: int) -> DataError:
        names = self.explainer
        return DataError(
            f"the Q-values of state {state} compare {names.action_name(preferred)} with {names.action_name(current)}, "
            "and one of them is NaN",
            hint="a NaN Q-value usually means the learning diverged (a too large learning rate or reward)",
        )

    def _q_error(self, q_values: Any) -> DataError:
        shape = getattr(q_values, "shape", None)
        if shape is not None:
            got = f"shape {shape}"
        else:
            try:
                got = f"length {len(q_values)}"
            except TypeError:
                got = _described(q_values)
        return DataError(
            f"q_values must hold one number per action ({self._n_actions}), got {got}",
            hint="pass the Q-values of the current state only, e.g. q_table[state]",
        )


#: numpy dtype kinds read as Q-values: signed and unsigned integers, floats (not bools,
#: complex numbers, strings or objects).
_REAL_KINDS = "iuf"
_FLOAT64 = np.dtype(np.float64)


def _as_array(values: Any, what: str) -> np.ndarray:
    """`np.asarray`, with what numpy cannot read (ragged lists, huge ints, undecodable bytes)
    as a DataError."""
    try:
        return np.asarray(values)
    except (ValueError, TypeError, OverflowError, UnicodeError) as error:
        raise DataError(f"decide_batch cannot read the {what} as an array: {error}", hint="pass numpy arrays (or lists of ints)") from None


def _switch(value: Any, name: str) -> bool:
    """A switch is True or False (a numpy bool too): `preferences="no"` or an array must not
    be read as its truth value."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise DataError(f"{name} must be True or False, got {_described(value)}", hint=f"e.g. {name}=False")


def _described(value: Any) -> str:
    """A value as an error message shows it: short repr and type."""
    if isinstance(value, np.ndarray):
        return f"an array of shape {value.shape} ({value.dtype})"
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{text} ({type(value).__name__})"


def _dtype_words(dtype: np.dtype[Any]) -> str:
    words = {"b": "booleans", "c": "complex numbers", "U": "strings", "S": "bytes", "O": "Python objects"}
    return f"{words.get(dtype.kind, 'values')} ({dtype})"


def _safe_action_tuples(safe: np.ndarray) -> list[tuple[int, ...]]:
    """Per state, its safe actions as a tuple: one tuple per distinct row of `safe` (a few
    dozen at most in practice), shared by every state with that row, so a shield of a million
    (product) states builds the list without a Python loop per state."""
    n_states, n_actions = safe.shape
    if n_actions <= 62:
        codes = safe.astype(np.int64) @ (np.int64(1) << np.arange(n_actions, dtype=np.int64))
        distinct, inverse = np.unique(codes, return_inverse=True)
        rows = [tuple(a for a in range(n_actions) if int(code) >> a & 1) for code in distinct.tolist()]
    else:
        distinct_rows, inverse = np.unique(safe, axis=0, return_inverse=True)
        rows = [tuple(np.flatnonzero(row).tolist()) for row in distinct_rows]
    shared = np.empty(len(rows), dtype=object)
    shared[:] = rows
    return shared[np.asarray(inverse).reshape(-1)].tolist()  # type: ignore[no-any-return]


#: A `Shield.step_plans` entry for a proposal out of range (`decide` refuses it).
_ASK_DECIDE: Any = object()


def _step_plan(plan: Any) -> Any:
    """`decide`'s plan for one proposal (`Shield._plan_row`) as `Shield.step_plans` gives it:
    the same, with every Decision kept with no explanation due, which a loop executes without
    recording it, replaced by None."""
    if plan.__class__ is Decision:
        return None if plan.kind == "kept" and plan.explanation_kind is None else plan
    if plan.__class__ is tuple:
        preferred, current, swapped, kept = plan
        return (preferred, current, _step_plan(swapped), _step_plan(kept))
    return [_step_plan(entry) for entry in plan]


def _readonly(array: np.ndarray) -> np.ndarray:
    view = np.asarray(array).view()
    view.flags.writeable = False
    return view


def _check_index_vector(values: np.ndarray, n: int, what: str) -> None:
    if values.size == 0:
        return
    if not np.issubdtype(values.dtype, np.integer):
        raise DataError(f"every {what} must be an integer, got an array of {values.dtype}")
    # One pass: read as unsigned, a negative index is larger than any valid one.
    unsigned = values.view(values.dtype.str.replace("i", "u")) if values.dtype.kind == "i" else values
    if int(unsigned.max()) < n:
        return
    low, high = int(values.min()), int(values.max())
    if low < 0 or high >= n:
        bad = low if low < 0 else high
        raise DataError(f"{what} {bad} is out of range (0..{n - 1})")


def _check_tables(tables: CompiledTables) -> None:
    """Refuse tables whose arrays disagree, before any decision reads them."""
    if not isinstance(tables, CompiledTables):
        raise DataError(f"a Shield is built from CompiledTables, got {type(tables).__name__}")
    safe = np.asarray(tables.safe)
    if safe.ndim != 2 or safe.shape[0] < 1 or safe.shape[1] < 1 or safe.dtype != np.bool_:
        raise DataError(f"tables.safe must be a bool array [S, A] with S, A >= 1, got {safe.dtype} {safe.shape}")
    n_states, n_actions = safe.shape
    expected = {
        "winning": (n_states,),
        "preferred": (n_states,),
        "preference_rule": (n_states,),
        "violation": (n_states, n_actions),
        "violation_state": (n_states, n_actions),
        "terminal": (n_states,),
    }
    for name, shape in expected.items():
        array = np.asarray(getattr(tables, name))
        if array.shape != shape:
            raise DataError(f"tables.{name} must have shape {shape} to match safe {safe.shape}, got {array.shape}")
        if name in ("winning", "terminal"):
            if array.dtype != np.bool_:
                raise DataError(f"tables.{name} must be bool, got {array.dtype}")
        elif not np.issubdtype(array.dtype, np.integer):
            raise DataError(f"tables.{name} must be an integer array, got {array.dtype}")
    preferred = np.asarray(tables.preferred)
    if preferred.size and (preferred.min() < -1 or preferred.max() >= n_actions):
        raise DataError(f"tables.preferred holds an action outside -1..{n_actions - 1}")
    violation = np.asarray(tables.violation)
    if violation.size and violation.min() < -2:
        raise DataError("tables.violation holds a value below -2")
    where = np.asarray(tables.violation_state)
    if where.size and (where.min() < -1 or where.max() >= n_states):
        raise DataError(f"tables.violation_state holds a state outside -1..{n_states - 1}")
    if not isinstance(tables.meta, Meta):
        raise DataError(f"tables.meta must be a Meta, got {type(tables.meta).__name__}")
    if tables.product is not None:
        from shieldlang.tables.artifact import check_product

        check_product(tables.product, n_states, n_actions, len(tables.meta.safety_rules))
