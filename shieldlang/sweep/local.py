"""Running batches of sweep runs on this machine: in this process, or one process per core."""

from __future__ import annotations

from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait

from shieldlang.sweep.runs import RunJob, RunRecord, run_batch


def run_local(batches: list[list[RunJob]], workers: int, curves: bool) -> Iterator[list[RunRecord]]:
    """Each batch's records as it finishes (completion order); in this process when `workers`
    is 1. Every batch is submitted at once: the pool hands them out as workers free up, so no
    core waits while runs remain."""
    if workers <= 1:
        for batch in batches:
            yield run_batch(batch, curves)
        return
    import multiprocessing
    import sys

    # fork on Linux: the workers start with numpy, gymnasium and the agents already imported.
    context = multiprocessing.get_context("fork" if sys.platform.startswith("linux") else None)
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=context)
    try:
        pending: set[Future[list[RunRecord]]] = {pool.submit(run_batch, batch, curves) for batch in batches}
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                yield future.result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
