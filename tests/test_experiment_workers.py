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
from hypothesis import given, settings
from hypothesis import strategies as st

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


# ------------------------------------------------------------------ long-lived workers


def _pid_of(task: int) -> tuple[int, int]:
    return task, os.getpid()


def test_workers_are_forked_once_and_run_many_tasks() -> None:
    results = list(run_tasks(list(range(30)), _pid_of, 2))
    assert sorted(task for task, _ in results) == list(range(30))
    pids = {pid for _, pid in results}
    assert len(pids) <= 2 and os.getpid() not in pids
    assert _children() == []


def _dies_once_at_five(task: tuple[int, str]) -> tuple[int, int]:
    number, flag = task
    if number == 5 and not os.path.exists(flag):
        Path(flag).write_text("x")
        os.kill(os.getpid(), signal.SIGKILL)
    return number, os.getpid()


def test_a_killed_workers_earlier_results_are_kept_and_only_its_current_task_runs_again(tmp_path: Path) -> None:
    warnings: list[str] = []
    flag = str(tmp_path / "killed")
    tasks = [(n, flag) for n in range(12)]
    results = list(run_tasks(tasks, _dies_once_at_five, 2, name=lambda t: f"run {t[0]}", warn=warnings.append))
    assert sorted(number for number, _ in results) == list(range(12))  # each exactly once
    assert warnings == ["the worker of run run 5 was killed by SIGKILL; running it again"]
    assert len({pid for _, pid in results}) == 3  # two workers, and the one that replaced the dead one
    assert _children() == []


def _square(task: int) -> int:
    return task * task


@settings(max_examples=15, deadline=None)
@given(tasks=st.lists(st.integers(-1000, 1000), max_size=12), workers=st.integers(1, 4))
def test_every_task_is_run_exactly_once_whatever_the_workers(tasks: list[int], workers: int) -> None:
    assert sorted(run_tasks(tasks, _square, workers)) == sorted(t * t for t in tasks)


def _unpicklable(task: int) -> object:
    return (lambda: task) if task == 1 else task


def test_a_result_that_cannot_be_sent_back_is_an_error_in_the_parent() -> None:
    with pytest.raises(DataError, match="a result could not be sent back"):
        list(run_tasks([0, 1, 2], _unpicklable, 2))
    assert _children() == []


def test_a_long_task_does_not_hold_up_the_other_worker() -> None:
    """One worker on a slow task, the other takes every quick one as it frees up."""
    start = time.monotonic()
    results = list(run_tasks([(0, 1.5)] + [(n, 0.05) for n in range(1, 11)], _slow_square, 2))
    assert sorted(results) == sorted(n * n for n in range(11))
    assert results[-1] == 0  # the slow one came last: the quick ones did not wait for it
    assert time.monotonic() - start < 15


# ------------------------------------------------------------------ the helper process


def _helper_pid(*numbers: int) -> tuple[int, int]:
    return sum(numbers), os.getpid()


def _raises_data_error() -> None:
    raise DataError("the picture cannot be drawn", hint="a hint")


def _sleep_then_pid(seconds: float) -> int:
    time.sleep(seconds)
    return os.getpid()


def _warmed() -> int:
    return int(os.environ.get("SHIELDLANG_TEST_WARM", "0"))


def _warm() -> None:
    os.environ["SHIELDLANG_TEST_WARM"] = "1"


def test_a_helper_runs_its_call_in_its_own_warmed_process() -> None:
    from shieldlang.experiment.workers import Helper

    helper = Helper(_warm)
    assert helper.call(_helper_pid, 2, 3)[0] == 5
    helper = Helper(_warm)
    total, pid = helper.call(_helper_pid, 1)
    assert total == 1 and pid != os.getpid()
    assert Helper(_warm).call(_warmed) == 1 and "SHIELDLANG_TEST_WARM" not in os.environ
    assert _children() == []


