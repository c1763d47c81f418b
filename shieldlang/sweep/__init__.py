"""Sweeps: the product of specs, conditions, agents, hyper-parameters and seeds, run on this
machine or on Ray, streamed to one results file, and the report over it (docs/sweeps.md).

`sweepfile` reads and checks the TOML sweep file; `planning` turns it into runs (each the
experiment's `Task`); `runs` executes a batch of them; `local` and `ray_backend` schedule the
batches; `output` streams rows to CSV or Parquet and reads them back; `runner` ties these
together, with resume; `reporting` aggregates the rows (bootstrap intervals, interquartile mean)
and `plots` draws them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from shieldlang._lazy import lazy_exports

if TYPE_CHECKING:
    from shieldlang.sweep.output import read_results
    from shieldlang.sweep.reporting import report
    from shieldlang.sweep.runner import prepare, run_sweep
    from shieldlang.sweep.sweepfile import SweepFile, load_sweep, loads_sweep

__all__ = ["SweepFile", "load_sweep", "loads_sweep", "prepare", "read_results", "report", "run_sweep"]

__getattr__ = lazy_exports(
    __name__,
    {
        "SweepFile": "sweepfile",
        "load_sweep": "sweepfile",
        "loads_sweep": "sweepfile",
        "prepare": "runner",
        "read_results": "output",
        "report": "reporting",
        "run_sweep": "runner",
    },
)
