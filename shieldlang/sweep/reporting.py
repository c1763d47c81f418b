"""The report over a sweep's results: per comparison, each condition's aggregates over its runs.

A *comparison* is one value of the `by` columns (default: spec, agent and every parameter):
its conditions, each over its seeds. Per condition: the metric's mean ± sample standard
deviation (what `shieldlang experiment` prints for the same runs), a 95 % percentile-bootstrap
confidence interval of that mean, the interquartile mean (the mean of the middle 50 % of runs,
robust to a few outlying seeds, as Agarwal et al., "Deep RL at the edge of the statistical
precipice", 2021, recommend) with its own bootstrap interval, violations and crashes (totals),
overrides (mean), the fraction of runs whose final greedy episode reached a goal, and the
greedy policy's settling episode as `experiment` defines it. With curves recorded, the mean
accumulated reward per episode with a bootstrap band.

The bootstrap is seeded, so the same results give the same report.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shieldlang.errors import DataError, did_you_mean
from shieldlang.sweep.output import Results

#: Measures the report can summarise (`--metric`).
METRICS: tuple[str, ...] = ("total_reward", "final_reward", "steps", "violations", "overrides", "final_steps", "crashes")
DEFAULT_RESAMPLES = 2000
CONFIDENCE = 0.95
#: At most this many numbers in one bootstrap draw (resamples x runs x episodes): the curves
#: are resampled in chunks of episodes under it.
_CHUNK_ELEMENTS = 20_000_000


# ---------------------------------------------------------------------- statistics


def iqm(values: np.ndarray, axis: int = -1) -> np.ndarray:
    """The interquartile mean along `axis`: the mean after dropping the lowest and highest
    quarter (floor(n / 4) values each side, as `scipy.stats.trim_mean(x, 0.25)`)."""
    data = np.sort(np.asarray(values, dtype=np.float64), axis=axis)
    n = data.shape[axis]
    if n == 0:
        raise ValueError("the interquartile mean of no values")
    cut = n // 4
    return np.take(data, np.arange(cut, n - cut), axis=axis).mean(axis=axis)


def bootstrap_interval(
    values: np.ndarray, statistic: str = "mean", *, resamples: int = DEFAULT_RESAMPLES, seed: int = 0, confidence: float = CONFIDENCE
) -> tuple[float, float]:
    """The percentile-bootstrap interval of the mean (or `iqm`) of `values`: the statistic of
    `resamples` draws of n values with replacement, its (1 - confidence) / 2 tails cut off."""
    data = np.asarray(values, dtype=np.float64).reshape(-1)
    if data.size == 0:
        return math.nan, math.nan
    if data.size == 1:
        return float(data[0]), float(data[0])
    rng = np.random.default_rng(seed)
    draws = data[rng.integers(0, data.size, size=(resamples, data.size))]
    stats = draws.mean(axis=1) if statistic == "mean" else iqm(draws, axis=1)
    tail = 100.0 * (1.0 - confidence) / 2.0
    low, high = np.percentile(stats, [tail, 100.0 - tail])
    return float(low), float(high)


def bootstrap_band(
    curves: np.ndarray, *, resamples: int = 1000, seed: int = 0, confidence: float = CONFIDENCE
) -> tuple[np.ndarray, np.ndarray]:
    """Per episode (axis 1 of `curves` [runs, episodes]): the bootstrap interval of the mean
    over runs, the same resampled runs for every episode (a draw is a set of whole curves)."""
    data = np.asarray(curves, dtype=np.float64)
    runs, episodes = data.shape
    if runs < 2:
        return data[0].copy(), data[0].copy()
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, runs, size=(resamples, runs))
    tail = 100.0 * (1.0 - confidence) / 2.0
    low = np.empty(episodes)
    high = np.empty(episodes)
    step = max(1, _CHUNK_ELEMENTS // (resamples * runs))
    for start in range(0, episodes, step):
        means = data[:, start : start + step][picks].mean(axis=1)  # [resamples, chunk]
        low[start : start + step], high[start : start + step] = np.percentile(means, [tail, 100.0 - tail], axis=0)
    return low, high


# ---------------------------------------------------------------------- aggregates


@dataclass(frozen=True)
class ConditionSummary:
    """One condition of one comparison, over its runs."""

    condition: str
    runs: int
    metric: str
    mean: float
    std: float
    """sample standard deviation (ddof 1; 0 for one run), as `experiment` prints"""
    mean_ci: tuple[float, float]
    iqm: float
    iqm_ci: tuple[float, float]
    violations: int
    crashes: int
    overrides_mean: float
    reached_goal: int
    """runs whose final greedy episode ended in a goal"""
    settled_mean: float | None
    settled_std: float | None
    settled_runs: int
    seeds: tuple[int, ...]

    @property
    def goal_fraction(self) -> float:
        return self.reached_goal / self.runs if self.runs else math.nan


@dataclass(frozen=True)
class Comparison:
    """The conditions of one value of the `by` columns."""

    key: tuple[tuple[str, Any], ...]
    conditions: tuple[ConditionSummary, ...]
    runs: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    """condition -> its run ids, in seed order (for the curves)"""

    @property
    def title(self) -> str:
        return ", ".join(f"{name} {value}" if name in ("spec", "agent") else f"{name}={value}" for name, value in self.key) or "all runs"


def condition_order(names: Sequence[str]) -> list[str]:
    """Conditions in the order `experiment --help` lists them; others after, by name."""
    from shieldlang.experiment.compare import CONDITION_NAMES

    known = [c for c in CONDITION_NAMES if c in names]
    return known + sorted(set(names) - set(known))


def report(
    results: Results,
    *,
    by: Sequence[str] | None = None,
    metric: str = "total_reward",
    resamples: int = DEFAULT_RESAMPLES,
    seed: int = 0,
) -> list[Comparison]:
    """The comparisons of `results`, each condition aggregated over its runs. `by` names the
    columns that make a comparison (default: spec, agent and the parameters); every other
    key column but `condition` is pooled (`by=["agent"]`: each agent over all specs)."""
    if metric not in METRICS:
        raise DataError(f"unknown metric `{metric}`", hint=did_you_mean(metric, METRICS, known="metrics"))
    groupable = ("spec", "agent", *results.param_names, "seed", "episodes")
    columns = list(by) if by is not None else ["spec", "agent", *results.param_names]
    for name in columns:
        if name not in groupable:
            raise DataError(f"cannot compare by `{name}`", hint=did_you_mean(name, groupable, known="columns"))
    n = len(results)
    if n == 0:
        raise DataError("the results hold no runs yet", where=results.path)
    data = results.data
    groups: dict[tuple[Any, ...], dict[str, list[int]]] = {}
    seen: set[str] = set()
    for i in range(n):
        if data["run"][i] in seen:
            continue  # a run recorded twice (two sweeps on one file): its rows are the same
        seen.add(data["run"][i])
        key = tuple(data[c][i] for c in columns)
        groups.setdefault(key, {}).setdefault(data["condition"][i], []).append(i)
    values = np.asarray(data[metric], dtype=np.float64)
    out: list[Comparison] = []
    for key in sorted(groups, key=lambda k: tuple(str(v) for v in k)):
        by_condition = groups[key]
        summaries = []
        runs: dict[str, tuple[str, ...]] = {}
        for name in condition_order(list(by_condition)):
            rows = sorted(by_condition[name], key=lambda i: (data["seed"][i], str(data["run"][i])))
            runs[name] = tuple(data["run"][i] for i in rows)
            summaries.append(_summary(name, rows, values, data, metric, resamples, seed))
        out.append(Comparison(tuple(zip(columns, key)), tuple(summaries), runs))
    return out


def _summary(
    name: str, rows: list[int], values: np.ndarray, data: Mapping[str, list[Any]], metric: str, resamples: int, seed: int
) -> ConditionSummary:
    x = values[rows]
    settled = [data["settled"][i] for i in rows if data["settled"][i] is not None]
    return ConditionSummary(
        condition=name,
        runs=len(rows),
        metric=metric,
        mean=float(x.mean()),
        std=float(x.std(ddof=1)) if x.size > 1 else 0.0,
        mean_ci=bootstrap_interval(x, "mean", resamples=resamples, seed=seed),
        iqm=float(iqm(x)),
        iqm_ci=bootstrap_interval(x, "iqm", resamples=resamples, seed=seed),
        violations=int(sum(data["violations"][i] for i in rows)),
        crashes=int(sum(data["crashes"][i] for i in rows)),
        overrides_mean=float(np.mean([data["overrides"][i] for i in rows])),
        reached_goal=int(sum(bool(data["reached_goal"][i]) for i in rows)),
        settled_mean=float(np.mean(settled)) if settled else None,
        settled_std=float(np.std(settled, ddof=1)) if len(settled) > 1 else None,
        settled_runs=len(settled),
        seeds=tuple(int(data["seed"][i]) for i in rows),
    )


def accumulated_bands(
    comparison: Comparison, curves: Mapping[str, np.ndarray], *, resamples: int = 1000, seed: int = 0
) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, int]]:
    """Per condition with curves: (mean, low, high) accumulated reward per episode and the
    number of runs; runs of another length than the condition's first are left out."""
    bands: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, int]] = {}
    for name, run_ids in comparison.runs.items():
        found = [curves[r] for r in run_ids if r in curves]
        if not found:
            continue
        length = found[0].shape[0]
        stack = np.cumsum(np.stack([c for c in found if c.shape[0] == length]), axis=1)
        low, high = bootstrap_band(stack, resamples=resamples, seed=seed)
        bands[name] = (stack.mean(axis=0), low, high, stack.shape[0])
    return bands


