"""A picture per comparison of a sweep: learning curves with bands, and the aggregates.

Left (when the sweep recorded curves): each condition's mean accumulated reward per episode,
with its 95 % bootstrap band over runs. Right: per condition, the interquartile mean and the
mean of the metric, each with its 95 % bootstrap interval, and the share of runs whose greedy
policy reached the goal. matplotlib is imported only here, through `matplotlib.figure.Figure`
(no pyplot: no display needed, no backend changed).
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from shieldlang.errors import DataError
from shieldlang.experiment.plots import COLOURS, require_matplotlib
from shieldlang.sweep.reporting import Comparison


def plot_paths(path: str | os.PathLike[str], comparisons: Sequence[Comparison]) -> list[Path]:
    """`report.png` for one comparison; `report-<its key>.png` for each of several."""
    target = Path(path)
    if len(comparisons) == 1:
        return [target]
    paths = []
    for index, comparison in enumerate(comparisons, start=1):
        slug = "-".join(_slug(str(value)) for _, value in comparison.key) or str(index)
        paths.append(target.with_name(f"{target.stem}-{slug}{target.suffix}"))
    if len(set(paths)) != len(paths):
        paths = [target.with_name(f"{target.stem}-{i}{target.suffix}") for i in range(1, len(comparisons) + 1)]
    return paths


def _slug(text: str) -> str:
    stem = Path(text).stem if text.endswith(".shield") else text
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", stem).strip("_") or "x"


def plot_comparison(
    comparison: Comparison,
    path: str | os.PathLike[str],
    bands: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray, int]] | None = None,
    *,
    dpi: int = 100,
) -> None:
    """Draw one comparison to `path` (.png, .svg or .pdf)."""
    require_matplotlib()
    from matplotlib.figure import Figure

    summaries = comparison.conditions
    if not summaries:
        raise DataError("nothing to plot: the comparison has no runs")
    has_curves = bool(bands)
    fig = Figure(figsize=(12.0 if has_curves else 6.5, 5.2), layout="constrained")
    axes = fig.subplots(1, 2, width_ratios=[1.5, 1.0]) if has_curves else [fig.add_subplot()]
    if has_curves and bands is not None:
        ax = axes[0]
        for index, (name, (mean, low, high, runs)) in enumerate(bands.items()):
            x = np.arange(1, mean.shape[0] + 1)
            colour = COLOURS.get(name, f"C{index % 10}")
            ax.plot(x, mean, "--" if name == "none" else "-", color=colour, linewidth=1.8, label=f"{name} ({runs} runs)")
            ax.fill_between(x, low, high, color=colour, alpha=0.18, linewidth=0)
        ax.axhline(0.0, color="#999999", linewidth=0.6, zorder=0)
        ax.grid(True, alpha=0.3)
        ax.set_xlabel("episode")
        ax.set_ylabel("accumulated reward (mean, 95% bootstrap band)")
        ax.legend(fontsize=8.5, frameon=False)
        ax.set_title("learning curves")
    ax = axes[-1]
    metric = summaries[0].metric
    ys = np.arange(len(summaries))[::-1]
    for y, s in zip(ys, summaries):
        colour = COLOURS.get(s.condition, "#444444")
        ax.plot(list(s.iqm_ci), [y + 0.12, y + 0.12], color=colour, linewidth=3.0, solid_capstyle="butt")
        ax.plot([s.iqm], [y + 0.12], "o", color=colour, markersize=6)
        ax.plot(list(s.mean_ci), [y - 0.12, y - 0.12], color=colour, linewidth=1.2, alpha=0.8)
        ax.plot([s.mean], [y - 0.12], "o", markerfacecolor="white", markeredgecolor=colour, markersize=6)
    ax.set_yticks(ys, [f"{s.condition}\ngoal {s.reached_goal}/{s.runs}" for s in summaries], fontsize=8.5)
    ax.set_ylim(-0.6, len(summaries) - 0.4)
    ax.grid(True, axis="x", alpha=0.3)
    ax.set_xlabel(f"{metric}\nIQM (filled), mean (open), 95% bootstrap CI")
    ax.set_title("per condition")
    fig.suptitle(comparison.title, fontsize=11)
    _save(fig, path, dpi)


def _save(fig: object, path: str | os.PathLike[str], dpi: int) -> None:
    target = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(target))
    if not os.path.isdir(folder):
        raise DataError("cannot write the plot: no such folder", hint=f"create {folder} first", where=target)
    try:
        fig.savefig(target, dpi=dpi)  # type: ignore[attr-defined]
    except OSError as error:
        raise DataError(f"cannot write the plot: {error.strerror or error}", where=target) from None
    except ValueError as error:
        raise DataError(f"cannot write the plot: {error}", hint="give a .png, .svg or .pdf path", where=target) from None
