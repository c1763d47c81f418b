"""Benchmark: the paper's experiment as a user runs it, from Python start-up to the written PNG.

    shieldlang experiment --compare none,north,south,clockwise,anticlockwise \
        --seeds 10 --episodes 300 --csv out.csv --plot out.png

Target (issue 17; issue 6 asked for 30 s): at most 1.5 s of wall time on a 2-core machine,
with every core in use. The command is run as a subprocess (`python -m shieldlang`, the checkout
on PYTHONPATH), best of REPEATS; wall time, because the work is spread over processes. Beside it,
the CPU time of all its processes (user + system, the parent, the workers and the plot
process), which a busy machine disturbs less than wall time. A row with `--jobs 1` shows the
gain from the workers; the last gives the training throughput.

    PYTHONPATH=. .venv/bin/python benchmarks/bench_experiment.py
"""

from __future__ import annotations

import csv
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
CONDITIONS = "none,north,south,clockwise,anticlockwise"
SEEDS, EPISODES = 10, 300
TARGET_SECONDS = 1.5
REPEATS = 5


def _command(folder: Path, jobs: int | None) -> list[str]:
    command = [
        sys.executable, "-m", "shieldlang", "experiment", "--compare", CONDITIONS,
        "--seeds", str(SEEDS), "--episodes", str(EPISODES),
        "--csv", str(folder / "out.csv"), "--plot", str(folder / "out.png"), "-q",
    ]  # fmt: skip
    if jobs is not None:
        command += ["--jobs", str(jobs)]
    return command


def _time(jobs: int | None) -> tuple[float, float, Path]:
    """Best wall time and best CPU time (all processes) of REPEATS runs, and their folder."""
    import resource

    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""), MPLBACKEND="Agg")
    best = best_cpu = float("inf")
    folder = Path(tempfile.mkdtemp(prefix="bench_experiment_"))
    for _ in range(REPEATS):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        subprocess.run(_command(folder, jobs), cwd=ROOT, env=env, check=True, capture_output=True, text=True)
        best = min(best, time.perf_counter() - start)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)  # the command and every process it waited for
        best_cpu = min(best_cpu, after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
    return best, best_cpu, folder


def _episodes(folder: Path) -> int:
    """Training episodes the command ran: the CSV has one row per episode."""
    with open(folder / "out.csv", newline="") as handle:
        return sum(1 for _ in csv.DictReader(handle))


def run() -> list[dict[str, Any]]:
    """Rows: benchmark, figure, value, unit, target (None where there is none)."""
    label = f"experiment: 5 paper conditions x {SEEDS} seeds x {EPISODES} episodes, CSV + PNG"
    cores = os.cpu_count() or 1
    parallel, cpu, folder = _time(None)
    serial, _, _ = _time(1)
    episodes = _episodes(folder)
    return [
        {
            "benchmark": label,
            "figure": f"wall time, {cores} processes (best of {REPEATS})",
            "value": round(parallel, 2),
            "unit": "s",
            "target": TARGET_SECONDS,
        },
        {
            "benchmark": label,
            "figure": f"CPU time of all processes, {cores} processes (best of {REPEATS})",
            "value": round(cpu, 2),
            "unit": "s",
            "target": None,
        },
        {"benchmark": label, "figure": f"wall time, --jobs 1 (best of {REPEATS})", "value": round(serial, 2), "unit": "s", "target": None},
        {
            "benchmark": label,
            "figure": "training episodes per second, all processes",
            "value": round(episodes / parallel),
            "unit": "episodes/s",
            "target": None,
        },
    ]


def main() -> None:
    for row in run():
        target = "" if row["target"] is None else f"  (target <= {row['target']} {row['unit']})"
        print(f"{row['benchmark']}: {row['figure']}: {row['value']} {row['unit']}{target}")


if __name__ == "__main__":
    main()
