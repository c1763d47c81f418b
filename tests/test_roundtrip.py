"""Printing a parsed spec and parsing it again gives the same spec (docs/design.md, testing)."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given

from shieldlang.lang import syntax as ast
from shieldlang.lang.loading import load, loads
from shieldlang.lang.parser import parse
from shieldlang.lang.printer import format_spec
from tests.syntax_strategies import spec_files

ROOT = Path(__file__).resolve().parent.parent
SPECS = sorted((ROOT / "specs").glob("*.shield")) + [ROOT / "shieldlang" / "scenarios" / "paper.shield"]


@given(spec_files)
def test_any_syntax_tree_round_trips_through_fmt(tree: ast.SpecFile) -> None:
    text = format_spec(tree)
    assert parse(text, "<fmt>") == tree, text


@pytest.mark.parametrize("path", SPECS, ids=lambda p: p.name)
def test_every_example_spec_round_trips(path: Path) -> None:
    text = path.read_text()
    tree = parse(text, str(path))
    canonical = format_spec(tree)
    assert parse(canonical) == tree
    assert format_spec(parse(canonical)) == canonical, "fmt is not idempotent"
    # The checked spec of the canonical text means the same as the original.
    original, again = load(path), loads(canonical, str(path))
    assert original.tree == again.tree
    assert original.templates == again.templates


def test_spans_do_not_affect_equality() -> None:
    a = parse('world grid {\n  map """\n  S . G\n  """\n}\n')
    b = parse('\n\n# moved\nworld grid {\n map """ S . G """\n}')
    assert a == b
    assert a.world.items[0].span != b.world.items[0].span  # type: ignore[union-attr]
