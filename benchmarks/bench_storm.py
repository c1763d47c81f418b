"""Benchmark: shieldlang's sound `Pmin` beside Storm's sound method on the random MDPs.

The MDPs are those of bench_probabilistic (100 000 states, 4 actions, 3 successors, 5 % and
30 % bad, global and local successors). Each is written once as Storm's explicit DRN format
(terminal and bad states absorbing: the same semantics), parsed by stormpy, and then the two
solvers are timed on the same model, best of REPEATS each (wall and CPU time), in the same
process one after the other:

- shieldlang: `probabilistic_shield` (zero and one sets, bounded value iteration, risk and safe
  tables: more than Storm computes) with its proven bound 1e-10;
- Storm: `Pmin=? [F "bad"]` with its sound environment, interval iteration, absolute
  precision 1e-10 (its graph precomputations included).

Both run in this one virtualenv: Storm's solver is C++ inside stormpy, so the interpreter
around the call changes nothing of what is timed (model building, which differs, is not).
The largest difference between the two Pmin vectors is printed too. Skipped with a message
where stormpy is not installed (`pip install 'shieldlang[storm]'`).

    PYTHONPATH=. .venv/bin/python benchmarks/bench_storm.py
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_probabilistic import random_mdp  # noqa: E402

from shieldlang.synthesis.probabilistic import probabilistic_shield  # noqa: E402
from shieldlang.worlds.model import WorldModel  # noqa: E402

REPEATS = int(os.environ.get("BENCH_STORM_REPEATS", "3"))
PRECISION = 1e-10


def drn_text(world: WorldModel, bad: np.ndarray) -> str:
    """The world as Storm's DRN: one choice per action, merged successors; bad and terminal
    states a single self-loop."""
    absorbing = bad | np.asarray(world.terminal, dtype=bool)
    lines: list[str] = []
    n_choices = 0
    for s in range(world.n_states):
        labels = (" init" if s == 0 else "") + (" bad" if bad[s] else "")
        lines.append(f"state {s}{labels}")
        if absorbing[s]:
            lines.append("\taction 0\n\t\t" + f"{s} : 1")
            n_choices += 1
            continue
        for a in range(world.n_actions):
            merged: dict[int, float] = {}
            for t, p in zip(world.next_state[s, a].tolist(), world.probability[s, a].tolist()):
                if p > 0:
                    merged[t] = merged.get(t, 0.0) + p
            lines.append(f"\taction {a}")
            lines.extend(f"\t\t{t} : {p!r}" for t, p in sorted(merged.items()))
            n_choices += 1
    header = f"@type: MDP\n@parameters\n\n@reward_models\n\n@nr_states\n{world.n_states}\n@nr_choices\n{n_choices}\n@model\n"
    return header + "\n".join(lines) + "\n"


def storm_check(stormpy: Any, model: Any) -> np.ndarray:
    from stormpy import environments

    prop = stormpy.parse_properties('Pmin=? [F "bad"]')[0]
    env = environments.sound()
    minmax = env.solver().min_max()
    minmax.method = environments.MinMaxMethod.INTERVAL_ITERATION
    minmax.precision = stormpy.Rational(f"1/{round(1 / PRECISION)}")
    minmax.relative_termination_criterion = False
    result = stormpy.model_checking(model, prop.get_raw_formula(), environment=env, only_initial_states=False)
    return np.asarray(result.get_value_vector(), dtype=np.float64)


def _best(call: Any) -> tuple[float, float, Any]:
    """`(wall seconds, CPU seconds, result)`, each the best of REPEATS (the CPU time is the
    process's, every thread counted: the fair figure on a shared machine)."""
    best, best_cpu, out = float("inf"), float("inf"), None
    for _ in range(REPEATS):
        start, start_cpu = time.perf_counter(), time.process_time()
        out = call()
        best_cpu = min(best_cpu, time.process_time() - start_cpu)
        best = min(best, time.perf_counter() - start)
    return best, best_cpu, out


def run() -> list[dict[str, Any]]:
    """The rows `benchmarks/run.py` records: per MDP, both CPU times and their ratio (target:
    at most Storm's), and the largest difference of the two Pmin vectors. Empty, with a
    message, where stormpy is not installed."""
    try:
        import stormpy
    except ImportError:
        print("bench_storm: skipped, stormpy is not installed (pip install 'shieldlang[storm]')", file=sys.stderr)
        return []
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    cases = [("5 % bad", 0.05, False), ("30 % bad", 0.30, False), ("5 % bad, local", 0.05, True), ("30 % bad, local", 0.30, True)]
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as directory:
        for name, fraction, local in cases:
            world, bad = random_mdp(seed=0, bad_fraction=fraction, local=local)
            path = Path(directory) / "mdp.drn"
            path.write_text(drn_text(world, bad))
            model = stormpy.build_model_from_drn(str(path))
            allowed = np.ones((world.n_states, world.n_actions), dtype=bool)
            ours_s, ours_cpu, ours = _best(partial(probabilistic_shield, world, bad, allowed, 0.1))
            storm_s, storm_cpu, storm = _best(partial(storm_check, stormpy, model))
            gap = float(np.max(np.abs(ours.pmin - storm)))
            print(
                f"random MDP 100k x 4 x 3, {name}: shieldlang {ours_s:.3f} s (CPU {ours_cpu:.3f} s, bound {ours.error:.1e}), "
                f"Storm interval iteration {storm_s:.3f} s (CPU {storm_cpu:.3f} s), ratio {ours_s / storm_s:.2f}x "
                f"(CPU {ours_cpu / storm_cpu:.2f}x), largest |difference| {gap:.1e}"
            )
            figure = f"random MDP 100k x 4 x 3, {name}"
            rows += [
                {"benchmark": "storm", "figure": f"{figure}: shieldlang Pmin, CPU", "value": round(ours_cpu, 4), "unit": "s", "target": ""},
                {
                    "benchmark": "storm",
                    "figure": f"{figure}: Storm interval iteration, CPU",
                    "value": round(storm_cpu, 4),
                    "unit": "s",
                    "target": "",
                },
                {
                    "benchmark": "storm",
                    "figure": f"{figure}: shieldlang / Storm",
                    "value": round(ours_cpu / storm_cpu, 2),
                    "unit": "x",
                    "target": "<= 1",
                },
                {
                    "benchmark": "storm",
                    "figure": f"{figure}: largest Pmin difference",
                    "value": f"{gap:.1e}",
                    "unit": "",
                    "target": "<= 2e-10",
                },
            ]
    return rows


def main() -> None:
    run()


if __name__ == "__main__":
    main()
