"""The grammar itself: conflict-free, every terminal named for humans, the map one token."""

from __future__ import annotations

from shieldlang.lang.parser import TERMINAL_NAMES, keyword_terminals, lark_parser, parse


def test_grammar_builds_in_strict_mode() -> None:
    # strict=True raises on any shift/reduce conflict or colliding terminals.
    assert lark_parser(strict=True) is not None


def test_every_terminal_has_a_human_name() -> None:
    terminals = {t.name for t in lark_parser().terminals}
    unnamed = sorted(t for t in terminals if t not in TERMINAL_NAMES and t not in keyword_terminals())
    assert not unnamed, f"give these terminals a human name in parser.TERMINAL_NAMES: {unnamed}"
    assert "$END" in TERMINAL_NAMES


def test_no_anonymous_terminals() -> None:
    names = {t.name for t in lark_parser().terminals}
    assert not [n for n in names if n.startswith("__ANON")]


def test_large_map_is_one_token() -> None:
    rows = ["S" + " ." * 999] + [". " * 999 + "." for _ in range(998)] + [". " * 999 + "G"]
    text = 'world grid {\n  map """\n' + "\n".join(rows) + '\n  """\n}\n'
    tokens = list(lark_parser().lex(text))
    assert len(tokens) < 20
    tree = parse(text)
    layout = tree.world.items[0]  # type: ignore[union-attr]
    assert len(layout.rows) == 1000 and all(len(r.cells) == 1000 for r in layout.rows)  # type: ignore[union-attr]


def test_keywords_are_read_from_the_grammar() -> None:
    words = keyword_terminals()
    assert words["NEVER"] == "never" and words["ANTI_CLOCKWISE"] == "anti-clockwise"


def test_a_map_lexes_in_memory_linear_in_its_size() -> None:
    # `(.|\n)*?` kept a backtracking frame per map byte: about 150 bytes per byte.
    import tracemalloc

    rows = ["S" + " ." * 499] + [". " * 499 + "." for _ in range(998)] + [". " * 499 + "G"]
    text = 'world grid {\n  map """\n' + "\n".join(rows) + '\n  """\n}\n'
    tracemalloc.start()
    try:
        parse(text)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 20 * len(text), f"{peak / len(text):.0f} bytes per map byte"


def test_keyword_terminals_come_from_lark() -> None:
    names = {t.name for t in lark_parser().terminals}
    assert set(keyword_terminals()) <= names
    assert "NAME" not in keyword_terminals() and "LBRACE" not in keyword_terminals()
