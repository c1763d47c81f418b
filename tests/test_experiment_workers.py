"""The experiment's worker processes under hostile conditions: killed (-9, -TERM, -SEGV),
stopped (-STOP), too slow, or orphaned by a killed parent. Finished runs are never lost, a dead
worker is reported and its run run again or named, and no worker outlives its parent."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from shieldlang.errors import DataError
from shieldlang.experiment.workers import run_tasks
from tests.conftest import ROOT

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="signals and /proc: Linux")


def _slow_square(task: tuple[int, float]) -> int:
    number, seconds = task
    time.sleep(seconds)
    return number * number


def _failing(task: int) -> int:
    if task == 2:
        raise DataError("run 2 has a bad spec")
    return task


def _children() -> list[int]:
    import multiprocessing

    return [p.pid for p in multiprocessing.active_children() if p.pid is not None]


def _signal_first_child(signum: int, after: float = 0.3) -> threading.Thread:
    """In a thread: wait until a worker runs, then send it `signum`."""

    def act() -> None:
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            children = _children()
            if children:
                time.sleep(after)
                os.kill(children[0], signum)
                return
            time.sleep(0.02)

    thread = threading.Thread(target=act, daemon=True)
    thread.start()
    return thread


@pytest.fixture
def _quiet_faults() -> Iterator[None]:
    """pytest's faulthandler, inherited by a forked worker, would print a dump for SIGSEGV."""
    import faulthandler

    enabled = faulthandler.is_enabled()
    faulthandler.disable()
    yield
    if enabled:
        faulthandler.enable()


@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGTERM, signal.SIGSEGV])
def test_a_killed_worker_is_reported_and_its_run_run_again(signum: int, _quiet_faults: None) -> None:
    warnings: list[str] = []
    thread = _signal_first_child(signum)
    tasks = [(n, 1.0) for n in range(4)]
    results = list(run_tasks(tasks, _slow_square, 2, name=lambda t: f"run {t[0]}", warn=warnings.append))
    thread.join()
    assert sorted(results) == [0, 1, 4, 9]
    assert len(warnings) == 1 and f"was killed by {signal.Signals(signum).name}; running it again" in warnings[0]


def test_a_run_that_dies_every_time_is_named_after_the_others_finish() -> None:
    thread = _signal_first_child(signal.SIGKILL)
    finished: list[int] = []
    with pytest.raises(DataError, match=r"1 run could not be finished: run \d \(was killed by SIGKILL\)"):
        for result in run_tasks([(n, 1.0) for n in range(4)], _slow_square, 2, name=lambda t: f"run {t[0]}", retries=0):
            finished.append(result)
    thread.join()
    assert len(finished) == 3  # every other run was handed on as it finished


def test_a_stopped_worker_times_out_with_a_message() -> None:
    warnings: list[str] = []
    thread = _signal_first_child(signal.SIGSTOP)
    start = time.monotonic()
    results = list(run_tasks([(n, 1.0) for n in range(3)], _slow_square, 2, stopped_grace=1.0, warn=warnings.append))
    thread.join()
    assert sorted(results) == [0, 1, 4]
    assert len(warnings) == 1 and "was stopped (SIGSTOP?) for 1 s and was killed; running it again" in warnings[0]
    assert time.monotonic() - start < 20
    assert _children() == []


def test_a_run_longer_than_the_timeout_is_killed_and_named() -> None:
    with pytest.raises(DataError, match=r"took longer than 0.5 s and was killed, 2 tries"):
        list(run_tasks([(1, 30.0)], _slow_square, 2, run_timeout=0.5, retries=1, warn=lambda _: None))
    assert _children() == []


def test_a_runs_own_error_ends_the_experiment_and_no_worker_is_left() -> None:
    with pytest.raises(DataError, match="run 2 has a bad spec"):
        list(run_tasks([0, 1, 2, 3], _failing, 2))
    assert _children() == []


