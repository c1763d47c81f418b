"""The Storm cross-check (`shieldlang verify SPEC --storm`, docs/storm.md).

The shield's world is exported to DRN (`interop.export`), parsed by Storm, and checked with
Storm's own engine and sound settings (interval iteration, absolute precision 1e-9). Storm's
answers are then compared with shieldlang's tables state by state and pair by pair:

- the winning region: Storm's `Pmin=? [F "bad"] = 0` states (under `lookahead 1`: the states
  outside `bad`, and `Pmin=? [X "bad"] = 0`: where some action is safe);
- the safe actions of every non-terminal state, derived from Storm's parsed model alone (its
  transition matrix, its labels and its winning region): in a winning state the actions all of
  whose successors are winning, elsewhere those with no successor labelled `bad`;
- for each probabilistic rule, on the product with the qualitative shield, Storm's `Pmin` against
  shieldlang's (within `VALUE_TOLERANCE`) and the states within the rule's bound.

Every difference is reported with the cell. stormpy is optional (`pip install 'shieldlang[storm]'`).
"""

from __future__ import annotations

import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shieldlang.errors import DataError
from shieldlang.interop.export import (
    ExportedModel,
    Property,
    drn_bytes,
    export_model,
    probabilistic_rules,
    product_variables,
    qualitative_rules,
    qualitative_safety,
)
from shieldlang.lang.syntax import SafetyRule
from shieldlang.worlds.model import WorldModel

INSTALL_HINT = "install it with `pip install 'shieldlang[storm]'` (stormpy 2.0 or newer)"

#: Storm's sound methods stop within this absolute error.
PRECISION = 1e-9

#: How far Storm's and shieldlang's Pmin may be apart: both methods are sound, Storm's within
#: PRECISION (1e-9) of the true value and shieldlang's interval iteration within 1e-10 of it
#: (synthesis/probabilistic.py), so they differ by at most 1.1e-9; the rest is rounding.
VALUE_TOLERANCE = 2e-9

#: Differences listed before "... and N more".
SHOWN = 20


def stormpy_available() -> bool:
    try:
        import stormpy  # noqa: F401
    except ImportError:
        return False
    return True


def missing_stormpy() -> DataError:
    """The error of a Storm feature used without stormpy."""
    return DataError("the Storm cross-check needs stormpy, which is not installed", hint=INSTALL_HINT, where="--storm")


@dataclass(frozen=True)
class Difference:
    """One place where the two engines disagree."""

    check: str
    state: int
    where: str
    shieldlang: str
    storm: str
    action: str | None = None

    def format(self) -> str:
        place = f"{self.where}, action {self.action}" if self.action is not None else self.where
        return f"{self.check} at {place}: shieldlang says {self.shieldlang}, Storm says {self.storm}"


@dataclass
class StormReport:
    """What was compared, and where the engines differ."""

    name: str
    n_states: int = 0
    n_choices: int = 0
    checks: list[str] = field(default_factory=list)
    differences: list[Difference] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.differences

    def __bool__(self) -> bool:
        return self.ok

    def format(self) -> str:
        verdict = "agrees" if self.ok else f"DIFFERS in {len(self.differences)} place(s)"
        lines = [f"storm: `{self.name}`: Storm {verdict} ({self.n_states} states, {self.n_choices} choices in the DRN export)"]
        lines += [f"  {check}" for check in self.checks]
        for difference in self.differences[:SHOWN]:
            lines.append(f"  DIFFERENCE {difference.format()}")
        if len(self.differences) > SHOWN:
            lines.append(f"  ... and {len(self.differences) - SHOWN} more")
        return "\n".join(lines)


# ---------------------------------------------------------------- Storm's side


