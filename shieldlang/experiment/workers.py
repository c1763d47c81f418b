"""Worker processes for the experiment and the local sweep: long-lived, watched, and never outliving us.

`concurrent.futures.ProcessPoolExecutor` was the first version. It fails the way a user
notices: a worker killed by a signal breaks the whole pool (every pending run raises
`BrokenProcessPool` and the finished ones are lost with the traceback), a stopped worker
(`kill -STOP`) hangs the parent for ever, and killing the parent leaves the workers running.
The second version forked one process per run; its robustness is kept here, but forking a
parent that has numpy and the compiler loaded costs about 10 ms a run in the parent and as much
again in the child (copied page tables and pages, the exit), a third of a paper run's 20 ms.

So `run_tasks` forks `workers` processes once (on Linux, so each starts with everything
imported and every task in memory) and hands each one task at a time over its own pipe: the
task's index goes out, the result comes back, and the next index goes out before the result is
handed on, so a worker never waits for the caller. The parent watches every worker:

- a result is handed on the moment it arrives (the caller streams it to disk);
- a worker that dies (a signal, `os._exit`, out of memory) is reported, and the task it was
  running is run again in a fresh worker, `retries` times, then named in the error that ends
  the experiment once every other task has finished; the results it sent before are kept;
- a worker stopped for longer than `stopped_grace` seconds (state `T` in `/proc`), or a task
  running longer than `run_timeout` seconds, is killed and treated the same way;
- every worker dies with its parent: `prctl(PR_SET_PDEATHSIG, SIGKILL)` on Linux, a watchdog
  thread on `os.getppid()` elsewhere, and a worker whose pipe closes exits; and when the
  parent leaves `run_tasks` by any path (an error, Ctrl-C), it kills the workers still running.

An exception raised by a task itself (a bad spec, an agent's error) is not a dead worker: it is
raised in the parent as it was raised in the worker, and ends the experiment.

A worker runs many tasks, so a task must not depend on what an earlier task in the same process
left behind; the experiment's runs do not (each seeds its own generators, and `--jobs 1` runs
them all in one process with the same rows). Caches survive from task to task, on purpose.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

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
class _Worker:
    """One worker process, the parent's end of its pipe, and the task it is running."""

    process: Any
    connection: Any
    task: int = -1
    attempt: int = 0
    started: float = 0.0
    stopped_since: float | None = None

    def assign(self, task: int, attempt: int) -> None:
        self.task, self.attempt, self.started, self.stopped_since = task, attempt, time.monotonic(), None
        try:
            self.connection.send(task)
        except OSError:  # it died since its last result: the sentinel says so on the next wait
            pass


