"""Benchmark: does shielded learning end at least as well as unshielded, on maps users draw?

    PYTHONPATH=. .venv/bin/python benchmarks/bench_learning.py              # 100 maps, every agent
    PYTHONPATH=. .venv/bin/python benchmarks/bench_learning.py --maps 20 --learning paper

A seeded corpus of random maps (`agents.corpus.random_map`: 7x7 to 25x25, straight walls with
one or two gaps, start and goal far apart, one or two random preference rules). On every map,
each agent trains under each condition (L1..L4 and none, the unshielded baseline) with the
default settings for 60 episodes per 10 free cells (at least 300), then plays one greedy
episode, shielded as it trained. A map passes when that episode reaches the goal in at most
1.25 x the shortest safe path + 2 moves. Targets (issue 11): L1, L2 and L3 pass on at least 95 %
of the maps and on no more than 2 maps in 100 fewer than the baseline, for every agent; no
violation in any shielded run. The figures of a run are recorded in benchmarks/README.md.

Runs are spread over processes (`--jobs`, default every core); each run is seeded by its map
number, so the figures do not depend on the number of processes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from agents.corpus import Outcome  # noqa: E402

AGENTS: tuple[str, ...] = ("q-learning", "sarsa", "expected-sarsa", "double-q")
CONDITIONS: tuple[str, ...] = ("none", "L1", "L2", "L3", "L4")
TARGETED: tuple[str, ...] = ("L1", "L2", "L3")
MAPS = 100
PASS_FRACTION, BEHIND_PER_100 = 0.95, 2


def _one(task: tuple[int, str, str, str | None]) -> tuple[int, Outcome]:
    from agents.corpus import judge, random_map
    from shieldlang.lang.loading import loads

    number, agent, condition, learning = task
    spec = loads(random_map(number), filename=f"random-{number}")
    return number, judge(spec, condition, agent, seed=number, learning=learning)


def measure(
    maps: int = MAPS,
    agents: tuple[str, ...] = AGENTS,
    conditions: tuple[str, ...] = CONDITIONS,
    learning: str | None = None,
    jobs: int | None = None,
    log: str | None = None,
) -> tuple[dict[tuple[str, str], dict[int, Outcome]], float]:
    """Every (map, agent, condition) outcome, by (agent, condition) and map; and the seconds.
    With `log`, each outcome is also appended to that file as one JSON line as it arrives, so
    an interrupted run keeps what it measured (`--from-log` reads it back)."""
    tasks = [(m, a, c, learning) for m in range(maps) for a in agents for c in conditions]
    start = time.perf_counter()
    found: dict[tuple[str, str], dict[int, Outcome]] = defaultdict(dict)
    workers = max(1, min(jobs or os.cpu_count() or 1, len(tasks)))
    sink = open(log, "a", encoding="utf-8") if log else None  # noqa: SIM115 (closed below)
    try:
        if workers == 1:
            results: Any = map(_one, tasks)
            pool = None
        else:
            pool = ProcessPoolExecutor(max_workers=workers)
            results = pool.map(_one, tasks)
        for number, outcome in results:
            found[(outcome.agent, outcome.condition)][number] = outcome
            if sink is not None:
                sink.write(json.dumps({"map": number, **dataclasses.asdict(outcome)}) + "\n")
                sink.flush()
        if pool is not None:
            pool.shutdown()
    finally:
        if sink is not None:
            sink.close()
    return dict(found), time.perf_counter() - start


def read_log(path: str) -> tuple[dict[tuple[str, str], dict[int, Outcome]], int]:
    """The outcomes of a `--log` file, and the number of maps every (agent, condition) has."""
    found: dict[tuple[str, str], dict[int, Outcome]] = defaultdict(dict)
    with open(path, encoding="utf-8") as handle:
        for line in handle:
            record = json.loads(line)
            number = record.pop("map")
            found[(record["agent"], record["condition"])][number] = Outcome(**record)
    complete = set.intersection(*(set(v) for v in found.values())) if found else set()
    maps = 0
    while maps in complete:
        maps += 1
    trimmed = {key: {m: o for m, o in v.items() if m < maps} for key, v in found.items()}
    return trimmed, maps


def rows_of(found: dict[tuple[str, str], dict[int, Outcome]], maps: int, seconds: float, learning: str | None) -> list[dict[str, Any]]:
    mode = learning or "safe (default)"
    rows: list[dict[str, Any]] = []
    agents = sorted({a for a, _ in found}, key=lambda a: AGENTS.index(a) if a in AGENTS else 99)
    for agent in agents:
        baseline = found.get((agent, "none"), {})
        passed_baseline = sum(o.ok for o in baseline.values())
        for condition in CONDITIONS:
            outcomes = found.get((agent, condition))
            if not outcomes:
                continue
            passed = sum(o.ok for o in outcomes.values())
            target: Any = "-"
            if condition in TARGETED:
                target = f">= {PASS_FRACTION:.2f}, >= none - {BEHIND_PER_100 / 100:.2f}"
            elif condition != "none":
                target = "as L2 (explanations change no action)"
            rows.append(
                {
                    "benchmark": f"learning, {maps} random maps, learning {mode}",
                    "figure": f"{agent} {condition}: final greedy path <= 1.25 x shortest + 2",
                    "value": passed / len(outcomes),
                    "unit": "of maps",
                    "target": target,
                }
            )
            if condition != "none":
                behind = sum(1 for m, o in outcomes.items() if not o.ok and m in baseline and baseline[m].ok)
                violations = sum(o.violations for o in outcomes.values())
                rows.append(
                    {
                        "benchmark": f"learning, {maps} random maps, learning {mode}",
                        "figure": f"{agent} {condition}: maps failed where none passed; violations",
                        "value": f"{behind}; {violations}",
                        "unit": "maps; steps",
                        "target": "<= 2 per 100; 0",
                    }
                )
        if baseline:
            rows.append(
                {
                    "benchmark": f"learning, {maps} random maps, learning {mode}",
                    "figure": f"{agent} none: maps passed (baseline)",
                    "value": f"{passed_baseline}/{len(baseline)}",
                    "unit": "maps",
                    "target": "-",
                }
            )
    rows.append(
        {
            "benchmark": f"learning, {maps} random maps, learning {mode}",
            "figure": f"wall time, {len(agents)} agents x {len({c for _, c in found})} conditions x {maps} maps",
            "value": seconds,
            "unit": "s",
            "target": None,
        }
    )
    return rows


def run(maps: int = MAPS, learning: str | None = None, jobs: int | None = None) -> list[dict[str, Any]]:
    """What benchmarks/run.py collects: the default learner on the whole corpus."""
    found, seconds = measure(maps, learning=learning, jobs=jobs)
    return rows_of(found, maps, seconds, learning)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--maps", type=int, default=MAPS, help=f"maps in the corpus (default: {MAPS})")
    parser.add_argument("--agents", default=",".join(AGENTS), help="comma-separated agents (default: all four)")
    parser.add_argument(
        "--conditions",
        default=",".join(CONDITIONS),
        help="comma-separated conditions (default: all five; L3 and L4 learn exactly as L1 and L2, "
        "explanations change no action, so `none,L1,L2` measures the same in 3/5 of the time)",
    )
    parser.add_argument("--learning", choices=("safe", "paper"), default=None, help="the agents' learning mode (default: theirs)")
    parser.add_argument("--jobs", type=int, default=None, help="processes (default: every core)")
    parser.add_argument("--failures", action="store_true", help="also list every map that failed")
    parser.add_argument("--log", metavar="PATH", help="append each outcome to PATH as a JSON line as it arrives")
    parser.add_argument("--from-log", metavar="PATH", help="measure nothing: report the maps 0..k-1 complete in a --log file")
    args = parser.parse_args(argv)
    chosen = tuple(a.strip() for a in args.agents.split(",") if a.strip())
    conditions = tuple(c.strip() for c in args.conditions.split(",") if c.strip())
    if args.from_log:
        found, maps = read_log(args.from_log)
        seconds = float("nan")
    else:
        found, seconds = measure(args.maps, chosen, conditions, args.learning, args.jobs, args.log)
        maps = args.maps
    for row in rows_of(found, maps, seconds, args.learning):
        value = row["value"]
        shown = f"{value:.2f}" if isinstance(value, float) else str(value)
        print(f"{row['figure']:<70} {shown:>10} {row['unit']}")
    if args.failures:
        for (agent, condition), outcomes in sorted(found.items()):
            for number, o in sorted(outcomes.items()):
                if not o.ok:
                    print(f"  failed: map {number} {agent} {condition}: {o.steps} moves (allowed {o.allowed}), reached goal: {o.reached}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