class _StormModel:
    """A DRN file parsed by Storm, with what the comparison reads from it as arrays."""

    def __init__(self, stormpy: Any, exported: ExportedModel, directory: Path, stem: str) -> None:
        from stormpy import io

        path = directory / f"{stem}.drn"
        path.write_bytes(drn_bytes(exported))
        options = io.DirectEncodingParserOptions()
        options.build_choice_labeling = True
        self.stormpy = stormpy
        self.model = stormpy.build_model_from_drn(str(path), options=options)
        self.exported = exported
        n = int(self.model.nr_states)
        if n != exported.n_states:
            raise AssertionError(f"Storm read {n} states from the export, which has {exported.n_states}")
        starts = np.asarray(self.model.nondeterministic_choice_indices, dtype=np.int64)
        self.group_start = starts[:-1]
        self.group_size = np.diff(starts)
        matrix = self.model.transition_matrix
        rows: list[int] = []
        columns: list[int] = []
        values: list[float] = []
        for row in range(int(matrix.nr_rows)):
            for entry in matrix.get_row(row):
                rows.append(row)
                columns.append(int(entry.column))
                values.append(float(entry.value))
        self.entry_row = np.asarray(rows, dtype=np.int64)
        self.entry_column = np.asarray(columns, dtype=np.int64)
        self.entry_value = np.asarray(values, dtype=np.float64)
        self.n_choices = int(matrix.nr_rows)
        labeling = self.model.labeling
        self.labels = {name: self._states(labeling.get_states(name)) for name in labeling.get_labels()}
        self.choice_actions = [next(iter(self.model.choice_labeling.get_labels_of_choice(c)), None) for c in range(self.n_choices)]

    def _states(self, bits: Any) -> np.ndarray:
        out = np.zeros(int(self.model.nr_states), dtype=bool)
        out[np.fromiter(iter(bits), dtype=np.int64)] = True
        return out

    def label(self, name: str) -> np.ndarray:
        return self.labels.get(name, np.zeros(int(self.model.nr_states), dtype=bool))

    def values(self, formula: str) -> np.ndarray:
        """float [N]: Storm's value of a quantitative formula in every state (sound method)."""
        result = self._check(formula)
        return np.asarray(result.get_value_vector(), dtype=np.float64).reshape(-1)

    def truth(self, formula: str) -> np.ndarray:
        """bool [N]: where a qualitative formula holds."""
        result = self._check(formula)
        return self._states(result.get_truth_values_vector())

    def _check(self, formula: str) -> Any:
        stormpy = self.stormpy
        from stormpy import environments

        prop = stormpy.parse_properties(formula)[0]
        env = environments.sound()
        minmax = env.solver().min_max()
        minmax.method = environments.MinMaxMethod.INTERVAL_ITERATION
        minmax.precision = stormpy.Rational(f"1/{round(1 / PRECISION)}")
        minmax.relative_termination_criterion = False
        return stormpy.model_checking(self.model, prop.get_raw_formula(), environment=env, only_initial_states=False)

    def world_choices(self, n_world: int, n_actions: int) -> np.ndarray:
        """int [S, A]: Storm's choice index of each world pair (checked against its action
        label), -1 for an action the state does not offer (a PRISM world's)."""
        offered = np.asarray(self.exported.available[:n_world], dtype=bool)
        if not (self.group_size[:n_world] == offered.sum(axis=1)).all():
            raise AssertionError("Storm's model does not offer the actions the export wrote")
        rank = np.cumsum(offered, axis=1) - 1
        return np.where(offered, self.group_start[:n_world, None] + rank, -1)

    def choice_all(self, members: np.ndarray) -> np.ndarray:
        """bool [choices]: every successor of the choice is in `members`."""
        out = np.ones(self.n_choices, dtype=bool)
        out[self.entry_row[~members[self.entry_column] & (self.entry_value > 0)]] = False
        return out

    def choice_any(self, members: np.ndarray) -> np.ndarray:
        """bool [choices]: some successor of the choice is in `members`."""
        out = np.zeros(self.n_choices, dtype=bool)
        out[self.entry_row[members[self.entry_column] & (self.entry_value > 0)]] = True
        return out

    def risk(self, pmin: np.ndarray) -> np.ndarray:
        """float [choices]: sum of P(s') pmin(s') per choice."""
        return np.bincount(self.entry_row, weights=self.entry_value * pmin[self.entry_column], minlength=self.n_choices)


def _import_stormpy() -> Any:
    try:
        import stormpy
    except ImportError as error:
        raise missing_stormpy() from error
    return stormpy


# ---------------------------------------------------------------- the comparison


