"""Benchmarks of grids with moving agents (issue 14): the whole `shieldlang compile` of a 30 x 30
household with a person wandering a 10 x 10 room, and of a 100 x 100 map with two people walking
routes of 40 cells; where the time goes in process; and how fast a world far too big to build
(200 x 200, three wanderers) is refused.

`run()` returns rows `{benchmark, figure, value, unit, target}`; `benchmarks/run.py agents`
prints them (and records them in benchmarks/README.md with --write). Times are the best of a
few runs (the machine may be shared); nothing here is asserted by the test suite.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import bench_compile as bench  # noqa: E402  (bench_compile.py's helpers (map, timing, a measured command))

_MEASURE = """
import json, resource, subprocess, sys, time
started = time.perf_counter()
done = subprocess.run(sys.argv[1:], capture_output=True, text=True)
elapsed = time.perf_counter() - started
usage = resource.getrusage(resource.RUSAGE_CHILDREN)
print(json.dumps({"seconds": elapsed, "cpu": usage.ru_utime + usage.ru_stime, "peak_kb": usage.ru_maxrss,
                  "code": done.returncode, "stderr": done.stderr[-2000:]}))
"""


def measure_command(args: list[str]) -> dict[str, Any]:
    """Wall time, CPU time and peak RSS of one command (a fresh parent process, so the figures
    are that command's alone): on a shared machine the CPU time is what the command costs."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(HERE.parent) + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run([sys.executable, "-c", _MEASURE, *args], capture_output=True, text=True, env=env, check=True)
    result: dict[str, Any] = json.loads(out.stdout)
    if result["code"] != 0:
        raise RuntimeError(f"{' '.join(args)} failed:\n{result['stderr']}")
    return result


def loop(top: int, left: int, side: int) -> list[tuple[int, int]]:
    """The cells round a square's edge, clockwise from its top-left corner: 4 * (side - 1) cells."""
    right, bottom = left + side - 1, top + side - 1
    cells = [(top, c) for c in range(left, right)]
    cells += [(r, right) for r in range(top, bottom)]
    cells += [(bottom, c) for c in range(right, left, -1)]
    cells += [(r, left) for r in range(bottom, top, -1)]
    return cells


def agents_spec_text(side: int, agent_lines: list[str], clear: list[tuple[int, int]], rules: list[str], name: str) -> str:
    """A random `side` x `side` map (5 % obstacles, `clear` cells kept free) with agents."""
    rows = [list(row) for row in bench.random_map(side, seed=side)]
    for r, c in clear:
        if rows[r][c] == "#":
            rows[r][c] = "."
    lines = [f'shield "{name}"', "", "world grid {", '  map """']
    lines.extend("    " + " ".join(row) for row in rows)
    lines.append('  """')
    lines.extend("  " + line for line in agent_lines)
    lines.extend(["}", "", "safety {"])
    lines.extend("  " + rule for rule in rules)
    lines.extend(["}", "", "preferences {", "  prefer going towards goal", "}"])
    return "\n".join(lines) + "\n"


def household_text() -> str:
    """30 x 30, a person wandering a 10 x 10 room (tens of thousands of joint states)."""
    room = [(r, c) for r in range(10, 20) for c in range(10, 20)]
    lines = ["region room rows 10..19 cols 10..19", "agent person starts (15, 15) wanders in room"]
    rules = ["never enter obstacle", "never leave grid", "never enter person", "never come within 1 of person"]
    return agents_spec_text(30, lines, room, rules, "household30")


def routes_text() -> str:
    """100 x 100, two people walking square loops of 40 cells each."""
    first, second = loop(20, 20, 11), loop(60, 55, 11)
    assert len(first) == len(second) == 40

    def walks(name: str, route: list[tuple[int, int]]) -> str:
        cells = ", ".join(f"({r}, {c})" for r, c in route)
        return f"agent {name} starts {route[0]} walks {cells}"

    lines = [walks("ann", first), walks("bob", second)]
    rules = ["never enter obstacle", "never leave grid", "never enter ann", "never enter bob", "never come within 2 of ann"]
    return agents_spec_text(100, lines, first + second, rules, "routes100")


def bench_compile(folder: Path, name: str, text: str, target: str) -> list[dict[str, Any]]:
    spec = folder / f"{name}.shield"
    spec.write_text(text)
    command = [bench.sys.executable, "-m", "shieldlang", "compile", str(spec), "-o", str(folder / f"{name}.npz"), "-q"]
    runs = [measure_command(command) for _ in range(bench.REPEATS)]
    from shieldlang.lang.loading import load
    from shieldlang.synthesis.compiler import compile_tables, world_model
    from shieldlang.synthesis.preferences import compile_preferences
    from shieldlang.synthesis.safety import compile_safety

    loaded = load(spec)
    world = world_model(loaded)
    label = f"shieldlang compile, {name} ({world.n_states:,} joint states, {world.n_successors} successors per move)"
    rows = [
        _row(label, "wall time (best of 3)", min(r["seconds"] for r in runs), "s", target),
        _row(label, "CPU time, user + system (best of 3)", min(r["cpu"] for r in runs), "s", target),
        _row(label, "load average while measured (2 cores)", os.getloadavg()[0], "", ""),
        _row(label, "peak RSS", max(r["peak_kb"] for r in runs) / 1024.0, "MB", ""),
    ]
    safety = compile_safety(world, loaded.safety_rules)
    parts = (
        ("parse + check", lambda: load(spec)),
        ("joint world model", lambda: world_model(loaded)),
        ("safety", lambda: compile_safety(world, loaded.safety_rules)),
        ("preferences", lambda: compile_preferences(world, loaded.preference_rules, safety.safe)),
        ("compile_tables (all, with warnings)", lambda: compile_tables(loaded)),
    )
    for part, call in parts:
        rows.append(_row(f"{name}, in process", part, bench.best(call), "s", ""))
    return rows


def bench_refusal(folder: Path) -> list[dict[str, Any]]:
    """`shieldlang check` of a 200 x 200 grid with three people wandering 100 x 100 each."""
    spec = folder / "too_big.shield"
    lines = ["world grid 200 by 200 {", "  start (0, 0)", "  goal (199, 199)", "  region hall rows 0..99 cols 0..99"]
    lines += [f"  agent p{i} starts ({i + 1}, {i + 1}) wanders in hall" for i in range(3)]
    spec.write_text("\n".join([*lines, "}", ""]))
    from shieldlang.errors import SpecError
    from shieldlang.lang.loading import load

    def refuse() -> None:
        try:
            load(spec)
        except SpecError:
            return
        raise AssertionError("the world was not refused")

    started = time.perf_counter()
    refuse()
    first = time.perf_counter() - started
    label = "200x200 grid, 3 wanderers in 100x100 (4e16 joint states)"
    return [
        _row(label, "refused by the checker (first call)", first, "s", "before allocating"),
        _row(label, "refused by the checker (best of 3)", bench.best(refuse), "s", ""),
    ]


def run() -> list[dict[str, Any]]:
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        rows = bench_compile(folder, "household30", household_text(), "<= 2 s")
        rows += bench_compile(folder, "routes100", routes_text(), "<= 3 s")
        rows += bench_refusal(folder)
    return rows


def _row(benchmark: str, figure: str, value: float, unit: str, target: str) -> dict[str, Any]:
    return {"benchmark": benchmark, "figure": figure, "value": value, "unit": unit, "target": target}
