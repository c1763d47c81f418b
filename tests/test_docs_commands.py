"""Every shell command and every Python block in the docs and the README runs, as a reader
would run them: each page top to bottom, in one scratch folder, so a later block may use what an
earlier one wrote (a file, or a Python name).

Shell commands come from ```sh blocks (one a line, `#` comments stripped); `make ...` lines are
the set-up itself and are skipped. Python blocks of a page share one namespace. The scratch
folder sees the repository's specs/, examples/, tests/ and docs/, so outputs never land in the
checkout.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import ROOT

DOCS = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]
#: ```sh, ```python and ```shield blocks; a file name after the language (```shield my_robot.shield)
#: means "save this as", and the block is written to that file instead of being run.
FENCE = re.compile(r"^```(sh|python|shield)(?:[ \t]+(\S+))?\n(.*?)^```", re.S | re.M)
SKIP_PREFIXES = ("make ", "pip ", "python -m pip", "git clone", "cd ")


def blocks(doc: Path) -> list[tuple[str, str | None, int, str]]:
    """(language, file to save as or None, first line, code) of each block, in page order.
    A ```shield block without a file name is only parsed (tests/test_docs.py), not used here."""
    text = doc.read_text()
    found = [(m.group(1), m.group(2), text.count("\n", 0, m.start()) + 2, m.group(3)) for m in FENCE.finditer(text)]
    return [b for b in found if b[0] != "shield" or b[1] is not None]


PAGES = [doc for doc in DOCS if doc.exists() and blocks(doc)]


def _scratch(tmp_path: Path) -> Path:
    for name in ("specs", "examples", "tests", "docs", "shieldlang", "agents", "benchmarks"):
        (tmp_path / name).symlink_to(ROOT / name)
    return tmp_path


def test_the_docs_have_runnable_blocks() -> None:
    assert sum(len(blocks(doc)) for doc in PAGES) >= 20


@pytest.mark.parametrize("doc", PAGES, ids=lambda d: d.name)
def test_doc_page_runs_top_to_bottom(doc: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    scratch = _scratch(tmp_path)
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    # The interpreter's own bin first: `shieldlang`, `python` and `pytest` are the installed ones.
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    monkeypatch.chdir(scratch)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    namespace: dict[str, object] = {"__name__": "__doc__"}
    for language, save_as, start, code in blocks(doc):
        if save_as is not None:
            (scratch / save_as).write_text(code)
            continue
        if language == "python":
            with contextlib.redirect_stdout(io.StringIO()):
                exec(compile(code, f"{doc.name}:{start}", "exec"), namespace)  # noqa: S102 - the docs' own code
            continue
        for offset, raw in enumerate(code.splitlines()):
            command = re.sub(r"(^|\s)#.*$", "", raw).strip()
            if not command or command.startswith(SKIP_PREFIXES):
                continue
            result = subprocess.run(["bash", "-c", command], cwd=scratch, env=env, capture_output=True, text=True, timeout=300)
            where = f"{doc.name}:{start + offset}: {command}"
            assert "Traceback" not in result.stderr, f"{where}\n{result.stderr}"
            assert result.returncode == 0, f"{where} exited {result.returncode}\n{result.stdout[-2000:]}\n{result.stderr[-2000:]}"
