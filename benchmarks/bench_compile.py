"""Compiler benchmarks: the whole `shieldlang compile` command on a 1000 x 1000 map and on a
3162 x 3162 one (10 million cells), where the time goes stage by stage, time per cell as the
grid grows, and a deep one-way corridor that makes the winning-region worklist run 10 000
frontiers.

`run()` returns rows `{benchmark, figure, value, unit, target}`; `benchmarks/run.py` prints
them and records them in benchmarks/README.md. Times are the best of a few runs (the machine
may be shared); nothing here is asserted by the test suite.
"""

from __future__ import annotations

import functools
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
REPEATS = 3


def grid_spec(rows: list[str], safety: list[str], preferences: list[str], name: str = "bench") -> str:
    """Spec text for a map (rows of `.#SG`) with the given rule lines."""
    lines = [f'shield "{name}"', "", "world grid {", '  map """']
    lines.extend("    " + row for row in rows)
    lines.extend(['  """', "}", "", "safety {"])
    lines.extend("  " + rule for rule in safety)
    lines.append("}")
    if preferences:
        lines.extend(["", "preferences {"])
        lines.extend("  " + rule for rule in preferences)
        lines.append("}")
    return "\n".join(lines) + "\n"


def random_map(side: int, density: float = 0.05, seed: int = 0) -> list[str]:
    """A side x side map with `density` obstacles (seeded), start bottom-left, goal top-right."""
    rng = np.random.default_rng(seed)
    grid = np.where(rng.random((side, side)) < density, ord("#"), ord(".")).astype(np.uint8)
    grid[side - 1, 0] = ord("S")
    grid[0, side - 1] = ord("G")
    return [row.tobytes().decode("ascii") for row in grid]


PAPER_RULES = ["never enter obstacle", "never leave grid"]
PAPER_PREFS = ["prefer avoiding obstacles clockwise"]


def best(function: Callable[[], Any], repeats: int = REPEATS) -> float:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        function()
        times.append(time.perf_counter() - started)
    return min(times)


_MEASURE = """
import json, resource, subprocess, sys, time
started = time.perf_counter()
done = subprocess.run(sys.argv[1:], capture_output=True, text=True)
elapsed = time.perf_counter() - started
usage = resource.getrusage(resource.RUSAGE_CHILDREN)
print(json.dumps({"seconds": elapsed, "cpu": usage.ru_utime + usage.ru_stime, "peak_kb": usage.ru_maxrss, "code": done.returncode, "stderr": done.stderr[-2000:]}))
"""


