"""Version 2 grid benchmarks: the whole `shieldlang compile` of a slippery 8-move map, where the
time goes in process (the world's arrays, safety, preferences), and walking distances on a
1000 x 1000 map against the Manhattan distance they replace.

`run()` returns rows `{benchmark, figure, value, unit, target}`; `benchmarks/run.py grid_v2`
prints them (and records them in benchmarks/README.md with --write). Times are the best of a
few runs (the machine may be shared); nothing here is asserted by the test suite.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import bench_compile as bench  # noqa: E402  (bench_compile.py's helpers (map, spec text, timing, a measured command))


def v2_spec_text(side: int, world_lines: list[str], safety: list[str], preferences: list[str], name: str) -> str:
    """A random `side` x `side` map (5 % obstacles) with a few `H` cells (human), extra world
    lines, and rules."""
    rows = [list(row) for row in bench.random_map(side, seed=side)]
    rng = np.random.default_rng(1)
    for r, c in rng.integers(1, side - 1, size=(max(1, side // 100), 2)):
        rows[r][c] = "H"
    lines = [f'shield "{name}"', "", "world grid {", '  map """']
    lines.extend("    " + "".join(row) for row in rows)
    lines.extend(['  """', "  legend H = human", f"  region dock rows 0..{side // 10} cols {side - side // 10}..{side - 1}"])
    lines.extend("  " + line for line in world_lines)
    lines.extend(["}", "", "safety {"])
    lines.extend("  " + rule for rule in safety)
    lines.extend(["}", "", "preferences {"])
    lines.extend("  " + rule for rule in preferences)
    lines.append("}")
    return "\n".join(lines) + "\n"


SLIPPERY_WORLD = ["moves 8 with stay", "slip 0.1"]
SLIPPERY_RULES = ["never enter obstacle", "never come within 2 moves of human", "never enter dock except going north"]
PREFERENCES = ["prefer avoiding obstacles clockwise", "prefer going towards goal"]


def bench_slippery_command(folder: Path) -> list[dict[str, Any]]:
    side = 500
    spec = folder / "slippery.shield"
    spec.write_text(v2_spec_text(side, SLIPPERY_WORLD, SLIPPERY_RULES, PREFERENCES, "slippery"))
    command = [bench.sys.executable, "-m", "shieldlang", "compile", str(spec), "-o", str(folder / "slippery.npz"), "-q"]
    runs = [bench.measure_command(command) for _ in range(bench.REPEATS)]
    name = f"shieldlang compile, {side}x{side} map, moves 8 with stay, slip 0.1 (9 actions, 3 outcomes)"
    rows = [
        _row(name, "wall time (best of 3)", min(r["seconds"] for r in runs), "s", ""),
        _row(name, "peak RSS", max(r["peak_kb"] for r in runs) / 1024.0, "MB", ""),
    ]
    from shieldlang.lang.loading import load
    from shieldlang.synthesis.compiler import compile_tables, world_model
    from shieldlang.synthesis.preferences import compile_preferences
    from shieldlang.synthesis.safety import compile_safety

    loaded = load(spec)
    world = world_model(loaded)
    safety = compile_safety(world, loaded.safety_rules)
    parts = (
        ("world model (slips merged)", lambda: world_model(loaded)),
        ("safety", lambda: compile_safety(world, loaded.safety_rules)),
        ("preferences", lambda: compile_preferences(world, loaded.preference_rules, safety.safe)),
        ("compile_tables (all, with warnings)", lambda: compile_tables(loaded)),
    )
    for part, call in parts:
        rows.append(_row(f"{side}x{side} slippery map, in process", part, bench.best(call), "s", ""))
    return rows


def bench_walking(folder: Path) -> list[dict[str, Any]]:
    from shieldlang.lang.loading import loads
    from shieldlang.synthesis.compiler import world_model

    side = 1000
    spec = loads(v2_spec_text(side, ["moves 8"], ["never enter obstacle"], [], "walking"), "walking.shield")
    world = world_model(spec)
    human = world.state_labels["human"]
    rows = [_row(f"{side}x{side} map, 10 people", "Manhattan distance (whole grid)", bench.best(lambda: world.distance_to(human)), "s", "")]
    for limit in (2, 10, None):
        seconds = bench.best(lambda limit=limit: world.walking_distance_to(human, limit=limit))
        reach = f"up to {limit} moves" if limit is not None else "to every cell"
        rows.append(_row(f"{side}x{side} map, 8 moves, 10 people", f"walking distance {reach}", seconds, "s", ""))
    return rows


def run() -> list[dict[str, Any]]:
    with tempfile.TemporaryDirectory() as folder:
        return bench_slippery_command(Path(folder)) + bench_walking(Path(folder))


def _row(benchmark: str, figure: str, value: float, unit: str, target: str) -> dict[str, Any]:
    return {"benchmark": benchmark, "figure": figure, "value": value, "unit": unit, "target": target}
