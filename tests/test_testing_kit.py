"""shieldlang.testing: the strategies produce valid specs, the checks pass on real shields and
catch deliberately broken ones, and `verify` reports counterexamples."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import shieldlang
from shieldlang import cli
from shieldlang.runtime.shield import Decision, Shield
from shieldlang.testing import (
    check_decision,
    check_goal_reachable,
    check_winning_region,
    decision_inputs,
    reference,
    spec_texts,
    specs,
    verify,
)
from tests.conftest import ROOT, run_shieldlang

PAPER = ROOT / "specs" / "paper_clockwise.shield"
GRID_SPECS = [p for p in sorted((ROOT / "specs").glob("*.shield")) if "world grid" in p.read_text()]


@given(spec_texts())
def test_spec_texts_are_valid_specs(text: str) -> None:
    spec = shieldlang.loads(text)
    assert spec.is_grid


@given(specs(), st.data())
@settings(max_examples=60)
def test_every_invariant_on_random_specs(spec: shieldlang.Spec, data: st.DataObject) -> None:
    ref = reference(spec)
    shield = shieldlang.compile(spec, seed=0)
    # Exhaustively: every safe action of every winning state stays in the winning region.
    for state in np.flatnonzero(ref.tables.winning):
        for action in np.flatnonzero(shield.safe[state]):
            check_winning_region(shield, ref, int(state), int(action))
    check_goal_reachable(shield, ref)
    for _ in range(10):
        state, proposed, q = data.draw(decision_inputs(shield))
        check_decision(shield, state, proposed, q, ref=ref)


@pytest.mark.parametrize("path", GRID_SPECS, ids=lambda p: p.name)
def test_verify_passes_on_every_grid_spec(path: Path) -> None:
    report = verify(path, examples=100)
    assert report.ok, report.format()


# ------------------------------------------------------------------ broken shields are caught


def _with_tables(shield: Shield, **arrays: np.ndarray) -> Shield:
    return Shield(dataclasses.replace(shield.tables, **arrays), seed=0)


def _failed(report: shieldlang.testing.VerifyReport) -> set[str]:
    return {r.name for r in report.results if not r.ok}


def test_a_shield_that_allows_a_crash_is_caught() -> None:
    spec = shieldlang.load(PAPER)
    good = shieldlang.compile(spec)
    safe = good.safe.copy()
    # (2, 1) going right would enter the obstacle at (2, 2).
    state = 2 * 6 + 1
    safe[state, 1] = True
    safe[state, [0, 2, 3]] = False
    report = verify(spec, shield=_with_tables(good, safe=safe), examples=300)
    assert "safety" in _failed(report)
    failure = next(r for r in report.results if r.name == "safety")
    assert failure.counterexample is not None and f"({state}," in failure.counterexample
    assert "FAIL safety" in report.format()


class _IgnoresSafety(Shield):
    def decide(self, state: int, proposed: int, q_values=None) -> Decision:  # type: ignore[no-untyped-def, override]
        d = super().decide(state, proposed, q_values)
        return dataclasses.replace(d, action=proposed) if d.kind == "unsafe" else d


class _NeverPrefers(Shield):
    def decide(self, state: int, proposed: int, q_values=None) -> Decision:  # type: ignore[no-untyped-def, override]
        return super().decide(state, proposed, None)


def test_a_runtime_that_ignores_safety_is_caught() -> None:
    spec = shieldlang.load(PAPER)
    broken = _IgnoresSafety(shieldlang.compile(spec).tables, seed=0)
    assert {"safety", "runtime"} <= _failed(verify(spec, shield=broken, examples=300))


def test_a_runtime_that_ignores_preferences_is_caught() -> None:
    spec = shieldlang.load(PAPER)
    broken = _NeverPrefers(shieldlang.compile(spec).tables, seed=0)
    failed = _failed(verify(spec, shield=broken, examples=300))
    assert failed == {"runtime"}


class _ForgetsBlocked(Shield):
    def decide(self, state: int, proposed: int, q_values=None) -> Decision:  # type: ignore[no-untyped-def, override]
        d = super().decide(state, proposed, q_values)
        return dataclasses.replace(d, explanation_kind=None) if d.explanation_kind == "blocked" else d


def test_a_runtime_that_forgets_an_explanation_is_caught() -> None:
    spec = shieldlang.load(PAPER)
    broken = _ForgetsBlocked(shieldlang.compile(spec).tables, seed=0)
    report = verify(spec, shield=broken, examples=300)
    assert _failed(report) == {"runtime"}
    assert "explanation missing" in (next(r for r in report.results if r.name == "runtime").message or "")


class _DeciderIgnoresPreferences(Shield):
    """`decide` is right; only the per-step form the training loop uses is broken."""

    def decider(self, q_values):  # type: ignore[no-untyped-def, override]
        return lambda state, proposed: self.decide(state, proposed, None)


def test_a_broken_training_loop_decider_is_caught() -> None:
    spec = shieldlang.load(PAPER)
    broken = _DeciderIgnoresPreferences(shieldlang.compile(spec).tables, seed=0)
    assert _failed(verify(spec, shield=broken, examples=300)) == {"runtime"}


def test_the_templates_are_validated_when_a_shield_is_built() -> None:
    good = shieldlang.compile(shieldlang.load(PAPER))
    meta = dict(good.meta, templates=dict(good.meta["templates"], preferred="I went {chosen} because }"))
    with pytest.raises(shieldlang.DataError, match="unpaired|no `{` before it"):
        Shield(dataclasses.replace(good.tables, meta=meta))


def test_a_shield_that_cuts_off_the_goal_is_caught() -> None:
    spec = shieldlang.load(PAPER)
    good = shieldlang.compile(spec)
    safe = good.safe.copy()
    safe[0 * 6 + 4, 1] = False  # (0, 4) may no longer step right onto the goal (0, 5)
    safe[1 * 6 + 5, 0] = False  # (1, 5) may no longer step up onto it
    report = verify(spec, shield=_with_tables(good, safe=safe), examples=50)
    assert "goal" in _failed(report)


def test_verify_command_prints_the_counterexample_and_exits_1(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    import shieldlang.runtime.build

    real = shieldlang.runtime.build.compile
    monkeypatch.setattr(shieldlang.runtime.build, "compile", lambda spec, **kw: _IgnoresSafety(real(spec).tables, seed=0))
    assert cli.main(["verify", str(PAPER), "--examples", "200"]) == 1
    out = capsys.readouterr().out
    assert "FAIL safety" in out and "counterexample: (" in out


def test_verify_command_on_a_good_spec() -> None:
    result = run_shieldlang("verify", "specs/paper_north.shield", "--examples", "100")
    assert result.returncode == 0, result.stderr
    assert "all 6 properties hold" in result.stdout


def test_verify_command_on_a_broken_spec_is_a_spec_error() -> None:
    result = run_shieldlang("verify", "tests/errors/unknown_label.shield")
    assert result.returncode == 1 and "unknown label" in result.stderr and "Traceback" not in result.stderr


# ------------------------------------------------------------------ the report says only what was checked


def test_a_report_is_false_when_a_property_fails() -> None:
    spec = shieldlang.load(PAPER)
    assert verify(spec, examples=50)
    failed = verify(spec, shield=_IgnoresSafety(shieldlang.compile(spec).tables, seed=0), examples=200)
    assert not failed and not failed.ok
    with pytest.raises(AssertionError):
        assert verify(spec, shield=_IgnoresSafety(shieldlang.compile(spec).tables, seed=0), examples=200)


SILENT = """world grid 1 by 4 { start (0, 0); goal (0, 3); obstacle (0, 2) }
safety { never enter obstacle }
preferences { prefer going east }
explanations {
  unsafe "I changed my mind."
  preferred "I went {chosen}."
}
"""


def test_templates_that_name_no_action_are_not_reported_as_naming_both() -> None:
    report = verify(shieldlang.loads(SILENT), examples=50)
    runtime = next(r for r in report.results if r.name == "runtime")
    assert "naming both actions" not in runtime.description
    assert "except the `unsafe`, `preferred` templates" in runtime.description and "(not checked)" in runtime.description
    assert "naming both actions" in next(r for r in verify(PAPER, examples=20).results if r.name == "runtime").description


def test_an_unreachable_goal_is_not_reported_as_kept_reachable() -> None:
    walled = shieldlang.loads("world grid 1 by 3 { start (0, 0); goal (0, 2); obstacle (0, 1) }\nsafety { never enter obstacle }\n")
    goal = next(r for r in verify(walled, examples=20).results if r.name == "goal")
    assert not goal.ok and "no goal is reachable safely from the start" in (goal.message or "")
    report = verify(ROOT / "specs" / "cliffwalking.shield", examples=20)  # a gym world without `goal` cells
    goal = next(r for r in report.results if r.name == "goal")
    assert goal.skipped == "the world has no goal cells" and report.ok
    assert "skip goal: the world has no goal cells" in report.format()


def test_grid_maps_shrink_towards_free_cells() -> None:
    from hypothesis import find

    from shieldlang.testing import grid_maps

    minimal = find(grid_maps(min_side=3, max_side=3, labels=()), lambda text: True, settings=settings(database=None))
    rows = [line.split() for line in minimal.split('"""')[1].strip().splitlines()]
    assert [cell for row in rows for cell in row].count("#") == 0, minimal
    assert [cell for row in rows for cell in row].count(".") == 7
    walled = find(grid_maps(min_side=3, max_side=3, labels=()), lambda text: text.count("#") >= 2, settings=settings(database=None))
    assert walled.count("#") == 2  # exactly as many obstacles as the condition needs


def test_verify_asks_hypothesis_for_the_counterexample_not_given() -> None:
    """`verify` runs `hypothesis.find` (no health check silenced, no example database)."""
    import inspect

    import shieldlang.testing as kit

    source = inspect.getsource(kit._run_property)
    assert "find(" in source and "suppress_health_check" not in inspect.getsource(kit)


def test_a_fault_in_one_pair_is_found_whatever_the_seed() -> None:
    """Small shields have every (state, proposal) pair tried before hypothesis draws."""
    spec = shieldlang.load(PAPER)
    good = shieldlang.compile(spec)
    safe = good.safe.copy()
    safe[13, 1] = True  # (2, 1) may go right, into the obstacle at (2, 2), and nothing else
    safe[13, [0, 2, 3]] = False
    broken = _with_tables(good, safe=safe)
    for seed in range(5):
        report = verify(spec, shield=broken, examples=10, seed=seed)
        failure = next(r for r in report.results if r.name == "safety")
        assert not failure.ok and failure.counterexample is not None and failure.counterexample.startswith("(13, ")