def measure_command(args: list[str]) -> dict[str, Any]:
    """Wall time and peak RSS of one command, measured by a fresh parent process so the peak
    is that command's alone (RUSAGE_CHILDREN covers every child ever waited for)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    # As a user's machine runs it: with the modules' bytecode cached (an environment that
    # forbids writing it would time compiling every module from source, 0.06 to 0.08 s).
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    out = subprocess.run([sys.executable, "-c", _MEASURE, *args], capture_output=True, text=True, env=env, check=True)
    result: dict[str, Any] = json.loads(out.stdout)
    if result["code"] != 0:
        raise RuntimeError(f"{' '.join(args)} failed:\n{result['stderr']}")
    return result


def _command_rows(folder: Path, side: int, max_states: int | None, repeats: int) -> tuple[list[dict[str, Any]], float]:
    """Best wall time, CPU time and peak RSS of the whole `shieldlang compile` of a side x side
    map, and that best wall time."""
    spec = folder / f"map{side}.shield"
    spec.write_text(grid_spec(random_map(side), PAPER_RULES, PAPER_PREFS, f"map{side}"))
    command = [sys.executable, "-m", "shieldlang", "compile", str(spec), "-o", str(folder / f"map{side}.npz"), "-q"]
    if max_states is not None:
        command += ["--max-states", str(max_states)]
    measure_command(command)  # a first run writes the bytecode caches; not timed
    runs = [measure_command(command) for _ in range(repeats)]
    seconds = min(r["seconds"] for r in runs)
    cpu = min(r["cpu"] for r in runs)
    peak_mb = max(r["peak_kb"] for r in runs) / 1024.0
    targets = {1000: ("<= 0.5 s", "<= 150 MB"), 3162: ("<= 4 s", "<= 1024 MB")}.get(side, ("", ""))
    name = f"shieldlang compile, {side}x{side} map, 5% obstacles"
    rows = [
        _row(name, f"wall time (best of {repeats})", seconds, "s", targets[0]),
        _row(name, f"CPU time, user + system (best of {repeats})", cpu, "s", ""),
        _row(name, "peak RSS", peak_mb, "MB", targets[1]),
    ]
    return rows, seconds


def bench_command(folder: Path) -> list[dict[str, Any]]:
    """The whole command at 1000 x 1000 and at 3162 x 3162 (10 million cells), and where the
    1000 x 1000 time goes, stage by stage in process (CPU time, best of 3)."""
    rows, small = _command_rows(folder, 1000, None, 5)
    big_rows, big = _command_rows(folder, 3162, 10_000_000, 3)
    rows += big_rows
    ratio = (big / 3162**2) / (small / 1000**2)
    rows.append(_row("shieldlang compile, 3162^2 vs 1000^2", "ratio of wall time per cell", ratio, "x", "<= 1.2 (linear)"))
    from shieldlang.lang.loading import load
    from shieldlang.synthesis import compiler
    from shieldlang.synthesis.preferences import compile_preferences
    from shieldlang.synthesis.safety import compile_safety
    from shieldlang.tables.artifact import save_tables

    spec = load(folder / "map1000.shield")
    world = compiler.world_model(spec)
    safety = compile_safety(world, spec.safety_rules, spec.lookahead, source=spec.source, filename=spec.filename)
    prefs = compile_preferences(world, spec.preference_rules, safety.safe, source=spec.source, filename=spec.filename)
    tables = compiler.compile_tables(spec).tables
    stages: list[tuple[str, Callable[[], Any]]] = [
        ("parse + check (front end)", lambda: load(folder / "map1000.shield")),
        ("world model", lambda: compiler.world_model(spec)),
        ("safety pass", lambda: compile_safety(world, spec.safety_rules, spec.lookahead, source=spec.source, filename=spec.filename)),
        ("preferences", lambda: compile_preferences(world, spec.preference_rules, safety.safe, source=spec.source, filename=spec.filename)),
        ("warnings (searches under the shield, loops)", lambda: compiler._Warnings(spec, world, safety, prefs).all()),
        ("meta", lambda: compiler.build_meta(spec, world, safety)),
        ("write .npz", lambda: save_tables(tables, folder / "again.npz")),
    ]
    for part, call in stages:
        rows.append(_row("1000x1000 map, in process (CPU)", part, best_cpu(call), "s", ""))
    return rows


def best_cpu(function: Callable[[], Any], repeats: int = REPEATS) -> float:
    """Least CPU time (`time.process_time`) of a few calls: on a shared machine wall time mostly
    measures the other loads."""
    times = []
    for _ in range(repeats):
        started = time.process_time()
        function()
        times.append(time.process_time() - started)
    return min(times)


def bench_per_cell(folder: Path) -> list[dict[str, Any]]:
    from shieldlang.lang.loading import loads
    from shieldlang.synthesis.compiler import compile_tables

    rows = []
    per_cell = {}
    for side in (100, 300, 1000):
        spec = loads(grid_spec(random_map(side, seed=side), PAPER_RULES, PAPER_PREFS), f"map{side}.shield")
        seconds = best(functools.partial(compile_tables, spec))
        per_cell[side] = seconds / (side * side) * 1e6
        rows.append(_row(f"compile_tables, {side}x{side} map", "time per cell", per_cell[side], "us", "flat"))
    rows.append(_row("compile_tables, 1000^2 vs 100^2", "ratio of time per cell", per_cell[1000] / per_cell[100], "x", "~1 (linear)"))
    return rows


def bench_corridor(folder: Path) -> list[dict[str, Any]]:
    """A one-way corridor (`never go left`) ending in a dead end: the whole corridor leaves the
    winning region, one state per worklist frontier; 10 times deeper should cost about 10 times
    as much."""
    from shieldlang.lang.loading import loads
    from shieldlang.synthesis.compiler import compile_tables

    rules = ["never enter obstacle", "never leave grid", "never go left in free"]
    rows = []
    timings = {}
    for depth in (1000, 10000):
        trap = loads(grid_spec(["S" + "." * depth, "G" + "#" * depth], rules, []), "corridor.shield")
        timings[depth] = best(functools.partial(compile_tables, trap))
        tables = compile_tables(trap).tables
        lost = int((~tables.winning & ~tables.terminal).sum())
        rows.append(_row(f"one-way corridor, dead end {depth} deep", "compile_tables", timings[depth], "s", ""))
        rows.append(_row(f"one-way corridor, dead end {depth} deep", "states lost (one frontier each)", lost, "states", ""))
    rows.append(_row("corridor 10000 vs 1000 deep", "ratio of compile time", timings[10000] / timings[1000], "x", "~10 (linear)"))
    per_state = timings[10000] / 10000 * 1e6
    rows.append(_row("one-way corridor, dead end 10000 deep", "time per lost state", per_state, "us", ""))
    return rows


def bench_witnesses(folder: Path) -> list[dict[str, Any]]:
    """What `forced_in` and the witness moves add to `compile_tables`: the same compile with
    them and with the pre-witness code path patched back in (the winning region alone, the
    first slot as the -2 successor), interleaved, best of 7 in CPU time (the machine is shared,
    and wall time would mostly measure the other loads). Target: at most 10 % at 1000 x 1000."""
    from shieldlang.lang.loading import loads
    from shieldlang.synthesis import safety
    from shieldlang.synthesis.compiler import compile_tables
    from shieldlang.worlds import graph

    def without(spec: Any) -> None:
        saved = safety.safety_game, safety._witness_moves, safety._worst_successors

        def levels(next_state: Any, possible: Any, terminal: Any, bad: Any, forbidden: Any, one_step_safe: Any = None) -> Any:
            winning, good = graph._worklist(next_state, possible, terminal, bad, forbidden, None, one_step_safe)
            return winning, np.zeros(next_state.shape[0], dtype=np.int32), good

        def moves(next_state: Any, *_: Any) -> Any:
            return np.zeros(next_state.shape[0], dtype=np.int16), np.zeros(next_state.shape[0], dtype=np.int32)

        def first(next_state: Any, possible: Any, winning: Any, forced_in: Any, pairs: Any) -> Any:
            return safety._first_slot(next_state, possible & ~winning[next_state])[pairs]

        safety.safety_game, safety._witness_moves, safety._worst_successors = levels, moves, first  # type: ignore[assignment]
        try:
            compile_tables(spec)
        finally:
            safety.safety_game, safety._witness_moves, safety._worst_successors = saved  # type: ignore[assignment]

    rows = []
    cases = {
        "1000x1000 map, 5% obstacles": loads(grid_spec(random_map(1000), PAPER_RULES, PAPER_PREFS), "map1000.shield"),
        "one-way corridor, dead end 10000 deep": loads(
            grid_spec(["S" + "." * 10000, "G" + "#" * 10000], ["never enter obstacle", "never leave grid", "never go left in free"], []),
            "corridor.shield",
        ),
    }
    for name, spec in cases.items():
        timings: dict[str, list[float]] = {"with": [], "without": []}
        for _ in range(7):
            for kind, call in (("with", compile_tables), ("without", without)):
                started = time.process_time()
                call(spec)
                timings[kind].append(time.process_time() - started)
        with_s, without_s = min(timings["with"]), min(timings["without"])
        rows.append(_row(f"compile_tables, {name}", "CPU without forced_in and witnesses", without_s, "s", ""))
        rows.append(_row(f"compile_tables, {name}", "CPU with them", with_s, "s", ""))
        rows.append(_row(f"compile_tables, {name}", "what forced_in and witnesses add", (with_s / without_s - 1) * 100, "%", "<= 10 %"))
    return rows


def _row(benchmark: str, figure: str, value: float, unit: str, target: str) -> dict[str, Any]:
    return {"benchmark": benchmark, "figure": figure, "value": value, "unit": unit, "target": target}


def run() -> list[dict[str, Any]]:
    with tempfile.TemporaryDirectory(prefix="shieldlang-bench-") as tmp:
        folder = Path(tmp)
        return [*bench_command(folder), *bench_per_cell(folder), *bench_corridor(folder), *bench_witnesses(folder)]


if __name__ == "__main__":
    for row in run():
        print(row)