def cross_check_spec(spec: Any, tables: Any = None) -> StormReport:
    """Cross-check a checked spec's compiled tables with Storm (or `tables`, e.g. an artifact's
    `CompiledTables`; Pmin, which no artifact stores, is always the compiler's)."""
    from shieldlang.synthesis.compiler import compile_tables

    result = compile_tables(spec)
    assert result.safety is not None
    checked = result.tables if tables is None else tables
    if np.shape(checked.safe) != np.shape(result.tables.safe):
        raise DataError(
            f"the tables have {np.shape(checked.safe)} state-action pairs, the spec's world {np.shape(result.tables.safe)}",
            hint="check an artifact against the spec it was compiled from",
            where="--storm",
        )
    product = getattr(result, "product", None)
    return cross_check(
        result.world,
        spec.safety_rules,
        spec.lookahead,
        safe=checked.safe,
        winning=checked.winning,
        pmin=result.safety.pmin,
        name=spec.name,
        history=None if product is None else product.rules,
        variables=None if product is None else product_variables(product),
    )


def cross_check(
    world: WorldModel,
    rules: Sequence[SafetyRule],
    lookahead: int | None,
    *,
    safe: np.ndarray,
    winning: np.ndarray,
    pmin: Mapping[int, np.ndarray],
    name: str = "shield",
    history: Any = None,
    variables: Mapping[str, np.ndarray] | None = None,
) -> StormReport:
    """Compare shieldlang's `safe`, `winning` and per-rule `pmin` with Storm's, state by state.

    Without probabilistic rules `safe` and `winning` are the tables themselves; with them, the
    qualitative part is checked against shieldlang's qualitative shield (the rules without a
    probability) and each rule's `Pmin` against Storm's on the product.
    """
    stormpy = _import_stormpy()
    report = StormReport(name=name)
    prob_rules = probabilistic_rules(rules)
    qual_rules = qualitative_rules(rules)
    qualitative = qualitative_safety(world, rules, lookahead, history)
    if prob_rules:
        safe, winning = qualitative.safe, qualitative.winning
    plain = export_model(world, qual_rules, lookahead, name=name, qualitative=qualitative, variables=variables)
    with tempfile.TemporaryDirectory(prefix="shieldlang-storm-") as tmp:
        directory = Path(tmp)
        storm = _StormModel(stormpy, plain, directory, "world")
        report.n_states, report.n_choices = storm.exported.n_states, storm.n_choices
        _check_actions(report, storm, world)
        _check_qualitative(report, storm, world, lookahead, np.asarray(safe, dtype=bool), np.asarray(winning, dtype=bool))
        if prob_rules:
            product = export_model(world, rules, lookahead, name=name, history=history, variables=variables)
            storm_product = _StormModel(stormpy, product, directory, "product")
            for prop in product.properties:
                if prop.rule is not None and prop.name.startswith("pmin_"):
                    _check_pmin(report, storm_product, world, prop, np.asarray(pmin[prop.rule], dtype=np.float64))
    return report


def _check_actions(report: StormReport, storm: _StormModel, world: WorldModel) -> None:
    choices = storm.world_choices(world.n_states, world.n_actions)
    wrong = [
        (s, a)
        for s in range(world.n_states)
        for a in range(world.n_actions)
        if choices[s, a] >= 0 and storm.choice_actions[choices[s, a]] != str(world.action_names[a])
    ]
    for s, a in wrong[: SHOWN + 1]:
        got = storm.choice_actions[choices[s, a]]
        report.differences.append(Difference("action order", s, world.state_name(s), str(world.action_names[a]), str(got), action=str(a)))


