"""One sweep run, and a batch of them: what a worker process or a Ray task executes.

A run is `shieldlang.experiment.compare.run_one` on a `Task` (condition, seed, the variant's
text, `Settings`), exactly as `shieldlang experiment` runs it, so a sweep's row and an
experiment's run of the same (spec, condition, agent, parameters, seed, episodes) agree. The
task carries the spec's text, not its path, so a remote machine needs no copy of the files.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from shieldlang.experiment.compare import RunResult, Task, run_one

#: The columns every results file starts with; the parameters' own columns follow `seed`.
KEY_COLUMNS: tuple[str, ...] = ("spec", "condition", "agent", "seed")
#: The measures of a run, after the parameters.
MEASURE_COLUMNS: tuple[str, ...] = (
    "episodes",
    "steps",
    "total_reward",
    "violations",
    "overrides",
    "final_reward",
    "final_steps",
    "reached_goal",
    "crashes",
    "settled",
)
#: The last column: the run's identity, what a resumed sweep looks up.
RUN_COLUMN = "run"

#: Bumped when a run's rows would change for the same inputs, so old rows are not reused.
RUN_FORMAT = "shieldlang-sweep/1"

#: Per-episode columns of the curves file (`--curves`, `curves = true`).
CURVE_COLUMNS: tuple[str, ...] = ("run", "episode", "reward", "steps", "violations", "overrides")


def columns(param_names: tuple[str, ...]) -> tuple[str, ...]:
    """The results file's header for a sweep over these parameters."""
    return (*KEY_COLUMNS, *param_names, *MEASURE_COLUMNS, RUN_COLUMN)


@dataclass(frozen=True)
class RunJob:
    """One run of a sweep: where its row goes, and the task that computes it."""

    run_id: str
    spec: str
    """the `spec` column: the file's path relative to the sweep file"""
    agent: str
    params: tuple[tuple[str, Any], ...]
    """this run's parameter values, in the sweep file's order"""
    task: Task

    @property
    def condition(self) -> str:
        return self.task.condition.name

    @property
    def seed(self) -> int:
        return self.task.seed


def run_id(spec: str, task: Task) -> str:
    """A stable name of a run from everything that decides its rows: the spec's label and
    text, the condition, every setting and the seed (not the process or the machine)."""
    settings = dataclasses.asdict(task.settings)
    payload = json.dumps(
        [RUN_FORMAT, spec, hashlib.sha256(task.text.encode("utf-8")).hexdigest(), task.condition.name, settings, task.seed],
        sort_keys=True,
        default=repr,
    )
    return hashlib.sha256(payload.encode("utf-8")).hexdigest()[:16]


@dataclass(frozen=True)
class RunRecord:
    """What a finished run sends back: its row, and its episodes when curves are recorded."""

    row: dict[str, Any]
    curve: dict[str, np.ndarray] | None = None
    seconds: float = 0.0
    """the run's wall time in its worker (not in the row: rows depend on the run alone)"""


def run_batch(jobs: list[RunJob], curves: bool = False) -> list[RunRecord]:
    """Run `jobs` one after the other in this process (a worker's or a Ray task's unit of work:
    one task per run would cost more in scheduling than a short tabular run takes)."""
    records = []
    for job in jobs:
        start = time.perf_counter()
        result = run_one(job.task)
        records.append(record(job, result, curves, time.perf_counter() - start))
    return records


def record(job: RunJob, result: RunResult, curves: bool = False, seconds: float = 0.0) -> RunRecord:
    """A run's row: its keys, its parameters, then the measures (docs/sweeps.md lists them)."""
    rewards = result.rewards
    episodes = int(rewards.shape[0])
    final_reward = float(result.eval_rewards[-1]) if result.eval_rewards.size else math.nan
    row: dict[str, Any] = {"spec": job.spec, "condition": job.condition, "agent": job.agent, "seed": job.seed}
    row.update(job.params)
    row.update(
        episodes=episodes,
        steps=int(result.steps),
        total_reward=float(rewards.sum()),
        violations=int(result.violations.sum()),
        overrides=int(result.overrides.sum()),
        final_reward=final_reward,
        final_steps=int(result.eval_steps[-1]) if result.eval_steps.size else 0,
        reached_goal=bool(result.eval_goal[-1]) if result.eval_goal.size else False,
        crashes=int(result.crashes),
        settled=result.settled,
        run=job.run_id,
    )
    curve = None
    if curves:
        curve = {
            "reward": rewards.astype(np.float64),
            "steps": result.episode_steps.astype(np.int64),
            "violations": result.violations.astype(np.int64),
            "overrides": result.overrides.astype(np.int64),
        }
    return RunRecord(row, curve, seconds)
