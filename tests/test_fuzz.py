"""The spec language under fuzzing: whatever the text or the bytes, the front end returns a Spec or
raises the project's own error (SpecError, DataError), nothing else, in bounded memory.

Four categories, each its own test: text generated from the grammar itself
(`hypothesis.extra.lark.from_lark`), text mutations of the shipped specs, byte mutations of the
shipped specs read back from a file, and arbitrary text. Every input that parses must also
survive `fmt`: the canonical text parses back to the same tree and keeps every comment.

Short in `make test` (the dev profile); long with `make fuzz` (`HYPOTHESIS_PROFILE=fuzz`,
`FUZZ_EXAMPLES` inputs per category). With `-s` each category prints what happened to its
inputs (loaded, SpecError, DataError, the commonest codes), and `FUZZ_REPORT=FILE` appends the
same lines to FILE: docs/robustness.md records the figures.
"""

from __future__ import annotations

import os
import sys
import tempfile
import tracemalloc
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.lark import from_lark
from lark import Lark

from shieldlang.errors import DataError, SpecError
from shieldlang.lang.loading import load, loads
from shieldlang.lang.parser import comments, grammar_text, keyword_terminals, parse
from shieldlang.lang.printer import format_spec
from tests.strategies import mutated_bytes, mutated_specs

pytestmark = pytest.mark.fuzz

ROOT = Path(__file__).resolve().parent.parent
#: Keep the fuzzed worlds small: a mutation that makes a 10,000 x 10,000 grid must be refused.
MAX_STATES = 40_000
#: What loading one input may allocate at its peak, besides a few bytes per input byte (traced
#: around the load only: hypothesis's own memory grows with the number of inputs).
MEMORY_BUDGET = 64 * 1024 * 1024

OUTCOMES: dict[str, Counter[str]] = {}
#: The first code of each refused input, per category (what the fuzzer mostly runs into).
CODES: dict[str, Counter[str]] = {}


@pytest.fixture(scope="module", autouse=True)
def _report() -> Iterator[None]:
    yield
    for category, counts in sorted(OUTCOMES.items()):
        shown = ", ".join(f"{outcome} {n:,}" for outcome, n in sorted(counts.items()))
        common = ", ".join(f"{code} {n:,}" for code, n in CODES.get(category, Counter()).most_common(6))
        line = f"fuzz {category}: {sum(counts.values()):,} inputs: {shown} (codes: {common})"
        print("\n" + line, file=sys.stderr)
        if os.environ.get("FUZZ_REPORT"):  # under xdist the printout is lost: also append it to a file
            with open(os.environ["FUZZ_REPORT"], "a", encoding="utf-8") as report:
                report.write(line + "\n")


def _outcome(category: str, text: str | None = None, path: Path | None = None) -> None:
    """Load the input; only the project's own errors may come out, and fmt must round-trip."""
    counts = OUTCOMES.setdefault(category, Counter())
    size = len(text) if text is not None else path.stat().st_size if path is not None else 0
    tracemalloc.start()
    try:
        if path is not None:
            load(path, max_states=MAX_STATES)
        else:
            assert text is not None
            loads(text, "<fuzz>", max_states=MAX_STATES)
        counts["loaded"] += 1
    except SpecError as error:
        counts["SpecError"] += 1
        CODES.setdefault(category, Counter())[error.code] += 1
        assert error.line >= 1 and error.column >= 1
        assert all(d.code != "unclassified" for d in error.diagnostics), error
        report = str(error)
        assert "\x1b" not in report and len(report) < 200_000
    except DataError as error:
        counts["DataError"] += 1
        CODES.setdefault(category, Counter())[error.code] += 1
        assert error.code != "unclassified", error
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert peak < MEMORY_BUDGET + 50 * size, f"loading took {peak:,} bytes at its peak"
    if text is not None:
        _fmt_round_trips(text)


def _fmt_round_trips(text: str) -> None:
    try:
        tree = parse(text.removeprefix("\ufeff"), "<fuzz>")
        kept = comments(text.removeprefix("\ufeff"))
    except SpecError:
        return
    canonical = format_spec(tree, kept)
    assert parse(canonical) == tree, canonical
    # Every comment kept (in another order when fmt moves a block, its comments move with it).
    assert sorted(c.text for c in comments(canonical)) == sorted(c.text for c in kept)


