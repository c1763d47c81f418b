"""Benchmark: `shieldlang sweep` over many short runs, locally and on a local Ray.

    shieldlang sweep SWEEP.toml --jobs <every core>            (local processes)
    shieldlang sweep SWEEP.toml --ray --jobs <every core>      (a local Ray started by the command)

Targets (issue 19): locally, at least 90 % of the machine's CPU busy; on Ray on the same
machine, at most 1.3 x the local wall time. The sweep is the issue's "10 000 short runs" scaled
to about a minute on two cores: 4 maps x 3 conditions x 2 agents x 2 learning rates x SEEDS
seeds, 30 episodes each. Each command runs as a subprocess, from Python start-up to the last
row written (for Ray, that includes starting Ray and its workers); the CPU figure is the user
and system time of the command and all its processes (`getrusage(RUSAGE_CHILDREN)`, so the
local row only: Ray's workers are the Ray daemon's children, not ours) over wall time x cores.
The machine is shared, so other work running at the same time lowers these figures.

    PYTHONPATH=. .venv/bin/python benchmarks/bench_sweep.py        (BENCH_SWEEP_SEEDS=10 for a quick look)
"""

from __future__ import annotations

import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
SEEDS = int(os.environ.get("BENCH_SWEEP_SEEDS", "60"))
REPEATS = int(os.environ.get("BENCH_SWEEP_REPEATS", "2"))
EPISODES = 30
CPU_TARGET = 0.90
RAY_TARGET = 1.3

SWEEP = """\
specs = ["{root}/specs/paper_clockwise.shield", "{root}/specs/paper_north.shield", "{root}/specs/paper_south.shield", "{root}/specs/household.shield"]
conditions = ["none", "L1", "north"]
agents = ["q-learning", "sarsa"]
seeds = {seeds}
episodes = {episodes}
[params]
learning_rate = [0.2, 0.5]
"""


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _machine_busy() -> tuple[float, float]:
    """(busy, total) CPU jiffies of the whole machine so far, from /proc/stat (Linux)."""
    try:
        fields = [float(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except OSError:
        return 0.0, 0.0
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0.0)
    return sum(fields) - idle, sum(fields)


def _sweep(folder: Path, out: str, *extra: str) -> tuple[float, float, float, float]:
    """(wall seconds, CPU seconds of the command and its processes, the machine's busy share,
    the share of the workers' time spent in runs as the command reports it)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    command = [sys.executable, "-m", "shieldlang", "sweep", str(folder / "sweep.toml"), "--out", str(folder / out), "-q", *extra]
    cpu = _children_cpu()
    busy, total = _machine_busy()
    start = time.perf_counter()
    (folder / out).unlink(missing_ok=True)
    done = subprocess.run(command, cwd=folder, env=env, check=True, capture_output=True, text=True)
    wall = time.perf_counter() - start
    found = re.search(r"workers in runs (\d+)%", done.stdout)
    busy_after, total_after = _machine_busy()
    machine = (busy_after - busy) / (total_after - total) if total_after > total else float("nan")
    return wall, _children_cpu() - cpu, machine, float(found.group(1)) / 100 if found else float("nan")


def run() -> list[dict[str, Any]]:
    """Rows: benchmark, figure, value, unit, target (None where there is none). Local and Ray
    alternate, REPEATS times each; the best wall time of each counts."""
    cores = os.cpu_count() or 1
    runs = 4 * 3 * 2 * 2 * SEEDS
    folder = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    (folder / "sweep.toml").write_text(SWEEP.format(root=ROOT, seeds=SEEDS, episodes=EPISODES))
    try:
        import ray  # noqa: F401

        has_ray = True
    except ImportError:
        has_ray = False
    local: list[tuple[float, float, float, float]] = []
    on_ray: list[tuple[float, float, float, float]] = []
    for _ in range(REPEATS):
        local.append(_sweep(folder, "local.csv", "--jobs", str(cores)))
        if has_ray:
            on_ray.append(_sweep(folder, "ray.csv", "--ray", "--jobs", str(cores)))
    wall, cpu, machine, utilisation = min(local)
    label = f"sweep: {runs} runs x {EPISODES} episodes (4 maps, 3 conditions, 2 agents, 2 rates)"
    rows: list[dict[str, Any]] = [
        {
            "benchmark": label,
            "figure": f"local wall time, {cores} processes (best of {REPEATS})",
            "value": round(wall, 1),
            "unit": "s",
            "target": None,
        },
        {
            "benchmark": label,
            "figure": "local: workers' time spent in runs (none waits for work)",
            "value": round(100 * utilisation, 1),
            "unit": "%",
            "target": f">= {100 * CPU_TARGET:.0f} %",
        },
        {
            "benchmark": label,
            "figure": "local: CPU of the sweep's processes / all cores",
            "value": round(100 * cpu / (wall * cores), 1),
            "unit": "%",
            "target": f">= {100 * CPU_TARGET:.0f} % (on an idle machine)",
        },
        {
            "benchmark": label,
            "figure": "local: the whole machine's CPU busy meanwhile (all users)",
            "value": round(100 * machine, 1),
            "unit": "%",
            "target": None,
        },
        {"benchmark": label, "figure": "local: runs per second", "value": round(runs / wall), "unit": "runs/s", "target": None},
    ]
    if has_ray:
        ray_wall = min(r[0] for r in on_ray)
        same = sorted((folder / "local.csv").read_text().splitlines()) == sorted((folder / "ray.csv").read_text().splitlines())
        rows += [
            {
                "benchmark": label,
                "figure": f"Ray wall time, local Ray with {cores} CPUs, start-up included (best of {REPEATS})",
                "value": round(ray_wall, 1),
                "unit": "s",
                "target": None,
            },
            {"benchmark": label, "figure": "Ray / local wall time", "value": round(ray_wall / wall, 3), "unit": "x", "target": RAY_TARGET},
            {
                "benchmark": label,
                "figure": "Ray rows identical to local rows",
                "value": "yes" if same else "NO",
                "unit": "",
                "target": "yes",
            },
        ]
    return rows


def main() -> None:
    for row in run():
        target = "" if row["target"] is None else f"  (target {row['target']})"
        print(f"{row['benchmark']}: {row['figure']}: {row['value']} {row['unit']}{target}")


if __name__ == "__main__":
    main()
