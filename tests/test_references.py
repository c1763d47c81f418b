"""No file in the repository points at a document it does not contain.

Markdown links (`[text](path)`, in Markdown files) and plain mentions of `*.md` pages (`docs/design.md`, `README.md`)
in every tracked text file must name files that exist; the team's own planning documents outside
the repository are never named.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

_LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")
_MENTION = re.compile(r"(?<![\w/.-])((?:[\w.-]+/)*[\w.-]+\.md)\b")
_OUTSIDE = ("DESIGN.md", "LANGUAGE.md", "STYLE.md", "../shared")


def _tracked_text_files() -> list[Path]:
    try:
        listed = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    files = []
    for name in listed:
        path = ROOT / name
        if path.suffix in {".py", ".md", ".toml", ".lark", ".shield", ".txt"} or path.name in {"Makefile", "run"}:
            files.append(path)
    return files


def _targets(path: Path, text: str) -> list[tuple[str, Path]]:
    found = []
    links = _LINK.finditer(text) if path.suffix == ".md" else iter(())
    for match in links:
        target = match.group(1)
        if "://" in target or target.startswith("mailto:"):
            continue
        found.append((target, (path.parent / target).resolve()))
    for match in _MENTION.finditer(text):
        target = match.group(1)
        # A plain mention names a page from the repository root, beside the file, or in docs/.
        candidates = [ROOT / target, path.parent / target, ROOT / "docs" / target]
        found.append((target, next((c for c in candidates if c.exists()), candidates[0])))
    return found


def test_every_referenced_document_exists() -> None:
    missing = []
    for path in _tracked_text_files():
        if path == Path(__file__).resolve():
            continue
        text = path.read_text(encoding="utf-8", errors="replace")
        for word in _OUTSIDE:
            if word in text:
                missing.append(f"{path.relative_to(ROOT)} names {word}, which is not in the repository")
        for target, resolved in _targets(path, text):
            if not resolved.exists():
                missing.append(f"{path.relative_to(ROOT)} points at {target}")
    assert not missing, "\n".join(missing)