# ---------------------------------------------------------------------- text and CSV


def _num(value: float) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return f"{value:.1f}"


def format_report(comparisons: Sequence[Comparison], *, source: str = "") -> str:
    """The tables `shieldlang report` prints: one per comparison."""
    blocks = []
    for comparison in comparisons:
        metric = comparison.conditions[0].metric if comparison.conditions else "total_reward"
        head = (
            "condition",
            "runs",
            f"{metric}: mean ± std",
            "95% CI of mean",
            "IQM [95% CI]",
            "violations",
            "crashes",
            "overrides",
            "reached goal",
            "settled after",
        )
        lines = []
        for s in comparison.conditions:
            settled = (
                "never"
                if s.settled_mean is None
                else f"{s.settled_mean:.0f}" + ("" if s.settled_std is None else f" ± {s.settled_std:.0f}")
            )
            lines.append(
                (
                    s.condition,
                    str(s.runs),
                    f"{_num(s.mean)} ± {_num(s.std)}",
                    f"[{_num(s.mean_ci[0])}, {_num(s.mean_ci[1])}]",
                    f"{_num(s.iqm)} [{_num(s.iqm_ci[0])}, {_num(s.iqm_ci[1])}]",
                    str(s.violations),
                    str(s.crashes),
                    f"{s.overrides_mean:.1f}",
                    f"{s.reached_goal}/{s.runs} ({100 * s.goal_fraction:.0f}%)",
                    f"{settled} ({s.settled_runs}/{s.runs})",
                )
            )
        widths = [max(len(row[i]) for row in [head, *lines]) for i in range(len(head))]
        left = (True, False, False, False, False, False, False, False, False, True)

        total = sum(s.runs for s in comparison.conditions)
        blocks.append(
            "\n".join(
                [
                    f"{comparison.title} ({total} runs)",
                    "  " + _row(head, widths, left),
                    *("  " + _row(line, widths, left) for line in lines),
                ]
            )
        )
    notes = (
        "  mean ± std over runs; 95% CI: percentile bootstrap of the mean; IQM: interquartile mean (middle 50% of runs)\n"
        "  violations, crashes: totals over runs; overrides: mean per run; reached goal: runs whose final greedy episode\n"
        "  ended in a goal; settled after: training episodes after which every greedy evaluation reached the goal by a\n"
        "  shortest safe path (as `shieldlang experiment`), mean ± std over the runs where that happened"
    )
    title = f"report: {source}" if source else "report"
    return "\n\n".join([title, *blocks]) + "\n" + notes