def run_tasks(
    tasks: Sequence[TaskT],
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
    forking = sys.platform.startswith("linux")
    context = multiprocessing.get_context("fork" if forking else None)
    items = list(tasks)
    pending: deque[tuple[int, int]] = deque((index, 0) for index in range(len(items)))
    size = max(1, min(workers, len(items)))
    busy: list[_Worker] = []  # every worker here is running a task
    done: list[_Worker] = []  # told to stop; reaped at the end
    lost: list[str] = []
    parent = os.getpid()
    try:
        while pending or busy:
            while pending and len(busy) < size:
                worker = _start(context, work, items, [w.connection for w in busy + done] if forking else [], parent)
                busy.append(worker)
                worker.assign(*pending.popleft())
            wait([w.connection for w in busy] + [w.process.sentinel for w in busy], timeout=_POLL_SECONDS)
            now = time.monotonic()
            for worker in list(busy):
                outcome, payload = _outcome(worker, now, timeout, grace)
                if outcome == "running":
                    continue
                if outcome == "result":
                    if pending:  # the next task goes out before the caller sees this result
                        worker.assign(*pending.popleft())
                    else:
                        busy.remove(worker)
                        _stop(worker)
                        done.append(worker)
                    yield payload
                    continue
                if outcome == "error":
                    raise payload
                busy.remove(worker)
                _end(worker)
                task = items[worker.task]
                told = f"the worker of {what} {name(task)} {payload}"
                if worker.attempt < attempts_left:
                    say(f"{told}; running it again")
                    pending.append((worker.task, worker.attempt + 1))
                else:
                    tries = worker.attempt + 1
                    lost.append(f"{name(task)} ({payload}{f', {tries} tries' if tries > 1 else ''})")
    finally:
        for worker in busy:
            _end(worker)
        for worker in done:
            _end(worker, grace=1.0)
    if lost:
        raise DataError(
            f"{len(lost)} {what}{'s' if len(lost) > 1 else ''} could not be finished: " + "; ".join(lost),
            hint=lost_hint or f"every other {what} finished and was handed on; run the missing ones again (e.g. with --jobs 1)",
        )


def _start(context: Any, work: Callable[[Any], Any], items: list[Any], others: list[Any], parent: int) -> _Worker:
    """Fork one worker. It closes its copies of the parent's ends of every pipe (its own and
    the other workers'), so each worker sees its pipe close when the parent closes it or dies."""
    connection, child = context.Pipe(duplex=True)
    process = context.Process(target=_serve, args=(work, items, child, [connection, *others], parent), daemon=True)
    process.start()
    child.close()
    return _Worker(process, connection)


def _outcome(worker: _Worker, now: float, timeout: float, grace: float) -> tuple[str, Any]:
    """("result", value) | ("error", exception) | ("dead", why) | ("running", None)."""
    if worker.connection.poll():
        try:
            kind, task, payload = worker.connection.recv()
        except (EOFError, OSError):
            return "dead", _death(worker.process)
        except Exception as error:  # a result that does not unpickle: the worker was cut off mid-send
            return "dead", f"sent a result that could not be read ({type(error).__name__})"
        if task != worker.task:
            return "dead", f"answered for task {task} while running task {worker.task}"
        return ("result", payload) if kind == "ok" else ("error", payload)
    if not worker.process.is_alive():
        return "dead", _death(worker.process)
    if _is_stopped(worker.process.pid):
        worker.stopped_since = worker.stopped_since if worker.stopped_since is not None else now
        if now - worker.stopped_since >= grace:
            return "dead", f"was stopped (SIGSTOP?) for {grace:g} s and was killed"
    else:
        worker.stopped_since = None
    if now - worker.started >= timeout:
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


def _stop(worker: _Worker) -> None:
    """No task left for this worker: tell it to exit (it may already be gone)."""
    try:
        worker.connection.send(None)
    except OSError:
        pass


def _end(worker: _Worker, grace: float = 0.0) -> None:
    """Make sure the worker is gone: one told to stop gets `grace` seconds to exit, then (as
    a running one at once) SIGKILL, which also ends a stopped process (SIGTERM would wait for
    a SIGCONT)."""
    process = worker.process
    if grace > 0:
        process.join(grace)
    if process.is_alive():
        process.kill()
    process.join(5.0)
    worker.connection.close()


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


def _serve(work: Callable[[Any], Any], items: list[Any], connection: Any, inherited: list[Any], parent: int) -> None:
    """A worker: die with the parent, then run each task index that arrives and send back
    ("ok", index, result) or ("error", index, exception), until told to stop (None) or the
    pipe closes."""
    _die_with_parent(parent)
    _leave_ctrl_c_to_the_parent()
    for other in inherited:
        other.close()
    while True:
        try:
            index = connection.recv()
        except (EOFError, OSError):
            return
        if index is None:
            return
        try:
            message: tuple[str, int, Any] = ("ok", index, work(items[index]))
        except BaseException as error:  # the task's own error, raised again in the parent
            message = ("error", index, error)
        try:
            connection.send(message)
        except Exception as error:  # an exception or result that does not pickle
            what = "result" if message[0] == "ok" else "error"
            connection.send(("error", index, DataError(f"a {what} could not be sent back: {error}")))


class Helper:
    """One process forked early, which runs `warm()` at once (slow imports, on the core the
    parent leaves idle while it loads and plans) and later at most one call, so that call finds
    everything imported. `submit(function, *args)` hands the call over and returns at once;
    `result()` waits for it. A helper only ever saves time: where it cannot fork (not Linux),
    died (a warning says how), stopped for longer than `stopped_grace` or answers with something
    unreadable, the call runs in this process instead. It dies with the parent, as a worker does,
    and `result` or `close` ends it."""

    def __init__(self, warm: Callable[[], None], *, what: str = "helper", warn: Callable[[str], None] | None = None) -> None:
        self.what = what
        self._warn = warn if warn is not None else _warn
        self._process: Any = None
        self._connection: Any = None
        self._request: tuple[Callable[..., Any], tuple[Any, ...]] | None = None
        self._sent = False
        if not sys.platform.startswith("linux"):
            return
        import multiprocessing

        context = multiprocessing.get_context("fork")
        connection, child = context.Pipe(duplex=True)
        try:
            process = context.Process(target=_help, args=(warm, child, connection, os.getpid()), daemon=True)
            process.start()
        except OSError:  # no memory or no process slot for a fork: do without
            connection.close()
            return
        finally:
            child.close()
        self._process, self._connection = process, connection

    def call(self, function: Callable[..., ResultT], *args: Any) -> ResultT:
        """`submit` and `result` in one."""
        self.submit(function, *args)
        return self.result()  # type: ignore[no-any-return]

    def submit(self, function: Callable[..., Any], *args: Any) -> None:
        """Start `function(*args)` in the helper (a top-level function: it travels by name)."""
        if self._request is not None:
            raise RuntimeError("a helper takes one call")
        self._request = (function, args)
        if self._process is None:
            return
        try:
            self._connection.send(self._request)
            self._sent = True
        except (EOFError, OSError):
            self._warn(f"the {self.what} process {_death(self._process)}; doing its work here")
            self.close()
        except Exception as error:  # arguments that do not pickle
            self._warn(f"the {self.what} process could not be given its work ({type(error).__name__}: {error}); doing it here")
            self.close()

    def result(self, stopped_grace: float | None = None) -> Any:
        """The submitted call's value (its exception raised here); run here if the helper
        could not do it."""
        if self._request is None:
            raise RuntimeError("nothing was submitted")
        function, args = self._request
        reply = self._reply(STOPPED_GRACE if stopped_grace is None else stopped_grace) if self._sent else None
        if reply is None:
            return function(*args)
        kind, payload = reply
        if kind == "error":
            raise payload
        return payload

    def _reply(self, grace: float) -> tuple[str, Any] | None:
        process, connection = self._process, self._connection
        stopped_since: float | None = None
        try:
            while not connection.poll(_POLL_SECONDS):
                if not process.is_alive():
                    self._warn(f"the {self.what} process {_death(process)}; doing its work here")
                    return None
                if _is_stopped(process.pid):
                    now = time.monotonic()
                    stopped_since = stopped_since if stopped_since is not None else now
                    if now - stopped_since >= grace:
                        self._warn(f"the {self.what} process was stopped (SIGSTOP?) for {grace:g} s and was killed; doing its work here")
                        return None
                else:
                    stopped_since = None
            kind, payload = connection.recv()
            return str(kind), payload
        except (EOFError, OSError):
            self._warn(f"the {self.what} process {_death(process)}; doing its work here")
            return None
        except Exception as error:  # a reply that does not unpickle
            self._warn(f"the {self.what} process answered with something unreadable ({type(error).__name__}); doing its work here")
            return None
        finally:
            self.close()

    def close(self) -> None:
        """End the helper at once (it holds nothing worth waiting for)."""
        process, self._process = self._process, None
        if process is None:
            return
        if process.is_alive():
            process.kill()
        process.join(5.0)
        self._connection.close()


def _help(warm: Callable[[], None], connection: Any, parent_end: Any, parent: int) -> None:
    """A helper: die with the parent, warm up, then answer one (function, args) request."""
    _die_with_parent(parent)
    _leave_ctrl_c_to_the_parent()
    parent_end.close()
    try:
        warm()
    except BaseException:  # the call meets the same error and reports it where it belongs
        pass
    try:
        request = connection.recv()
    except (EOFError, OSError):
        return
    function, args = request
    try:
        message: tuple[str, Any] = ("ok", function(*args))
    except BaseException as error:
        message = ("error", error)
    try:
        connection.send(message)
    except Exception as error:  # an exception or result that does not pickle
        connection.send(("error", DataError(f"the {'result' if message[0] == 'ok' else 'error'} could not be sent back: {error}")))


def _leave_ctrl_c_to_the_parent() -> None:
    """Ctrl-C reaches the whole process group; the parent's KeyboardInterrupt ends every worker
    and helper, so one waiting for work must not print a KeyboardInterrupt traceback of its own."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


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


__all__ = ["RETRIES", "RUN_TIMEOUT", "STOPPED_GRACE", "Helper", "run_tasks"]