def test_a_helpers_error_is_raised_in_the_parent() -> None:
    from shieldlang.experiment.workers import Helper

    with pytest.raises(DataError, match="the picture cannot be drawn") as info:
        Helper(_warm).call(_raises_data_error)
    assert "a hint" in str(info.value)
    assert _children() == []


@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGSTOP])
def test_a_killed_or_stopped_helper_is_replaced_by_this_process(signum: int) -> None:
    from shieldlang.experiment.workers import Helper

    warnings: list[str] = []
    helper = Helper(_warm, what="plot", warn=warnings.append)
    helper.submit(_sleep_then_pid, 0.5)
    os.kill(_children()[0], signum)
    assert helper.result(stopped_grace=0.5) == os.getpid()  # done here instead
    told = "was killed by SIGKILL" if signum == signal.SIGKILL else "was stopped (SIGSTOP?) for 0.5 s and was killed"
    assert len(warnings) == 1 and warnings[0].startswith(f"the plot process {told}") and "doing its work here" in warnings[0]
    assert _children() == []


def test_a_closed_helper_is_gone_and_an_unused_one_costs_nothing() -> None:
    from shieldlang.experiment.workers import Helper

    helper = Helper(_warm)
    helper.close()
    assert _children() == []
    with pytest.raises(RuntimeError, match="nothing was submitted"):
        helper.result()
    helper.submit(_helper_pid, 4)
    assert helper.result() == (4, os.getpid())  # closed before the call: done here


def test_the_plot_process_dies_with_a_killed_parent(tmp_path: Path) -> None:
    command = [sys.executable, "-m", "shieldlang", "experiment", "--seeds", "4", "--episodes", "200000", "--jobs", "2", "-q"]
    command += ["--plot", str(tmp_path / "out.png")]
    parent = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 30
        children: list[int] = []
        while time.monotonic() < deadline and len(children) < 3:
            children = _descendants(parent.pid)
            time.sleep(0.1)
        assert len(children) == 3, "the experiment did not start its plot process and its workers"
        parent.kill()
        parent.wait()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(_alive(pid) for pid in children):
            time.sleep(0.1)
        assert not any(_alive(pid) for pid in children), "a child outlived its parent"
        assert not (tmp_path / "out.png").exists()
    finally:
        if parent.poll() is None:
            parent.kill()


def test_the_plot_drawn_by_the_helper_is_the_plot_drawn_here(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from shieldlang.experiment.compare import run_experiment
    from shieldlang.experiment.plots import plot_experiment, plot_helper
    from shieldlang.lang.loading import load_builtin

    result = run_experiment(load_builtin("paper"), "none,north", seeds=2, episodes=20, jobs=1)
    plot_experiment(result, tmp_path / "here.png")
    helper = plot_helper()
    plot_experiment(result, tmp_path / "there.png", helper=helper)
    helper.result()
    assert (tmp_path / "there.png").read_bytes() == (tmp_path / "here.png").read_bytes()
    assert _children() == []


def test_ctrl_c_ends_the_experiment_its_workers_and_its_plot_process_without_a_traceback(tmp_path: Path) -> None:
    out = tmp_path / "out.csv"
    command = [sys.executable, "-m", "shieldlang", "experiment", "--seeds", "6", "--episodes", "3000", "--jobs", "2", "-q"]
    command += ["--csv", str(out), "--plot", str(tmp_path / "out.png")]
    process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not out.exists() or out.read_text().count("\n") < 2):
        time.sleep(0.02)
    children = _descendants(process.pid)
    os.killpg(process.pid, signal.SIGINT)  # what Ctrl-C sends: the whole process group
    _, err = process.communicate(timeout=60)
    assert "Traceback" not in err, err
    if process.returncode == 130:
        assert err.rstrip().endswith("interrupted")
    else:  # finished before the signal arrived
        assert process.returncode == 0
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(pid) for pid in children):
        time.sleep(0.1)
    assert not any(_alive(pid) for pid in children)
