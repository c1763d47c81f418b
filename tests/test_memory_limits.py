"""Every command under a 2 GB address-space limit (`ulimit -v 2000000`) on hostile sizes ends
with a clear message: the size limits checked before allocation (`--max-states`, a PRISM
model's valuations, file sizes), and, where a raised limit lets a world past what the process
may use, the command line's own out-of-memory message, never a `MemoryError` traceback
(issue 12). Each case runs `shieldlang` in a child process with the limit set.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
LIMIT = 2_000_000 * 1024  # `ulimit -v 2000000` is in KiB

HUGE_GRID = 'shield "huge"\nworld grid 100000 by 100000 { start (0, 0); goal (1, 1) }\nsafety { never leave grid }\n'
HUGE_MODEL = "mdp\nconst int N;\nmodule m\n  x : [0..N] init 0;\n  [a] x < N -> (x'=x+1);\nendmodule\n"
SWEEP = 'specs = ["huge.shield"]\nconditions = ["none"]\nagents = ["q-learning"]\nseeds = 1\nepisodes = 2\n'


def _limit() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (LIMIT, LIMIT))


def shieldlang(folder: Path, *argv: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    command = [sys.executable, "-m", "shieldlang", *argv]
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    return subprocess.run(command, cwd=folder, env=env, capture_output=True, text=True, timeout=timeout, preexec_fn=_limit)


@pytest.fixture(scope="module")
def hostile(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("hostile")
    (folder / "huge.shield").write_text(HUGE_GRID)
    (folder / "huge.prism").write_text(HUGE_MODEL)
    (folder / "huge_prism.shield").write_text('world prism "huge.prism" { constant N 999999999 }\n')
    (folder / "sweep.toml").write_text(SWEEP)
    study = (ROOT / "shieldlang" / "studio" / "studies" / "paper.toml").read_text()
    (folder / "study.toml").write_text(study.replace('policy = "participant"', 'policy = "fixed"\nspec = "huge.shield"'))
    for name in ("answers.csv", "results.csv"):
        with open(folder / name, "wb") as handle:
            handle.truncate(2_500 * 1024 * 1024)  # 2.5 GB of nothing, sparse on disk
    return folder


CASES = {
    "export --drn": (["export", "huge.shield", "--drn", "out.drn"], "grid-too-large"),
    "export --prism of a PRISM world": (["export", "huge_prism.shield", "--prism", "out.prism"], "1,000,000,000 valuations"),
    "explain": (["explain", "huge.shield", "--at", "(0, 0)"], "more than the limit of 4,000,000"),
    "verify --storm": (["verify", "huge.shield", "--storm"], "more than the limit of 4,000,000"),
    "verify --storm of a PRISM world": (["verify", "huge_prism.shield", "--storm"], "1,000,000,000 valuations"),
    "sweep": (["sweep", "sweep.toml", "--out", "runs.csv", "-q"], "more than the limit of 4,000,000"),
    "studio --study with a fixed map": (["studio", "--study", "study.toml", "--port", "0"], "more than the limit of 4,000,000"),
    "analyze": (["analyze", "answers.csv"], "2,621,440,000 bytes"),
    "report": (["report", "results.csv"], "2,621,440,000 bytes"),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_a_hostile_size_ends_with_a_clear_message(name: str, hostile: Path) -> None:
    argv, expected = CASES[name]
    result = shieldlang(hostile, *argv, timeout=120)
    message = result.stderr.replace("grid-too-large", "")
    assert result.returncode == 1, (result.returncode, result.stdout[-500:], result.stderr[-2000:])
    assert "Traceback" not in result.stderr and "MemoryError" not in result.stderr, result.stderr[-2000:]
    if expected == "grid-too-large":
        assert "more than the limit of 4,000,000" in message and "--max-states" in message
    else:
        assert expected in result.stderr, result.stderr[-2000:]


def _map(side: int, seed: int = 0) -> str:
    rng = np.random.default_rng(seed)
    grid = np.where(rng.random((side, side)) < 0.05, ord("#"), ord(".")).astype(np.uint8)
    grid[side - 1, 0], grid[0, side - 1] = ord("S"), ord("G")
    rows = "\n".join("    " + row.tobytes().decode("ascii") for row in grid)
    return f'shield "big"\nworld grid {{\n  map """\n{rows}\n  """\n}}\nsafety {{\n  never enter obstacle\n  never leave grid\n}}\n'


@pytest.mark.slow
def test_a_raised_limit_past_the_memory_ends_with_the_out_of_memory_message(tmp_path: Path) -> None:
    """A 3000 x 3000 map with `--max-states 9000000` passes the size check; its export does not
    fit in 2 GB, and says so."""
    (tmp_path / "big.shield").write_text(_map(3000))
    result = shieldlang(tmp_path, "export", "big.shield", "--max-states", "9000000", "--drn", "big.drn", timeout=600)
    assert result.returncode == 1, result.stderr[-2000:]
    assert "out of memory" in result.stderr and "Traceback" not in result.stderr


def test_the_out_of_memory_message_names_the_input_of_data_commands() -> None:
    from shieldlang.cli.app import _out_of_memory

    assert "the input is too large" in _out_of_memory("report")
    assert "the world is too large" in _out_of_memory("export") and "--max-states" in _out_of_memory("export")
