"""Every `shield` snippet in docs/ and README.md parses and checks; every spec in specs/ loads."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from shieldlang.lang.loading import load, loads

ROOT = Path(__file__).resolve().parent.parent
DOCS = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]
FENCE = re.compile(r"^```shield(?:[ \t]+\S+)?\n(.*?)^```", re.S | re.M)


def snippets() -> list[tuple[str, str]]:
    found = []
    for doc in DOCS:
        if not doc.exists():
            continue
        text = doc.read_text()
        for number, match in enumerate(FENCE.finditer(text), start=1):
            line = text.count("\n", 0, match.start()) + 2
            found.append((f"{doc.name}:{line}#{number}", match.group(1)))
    return found


SNIPPETS = snippets()


def test_the_language_reference_has_snippets() -> None:
    assert sum(1 for name, _ in SNIPPETS if name.startswith("language.md")) >= 20


@pytest.mark.parametrize("name, text", SNIPPETS, ids=[name for name, _ in SNIPPETS])
def test_doc_snippet_checks(name: str, text: str) -> None:
    loads(text, name)


@pytest.mark.parametrize("path", sorted((ROOT / "specs").glob("*.shield")), ids=lambda p: p.name)
def test_example_spec_checks(path: Path) -> None:
    load(path)
