"""`shieldlang sweep` and `shieldlang report`: the sweep file, planning, identical rows for any
number of processes, resume after a kill, Parquet, the report's statistics against brute-force
references, and the report reproducing `shieldlang experiment`'s numbers for the same runs."""

from __future__ import annotations

import csv
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from shieldlang.cli.app import main
from shieldlang.errors import DataError, SpecError
from shieldlang.sweep.output import ResultsWriter, curves_path, journal_path, read_curves, read_results
from shieldlang.sweep.planning import plan_sweep
from shieldlang.sweep.reporting import bootstrap_band, bootstrap_interval, iqm, report
from shieldlang.sweep.runner import prepare, run_sweep
from shieldlang.sweep.runs import columns
from shieldlang.sweep.sweepfile import load_sweep, loads_sweep
from tests.conftest import ROOT, assert_no_traceback, run_shieldlang

SPECS = ROOT / "specs"


def write_sweep(folder: Path, body: str, name: str = "sweep.toml") -> Path:
    path = folder / name
    path.write_text(body)
    return path


SMALL = f"""
specs = ["{SPECS / "paper_clockwise.shield"}", "{SPECS / "household.shield"}"]
conditions = ["none", "L1", "north"]
agents = ["q-learning", "sarsa"]
seeds = 2
episodes = 12
curves = true
[params]
learning_rate = [0.2, 0.5]
"""


def rows_of(path: Path) -> list[tuple[str, ...]]:
    """The rows of a results CSV, sorted (the order runs finish in is free)."""
    with open(path, newline="") as handle:
        reader = csv.reader(handle)
        next(reader)
        return sorted(tuple(r) for r in reader)


def lines_of(path: Path) -> list[str]:
    return sorted(path.read_text().splitlines()[1:])


# ---------------------------------------------------------------------- the sweep file


def test_the_example_sweep_file_loads_and_counts_its_runs() -> None:
    sweep = load_sweep(ROOT / "examples" / "sweep.toml")
    assert sweep.specs == ("../specs/paper_clockwise.shield", "../specs/household.shield")
    assert sweep.size() == 2 * 3 * 2 * 2 * 5
    assert len(plan_sweep(sweep)) == sweep.size()


def test_globs_are_read_relative_to_the_sweep_file(tmp_path: Path) -> None:
    (tmp_path / "maps").mkdir()
    for name in ("paper_north.shield", "paper_south.shield"):
        (tmp_path / "maps" / name).write_text((SPECS / name).read_text())
    path = write_sweep(tmp_path, 'specs = ["maps/paper_*.shield"]\nconditions = ["none"]\nseeds = [3, 1, 3]\n')
    sweep = load_sweep(path)
    assert sweep.specs == ("maps/paper_north.shield", "maps/paper_south.shield")
    assert sweep.seeds == (3, 1)
    assert sweep.episodes == 300 and sweep.agents == ("q-learning",)


def test_aliases_are_canonical(tmp_path: Path) -> None:
    sweep = loads_sweep(
        f'specs = ["{SPECS / "paper_north.shield"}"]\nconditions = ["baseline", "counterclockwise"]\nagents = ["Q", "double_q"]\n',
        str(tmp_path / "s.toml"),
    )
    assert sweep.conditions == ("none", "anticlockwise")
    assert sweep.agents == ("q-learning", "double-q")


