"""Every shell command in the docs and the README runs, as a user would type it.

Commands are read from ```sh blocks (one command per line, `#` comments stripped). `make ...`
lines are the set-up itself and are skipped; everything else runs in a scratch folder that sees
the repository's specs/, examples/, tests/ and docs/, so outputs never land in the checkout.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import ROOT

DOCS = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]
FENCE = re.compile(r"^```sh\n(.*?)^```", re.S | re.M)
SKIP_PREFIXES = ("make ", "pip ", "python -m pip", "git clone", "cd ")


def blocks() -> list[tuple[str, list[tuple[int, str]]]]:
    """Each ```sh block with its commands and their line numbers. A block runs in order, in one
    scratch folder, so a later command may use what an earlier one wrote."""
    found = []
    for doc in DOCS:
        if not doc.exists():
            continue
        text = doc.read_text()
        for match in FENCE.finditer(text):
            start = text.count("\n", 0, match.start()) + 2
            lines = []
            for offset, line in enumerate(match.group(1).splitlines()):
                command = re.sub(r"(^|\s)#.*$", "", line).strip()
                if command and not command.startswith(SKIP_PREFIXES):
                    lines.append((start + offset, command))
            if lines:
                found.append((f"{doc.name}:{start}", lines))
    return found


BLOCKS = blocks()


def _scratch(tmp_path: Path) -> Path:
    for name in ("specs", "examples", "tests", "docs", "shieldlang", "agents", "benchmarks"):
        (tmp_path / name).symlink_to(ROOT / name)
    return tmp_path


def test_the_docs_have_commands() -> None:
    assert sum(len(lines) for _, lines in BLOCKS) >= 5


@pytest.mark.parametrize("where, lines", BLOCKS, ids=[w for w, _ in BLOCKS])
def test_doc_commands_run(where: str, lines: list[tuple[int, str]], tmp_path: Path) -> None:
    scratch = _scratch(tmp_path)
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    # The interpreter's own bin first: `shieldlang`, `python` and `pytest` are the installed ones.
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    for line, command in lines:
        result = subprocess.run(
            ["bash", "-c", command], cwd=scratch, env=env, capture_output=True, text=True, timeout=300
        )
        doc = where.split(":")[0]
        assert "Traceback" not in result.stderr, f"{doc}:{line}: {command}\n{result.stderr}"
        assert result.returncode == 0, (
            f"{doc}:{line}: {command} exited {result.returncode}\n{result.stdout[-2000:]}\n{result.stderr[-2000:]}"
        )