def _check_qualitative(
    report: StormReport, storm: _StormModel, world: WorldModel, lookahead: int | None, safe: np.ndarray, winning: np.ndarray
) -> None:
    n_world = world.n_states
    bad = storm.label("bad")
    terminal = storm.label("terminal")[:n_world]
    formula = storm.exported.properties[0].formula
    if lookahead == 1:
        storm_winning = ~bad
    else:
        storm_winning = storm.values(formula) == 0.0
    _compare_states(report, world, "winning region", winning, storm_winning[:n_world], "winning", "not winning")
    choices = storm.world_choices(n_world, world.n_actions)
    if lookahead == 1:
        storm_safe_choice = ~storm.choice_any(bad)
        some_safe = storm.values(formula)[:n_world] == 0.0
        _compare_states(
            report,
            world,
            "some action safe",
            safe.any(axis=1) | terminal,
            some_safe | terminal,
            "a safe action",
            "no safe action",
            count=False,
        )
    else:
        stays = storm.choice_all(storm_winning)
        one_step = ~storm.choice_any(bad)
        in_winning = np.repeat(storm_winning[:n_world], world.n_actions)
        storm_safe_choice = np.zeros(storm.n_choices, dtype=bool)
        flat = choices.reshape(-1)
        valid = flat >= 0
        storm_safe_choice[flat[valid]] = np.where(in_winning[valid], stays[flat[valid]], one_step[flat[valid]])
    # An action the state does not offer is no choice of Storm's: never safe, in either engine.
    storm_safe = np.where(choices >= 0, storm_safe_choice[np.maximum(choices, 0)], False)
    moving = ~terminal
    differ = (storm_safe != safe) & moving[:, None]
    for s, a in zip(*np.nonzero(differ)):
        report.differences.append(
            Difference(
                "safe action",
                int(s),
                world.state_name(int(s)),
                "safe" if safe[s, a] else "unsafe",
                "safe" if storm_safe[s, a] else "unsafe",
                action=str(world.action_names[a]),
            )
        )
    pairs = int(np.count_nonzero(moving)) * world.n_actions
    if not differ.any():
        report.checks.append(
            f"safe actions: agree on all {pairs} pairs of non-terminal states ({int(np.count_nonzero(safe & moving[:, None]))} safe)"
        )
    else:
        report.checks.append(f"safe actions: differ on {int(np.count_nonzero(differ))} of {pairs} pairs")


def _compare_states(
    report: StormReport, world: WorldModel, check: str, ours: np.ndarray, theirs: np.ndarray, yes: str, no: str, count: bool = True
) -> None:
    differ = ours != theirs
    for s in np.flatnonzero(differ):
        report.differences.append(Difference(check, int(s), world.state_name(int(s)), yes if ours[s] else no, yes if theirs[s] else no))
    if not differ.any():
        extra = f" ({int(np.count_nonzero(ours))} {yes})" if count else ""
        report.checks.append(f"{check}: agrees on all {ours.size} states{extra}")
    else:
        report.checks.append(f"{check}: differs on {int(np.count_nonzero(differ))} of {ours.size} states")


def _check_pmin(report: StormReport, storm: _StormModel, world: WorldModel, prop: Property, ours: np.ndarray) -> None:
    n_world = world.n_states
    theirs = storm.values(prop.formula)[:n_world]
    gap = np.abs(theirs - ours)
    rule = f"Pmin of rule {prop.rule + 1 if prop.rule is not None else '?'}"
    for s in np.flatnonzero(gap > VALUE_TOLERANCE):
        report.differences.append(Difference(rule, int(s), world.state_name(int(s)), f"{ours[s]:.9g}", f"{theirs[s]:.9g}"))
    threshold = float(prop.threshold if prop.threshold is not None else 0.0)
    within = storm.truth(prop.formula.replace("Pmin=?", f"Pmin<={threshold!r}", 1))[:n_world]
    # Values this close to the bound are the engines' rounding, not a disagreement.
    decided = np.abs(ours - threshold) > VALUE_TOLERANCE
    ours_within = ours <= threshold
    differ = (ours_within != within) & decided
    for s in np.flatnonzero(differ):
        report.differences.append(
            Difference(
                f"{rule} <= {threshold:g}",
                int(s),
                world.state_name(int(s)),
                str(bool(ours_within[s])).lower(),
                str(bool(within[s])).lower(),
            )
        )
    worst = float(gap.max()) if gap.size else 0.0
    if not (gap > VALUE_TOLERANCE).any() and not differ.any():
        report.checks.append(
            f"{rule}: agrees on all {n_world} states (largest difference {worst:.1e}); within {threshold:g} on {int(np.count_nonzero(within))}"
            + (f", {int(np.count_nonzero(~decided))} at the bound not compared" if (~decided).any() else "")
        )
    else:
        report.checks.append(f"{rule}: differs on {int(np.count_nonzero((gap > VALUE_TOLERANCE) | differ))} of {n_world} states")
