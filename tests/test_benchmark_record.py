"""benchmarks/run.py records a partial run without losing the other benchmarks' rows."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import ROOT


def _runner() -> Any:
    spec = importlib.util.spec_from_file_location("bench_run", ROOT / "benchmarks" / "run.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_partial_write_replaces_only_its_own_rows(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    run = _runner()
    readme = tmp_path / "README.md"
    monkeypatch.setattr(run, "README", readme)
    row = {"unit": "s", "target": ""}
    run.record(
        [{"benchmark": "a", "figure": "one", "value": 1.0, **row}, {"benchmark": "b", "figure": "two", "value": 2.0, **row}],
        ["bench_a.py", "bench_b.py"],
    )
    run.record([{"benchmark": "a", "figure": "one", "value": 3.0, **row}], ["bench_a.py"])
    text = readme.read_text()
    runs, rows = run.parse_block(text.split(run.BEGIN)[1].split(run.END)[0])
    assert [run._cells(r)[:3] for r in rows] == [["a", "one", "3.00"], ["b", "two", "2.00"]]
    assert len(runs) == 2 and runs[-1].endswith("Benchmarks: bench_a.py.")  # the first run still vouches for b
    run.record(
        [{"benchmark": "a", "figure": "one", "value": 4.0, **row}, {"benchmark": "b", "figure": "two", "value": 5.0, **row}],
        ["bench_a.py", "bench_b.py"],
    )
    runs, rows = run.parse_block(readme.read_text().split(run.BEGIN)[1].split(run.END)[0])
    assert len(runs) == 1 and [run._cells(r)[2] for r in rows] == ["4.00", "5.00"]


@pytest.mark.parametrize("path", sorted((ROOT / "benchmarks").glob("bench_*.py")), ids=lambda p: p.name)
def test_every_benchmark_has_the_run_that_run_py_calls(path: Path) -> None:
    """`make bench` (benchmarks/run.py) calls every module's `run()`: one without it stops the
    whole run (bench_storm.py had only a `main`). Read as text: importing a benchmark builds
    its inputs."""
    assert "\ndef run(" in path.read_text(), f"{path.name} has no run() for benchmarks/run.py"