_SETTINGS = settings(suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much, HealthCheck.data_too_large])


@given(mutated_specs())
@_SETTINGS
def test_mutated_specs_load_or_raise_our_errors(text: str) -> None:
    _outcome("text mutations", text)


#: The language's grammar with one more start rule that always has a world, so generated files
#: get past "no world" to the checker.
_FUZZ_GRAMMAR = Lark(grammar_text() + "\nfuzz_start: _NL? world (_NL top)* _NL?\n", parser="lalr", lexer="basic", start="fuzz_start")


def _spaced_terminals() -> dict[str, st.SearchStrategy[str]]:
    """A strategy per terminal that ends in a space, so generated tokens lex back as themselves
    (from_lark joins terminals without the ignored whitespace: `world` `grid` would read as one
    name) and the text reaches the checker, not only the parser."""
    keywords = keyword_terminals()
    explicit: dict[str, st.SearchStrategy[str]] = {name: st.just(word + " ") for name, word in keywords.items()}
    for terminal in _FUZZ_GRAMMAR.terminals:
        if terminal.name not in keywords and terminal.name in _PUNCTUATION:
            explicit[terminal.name] = st.just(_PUNCTUATION[terminal.name] + " ")
    words = set(keywords.values())
    explicit["NAME"] = st.from_regex(r"[a-z_][a-z0-9_]{0,6}", fullmatch=True).filter(lambda n: n not in words).map(lambda n: n + " ")
    explicit["_NL"] = st.sampled_from(["\n", ";", "\n# a comment\n", "\n\n"])
    # Ignored terminals may stand between any two tokens: a comment there would swallow the
    # rest of its line, so it comes only inside end-of-line tokens (above).
    explicit["COMMENT"] = st.just(" ")
    explicit["WS_INLINE"] = st.sampled_from([" ", "\t", "  "])
    explicit["INT"] = st.integers(0, 12).map(lambda n: f"{n} ")
    explicit["SIGNED_NUMBER"] = st.sampled_from(["-1", "0.5", "-0.25", "1e-3", "+2", "1e309", "-1.5e2"]).map(lambda n: n + " ")
    text = st.text(st.characters(blacklist_characters='"\\\n\r', blacklist_categories=["Cs"]), max_size=12)
    known = ["FrozenLake-v1", "CliffWalking-v1", "H", "G", "{chosen}", "4x4", str(ROOT / "examples" / "robot.prism"), "pit", "x = 2"]
    explicit["ESCAPED_STRING"] = st.one_of(text, st.sampled_from(known)).map(lambda t: f'"{t}" ')
    row = st.text(st.sampled_from(list(".#SGHK ")), min_size=1, max_size=6)
    explicit["MAP_STRING"] = st.lists(row, min_size=1, max_size=5).map(lambda rows: '"""\n' + "\n".join(rows) + '\n""" ')
    return explicit


_PUNCTUATION = {"LBRACE": "{", "RBRACE": "}", "LPAR": "(", "RPAR": ")", "COMMA": ",", "EQUALS": "=", "DOTDOT": ".."}


@given(from_lark(_FUZZ_GRAMMAR, start="fuzz_start", explicit=_spaced_terminals()))
@_SETTINGS
def test_grammar_generated_text_loads_or_raises_our_errors(text: str) -> None:
    _outcome("grammar-generated", text)
    if os.environ.get("FUZZ_SHOW_SYNTAX"):
        try:
            parse(text)
        except SpecError as error:
            print(repr(text[:200]), error.message, file=sys.stderr)


_SCRATCH = Path(tempfile.mkdtemp(prefix="shieldlang-fuzz-"))


@given(mutated_bytes())
@_SETTINGS
def test_mutated_files_load_or_raise_our_errors(data: bytes) -> None:
    path = _SCRATCH / "input.shield"
    path.write_bytes(data)
    _outcome("byte mutations (files)", path=path)


@given(st.text(max_size=200))
@_SETTINGS
def test_arbitrary_text(text: str) -> None:
    _outcome("arbitrary text", text)


# ---------------------------------------------------------------- world prism blocks

