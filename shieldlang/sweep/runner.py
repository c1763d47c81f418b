"""A sweep from start to end: plan, skip what the output already holds, run, stream the rows.

    sweep = load_sweep("examples/sweep.toml")
    outcome = run_sweep(sweep, "results.csv", jobs=2)       # or ray=True, ray_address="auto"

Where the runs execute does not change a row: each run's randomness comes from its own seed
(`compare.seed_streams`), so `--jobs 1`, `--jobs 2` and Ray write the same rows, in the order
they finish.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from shieldlang.errors import DataError
from shieldlang.sweep.output import ResultsWriter, read_results
from shieldlang.sweep.planning import plan_sweep
from shieldlang.sweep.runs import RUN_COLUMN, RunJob, RunRecord, columns, run_batch
from shieldlang.sweep.sweepfile import SweepFile

#: Local batches: at most this many runs, and about this many batches per worker, so the
#: last batches finish close together and the rows stream often.
LOCAL_BATCH_CAP, LOCAL_BATCHES_PER_WORKER = 64, 16
#: Ray batches are larger: Ray's overhead per task is milliseconds, a short run's too.
RAY_BATCH_CAP, RAY_BATCHES_PER_WORKER = 256, 8


def batch_size(runs: int, workers: int, cap: int, per_worker: int) -> int:
    """Runs per batch: enough batches to keep every worker busy to the end, at most `cap`."""
    if runs <= 0:
        return 1
    return max(1, min(cap, math.ceil(runs / (max(1, workers) * per_worker))))


def batches(jobs: list[RunJob], size: int) -> list[list[RunJob]]:
    """Consecutive runs together: they share a variant, compiled once per batch and process."""
    return [jobs[i : i + size] for i in range(0, len(jobs), size)]


def default_output(sweep_path: str) -> str:
    """`sweep.toml` -> `sweep.csv` in the current folder."""
    return Path(sweep_path).stem + ".csv"


@dataclass(frozen=True)
class SweepPlan:
    """A sweep's runs against its output: which are recorded, which remain."""

    sweep: SweepFile
    out: str
    jobs: list[RunJob]
    pending: list[RunJob]
    foreign: int
    """rows in the output that belong to no run of this sweep (an edited spec or sweep file)"""

    @property
    def recorded(self) -> int:
        return len(self.jobs) - len(self.pending)

    @property
    def columns(self) -> tuple[str, ...]:
        return columns(self.sweep.param_names)


def prepare(sweep: SweepFile, out: str | os.PathLike[str]) -> SweepPlan:
    """Plan the sweep (every spec checked and compiled) and find the runs `out` already holds."""
    jobs = plan_sweep(sweep)
    header = columns(sweep.param_names)
    done: set[str] = set()
    out_path = Path(out)
    from shieldlang.sweep.output import journal_path, output_format

    kind = output_format(out_path)
    exists = out_path.exists() and out_path.stat().st_size > 0
    if exists or (kind == "parquet" and journal_path(out_path).exists()):
        results = read_results(out_path)
        if results.columns != header:
            raise DataError(
                "the output holds another sweep's results (its columns: " + ", ".join(results.columns) + ")",
                hint="give another --out, or delete the file to start afresh",
                where=str(out_path),
            )
        done = set(results.data[RUN_COLUMN])
    ids = {job.run_id for job in jobs}
    pending = [job for job in jobs if job.run_id not in done]
    return SweepPlan(sweep, str(out_path), jobs, pending, len(done - ids))


def estimate(plan: SweepPlan, samples: int = 3) -> float:
    """Seconds of one CPU per run: a few of the remaining runs timed in this process, spread
    over the plan (different specs and agents take different times)."""
    pending = plan.pending
    if not pending:
        return 0.0
    count = min(samples, len(pending))
    picks = [pending[(i * len(pending)) // count] for i in range(count)]
    run_batch(picks[:1])  # the first run also imports and compiles: not counted
    start = time.perf_counter()
    run_batch(picks)
    return (time.perf_counter() - start) / count


@dataclass(frozen=True)
class SweepOutcome:
    runs: int
    ran: int
    recorded_before: int
    seconds: float
    workers: int
    where: str
    """`N processes`, `this process` or `Ray (N CPUs)`"""
    busy_seconds: float = 0.0
    """the runs' wall time in their workers, together"""

    @property
    def utilisation(self) -> float:
        """The share of the workers' time spent in runs (1.0: no worker ever waited for work)."""
        return self.busy_seconds / (self.workers * self.seconds) if self.seconds > 0 else 0.0


def run_sweep(
    sweep: SweepFile,
    out: str | os.PathLike[str],
    *,
    jobs: int | None = None,
    ray: bool = False,
    ray_address: str | None = None,
    on_records: Callable[[list[RunRecord]], None] | None = None,
    plan: SweepPlan | None = None,
) -> SweepOutcome:
    """Run every run `out` does not hold yet, appending each batch's rows as it finishes.
    `jobs`: local processes (default: every core); with `ray`, the CPUs of a local Ray it starts."""
    plan = plan if plan is not None else prepare(sweep, out)
    if jobs is not None and (isinstance(jobs, bool) or jobs < 1):
        raise DataError(f"jobs must be at least 1, got {jobs!r}")
    writer = ResultsWriter(out, plan.columns, sweep.curves)
    start = time.perf_counter()
    ran = 0
    busy = [0.0]
    writer.open()
    try:
        if ray:
            from shieldlang.sweep.ray_backend import RaySession

            with RaySession(ray_address, jobs) as session:
                workers = session.cpus()
                size = batch_size(len(plan.pending), workers, RAY_BATCH_CAP, RAY_BATCHES_PER_WORKER)
                where = f"Ray ({workers} CPU{'s' * (workers != 1)})"
                ran = _drain(session.run(batches(plan.pending, size), sweep.curves), writer, on_records, busy)
        else:
            from shieldlang.sweep.local import run_local

            workers = min(jobs if jobs is not None else (os.cpu_count() or 1), max(1, len(plan.pending)))
            size = batch_size(len(plan.pending), workers, LOCAL_BATCH_CAP, LOCAL_BATCHES_PER_WORKER)
            where = "this process" if workers <= 1 else f"{workers} processes"
            ran = _drain(run_local(batches(plan.pending, size), workers, sweep.curves), writer, on_records, busy)
    finally:
        writer.close()
    return SweepOutcome(len(plan.jobs), ran, plan.recorded, time.perf_counter() - start, workers, where, busy[0])


def _drain(
    results: Iterator[list[RunRecord]], writer: ResultsWriter, on_records: Callable[[list[RunRecord]], None] | None, busy: list[float]
) -> int:
    ran = 0
    for records in results:
        writer.write(records)
        ran += len(records)
        busy[0] += sum(r.seconds for r in records)
        if on_records is not None:
            on_records(records)
    return ran