@pytest.mark.parametrize(
    "body, line, message, hint",
    [
        ('specs = ["x"]\nconditons = ["none"]\n', 2, "unknown key `conditons`", "did you mean `conditions`?"),
        ('specs = ["{spec}"]\nconditions = ["none", "nort"]\n', 2, "unknown condition 'nort'", "did you mean `north`?"),
        ('specs = ["{spec}"]\nconditions = ["none"]\nagents = ["sarsaa"]\n', 3, "unknown agent 'sarsaa'", "did you mean `sarsa`?"),
        (
            'specs = ["{spec}"]\nconditions = ["none"]\n\n[params]\nlerning_rate = [0.1]\n',
            5,
            "unknown agent parameter `lerning_rate`",
            "did you mean `learning_rate`?",
        ),
        ('specs = ["{spec}"]\nconditions = ["none"]\nepisodes = 0\n', 3, "`episodes` must be a whole number >= 1, got 0", "episodes = 300"),
        ('specs = ["{spec}"]\nconditions = ["none"]\nseeds = -2\n', 3, "a count of seeds is at least 1", "0..N-1"),
        ('specs = ["{spec}"]\nconditions = ["none"]\nseeds = [0, -1]\n', 3, "a seed is a whole number from 0", "negative"),
        (
            'specs = ["nowhere/*.shield"]\nconditions = ["none"]\n',
            1,
            "no spec file matches `nowhere/*.shield`",
            "relative to the sweep file's folder",
        ),
        ('specs = ["{spec}"]\nconditions = "none"\ncurves = "yes"\n', 3, "`curves` must be true or false", "curves = true"),
        ('specs = ["{spec}"]\nconditions = []\n', 2, "`conditions` is empty", "name at least one"),
    ],
)
def test_mistakes_point_at_their_line_with_a_hint(tmp_path: Path, body: str, line: int, message: str, hint: str) -> None:
    path = write_sweep(tmp_path, body.replace("{spec}", str(SPECS / "paper_north.shield")))
    with pytest.raises(SpecError) as caught:
        load_sweep(path)
    text = str(caught.value)
    assert text.startswith(f"{path}:{line}:"), text
    assert message in text and hint in text, text


def test_toml_syntax_errors_carry_tomllib_position(tmp_path: Path) -> None:
    path = write_sweep(tmp_path, 'specs = ["a"]\nconditions = ["none"\nseeds = 2\n')
    with pytest.raises(SpecError) as caught:
        load_sweep(path)
    assert str(caught.value).startswith(f"{path}:3:1: error: not valid TOML"), str(caught.value)


def test_a_missing_key_and_a_missing_file_are_data_errors(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="no `conditions`"):
        load_sweep(write_sweep(tmp_path, f'specs = ["{SPECS / "paper_north.shield"}"]\n'))
    with pytest.raises(DataError, match="no such sweep file"):
        load_sweep(tmp_path / "absent.toml")


def test_a_broken_spec_is_reported_at_its_own_position_before_any_run(tmp_path: Path) -> None:
    (tmp_path / "bad.shield").write_text((SPECS / "paper_north.shield").read_text().replace("never enter obstacle", "never enter obstacel"))
    sweep = load_sweep(write_sweep(tmp_path, 'specs = ["bad.shield"]\nconditions = ["none"]\nseeds = 1\nepisodes = 2\n'))
    with pytest.raises(SpecError) as caught:
        plan_sweep(sweep)
    assert "bad.shield:" in str(caught.value) and "obstacle" in str(caught.value)


# ---------------------------------------------------------------------- planning


def test_run_ids_are_stable_unique_and_follow_every_setting(tmp_path: Path) -> None:
    sweep = load_sweep(write_sweep(tmp_path, SMALL))
    first = [job.run_id for job in plan_sweep(sweep)]
    assert first == [job.run_id for job in plan_sweep(sweep)]
    assert len(set(first)) == len(first) == sweep.size()
    longer = load_sweep(write_sweep(tmp_path, SMALL.replace("episodes = 12", "episodes = 13"), "longer.toml"))
    assert not set(first) & {job.run_id for job in plan_sweep(longer)}


# ---------------------------------------------------------------------- running


