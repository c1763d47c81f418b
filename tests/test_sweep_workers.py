"""The sweep's local processes under hostile conditions, as the experiment's are
(tests/test_experiment_workers.py): a worker killed mid-batch is reported and its batch run
again, a batch that cannot be finished is named after every other batch's rows are written (and
a rerun completes the sweep), and no worker outlives a killed `shieldlang sweep`."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from shieldlang.errors import DataError
from shieldlang.sweep import local
from shieldlang.sweep.output import read_results
from shieldlang.sweep.runner import run_sweep
from shieldlang.sweep.sweepfile import load_sweep
from tests.conftest import ROOT
from tests.test_sweep import SMALL, rows_of, write_sweep

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="signals and /proc: Linux")


@pytest.fixture(scope="module")
def serial(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("sweep-workers")
    path = write_sweep(folder, SMALL)
    out = folder / "serial.csv"
    run_sweep(load_sweep(path), out, jobs=1)
    return path, out


def test_a_worker_killed_mid_batch_is_reported_and_its_batch_run_again(
    serial: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    path, reference = serial
    flag = tmp_path / "killed-once"
    real = local.run_batch

    def dies_once(batch: list, curves: bool) -> list:  # type: ignore[type-arg]
        if not flag.exists():
            flag.write_text("x")
            os.kill(os.getpid(), signal.SIGKILL)
        return real(batch, curves)

    monkeypatch.setattr(local, "run_batch", dies_once)  # the forked workers see it
    out = tmp_path / "parallel.csv"
    run_sweep(load_sweep(path), out, jobs=2)
    assert rows_of(out) == rows_of(reference)
    err = capsys.readouterr().err
    assert "warning: the worker of batch 1 of" in err and "was killed by SIGKILL; running it again" in err


def test_a_batch_that_cannot_finish_is_named_after_the_others_are_written(
    serial: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path, reference = serial
    sweep = load_sweep(path)
    real = local.run_batch
    doomed: list[str] = []

    def always_dies(batch: list, curves: bool) -> list:  # type: ignore[type-arg]
        if batch and batch[0].run_id == doomed[0]:
            os._exit(3)
        return real(batch, curves)

    from shieldlang.sweep.runner import LOCAL_BATCH_CAP, LOCAL_BATCHES_PER_WORKER, batch_size, batches, prepare

    out = tmp_path / "partial.csv"
    plan = prepare(sweep, out)
    size = batch_size(len(plan.pending), 2, LOCAL_BATCH_CAP, LOCAL_BATCHES_PER_WORKER)
    groups = batches(plan.pending, size)
    doomed.append(groups[1][0].run_id)
    monkeypatch.setattr(local, "run_batch", always_dies)
    with pytest.raises(DataError) as info:
        run_sweep(sweep, out, jobs=2, plan=plan)
    message = str(info.value)
    assert "1 batch could not be finished: 2 of" in message and "exited with status 3" in message and "2 tries" in message
    assert "run the sweep again" in message
    written = read_results(out).data["run"]
    assert len(written) == len(plan.pending) - len(groups[1])  # every other batch's rows
    monkeypatch.setattr(local, "run_batch", real)
    run_sweep(sweep, out, jobs=2)
    assert rows_of(out) == rows_of(reference)


def _processes_running(marker: str) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            if marker.encode() in (entry / "cmdline").read_bytes():
                found.append(int(entry.name))
        except OSError:
            continue
    return found


def test_no_worker_outlives_a_killed_sweep(tmp_path: Path) -> None:
    path = write_sweep(tmp_path, SMALL.replace("seeds = 2", "seeds = 8").replace("episodes = 12", "episodes = 400"), "orphans.toml")
    out = tmp_path / "orphans.csv"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    process = subprocess.Popen(
        [sys.executable, "-m", "shieldlang", "sweep", str(path), "--out", str(out), "--jobs", "2", "-q"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    marker = str(path)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(_processes_running(marker)) < 3:
        time.sleep(0.05)
    assert len(_processes_running(marker)) >= 3, "the sweep never started its workers"
    process.kill()  # the parent only: its workers must follow it
    process.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and _processes_running(marker):
        time.sleep(0.1)
    assert _processes_running(marker) == []