def _row(cells: Sequence[str], widths: Sequence[int], left: Sequence[bool]) -> str:
    return "  ".join(c.ljust(w) if lft else c.rjust(w) for c, w, lft in zip(cells, widths, left)).rstrip()


SUMMARY_COLUMNS: tuple[str, ...] = (
    "condition", "runs", "metric", "mean", "std", "mean_ci_low", "mean_ci_high", "iqm", "iqm_ci_low", "iqm_ci_high",
    "violations", "crashes", "overrides_mean", "reached_goal", "goal_fraction", "settled_mean", "settled_std", "settled_runs",
)  # fmt: skip


def write_summary_csv(comparisons: Sequence[Comparison], path: str | os.PathLike[str]) -> int:
    """One row per (comparison, condition): the `by` columns, then SUMMARY_COLUMNS. Rows written."""
    from shieldlang.sweep.output import format_value

    keys = [name for name, _ in comparisons[0].key] if comparisons else []
    rows = 0
    try:
        with open(path, "w", newline="", encoding="utf-8") as handle:
            writer = csv.writer(handle, lineterminator="\n")
            writer.writerow([*keys, *SUMMARY_COLUMNS])
            for comparison in comparisons:
                for s in comparison.conditions:
                    cells = [
                        s.condition, s.runs, s.metric, s.mean, s.std, *s.mean_ci, s.iqm, *s.iqm_ci, s.violations, s.crashes,
                        s.overrides_mean, s.reached_goal, s.goal_fraction, s.settled_mean, s.settled_std, s.settled_runs,
                    ]  # fmt: skip
                    writer.writerow([format_value(v) for v in [*(v for _, v in comparison.key), *cells]])
                    rows += 1
    except OSError as error:
        raise DataError(f"cannot write the summary: {error.strerror or error}", where=str(path)) from None
    return rows
