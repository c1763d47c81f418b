"""Running batches of sweep runs on this machine: in this process, or one process per core.

Several processes share the experiment's watched workers (`experiment.workers.run_tasks`), so a
sweep holds up the way `experiment --jobs N` does: long-lived worker processes, forked once
with everything imported, take one batch at a time; a batch's rows are handed on (and written)
the moment it finishes; a worker killed by a signal, out of memory or stopped (SIGSTOP) for long
is reported, and its batch is run again once in a fresh worker, then named in the error that ends the sweep after every other batch
has finished (a rerun of the sweep then runs only what is missing); and no worker outlives the
sweep (PR_SET_PDEATHSIG on Linux, a watchdog elsewhere, and every worker killed when the sweep
ends by any path).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from functools import partial

from shieldlang.sweep.runs import RunJob, RunRecord, run_batch

#: A sweep's batch can hold 64 runs of up to thousands of episodes: longer than one experiment run.
BATCH_TIMEOUT = 6 * 3600.0

LOST_HINT = "every other batch finished and its rows are written; run the sweep again: it runs only the missing runs"


def run_local(
    batches: list[list[RunJob]],
    workers: int,
    curves: bool,
    *,
    warn: Callable[[str], None] | None = None,
    retries: int | None = None,
    stopped_grace: float | None = None,
) -> Iterator[list[RunRecord]]:
    """Each batch's records as it finishes (completion order); in this process when `workers`
    is 1. Batches are started as workers free up, so no core waits while runs remain."""
    if workers <= 1:
        for batch in batches:
            yield run_batch(batch, curves)
        return
    from shieldlang.experiment.workers import run_tasks

    numbered = list(enumerate(batches))
    yield from run_tasks(
        numbered,
        partial(_run_numbered, curves=curves),
        workers,
        name=partial(_batch_name, total=len(batches)),
        run_timeout=BATCH_TIMEOUT,
        stopped_grace=stopped_grace,
        retries=retries,
        warn=warn,
        lost_hint=LOST_HINT,
        what="batch",
    )


def _run_numbered(numbered: tuple[int, list[RunJob]], curves: bool) -> list[RunRecord]:
    return run_batch(numbered[1], curves)


def _batch_name(numbered: tuple[int, list[RunJob]], total: int) -> str:
    index, batch = numbered
    first = batch[0].run_id if batch else "-"
    return f"{index + 1} of {total} ({len(batch)} run{'s' if len(batch) != 1 else ''}, first {first})"
