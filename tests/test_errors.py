"""Golden-text tests of what a user reads for each mistake (tests/errors/NAME.shield -> NAME.expected).

Each expected file ends with the codes of the diagnostics (`[codes: ...]`): tests key on codes,
the text shows the wording. Set UPDATE_GOLDEN=1 to rewrite the expected files after an intended
change; the diff then shows exactly how the messages changed. `test_every_code_has_a_golden_file`
fails when `shieldlang.lang.codes.CODES` lists a code no golden file shows.
"""

from __future__ import annotations

import os
import pickle
from collections.abc import Callable
from pathlib import Path

import pytest

from shieldlang.errors import DataError, ShieldlangError, SpecError
from shieldlang.lang.codes import CODES
from shieldlang.lang.loading import load, loads, parse_preference, read_spec_text

ROOT = Path(__file__).resolve().parent.parent
HERE = ROOT / "tests" / "errors"
CASES = sorted(HERE.glob("*.shield"))


def _text_of(error: ShieldlangError) -> str:
    codes = error.codes if isinstance(error, SpecError) else (error.code,)
    return f"{error}\n[codes: {', '.join(codes)}]\n"


def _report(path: Path) -> str:
    try:
        spec = load(path.relative_to(ROOT))
    except ShieldlangError as error:
        return _text_of(error)
    if spec.warnings:
        return "\n".join(w.format() for w in spec.warnings) + f"\n[codes: {', '.join(w.code for w in spec.warnings)}]\n"
    raise AssertionError(f"{path.name} should not be a valid spec")


def _compare(name: str, report: str) -> None:
    expected = HERE / f"{name}.expected"
    if os.environ.get("UPDATE_GOLDEN"):
        expected.write_text(report)
    assert expected.exists(), f"no golden text for {name}: run with UPDATE_GOLDEN=1 and review it"
    assert report == expected.read_text()


@pytest.fixture
def at_root(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)


@pytest.mark.parametrize("path", CASES, ids=lambda p: p.stem)
def test_golden_error_text(path: Path, at_root: None) -> None:
    _compare(path.stem, _report(path))


# ---- errors that no .shield file can show: strings, paths, sentences


def _fifo(tmp: Path) -> str:
    os.mkfifo(tmp / "pipe.shield")
    return "pipe.shield"


def _loop(tmp: Path) -> str:
    (tmp / "loop.shield").symlink_to(tmp / "loop.shield")
    return "loop.shield"


def _big(tmp: Path) -> None:
    (tmp / "big.shield").write_text("# " + "x" * 200 + "\n")
    read_spec_text("big.shield", max_bytes=100)


def _unreadable(tmp: Path) -> str:
    (tmp / "secret.shield").write_text("world grid 1 by 2 { goal (0, 1); start (0, 0) }\n")
    (tmp / "secret.shield").chmod(0)
    return "secret.shield"


_PRISM_MODEL = "mdp\nmodule m\n  x : [0..3] init 0;\n  [a] x<3 -> (x'=x+1);\nendmodule\n"


def _prism_syntax(tmp: Path) -> None:
    """A PRISM syntax error is reported at the model file's own line and column."""
    (tmp / "model.prism").write_text(_PRISM_MODEL.replace("(x'=x+1);", "(x'=x+1;"))
    (tmp / "robot.shield").write_text('world prism "model.prism" { }\n')
    load("robot.shield")


def _prism_without_stormpy(tmp: Path) -> None:
    import sys

    (tmp / "model.prism").write_text(_PRISM_MODEL)
    (tmp / "robot.shield").write_text('world prism "model.prism" { }\n')
    saved = sys.modules.get("stormpy")
    sys.modules["stormpy"] = None  # type: ignore[assignment]  # `import stormpy` now fails
    try:
        load("robot.shield")
    finally:
        if saved is None:
            del sys.modules["stormpy"]
        else:
            sys.modules["stormpy"] = saved


