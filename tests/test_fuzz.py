"""Whatever the text, the front end either returns a Spec or raises SpecError: nothing else."""

from __future__ import annotations

from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.lark import from_lark
from lark import Lark

from shieldlang.errors import SpecError
from shieldlang.lang.loading import loads
from shieldlang.lang.parser import grammar_text

ROOT = Path(__file__).resolve().parent.parent
SEEDS = [p.read_text() for p in sorted((ROOT / "specs").glob("*.shield"))]


def _parses_or_spec_error(text: str) -> None:
    try:
        loads(text, "<fuzz>")
    except SpecError as error:
        assert error.line >= 1 and error.column >= 1
        assert str(error).startswith("<fuzz>:")


@st.composite
def mutated_specs(draw: st.DrawFn) -> str:
    text = draw(st.sampled_from(SEEDS))
    for _ in range(draw(st.integers(1, 4))):
        position = draw(st.integers(0, len(text)))
        action = draw(st.sampled_from(["delete", "insert", "duplicate", "swap"]))
        if action == "delete":
            end = min(len(text), position + draw(st.integers(1, 12)))
            text = text[:position] + text[end:]
        elif action == "insert":
            piece = draw(
                st.sampled_from(
                    [
                        '"',
                        '"""',
                        "{",
                        "}",
                        "(",
                        ")",
                        "\n",
                        ";",
                        "#",
                        "..",
                        "-",
                        "1.5",
                        "never",
                        "prefer",
                        "\x00",
                        "é",
                        "\t",
                        "world grid {",
                        "=",
                        ",",
                    ]
                )
            )
            text = text[:position] + piece + text[position:]
        elif action == "duplicate":
            end = min(len(text), position + draw(st.integers(1, 40)))
            text = text[:end] + text[position:end] + text[end:]
        else:
            lines = text.split("\n")
            i, j = draw(st.integers(0, len(lines) - 1)), draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
            text = "\n".join(lines)
    return text


@given(mutated_specs())
@settings(suppress_health_check=[HealthCheck.too_slow])
def test_mutated_specs_parse_or_raise_spec_error(text: str) -> None:
    _parses_or_spec_error(text)


_FUZZ_GRAMMAR = Lark(grammar_text(), parser="lalr", lexer="basic", start="start")


@given(from_lark(_FUZZ_GRAMMAR, start="start"))
@settings(suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much, HealthCheck.data_too_large])
def test_grammar_generated_text_parses_or_raises_spec_error(text: str) -> None:
    _parses_or_spec_error(text)


@given(st.text(max_size=200))
def test_arbitrary_text(text: str) -> None:
    _parses_or_spec_error(text)
