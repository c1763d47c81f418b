"""Printing a parsed spec and parsing it again gives the same spec (docs/design.md, testing)."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given

from shieldlang.lang import syntax as ast
from shieldlang.lang.loading import load, loads
from shieldlang.lang.parser import parse
from shieldlang.lang.printer import format_spec
from tests.strategies import spec_files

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


def _fmt(text: str) -> str:
    from shieldlang.lang.parser import comments

    return format_spec(parse(text), comments(text))


def test_fmt_keeps_every_comment_where_it_was_written() -> None:
    text = (
        "# the header comment\n"
        'shield "x"   # after the name\n'
        "world grid {  # the world\n"
        "  # above the map\n"
        '  map """\n'
        "    S . G\n"
        '  """  # after the map\n'
        "  reward step -1 # a trailing one\n"
        "  # before the closing brace\n"
        "}\n"
        "safety {\n"
        "  never go up in free; never leave grid  # two statements, one comment\n"
        "}\n"
        "# the last words\n"
    )
    out = _fmt(text)
    assert out == (
        "# the header comment\n"
        'shield "x"  # after the name\n'
        "\n"
        "world grid {  # the world\n"
        "  # above the map\n"
        '  map """\n'
        "    S . G\n"
        '  """  # after the map\n'
        "  reward step -1  # a trailing one\n"
        "  # before the closing brace\n"
        "}\n"
        "\n"
        "safety {\n"
        "  never go north in free\n"
        "  never leave grid  # two statements, one comment\n"
        "}\n"
        "# the last words\n"
    )
    assert _fmt(out) == out, "fmt is not idempotent with comments"
    assert parse(out) == parse(text)


@pytest.mark.parametrize("path", SPECS, ids=lambda p: p.name)
def test_every_shipped_spec_is_in_canonical_layout_with_its_comments(path: Path) -> None:
    text = path.read_text()
    assert _fmt(text) == text


def test_fmt_prints_compass_words_everywhere() -> None:
    out = _fmt(
        "world grid 2 by 2 { start (0, 0); goal (1, 1) }\nsafety {\n  never go up in free\n}\npreferences {\n  prefer heading left\n}\n"
    )
    assert "never go north in free" in out and "prefer going west" in out


def test_fmt_output_always_parses_back() -> None:
    tree = parse('world grid {\n  legend "é" = human\n  map """\n  S é G\n  """\n}\n')
    out = format_spec(tree)
    assert 'legend "é" = human' in out and parse(out) == tree


def test_fmt_write_never_deletes_a_comment(tmp_path: Path, shieldlang_cli) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "mine.shield"
    path.write_text('world grid {\n  map """\n  S . G\n  """   # the map\n}\n# end\n')
    result = shieldlang_cli("fmt", "--write", str(path))
    assert result.returncode == 0, result.stderr
    assert "# the map" in path.read_text() and "# end" in path.read_text()
    assert shieldlang_cli("fmt", "--check", str(path)).returncode == 0


def test_fmt_check_passes_on_the_shipped_specs(shieldlang_cli) -> None:  # type: ignore[no-untyped-def]
    result = shieldlang_cli("fmt", "--check", *(str(p) for p in SPECS))
    assert result.returncode == 0, result.stderr


def test_the_fmt_example_of_the_language_reference_is_what_fmt_prints() -> None:
    import re

    blocks = re.findall(r"```shield\n(.*?)```", (ROOT / "docs" / "language.md").read_text(), re.S)
    source = next(b for b in blocks if b.startswith("world grid 3 by 4 { start"))
    shown = next(b for b in blocks if b.startswith("world grid 3 by 4 {\n"))
    assert _fmt(source) == shown
