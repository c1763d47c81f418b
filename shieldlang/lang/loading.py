"""The front end as users call it: `load`, `loads`, `parse_preference`.

Reading a file is where bad input first arrives (a missing path, a directory, a binary file), so
each of those becomes a clear `DataError` or positioned `SpecError` here, never an OSError.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from shieldlang.errors import DataError, Diagnostic, SpecError
from shieldlang.lang import syntax as ast
from shieldlang.lang.checker import check
from shieldlang.lang.parser import parse, parse_preference_text
from shieldlang.lang.spec import Spec


def loads(text: str, filename: str = "<string>", *, allow_import: bool = False) -> Spec:
    """Parse and check spec text. Raises SpecError listing every problem."""
    _reject_binary(text, filename)
    return check(parse(text, filename), text, filename, allow_import=allow_import)


def load(path: str | os.PathLike[str], *, allow_import: bool = False) -> Spec:
    """Read, parse and check a `.shield` file."""
    return loads(read_spec_text(path), str(path), allow_import=allow_import)


def load_builtin(name: str = "paper") -> Spec:
    """A scenario shipped with shieldlang (`shieldlang/scenarios/NAME.shield`); `run` and
    `experiment` use "paper", the paper's gridworld with the clockwise preference, without FILE."""
    from importlib.resources import files

    resource = files("shieldlang").joinpath("scenarios", f"{name}.shield")
    if not resource.is_file():
        raise DataError(f"no built-in scenario {name!r}", "the built-in scenario is `paper`")
    return loads(resource.read_text(encoding="utf-8"), f"<built-in scenarios/{name}.shield>")


def read_spec_text(path: str | os.PathLike[str]) -> str:
    name = str(path)
    file = Path(path)
    if file.is_dir():
        found = sorted(p.name for p in file.glob("*.shield"))[:3]
        hint = f"give a spec file, e.g. {os.path.join(name, found[0])}" if found else "give a .shield file, not a directory"
        raise DataError("this is a directory, not a spec file", hint, where=name)
    try:
        data = file.read_bytes()
    except FileNotFoundError:
        raise DataError("no such file", "check the path; spec files usually end in .shield", where=name) from None
    except PermissionError:
        raise DataError("permission denied", "check that the file is readable", where=name) from None
    except OSError as error:
        raise DataError(f"cannot read the file: {error.strerror or error}", None, where=name) from None
    if b"\x00" in data:
        _reject_binary(data.decode("latin-1"), name)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        line = data.count(b"\n", 0, error.start) + 1
        column = error.start - (data.rfind(b"\n", 0, error.start) + 1) + 1
        raise SpecError(
            Diagnostic(
                name,
                line,
                column,
                "this is not a text file: it is not valid UTF-8",
                "a spec is a UTF-8 text file; did you pass a compiled .npz or another binary file?",
            )
        ) from None


def _reject_binary(text: str, filename: str) -> None:
    position = text.find("\x00")
    if position < 0:
        return
    line = text.count("\n", 0, position) + 1
    column = position - (text.rfind("\n", 0, position) + 1) + 1
    raise SpecError(Diagnostic(filename, line, column, "this is not a text file: it holds a NUL byte", "a spec is a UTF-8 text file"))


# ------------------------------------------------------------------ one free sentence

_FILLER = re.compile(
    r"^(?:(?:i'?d|i would|we'?d|we would) (?:like|prefer|want)(?: (?:it|the robot|you))?(?: to)?|"
    r"(?:i|we) (?:want|prefer|like)(?: (?:it|the robot|you))?(?: to)?|"
    r"(?:it|the robot|you) should(?: always)?|please|always|try to|prefer(?: to)?)\s+"
)

_START_WORDS = ("go going move moving head heading navigate navigating avoid avoiding circle circling stay staying keep keeping").split()


def parse_preference(sentence: str) -> ast.PreferenceRule:
    """One preference typed as a sentence: "go around the obstacles clockwise",
    "I'd like it to head north", "stay away from the humans". Raises SpecError when no rule
    of the language matches; labels are not resolved (there is no world to resolve them in)."""
    text = sentence.strip().lower().rstrip(".!")
    text = re.sub(r"\banti[\s-]+clockwise\b", "anticlockwise", text)
    text = re.sub(r"\bcounter[\s-]+clockwise\b", "counterclockwise", text)
    text = re.sub(r"[,;]", " ", text)
    text = re.sub(r"\s+", " ", text).strip()
    previous = None
    while previous != text:
        previous = text
        text = _FILLER.sub("", text)
    words = text.split()
    for index, word in enumerate(words):
        if word in _START_WORDS:
            words = words[index:]
            break
    candidate = "prefer " + " ".join(words)
    try:
        return parse_preference_text(candidate, "<preference>")
    except SpecError:
        raise SpecError(
            Diagnostic(
                "<preference>",
                1,
                1,
                f"no preference of the language matches {sentence.strip()!r}",
                "say it like: go around the obstacles clockwise; head north; go towards the goal; stay away from the humans",
                source_line=sentence,
                width=max(1, len(sentence.rstrip())),
            )
        ) from None
