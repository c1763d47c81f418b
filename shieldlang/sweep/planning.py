"""From a checked sweep file to its runs: every spec loaded, every variant compiled, once.

The order is spec, agent, parameters, condition, seed: consecutive runs share a variant, so a
batch of them compiles it once per process (`compare._prepared` keeps the last few).
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import Any

from shieldlang.experiment.compare import Settings, plan
from shieldlang.sweep.runs import RunJob, run_id
from shieldlang.sweep.sweepfile import SweepFile


def settings_for(sweep: SweepFile, agent: str, params: tuple[tuple[str, Any], ...]) -> Settings:
    """The experiment's `Settings` of one (agent, parameter values) of the sweep."""
    return Settings(
        episodes=sweep.episodes,
        agent=agent,
        params=tuple(sorted(params)),
        max_steps=sweep.max_steps,
        eval_every=sweep.eval_every,
        unsafe_penalty=sweep.unsafe_penalty,
    )


def grid(sweep: SweepFile) -> list[tuple[tuple[str, Any], ...]]:
    """Every combination of the parameter grid, as (name, value) pairs in file order."""
    names = sweep.param_names
    return [tuple(zip(names, values)) for values in itertools.product(*(v for _, v in sweep.params))]


def plan_sweep(sweep: SweepFile) -> list[RunJob]:
    """Every run of the sweep, checked: each spec parses, checks and compiles under each
    condition, and each agent accepts each parameter value, before any run starts."""
    from shieldlang.lang.loading import load

    combos = grid(sweep)
    jobs: list[RunJob] = []
    for label in sweep.specs:
        spec = load(sweep.spec_path(label), allow_import=sweep.allow_import)
        first = settings_for(sweep, sweep.agents[0], combos[0])
        # The experiment's own planning: the conditions, each variant compiled, the agent built
        # on this world; its tasks are the template for every (agent, parameters) of the grid.
        _, _, template = plan(spec, list(sweep.conditions), list(sweep.seeds), first, sweep.allow_import)
        for agent in sweep.agents:
            for params in combos:
                settings = settings_for(sweep, agent, params)
                for task in template:
                    run = dataclasses.replace(task, settings=settings) if settings != first else task
                    jobs.append(RunJob(run_id(label, run), label, agent, params, run))
    return jobs


def describe(sweep: SweepFile) -> str:
    """`3 specs x 3 conditions x 2 agents x 2 parameter values x 5 seeds = 180 runs of 100 episodes`."""

    def count(n: int, word: str) -> str:
        return f"{n} {word}{'s' * (n != 1)}"

    parts = [count(len(sweep.specs), "spec"), count(len(sweep.conditions), "condition"), count(len(sweep.agents), "agent")]
    if sweep.params:
        names = ", ".join(sweep.param_names)
        parts.append(
            f"{count(sweep.grid_size(), 'parameter value')} ({names})"
            if len(sweep.params) == 1
            else f"{sweep.grid_size()} parameter combinations ({names})"
        )
    parts.append(count(len(sweep.seeds), "seed"))
    return " x ".join(parts) + f" = {count(sweep.size(), 'run')} of {count(sweep.episodes, 'episode')}"
