"""The front end as users call it: `load`, `loads`, `parse_preference`.

Reading a file is where bad input first arrives (a missing path, a directory, a device, a binary
or UTF-16 file, a compiled artifact), so each of those becomes a clear `DataError` or positioned
`SpecError` here, never an OSError, and nothing is read past `MAX_SPEC_BYTES`.
"""

from __future__ import annotations

import errno
import os
import re
import stat
from pathlib import Path

from shieldlang.errors import DataError, Diagnostic, SpecError
from shieldlang.lang import syntax as ast
from shieldlang.lang.checker import check
from shieldlang.lang.limits import DEFAULT_MAX_STATES, MAX_SPEC_BYTES
from shieldlang.lang.parser import parse, parse_preference_text
from shieldlang.lang.spec import Spec

_BOM = "\ufeff"


def loads(
    text: str,
    filename: str = "<string>",
    *,
    allow_import: bool = False,
    max_states: int = DEFAULT_MAX_STATES,
) -> Spec:
    """Parse and check spec text. Raises SpecError listing every problem.

    A leading byte-order mark is ignored (as in a file); `max_states` bounds a grid's size."""
    if text.startswith(_BOM):
        text = text[1:]
    _reject_binary(text, filename)
    return check(parse(text, filename), text, filename, allow_import=allow_import, max_states=max_states)


def load(path: str | os.PathLike[str], *, allow_import: bool = False, max_states: int = DEFAULT_MAX_STATES) -> Spec:
    """Read, parse and check a `.shield` file."""
    return loads(read_spec_text(path), str(path), allow_import=allow_import, max_states=max_states)


def load_builtin(name: str = "paper") -> Spec:
    """A scenario shipped with shieldlang (`shieldlang/scenarios/NAME.shield`); `run` and
    `experiment` use "paper", the paper's gridworld with the clockwise preference, without FILE."""
    from importlib.resources import files

    resource = files("shieldlang").joinpath("scenarios", f"{name}.shield")
    if not resource.is_file():
        raise DataError(f"no built-in scenario {name!r}", "the built-in scenario is `paper`")
    return loads(resource.read_text(encoding="utf-8"), f"<built-in scenarios/{name}.shield>")


def read_spec_text(path: str | os.PathLike[str], *, max_bytes: int = MAX_SPEC_BYTES) -> str:
    """The text of a spec file, read only if it is a regular file of at most `max_bytes`."""
    name = str(path)
    file = Path(path)
    try:
        info = os.stat(file)
    except OSError as error:
        raise _os_error(error, name) from None
    except ValueError:  # a NUL in the name (possible from Python, not from a shell)
        raise DataError("a file name cannot hold a NUL character", where=repr(name), code="no-such-file") from None
    if stat.S_ISDIR(info.st_mode):
        found = sorted(p.name for p in file.glob("*.shield"))[:3]
        hint = f"give a spec file, e.g. {os.path.join(name, found[0])}" if found else "give a .shield file, not a directory"
        raise DataError("this is a directory, not a spec file", hint, where=name, code="is-directory")
    if not stat.S_ISREG(info.st_mode):
        raise DataError(
            "this is not a regular file (a device, a FIFO or a socket); a spec is read from a file",
            "save the spec to a .shield file and give its path",
            where=name,
            code="not-regular-file",
        )
    if info.st_size > max_bytes:
        raise _too_large(name, info.st_size, max_bytes)
    try:
        with open(file, "rb") as handle:
            data = handle.read(max_bytes + 1)
    except OSError as error:
        raise _os_error(error, name) from None
    if len(data) > max_bytes:
        raise _too_large(name, len(data), max_bytes)
    return decode_spec_bytes(data, name)