@pytest.fixture(scope="module")
def small_sweep(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The SMALL sweep run once in this process: (sweep file, results)."""
    folder = tmp_path_factory.mktemp("sweep")
    path = write_sweep(folder, SMALL)
    out = folder / "serial.csv"
    outcome = run_sweep(load_sweep(path), out, jobs=1)
    assert outcome.ran == 48 and outcome.where == "this process"
    return path, out


def test_rows_do_not_depend_on_the_number_of_processes(small_sweep: tuple[Path, Path]) -> None:
    path, serial = small_sweep
    parallel = serial.with_name("parallel.csv")
    outcome = run_sweep(load_sweep(path), parallel, jobs=2)
    assert outcome.workers == 2
    assert rows_of(parallel) == rows_of(serial)
    assert lines_of(curves_path(parallel)) == lines_of(curves_path(serial))


def test_rows_have_the_documented_columns(small_sweep: tuple[Path, Path]) -> None:
    _, out = small_sweep
    results = read_results(out)
    assert results.columns == columns(("learning_rate",))
    assert results.columns[:4] == ("spec", "condition", "agent", "seed")
    assert results.param_names == ("learning_rate",)
    rows = list(results.rows())
    assert {r["learning_rate"] for r in rows} == {0.2, 0.5}
    curves = read_curves(curves_path(out), results.data["run"])
    assert set(curves) == set(results.data["run"])
    for row in rows:
        assert row["episodes"] == 12
        assert row["total_reward"] == pytest.approx(curves[row["run"]].sum())
        assert row["violations"] == 0 or row["condition"] == "none"
        assert row["overrides"] == 0 if row["condition"] == "none" else row["overrides"] >= 0
        assert row["final_steps"] >= 1 and isinstance(row["reached_goal"], bool)


def test_a_rerun_skips_every_recorded_run(small_sweep: tuple[Path, Path]) -> None:
    path, out = small_sweep
    before = out.read_text()
    outcome = run_sweep(load_sweep(path), out, jobs=2)
    assert (outcome.ran, outcome.recorded_before) == (0, 48)
    assert out.read_text() == before


def test_a_cut_file_resumes_to_the_same_rows(small_sweep: tuple[Path, Path], tmp_path: Path) -> None:
    """What a kill leaves: some rows, a last line cut in half, curves of runs with no row."""
    path, serial = small_sweep
    cut = tmp_path / "cut.csv"
    text = serial.read_text()
    lines = text.splitlines(keepends=True)
    cut.write_text("".join(lines[:11]) + lines[11][:17])
    kept = {line.split(",")[-1].strip() for line in lines[1:11]}
    curve_lines = curves_path(serial).read_text().splitlines(keepends=True)
    curves_path(cut).write_text("".join(curve_lines[: len(curve_lines) // 2]))
    plan = prepare(load_sweep(path), cut)
    assert plan.recorded == 10 and len(plan.pending) == 38
    run_sweep(load_sweep(path), cut, jobs=2, plan=plan)
    assert rows_of(cut) == rows_of(serial)
    assert lines_of(curves_path(cut)) == lines_of(curves_path(serial))
    assert kept <= set(read_results(cut).data["run"])


def test_a_killed_sweep_resumes(tmp_path: Path) -> None:
    """The real thing: `shieldlang sweep` killed with SIGKILL mid-way, then run again."""
    path = write_sweep(tmp_path, SMALL.replace("seeds = 2", "seeds = 6").replace("episodes = 12", "episodes = 40"))
    out = tmp_path / "killed.csv"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    process = subprocess.Popen(
        [sys.executable, "-m", "shieldlang", "sweep", str(path), "--out", str(out), "--jobs", "2", "-q"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not out.exists() or out.read_text().count("\n") < 20):
        time.sleep(0.05)
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    partial = out.read_text().count("\n") - 1
    assert 0 < partial < 144, partial
    result = run_shieldlang("sweep", str(path), "--out", str(out), "--jobs", "2", "-q", cwd=tmp_path)
    assert_no_traceback(result)
    assert result.returncode == 0, result.stderr
    assert "already recorded" in result.stdout
    fresh = tmp_path / "fresh.csv"
    run_sweep(load_sweep(path), fresh, jobs=2)
    assert rows_of(out) == rows_of(fresh)
    assert lines_of(curves_path(out)) == lines_of(curves_path(fresh))


def test_an_output_of_another_sweep_is_refused(small_sweep: tuple[Path, Path], tmp_path: Path) -> None:
    path, out = small_sweep
    other = write_sweep(tmp_path, SMALL.replace("learning_rate", "gamma"), "other.toml")
    with pytest.raises(DataError, match="another sweep's results"):
        prepare(load_sweep(other), out)


def test_parquet_streams_through_a_journal_and_resumes(small_sweep: tuple[Path, Path], tmp_path: Path) -> None:
    path, serial = small_sweep
    out = tmp_path / "results.parquet"
    sweep = load_sweep(path)
    jobs = plan_sweep(sweep)
    half = prepare(sweep, out)
    # A sweep killed half-way leaves the journal: the next run (and report) picks it up.
    from shieldlang.sweep.runs import run_batch

    writer = ResultsWriter(out, half.columns, curves=True)
    writer.open()
    writer.write(run_batch(jobs[:20], curves=True))
    writer._stream.close()  # as a kill would: no Parquet written, the journal left
    assert journal_path(out).exists() and not out.exists()
    assert len(read_results(out)) == 20
    outcome = run_sweep(sweep, out, jobs=2)
    assert (outcome.ran, outcome.recorded_before) == (28, 20)
    assert out.exists() and not journal_path(out).exists()
    parquet, csv_rows = read_results(out), read_results(serial)
    key = lambda r: r["run"]  # noqa: E731
    assert sorted(parquet.rows(), key=key) == sorted(csv_rows.rows(), key=key)


# ---------------------------------------------------------------------- the report


def test_the_report_reproduces_the_experiment(tmp_path: Path) -> None:
    from shieldlang.experiment.compare import run_experiment
    from shieldlang.lang.loading import load
    from shieldlang.sweep.reporting import accumulated_bands

    spec_path = SPECS / "paper_clockwise.shield"
    experiment = run_experiment(load(spec_path), ["none", "north", "L1"], seeds=4, episodes=25, jobs=1)
    path = write_sweep(
        tmp_path, f'specs = ["{spec_path}"]\nconditions = ["none", "north", "L1"]\nseeds = 4\nepisodes = 25\ncurves = true\n'
    )
    out = tmp_path / "results.csv"
    run_sweep(load_sweep(path), out, jobs=2)
    results = read_results(out)
    [comparison] = report(results)
    by_name = {s.condition: s for s in comparison.conditions}
    assert [s.condition for s in comparison.conditions] == ["none", "north", "L1"]
    for row in experiment.summary():
        mine = by_name[row["condition"]]
        assert mine.runs == row["seeds"]
        assert mine.mean == pytest.approx(row["final_mean"])
        assert mine.std == pytest.approx(row["final_std"])
        assert mine.violations == row["violations"] and mine.crashes == row["crashes"]
        assert mine.settled_runs == row["settled_runs"]
        assert (mine.settled_mean is None) == (row["settled_mean"] is None)
        if row["settled_mean"] is not None:
            assert mine.settled_mean == pytest.approx(row["settled_mean"])
    curves = read_curves(curves_path(out), results.data["run"])
    bands = accumulated_bands(comparison, curves)
    for name in ("none", "north", "L1"):
        assert np.allclose(bands[name][0], experiment.accumulated(name).mean(axis=0))


def test_report_pools_the_columns_not_compared(small_sweep: tuple[Path, Path]) -> None:
    _, out = small_sweep
    results = read_results(out)
    assert len(report(results)) == 2 * 2 * 2  # spec x agent x learning_rate
    by_agent = report(results, by=["agent"])
    assert [c.key for c in by_agent] == [(("agent", "q-learning"),), (("agent", "sarsa"),)]
    assert all(s.runs == 2 * 2 * 2 for c in by_agent for s in c.conditions)  # specs x rates x seeds
    [everything] = report(results, by=[])
    assert sum(s.runs for s in everything.conditions) == 48
    with pytest.raises(DataError, match="did you mean `agent`"):
        report(results, by=["agnet"])
    with pytest.raises(DataError, match="unknown metric"):
        report(results, metric="reward")


def iqm_reference(values: list[float]) -> float:
    """The interquartile mean by hand: drop floor(n/4) from each end of the sorted values."""
    ordered = sorted(values)
    cut = len(ordered) // 4
    middle = ordered[cut : len(ordered) - cut]
    return sum(middle) / len(middle)


finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)


@given(st.lists(finite, min_size=1, max_size=60))
def test_iqm_matches_the_reference(values: list[float]) -> None:
    assert float(iqm(np.array(values))) == pytest.approx(iqm_reference(values), rel=1e-9, abs=1e-6)


@given(st.lists(finite, min_size=1, max_size=40), st.sampled_from(["mean", "iqm"]), st.integers(0, 2**31))
def test_bootstrap_intervals_lie_within_the_data(values: list[float], statistic: str, seed: int) -> None:
    low, high = bootstrap_interval(np.array(values), statistic, resamples=200, seed=seed)
    slack = 1e-6 * (1 + max(abs(v) for v in values))
    assert min(values) - slack <= low <= high + slack <= max(values) + 2 * slack
    assert bootstrap_interval(np.array(values), statistic, resamples=200, seed=seed) == (low, high)


def test_bootstrap_interval_of_the_mean_matches_a_loop_reference() -> None:
    values = np.random.default_rng(5).normal(3.0, 2.0, size=25)
    low, high = bootstrap_interval(values, "mean", resamples=500, seed=11)
    rng = np.random.default_rng(11)
    picks = rng.integers(0, values.size, size=(500, values.size))
    means = sorted(sum(values[i] for i in row) / values.size for row in picks)
    assert low == pytest.approx(np.percentile(means, 2.5)) and high == pytest.approx(np.percentile(means, 97.5))
    assert low < values.mean() < high


@given(st.integers(2, 12), st.integers(1, 30), st.integers(0, 1000))
def test_bootstrap_band_brackets_nothing_outside_the_runs(runs: int, episodes: int, seed: int) -> None:
    data = np.cumsum(np.random.default_rng(seed).normal(size=(runs, episodes)), axis=1)
    low, high = bootstrap_band(data, resamples=100, seed=seed)
    assert low.shape == high.shape == (episodes,)
    assert np.all(low <= high + 1e-12)
    assert np.all(low >= data.min(axis=0) - 1e-9) and np.all(high <= data.max(axis=0) + 1e-9)


# ---------------------------------------------------------------------- the commands


def test_dry_run_counts_and_estimates(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_sweep(tmp_path, SMALL)
    assert main(["sweep", str(path), "--out", str(tmp_path / "r.csv"), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "= 48 runs of 12 episodes" in out and "estimate:" in out
    assert not (tmp_path / "r.csv").exists()


def test_sweep_and_report_commands(small_sweep: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _, out = small_sweep
    plot = tmp_path / "report.png"
    summary = tmp_path / "summary.csv"
    assert main(["report", str(out), "--by", "agent", "--plot", str(plot), "--csv", str(summary)]) == 0
    text = capsys.readouterr().out
    assert "agent q-learning (24 runs)" in text and "IQM [95% CI]" in text and "reached goal" in text
    assert (tmp_path / "report-q-learning.png").stat().st_size > 10_000
    assert (tmp_path / "report-sarsa.png").stat().st_size > 10_000
    with open(summary, newline="") as handle:
        assert len(list(csv.DictReader(handle))) == 2 * 3


@pytest.mark.parametrize(
    "content, message",
    [
        ("a,b\n1,2\n", "not a sweep results file: no column `spec`"),
        ("", "the results file is empty"),
    ],
)
def test_report_refuses_what_sweep_did_not_write(tmp_path: Path, capsys: pytest.CaptureFixture[str], content: str, message: str) -> None:
    path = tmp_path / "x.csv"
    path.write_text(content)
    assert main(["report", str(path)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"{path}: error: {message}"), err


def test_report_names_the_line_of_a_bad_cell(small_sweep: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _, out = small_sweep
    lines = out.read_text().splitlines(keepends=True)
    bad = tmp_path / "bad.csv"
    cells = lines[3].split(",")
    cells[7] = "lots"  # total_reward
    bad.write_text("".join(lines[:3]) + ",".join(cells) + "".join(lines[4:]))
    assert main(["report", str(bad)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"{bad}:4: error: column `total_reward`: 'lots'"), err


def test_ray_without_ray_says_how_to_install_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    path = write_sweep(tmp_path, SMALL)
    assert main(["sweep", str(path), "--out", str(tmp_path / "r.csv"), "--ray"]) == 1
    err = capsys.readouterr().err
    assert "--ray needs Ray" in err and "pip install 'shieldlang[ray]'" in err
    assert not (tmp_path / "r.csv").exists()


def test_unknown_output_format(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_sweep(tmp_path, SMALL)
    assert main(["sweep", str(path), "--out", str(tmp_path / "r.json")]) == 1
    assert "the results file ends in .csv or .parquet" in capsys.readouterr().err


def test_nan_free_rows(small_sweep: tuple[Path, Path]) -> None:
    results = read_results(small_sweep[1])
    assert not any(math.isnan(v) for v in results.data["final_reward"])


def test_a_finished_parquet_journal_is_folded_on_the_next_run(small_sweep: tuple[Path, Path], tmp_path: Path) -> None:
    """Killed after the last row but before the Parquet was written: the rerun writes it."""
    path, serial = small_sweep
    out = tmp_path / "done.parquet"
    journal_path(out).write_text(serial.read_text())
    assert main(["sweep", str(path), "--out", str(out), "-q"]) == 0
    assert out.exists() and not journal_path(out).exists()
    assert len(read_results(out)) == 48


@pytest.mark.parametrize(
    "address, message",
    [("127.0.0.1:1", "no Ray cluster answers at 127.0.0.1:1"), ("ray://nohost", "not a Ray address"), ("a:b", "not a Ray address")],
)
def test_an_unreachable_ray_address_fails_fast(address: str, message: str) -> None:
    from shieldlang.sweep.ray_backend import _check_reachable

    start = time.monotonic()
    with pytest.raises(DataError, match=message):
        _check_reachable(address, timeout=2.0)
    assert time.monotonic() - start < 10


def test_the_package_names_are_the_functions_whatever_was_imported_first() -> None:
    """A submodule named like an export would shadow it once imported (`sweep.report` did)."""
    import shieldlang.sweep as package
    import shieldlang.sweep.reporting  # noqa: F401
    from shieldlang.sweep import load_sweep as loaded
    from shieldlang.sweep import report as exported
    from shieldlang.sweep import run_sweep as runner

    assert exported is report and callable(loaded) and callable(runner)
    for name in package.__all__:
        assert not isinstance(getattr(package, name), type(package)), name


def test_one_writer_per_results_file(small_sweep: tuple[Path, Path], tmp_path: Path) -> None:
    path, _ = small_sweep
    out = tmp_path / "locked.csv"
    sweep = load_sweep(path)
    first = ResultsWriter(out, columns(sweep.param_names), curves=False)
    first.open()
    try:
        with pytest.raises(DataError, match="another `shieldlang sweep` is writing to this file"):
            run_sweep(sweep, out, jobs=1)
    finally:
        first.close()
    assert run_sweep(sweep, out, jobs=1).ran == 48  # free again once the first writer is done


def test_a_run_recorded_twice_counts_once(small_sweep: tuple[Path, Path], tmp_path: Path) -> None:
    _, out = small_sweep
    doubled = tmp_path / "doubled.csv"
    lines = out.read_text().splitlines(keepends=True)
    doubled.write_text("".join(lines) + "".join(lines[1:]))
    assert [s.runs for c in report(read_results(doubled)) for s in c.conditions] == [
        s.runs for c in report(read_results(out)) for s in c.conditions
    ]


def test_ctrl_c_stops_the_sweep_and_keeps_its_rows(tmp_path: Path) -> None:
    path = write_sweep(tmp_path, SMALL.replace("seeds = 2", "seeds = 6").replace("episodes = 12", "episodes = 40"))
    out = tmp_path / "stopped.csv"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    process = subprocess.Popen(
        [sys.executable, "-m", "shieldlang", "sweep", str(path), "--out", str(out), "--jobs", "2", "-q"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not out.exists() or out.read_text().count("\n") < 10):
        time.sleep(0.05)
    os.killpg(process.pid, signal.SIGINT)  # what Ctrl-C sends: the whole process group
    _, err = process.communicate(timeout=60)
    assert "Traceback" not in err, err
    rows = out.read_text().count("\n") - 1
    if process.returncode == 130:
        assert f"interrupted: {rows} of 144 runs are in {out}; run the same command again to resume" in err
    else:  # finished before the signal arrived
        assert process.returncode == 0 and rows == 144
    assert out.read_text().endswith("\n")
    assert len(read_results(out)) == rows
