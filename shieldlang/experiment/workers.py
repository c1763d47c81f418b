"""Worker processes for the experiment: one process per run, watched, and never outliving us.

`concurrent.futures.ProcessPoolExecutor` was the first version. It fails the way a user
notices: a worker killed by a signal breaks the whole pool (every pending run raises
`BrokenProcessPool` and the finished ones are lost with the traceback), a stopped worker
(`kill -STOP`) hangs the parent for ever, and killing the parent leaves the workers running.
Here each run gets its own process (forked on Linux, so it starts with everything imported)
and a pipe for its result, and the parent watches all of them:

- a result is handed on the moment it arrives (the caller streams it to disk);
- a worker that dies (a signal, `os._exit`, out of memory) is reported, and its run is run
  again, `retries` times, then named in the error that ends the experiment once every other
  run has finished;
- a worker stopped for longer than `stopped_grace` seconds (state `T` in `/proc`), or a run
  longer than `run_timeout` seconds, is killed and treated the same way;
- every worker dies with its parent: `prctl(PR_SET_PDEATHSIG, SIGKILL)` on Linux, a watchdog
  thread on `os.getppid()` elsewhere; and when the parent leaves `run_tasks` by any path
  (an error, Ctrl-C), it kills the workers still running.

An exception raised by a run itself (a bad spec, an agent's error) is not a dead worker: it is
raised in the parent as it was raised in the worker, and ends the experiment.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from shieldlang.errors import DataError

TaskT = TypeVar("TaskT")
ResultT = TypeVar("ResultT")

#: Longest a run may take (seconds) before its worker is killed as stuck. Generous: the
#: longest run of the paper's experiment takes a few seconds; a stuck one never ends.
RUN_TIMEOUT = 3600.0

#: How long a worker may stay stopped (SIGSTOP, a suspended job) before it counts as stuck.
STOPPED_GRACE = 30.0

#: How many times a run whose worker died is run again before it is given up.
RETRIES = 1

_POLL_SECONDS = 0.5
_PR_SET_PDEATHSIG = 1


@dataclass
class _Running(Generic[TaskT]):
    task: TaskT
    attempt: int
    process: Any
    receive: Any
    started: float
    stopped_since: float | None = None


def run_tasks(
    tasks: list[TaskT],
    work: Callable[[TaskT], ResultT],
    workers: int,
    *,
    name: Callable[[TaskT], str] = str,
    run_timeout: float | None = None,
    stopped_grace: float | None = None,
    retries: int | None = None,
    warn: Callable[[str], None] | None = None,
    lost_hint: str | None = None,
    what: str = "run",
) -> Iterator[ResultT]:
    """`work(task)` for every task in up to `workers` processes; results in completion order.

    `name(task)` names a run in messages ("L3 seed 2"), `what` says what a task is ("run", a
    sweep's "batch"). `warn(message)` hears about a worker that died and whose task is run
    again (default: a line on stderr). Raises DataError, after every other task has finished,
    naming the tasks that could not be finished (with `lost_hint` as its hint).
    """
    import multiprocessing
    from multiprocessing.connection import wait

    timeout = RUN_TIMEOUT if run_timeout is None else run_timeout
    grace = STOPPED_GRACE if stopped_grace is None else stopped_grace
    attempts_left = RETRIES if retries is None else retries
    say = warn if warn is not None else _warn
    context = multiprocessing.get_context("fork" if sys.platform.startswith("linux") else None)
    queue: deque[tuple[TaskT, int]] = deque((task, 0) for task in tasks)
    running: list[_Running[TaskT]] = []
    lost: list[str] = []
    parent = os.getpid()
    try:
        while queue or running:
            while queue and len(running) < workers:
                task, attempt = queue.popleft()
                receive, send = context.Pipe(duplex=False)
                process = context.Process(target=_worker, args=(work, task, send, parent), daemon=True)
                process.start()
                send.close()
                running.append(_Running(task, attempt, process, receive, time.monotonic()))
            wait([r.receive for r in running] + [r.process.sentinel for r in running], timeout=_POLL_SECONDS)
            now = time.monotonic()
            for run in list(running):
                outcome, reason = _outcome(run, now, timeout, grace)
                if outcome == "running":
                    continue
                running.remove(run)
                _end(run)
                if outcome == "result":
                    yield reason  # type: ignore[misc]
                    continue
                if outcome == "error":
                    raise reason  # type: ignore[misc]
                told = f"the worker of {what} {name(run.task)} {reason}"
                if run.attempt < attempts_left:
                    say(f"{told}; running it again")
                    queue.append((run.task, run.attempt + 1))
                else:
                    tries = run.attempt + 1
                    lost.append(f"{name(run.task)} ({reason}{f', {tries} tries' if tries > 1 else ''})")
    finally:
        for run in running:
            _end(run)
    if lost:
        raise DataError(
            f"{len(lost)} {what}{'s' if len(lost) > 1 else ''} could not be finished: " + "; ".join(lost),
            hint=lost_hint or f"every other {what} finished and was handed on; run the missing ones again (e.g. with --jobs 1)",
        )


def _outcome(run: _Running[Any], now: float, timeout: float, grace: float) -> tuple[str, Any]:
    """("result", value) | ("error", exception) | ("dead", why) | ("running", None)."""
    if run.receive.poll():
        try:
            kind, payload = run.receive.recv()
        except (EOFError, OSError):
            return "dead", _death(run.process)
        except Exception as error:  # a result that does not unpickle: the worker was cut off mid-send
            return "dead", f"sent a result that could not be read ({type(error).__name__})"
        return ("result", payload) if kind == "ok" else ("error", payload)
    if not run.process.is_alive():
        return "dead", _death(run.process)
    if _is_stopped(run.process.pid):
        run.stopped_since = run.stopped_since if run.stopped_since is not None else now
        if now - run.stopped_since >= grace:
            return "dead", f"was stopped (SIGSTOP?) for {grace:g} s and was killed"
    else:
        run.stopped_since = None
    if now - run.started >= timeout:
        return "dead", f"took longer than {timeout:g} s and was killed"
    return "running", None


def _death(process: Any) -> str:
    process.join(1.0)
    code = process.exitcode
    if code is None:
        return "stopped answering"
    if code < 0:
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with status {code} before sending its result"


def _end(run: _Running[Any]) -> None:
    """Make sure the worker is gone (a stopped one needs SIGCONT to die of SIGTERM: SIGKILL)."""
    process = run.process
    if process.is_alive():
        process.kill()
    process.join(5.0)
    run.receive.close()


def _is_stopped(pid: int | None) -> bool:
    """Linux: the process is stopped (`T`) or stopped by a tracer (`t`); elsewhere: unknown."""
    if pid is None:
        return False
    try:
        with open(f"/proc/{pid}/stat", "rb") as handle:
            stat = handle.read()
    except OSError:
        return False
    state = stat[stat.rfind(b")") + 2 : stat.rfind(b")") + 3]
    return state in (b"T", b"t")


def _warn(message: str) -> None:
    sys.stderr.write(f"warning: {message}\n")
    sys.stderr.flush()


def _worker(work: Callable[[Any], Any], task: Any, send: Any, parent: int) -> None:
    """One run in its own process: die with the parent, send ("ok", result) or ("error", exc)."""
    _die_with_parent(parent)
    try:
        message: tuple[str, Any] = ("ok", work(task))
    except BaseException as error:  # the run's own error, raised again in the parent
        message = ("error", error)
    try:
        send.send(message)
    except Exception as error:  # an exception or result that does not pickle
        send.send(("error", DataError(f"a run's {message[0] == 'ok' and 'result' or 'error'} could not be sent back: {error}")))
    finally:
        send.close()


def _die_with_parent(parent: int) -> None:
    """Linux: the kernel kills this process when the parent dies. Elsewhere a daemon thread
    polls `os.getppid()`. Either way, a parent that died before this ran is noticed now."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            _start_watchdog(parent)
    else:
        _start_watchdog(parent)
    if os.getppid() != parent:
        os._exit(1)


def _start_watchdog(parent: int) -> None:
    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="shieldlang-parent-watchdog", daemon=True).start()


__all__ = ["RETRIES", "RUN_TIMEOUT", "STOPPED_GRACE", "run_tasks"]