SPECIAL: dict[str, Callable[[Path], object]] = {
    "prism_syntax": _prism_syntax,
    "prism_no_stormpy": _prism_without_stormpy,
    "data_no_such_file": lambda tmp: load("missing.shield"),
    "data_directory": lambda tmp: load("."),
    "data_fifo": lambda tmp: load(_fifo(tmp)),
    "data_symlink_loop": lambda tmp: load(_loop(tmp)),
    "data_name_too_long": lambda tmp: load("n" * 5000 + ".shield"),
    "data_too_large": _big,
    "string_lone_surrogate": lambda tmp: loads("world grid 1 by 2 { goal (0, 1) }\n# \udc80\n", "<string>"),
    "preference_no_match": lambda tmp: parse_preference("dance a little"),
    "preference_negated": lambda tmp: parse_preference("I prefer it not to go north"),
}
if os.geteuid() != 0:  # root reads any file: the permission error cannot happen there
    SPECIAL["data_permission_denied"] = lambda tmp: load(_unreadable(tmp))


@pytest.mark.parametrize("name", sorted(SPECIAL))
def test_golden_special_error_text(name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    make_the_error = SPECIAL[name]
    with pytest.raises(ShieldlangError) as info:
        make_the_error(tmp_path)
    _compare(name, _text_of(info.value))


def test_every_code_has_a_golden_file() -> None:
    shown: set[str] = set()
    for expected in HERE.glob("*.expected"):
        last = expected.read_text().rstrip("\n").rsplit("\n", 1)[-1]
        assert last.startswith("[codes: "), f"{expected.name} does not end with its codes"
        shown |= set(last[len("[codes: ") : -1].split(", "))
    unknown = shown - set(CODES)
    assert not unknown, f"golden files show codes the registry lacks: {sorted(unknown)}"
    missing = set(CODES) - shown
    if os.geteuid() == 0:
        missing.discard("permission-denied")
    assert not missing, f"codes without a golden file in tests/errors/: {sorted(missing)}"


# ---- properties of every report


def test_every_error_has_position_and_points_into_the_file(at_root: None) -> None:
    for path in CASES:
        try:
            load(path)
        except SpecError as error:
            lines = path.read_bytes().split(b"\n")
            for diagnostic in error.diagnostics:
                assert diagnostic.line >= 1 and diagnostic.column >= 1
                assert diagnostic.line <= max(1, len(lines)), (path.name, diagnostic)
                assert diagnostic.filename == str(path)
        except DataError:
            pass


def test_errors_survive_pickling_with_every_diagnostic(at_root: None) -> None:
    with pytest.raises(SpecError) as info:
        load(HERE / "several_errors.shield")
    copy = pickle.loads(pickle.dumps(info.value))
    assert copy.diagnostics == info.value.diagnostics and str(copy) == str(info.value)
    data = DataError("bad", "fix it", where="x.npz", code="artifact-not-spec")
    again = pickle.loads(pickle.dumps(data))
    assert (again.message, again.hint, again.where, again.code, str(again)) == ("bad", "fix it", "x.npz", "artifact-not-spec", str(data))


def test_gym_world_error_is_one_of_the_family() -> None:
    from shieldlang.worlds.gym import GymWorldError

    error = GymWorldError("no such env", "did you mean `X`?")
    assert isinstance(error, DataError) and error.code == "gym-world"
    assert str(pickle.loads(pickle.dumps(error))) == str(error)


def test_specerror_fields() -> None:
    with pytest.raises(SpecError) as info:
        loads('world grid {\n  map """\n  S . G\n  """\n}\nsafety {\n  never enter lava\n}\n', "mine.shield")
    error = info.value
    assert (error.filename, error.line, error.column, error.code) == ("mine.shield", 7, 15, "unknown-label")
    assert error.message == "unknown label `lava`"
    assert error.hint is not None
    assert str(error).startswith("mine.shield:7:15: error: unknown label `lava`\n")


def test_several_errors_are_all_reported_in_order(at_root: None) -> None:
    with pytest.raises(SpecError) as info:
        load(HERE / "several_errors.shield")
    lines = [d.line for d in info.value.diagnostics]
    assert len(lines) == 4 and lines == sorted(lines)


def test_binary_file_is_a_positioned_error(tmp_path: Path) -> None:
    path = tmp_path / "model.bin"
    path.write_bytes(b"\x89PNG\xff\xfe\x00garbage")
    with pytest.raises(SpecError) as info:
        load(path)
    assert info.value.code == "nul-byte"


def test_an_artifact_is_named_as_one(tmp_path: Path) -> None:
    import numpy as np

    path = tmp_path / "tables.npz"
    np.savez(path, safe=np.ones((2, 2), dtype=bool))
    with pytest.raises(DataError) as info:
        load(path)
    assert info.value.code == "artifact-not-spec" and "shieldlang show" in str(info.value)


def test_utf16_and_bom_files(tmp_path: Path) -> None:
    text = 'world grid {\n  map """\n  S . G\n  """\n}\n'
    for encoding in ("utf-16", "utf-16-le", "utf-16-be"):
        path = tmp_path / f"{encoding}.shield"
        path.write_bytes(text.encode(encoding))
        with pytest.raises(SpecError) as info:
            load(path)
        assert info.value.code == "utf16", encoding
    path = tmp_path / "bom.shield"
    path.write_bytes(text.encode("utf-8-sig"))
    assert load(path).tree == loads("\ufeff" + text).tree == loads(text).tree


def test_dev_zero_is_refused_without_reading(tmp_path: Path) -> None:
    with pytest.raises(DataError) as info:
        load("/dev/zero")
    assert info.value.code == "not-regular-file"


def test_long_lines_are_cut_around_the_column() -> None:
    row = " ".join(["."] * 999 + ["X"])
    text = f'world grid {{\n  map """\n{"S " + " ".join(["."] * 998) + " G"}\n{row}\n  """\n}}\n'
    with pytest.raises(SpecError) as info:
        loads(text)
    report = str(info.value)
    assert info.value.code == "undeclared-letter"
    assert max(len(line) for line in report.splitlines()) < 160
    quoted, caret = report.splitlines()[1:3]
    assert quoted[caret.index("^")] == "X"


def test_many_errors_are_capped_and_reported_fast() -> None:
    cells = ", ".join(f"({r}, 99)" for r in range(40_000))
    with pytest.raises(SpecError) as info:
        loads('world grid {\n  map """\n  S . G\n  """\n  goal ' + cells + "\n}\n")
    assert len(info.value.diagnostics) == 40_000
    report = str(info.value)
    assert report.endswith("... and 39,975 more") and len(report) < 20_000


def test_control_characters_are_escaped_in_every_report() -> None:
    with pytest.raises(SpecError) as info:
        loads('world grid {\n  map """\n  S . G\n  """\n}\nexplanations {\n  unsafe "\x1b]0;pwned\x07 {nope}"\n}\n')
    report = str(info.value)
    assert "\x1b" not in report and "\x07" not in report and "\\x1b" in report
    with pytest.raises(DataError) as data:
        load("\x1b[2J.shield")
    assert "\x1b" not in str(data.value)


def test_bidi_marks_are_warned_about() -> None:
    spec = loads('shield "a\u202eb"\nworld grid {\n  map """\n  S . G\n  """\n}\n')
    assert [w.code for w in spec.warnings] == ["bidi-mark"] and "\u202e" not in spec.warnings[0].format()
    assert loads('world grid {\n  map """\n  S . G\n  """\n}\n').warnings == ()


def test_docs_list_every_code() -> None:
    table = (ROOT / "docs" / "language.md").read_text()
    missing = [code for code in CODES if f"| `{code}` |" not in table]
    assert not missing, f"docs/language.md, section Codes, lacks: {missing}"


def test_a_form_feed_does_not_shift_the_quoted_line() -> None:
    with pytest.raises(SpecError) as info:
        loads('world grid {\f\n  map """\n  S . G\n  """\n}\nsafety {\n  never enter \u2028lava\n}\n')
    assert info.value.first.source_line is not None and "lava" in info.value.first.source_line
