"""A sweep through a real local Ray with 2 CPUs gives the rows a local sweep gives.

One module, one Ray start (a few seconds), shut down at the end. Ray is in the `test` extra
(`pip install -e '.[test]'`), so this test runs wherever the suite does.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
import ray

from shieldlang.sweep.output import curves_path
from shieldlang.sweep.runner import run_sweep
from shieldlang.sweep.sweepfile import load_sweep
from tests.test_sweep import SMALL, lines_of, rows_of, write_sweep


@pytest.fixture(scope="module")
def local_ray() -> Iterator[None]:
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        yield
    finally:
        ray.shutdown()


def test_ray_rows_are_the_local_rows(local_ray: None, tmp_path: Path) -> None:
    sweep = load_sweep(write_sweep(tmp_path, SMALL))
    local, on_ray = tmp_path / "local.csv", tmp_path / "ray.csv"
    run_sweep(sweep, local, jobs=1)
    outcome = run_sweep(sweep, on_ray, ray=True)
    assert outcome.where == "Ray (2 CPUs)" and outcome.ran == sweep.size()
    assert ray.is_initialized()  # a Ray the caller started is left running
    assert rows_of(on_ray) == rows_of(local)
    assert lines_of(curves_path(on_ray)) == lines_of(curves_path(local))
    again = run_sweep(sweep, on_ray, ray=True)
    assert (again.ran, again.recorded_before) == (0, sweep.size())
