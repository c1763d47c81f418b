"""Benchmark: the whole `shieldlang compile` command beside Storm's whole process on the same grid.

Grids of 400 x 400 and 1000 x 1000 cells (5 % random obstacles, seeded, as bench_compile) with
`never enter obstacle` and `never leave grid`. For each:

- shieldlang: `shieldlang compile SPEC -o OUT.npz` in a fresh process (start-up, imports,
  reading and checking the spec, the world model, the winning region, the warnings, the write);
- Storm: a fresh Python process in Storm's own environment that imports stormpy, parses the
  world as Storm's explicit DRN model (written once, beforehand, by `shieldlang export --drn`:
  the same states, actions and successors, the forbidden moves into a `bad` sink) and computes
  `Pmin=? [F "bad"]` for every state, whose zero set is the shield's winning region (Storm's
  default engine and environment, as its command line would use them). The process prints how
  its time splits between parsing and building the model and checking the property.

  The PRISM export is not used: Storm's PRISM builder evaluates every label expression in
  every state it explores, and a 400 x 400 map's `obstacle` label is a disjunction of 7 533
  runs of cells; it had not finished after 20 minutes.

Wall time, best of REPEATS, alternating the two. The issue asks shieldlang to take at most 0.2x
of Storm's time. Storm runs in its own virtualenv, `.venv-storm` at the top of the checkout, made
on first use (`python -m venv` and `pip install stormpy`) or named by `BENCH_STORM_PYTHON`; the
benchmark is skipped with a message where that cannot be had.

    PYTHONPATH=. .venv/bin/python benchmarks/bench_storm_grid.py
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_compile import PAPER_RULES, ROOT, grid_spec, random_map  # noqa: E402

REPEATS = int(os.environ.get("BENCH_STORM_REPEATS", "3"))
SIDES = (400, 1000)
STORM_VENV = ROOT / ".venv-storm"

#: What the Storm process runs: parse the DRN file, check the property, count the zero set (so
#: the answer is used and printed: a check that the two agree).
_STORM_SCRIPT = """
import sys, time
import stormpy
started = time.perf_counter()
model = stormpy.build_model_from_drn(sys.argv[1])
prop = stormpy.parse_properties('Pmin=? [F "bad"]')[0]
built = time.perf_counter()
result = stormpy.model_checking(model, prop.get_raw_formula(), only_initial_states=False)
checked = time.perf_counter()
print(list(result.get_value_vector()).count(0.0), model.nr_states, built - started, checked - built)
"""


def storm_python() -> tuple[str | None, str]:
    """(interpreter with stormpy, how it was found) or (None, why not)."""
    named = os.environ.get("BENCH_STORM_PYTHON")
    candidates = [Path(named)] if named else [STORM_VENV / "bin" / "python"]
    for candidate in candidates:
        if candidate.exists() and _has_stormpy(str(candidate)):
            return str(candidate), f"Storm's environment {candidate.parent.parent}"
    if named:
        return None, f"BENCH_STORM_PYTHON={named} cannot import stormpy"
    print(f"making Storm's own environment in {STORM_VENV} (python -m venv; pip install stormpy)", file=sys.stderr)
    try:
        subprocess.run([sys.executable, "-m", "venv", str(STORM_VENV)], check=True, capture_output=True)
        pip = [str(STORM_VENV / "bin" / "python"), "-m", "pip", "install", "-q", "stormpy>=2.0"]
        subprocess.run(pip, check=True, capture_output=True, timeout=900)
    except (subprocess.SubprocessError, OSError) as error:
        return None, f"could not make Storm's environment ({error})"
    python = str(STORM_VENV / "bin" / "python")
    return (python, f"Storm's environment {STORM_VENV}") if _has_stormpy(python) else (None, "stormpy did not install")


def _has_stormpy(python: str) -> bool:
    done = subprocess.run([python, "-c", "import stormpy"], capture_output=True)
    return done.returncode == 0


def _timed(command: list[str], env: dict[str, str] | None = None) -> tuple[float, str]:
    started = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, env=env)
    elapsed = time.perf_counter() - started
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(command[:4])} ... failed:\n{done.stderr[-2000:]}")
    return elapsed, done.stdout.strip()


def bench_side(side: int, folder: Path, storm: str) -> list[dict[str, Any]]:
    spec = folder / f"grid{side}.shield"
    spec.write_text(grid_spec(random_map(side), PAPER_RULES, [], f"grid{side}"))
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    drn = folder / f"grid{side}.drn"
    subprocess.run([sys.executable, "-m", "shieldlang", "export", str(spec), "--drn", str(drn)], check=True, env=env, capture_output=True)
    ours = [sys.executable, "-m", "shieldlang", "compile", str(spec), "-o", str(folder / f"grid{side}.npz"), "-q"]
    shieldlang_s, storm_s = float("inf"), float("inf")
    split, answer = (0.0, 0.0), ""
    for _ in range(REPEATS):
        shieldlang_s = min(shieldlang_s, _timed(ours, env)[0])
        elapsed, out = _timed([storm, "-c", _STORM_SCRIPT, str(drn)])
        zeros, states, build_s, check_s = out.split()
        answer = f"{zeros} of {states}"
        if elapsed < storm_s:
            storm_s, split = elapsed, (float(build_s), float(check_s))
    winning = _winning_states(folder / f"grid{side}.npz")
    name = f"grid {side}x{side}, 5% obstacles, whole process"
    return [
        _row(name, "shieldlang compile (best of 3)", shieldlang_s, "s", "-"),
        _row(name, "Storm: DRN model + Pmin=? [F bad] (best of 3)", storm_s, "s", "-"),
        _row(name, "  of which Storm's parse and build / its check", f"{split[0]:.2f} / {split[1]:.2f}", "s", "-"),
        _row(name, "shieldlang / Storm", shieldlang_s / storm_s, "x", "<= 0.2"),
        _row(name, "winning states: shieldlang; Storm's Pmin = 0", f"{winning}; {answer}", "states", "equal"),
    ]


def _winning_states(artifact: Path) -> int:
    """States of the world (not the export's sink) with a safe action."""
    from shieldlang.runtime.shield import Shield

    shield = Shield.load(artifact)
    return int(shield.safe.any(axis=1).sum())


def _row(benchmark: str, figure: str, value: Any, unit: str, target: str) -> dict[str, Any]:
    shown = round(value, 3) if isinstance(value, float) else value
    return {"benchmark": benchmark, "figure": figure, "value": shown, "unit": unit, "target": target}


def run() -> list[dict[str, Any]]:
    storm, how = storm_python()
    if storm is None:
        print(f"bench_storm_grid skipped: {how}", file=sys.stderr)
        return []
    print(f"bench_storm_grid: Storm from {how}", file=sys.stderr)
    with tempfile.TemporaryDirectory(prefix="bench_storm_grid_") as temp:
        rows: list[dict[str, Any]] = []
        for side in SIDES:
            rows.extend(bench_side(side, Path(temp), storm))
        return rows


if __name__ == "__main__":
    for row in run():
        print(f"{row['benchmark']:50s} {row['figure']:50s} {row['value']} {row['unit']} (target {row['target']})")