def test_the_experiment_survives_a_killed_worker(tmp_path: Path) -> None:
    """`run_experiment --jobs 2`: every run is in the result, in the order asked for."""
    from shieldlang.experiment.compare import CsvStream, run_experiment
    from shieldlang.lang.loading import load_builtin

    stream = CsvStream(tmp_path / "runs.csv")
    thread = _signal_first_child(signal.SIGKILL, after=0.05)
    result = run_experiment(load_builtin("paper"), "none,L3", seeds=3, episodes=3000, jobs=2, on_run=stream)
    stream.close()
    thread.join()
    assert [r.seed for r in result.runs["none"]] == [0, 1, 2] and [r.seed for r in result.runs["L3"]] == [0, 1, 2]
    assert stream.runs == 6 and len((tmp_path / "runs.csv").read_text().splitlines()) == 1 + 6 * 3000


def _descendants(pid: int) -> list[int]:
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_bytes()
            except OSError:
                continue
            if int(stat[stat.rfind(b")") + 2 :].split()[1]) == pid:
                found.append(int(entry))
    return found


def test_workers_die_with_a_killed_parent(tmp_path: Path) -> None:
    command = [sys.executable, "-m", "shieldlang", "experiment", "--seeds", "4", "--episodes", "200000", "--jobs", "2", "-q"]
    parent = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 30
        children: list[int] = []
        while time.monotonic() < deadline and len(children) < 2:
            children = _descendants(parent.pid)
            time.sleep(0.1)
        assert len(children) == 2, "the experiment did not start its workers"
        parent.kill()
        parent.wait()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(_alive(pid) for pid in children):
            time.sleep(0.1)
        assert not any(_alive(pid) for pid in children), "a worker outlived its parent"
    finally:
        if parent.poll() is None:
            parent.kill()


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_bytes()
    except OSError:
        return False
    return state[state.rfind(b")") + 2 : state.rfind(b")") + 3] != b"Z"


def test_cli_experiment_with_a_killed_worker_writes_every_run(tmp_path: Path) -> None:
    out = tmp_path / "out.csv"
    command = [sys.executable, "-m", "shieldlang", "experiment", "--compare", "none,L3", "--seeds", "2", "--episodes", "4000"]
    command += ["--jobs", "2", "-q", "--csv", str(out)]
    process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not _descendants(process.pid):
        time.sleep(0.02)
    time.sleep(0.1)
    for pid in _descendants(process.pid)[:1]:
        os.kill(pid, signal.SIGKILL)
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == 0, stderr
    assert "Traceback" not in stderr and "was killed by SIGKILL; running it again" in stderr
    assert len(out.read_text().splitlines()) == 1 + 4 * 4000


def test_a_bad_output_path_fails_before_the_run(tmp_path: Path) -> None:
    from tests.conftest import run_shieldlang

    blocker = tmp_path / "file"
    blocker.write_text("x")
    read_only = tmp_path / "read-only.csv"
    read_only.write_text("")
    read_only.chmod(0o444)
    cases: list[tuple[list[str], str]] = [
        (["experiment", "--csv", str(tmp_path / "no" / "x.csv")], "no such folder"),
        (["experiment", "--csv", str(blocker / "x.csv")], "is not a folder"),
        (["experiment", "--csv", str(tmp_path)], "is a directory"),
        (["experiment", "--csv", str(tmp_path / ("x" * 300))], "file name is too long"),
        (["experiment", "--plot", str(tmp_path / "no" / "x.png")], "no such folder"),
        (["run", "--summary-json", str(tmp_path / "no" / "s.json")], "cannot write the summary: no such folder"),
        (["run", "--summary-json", str(blocker / "s.json")], "is not a folder"),
    ]
    if os.geteuid() != 0:  # root may write anything
        cases.append((["experiment", "--csv", str(read_only)], "the file is not writable"))
    for args, words in cases:
        start = time.monotonic()
        result = run_shieldlang(*args, "--episodes", "100000")
        assert result.returncode == 1 and words in result.stderr, (args, result.stderr)
        assert "Traceback" not in result.stderr
        assert time.monotonic() - start < 20, "the check came after the run"