def decode_spec_bytes(data: bytes, name: str) -> str:
    """Spec text from bytes: UTF-8 (a BOM allowed); an artifact, UTF-16 or binary data refused."""
    if data.startswith(b"PK\x03\x04") or data.startswith(b"PK\x05\x06"):
        raise DataError(
            "this is a compiled artifact (a .npz archive), not a spec",
            "look at it with `shieldlang show FILE`; load it in Python with `Shield.load(FILE)`; "
            "`check` and `fmt` read the .shield spec it was compiled from",
            where=name,
            code="artifact-not-spec",
        )
    if data.startswith((b"\xff\xfe", b"\xfe\xff")) or _looks_utf16(data):
        raise SpecError(
            Diagnostic(
                name,
                1,
                1,
                "this file is UTF-16 text; a spec is UTF-8",
                "save it as UTF-8 (e.g. `iconv -f UTF-16 -t UTF-8`, or choose UTF-8 in the editor)",
                code="utf16",
            )
        )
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
                code="not-utf8",
            )
        ) from None


def _looks_utf16(data: bytes) -> bool:
    """UTF-16 without a BOM: ASCII text with a NUL in every other byte."""
    sample = data[:200]
    if len(sample) < 4:
        return False
    evens, odds = sample[0::2], sample[1::2]
    return (odds.count(0) >= len(odds) * 0.9 and 0 not in evens) or (evens.count(0) >= len(evens) * 0.9 and 0 not in odds)


def _too_large(name: str, size: int, limit: int) -> DataError:
    return DataError(
        f"the file has {size:,} bytes; a spec is read up to {limit:,} bytes",
        "a spec this large is probably not a spec; a huge map belongs in a smaller world",
        where=name,
        code="file-too-large",
    )


def _os_error(error: OSError, name: str) -> DataError:
    if error.errno == errno.ENOENT:
        return DataError("no such file", "check the path; spec files usually end in .shield", where=name, code="no-such-file")
    if error.errno in (errno.EACCES, errno.EPERM):
        return DataError("permission denied", "check that the file is readable", where=name, code="permission-denied")
    if error.errno == errno.ENAMETOOLONG:
        return DataError(f"the file name is too long ({len(name):,} characters)", "check the path", where=name, code="name-too-long")
    if error.errno == errno.EISDIR:
        return DataError("this is a directory, not a spec file", "give a .shield file", where=name, code="is-directory")
    return DataError(f"cannot read the file: {error.strerror or error}", None, where=name, code="unreadable-file")


def _reject_binary(text: str, filename: str) -> None:
    """A NUL byte (binary data) or a lone surrogate (text no file can hold) is refused here."""
    position = text.find("\x00")
    code, message, hint = "nul-byte", "this is not a text file: it holds a NUL byte", "a spec is a UTF-8 text file"
    if position < 0:
        try:
            text.encode("utf-8")
            return
        except UnicodeEncodeError as error:
            position = error.start
            code = "lone-surrogate"
            message = f"the text holds a lone surrogate (U+{ord(text[position]):04X}), which is not a character"
            hint = "the string was decoded wrongly (e.g. with errors='surrogateescape'); decode it as UTF-8"
    line = text.count("\n", 0, position) + 1
    column = position - (text.rfind("\n", 0, position) + 1) + 1
    raise SpecError(Diagnostic(filename, line, column, message, hint, code=code))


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
    _refuse_negation(sentence)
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
                code="no-preference-match",
            )
        ) from None


_NEGATION = re.compile(
    r"\b(?:not|never|no|nor|neither|don'?t|doesn'?t|shouldn'?t|won'?t|mustn'?t|can'?t|cannot|isn'?t|aren'?t)\b"
    r"|\b(?:do|does|should|must|would) ?n['\u2019]t\b",
    re.IGNORECASE,
)


def _refuse_negation(sentence: str) -> None:
    """A sentence that says what *not* to do is refused, never read as its opposite: a preference
    names what to prefer, and a hard "never" is a safety rule."""
    found = _NEGATION.search(sentence.replace("\u2019", "'"))
    if found is None:
        return
    raise SpecError(
        Diagnostic(
            "<preference>",
            1,
            found.start() + 1,
            f"{sentence.strip()!r} says what not to do; a preference says what to prefer",
            "say what you prefer instead (e.g. `head south` rather than `do not go north`), or forbid it "
            "with a safety rule: `never go north in LABEL`",
            source_line=sentence,
            width=max(1, found.end() - found.start()),
            code="negated-preference",
        )
    )