#: PRISM models the fuzzed blocks name (absolute paths: the spec is a string), good and bad.
_PRISM_MODELS = [
    ROOT / "examples" / "robot.prism",
    ROOT / "tests" / "errors" / "prism" / "lift.prism",
    ROOT / "tests" / "errors" / "prism" / "two_commands.prism",
    ROOT / "tests" / "errors" / "prism" / "rates.prism",
    ROOT / "tests" / "errors" / "prism" / "missing.prism",
]
#: Pieces of label expressions: the models' variables and labels, PRISM's operators, and what
#: must not get through (a `;` that would close the label, a comment, a huge number).
_EXPRESSION_PIECES = ["x", "y", "battery", "level", "=", "<", ">=", "&", "|", "!", "(", ")", "0", "3", "W", "F", "true", "false"]
_EXPRESSION_PIECES += ["+", "-", "*", '\\"pit\\"', "pit", "delivered", "top", "floor", ";", "//", "1e309", "label", "endmodule", "max(x,1)"]


def _value_text(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    return repr(value)


@st.composite
def prism_blocks(draw: st.DrawFn) -> str:
    """`world prism` blocks over real and broken models: constants of every type and size,
    label expressions from pieces, and rules that need (or lack) what the model has."""
    model = draw(st.sampled_from(_PRISM_MODELS))
    lines = []
    if draw(st.integers(0, 3)) > 0:  # mostly the constant the model needs, of a plausible size
        lines.append(f"constant {'F' if model.name == 'lift.prism' else 'W'} {draw(st.integers(1, 12))}")
    for _ in range(draw(st.integers(0, 2))):
        name = draw(st.sampled_from(["W", "W", "F", "H", "B", "N", "w"]))
        value = draw(st.one_of(st.integers(-5, 10**12), st.floats(-1e6, 1e6, allow_nan=False), st.booleans(), st.just("x")))
        lines.append(f"constant {name} {_value_text(value)}")
    for _ in range(draw(st.integers(0, 3))):
        name = draw(st.sampled_from(["pit", "goal", "lava", "top", "flat", "obstacle"]))
        pieces = st.lists(st.sampled_from(_EXPRESSION_PIECES), max_size=8).map(" ".join)
        known = st.sampled_from(["pit", "delivered", "charger", "top", "x = 2", "level = 1", "battery < 2"])
        expression = draw(st.one_of(known, known, pieces))
        lines.append(f'label {name} = "{expression}"')
    if draw(st.booleans()):
        lines.append("region danger = pit or lava")
    rules = draw(
        st.sampled_from(
            [
                "",
                "safety {\n  never enter pit\n}\n",
                "safety {\n  never enter lava with probability above 0.1\n}\npreferences {\n  prefer going towards goal\n}\n",
                "preferences {\n  prefer avoiding obstacles clockwise\n}\n",
                "safety {\n  never enter danger\n  never leave grid\n}\n",
            ]
        )
    )
    return f'world prism "{model}" {{\n  ' + "\n  ".join(lines) + "\n}\n" + rules


@given(prism_blocks())
@_SETTINGS
def test_prism_world_blocks_load_compile_or_raise_our_errors(text: str) -> None:
    """A PRISM world block loads and compiles, or gives the project's own error; Storm's own
    messages never reach the terminal raw, whatever the constants and labels say."""
    from shieldlang.synthesis.compiler import compile_tables

    _outcome("prism worlds", text)
    try:
        spec = loads(text, "<fuzz>", max_states=MAX_STATES)
    except (SpecError, DataError):
        return
    try:
        compile_tables(spec)
    except SpecError as error:  # a rule the model cannot support (no grid, no such label)
        assert error.line >= 1 and "\x1b" not in str(error)


def test_a_region_built_from_a_refused_region_is_an_error_not_a_traceback() -> None:
    """Found by the grammar fuzz: `region _ = goal` refused (goal is an agent there), and
    `region _0 = _` built from it raised KeyError."""
    text = "world grid 1 by 1 { agent goal starts ( 0 , 0 ) wanders in goal \nregion _0 = _ \nregion _ = goal } "
    with pytest.raises(SpecError) as info:
        loads(text, "<fuzz>")
    assert "region-uses-agent" in info.value.codes
