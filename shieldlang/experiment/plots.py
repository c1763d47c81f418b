"""Pictures of an experiment: mean accumulated reward per episode, with a band over seeds.

    from shieldlang.experiment.plots import plot_experiment
    plot_experiment(result, "out.png")                 # result: shieldlang.experiment.compare.ExperimentResult

matplotlib is optional (`pip install 'shieldlang[plot]'`) and imported only here, when a
picture is drawn. The figure is built with `matplotlib.figure.Figure`, never `pyplot`, so
drawing one neither needs a display nor changes the backend of a program that imports this.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from shieldlang.errors import DataError

if TYPE_CHECKING:
    from shieldlang.experiment.compare import ExperimentResult
    from shieldlang.experiment.workers import Helper

#: The bands `plot_curves` can draw around the mean, and how the legend names them.
BANDS: Mapping[str, str] = {
    "se": "mean, band ± 1 standard error of the mean",
    "sd": "mean, band ± 1 standard deviation",
    "iqr": "mean, band 25-75 % range",
    "none": "mean",
}

#: One colour per condition name, so a condition looks the same in every picture.
COLOURS: Mapping[str, str] = {
    "none": "#222222",
    "north": "#1f77b4",
    "south": "#ff7f0e",
    "clockwise": "#2ca02c",
    "anticlockwise": "#d62728",
    "spec": "#9467bd",
    "L1": "#8c564b",
    "L2": "#e377c2",
    "L3": "#17becf",
    "L4": "#bcbd22",
}

INSTALL_HINT = "pip install 'shieldlang[plot]'  (or: pip install matplotlib)"


def require_matplotlib() -> None:
    """Raise a DataError naming the install command when matplotlib is missing: called before
    an experiment starts, so nobody waits for a run whose picture cannot be drawn."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise DataError("drawing a plot needs matplotlib, which is not installed", hint=INSTALL_HINT) from None


def check_matplotlib() -> None:
    """`require_matplotlib` without importing it (70 ms): only whether it is installed; a
    broken installation is reported when the picture is drawn."""
    import importlib.util

    try:
        found = importlib.util.find_spec("matplotlib") is not None
    except (ImportError, ValueError):
        found = False
    if not found:
        raise DataError("drawing a plot needs matplotlib, which is not installed", hint=INSTALL_HINT)


def plot_helper() -> Helper:
    """A process that imports matplotlib now, while this one loads the spec and trains, and
    later draws the picture (`plot_experiment(..., helper=)`): the import is two thirds of a
    plot's cost. Only `shieldlang experiment --plot` uses it; see `workers.Helper`."""
    from shieldlang.experiment.workers import Helper

    return Helper(_import_matplotlib, what="plot")


def _import_matplotlib() -> None:
    import matplotlib.figure  # noqa: F401
    from matplotlib.backends import backend_agg  # noqa: F401


def band_of(curves: np.ndarray, band: str) -> tuple[np.ndarray, np.ndarray, np.ndarray] | tuple[np.ndarray, None, None]:
    """(mean, low, high) over axis 0 of `curves` [seeds, episodes]; no band from one seed."""
    if band not in BANDS:
        raise DataError(f"unknown band {band!r}", hint="bands: " + ", ".join(BANDS))
    data = np.asarray(curves, dtype=np.float64)
    mean = data.mean(axis=0)
    if band == "none" or data.shape[0] < 2:
        return mean, None, None
    if band == "iqr":
        low, high = np.percentile(data, [25.0, 75.0], axis=0)
        return mean, low, high
    spread = data.std(axis=0, ddof=1)
    if band == "se":
        spread = spread / np.sqrt(data.shape[0])
    return mean, mean - spread, mean + spread


def plot_curves(
    curves: Mapping[str, np.ndarray],
    path: str | os.PathLike[str],
    *,
    labels: Mapping[str, str] | None = None,
    title: str = "Accumulated reward",
    band: str = "se",
    xlabel: str = "episode",
    ylabel: str = "accumulated reward (running sum of episode rewards)",
    caption: str | None = None,
    dpi: int = 100,
) -> None:
    """One line per key of `curves` ([seeds, episodes] arrays), x = episode 1..N, with the
    `band` over seeds around the mean; written to `path` (png, svg or pdf by its suffix)."""
    require_matplotlib()
    from matplotlib.figure import Figure

    if not curves:
        raise DataError("nothing to plot: no curves")
    seeds = {np.asarray(c).shape[0] for c in curves.values()}
    fig = Figure(figsize=(8.0, 5.6), layout="constrained")
    ax = fig.add_subplot()
    for index, (name, data) in enumerate(curves.items()):
        mean, low, high = band_of(np.asarray(data), band)
        x = np.arange(1, mean.shape[0] + 1)
        colour = COLOURS.get(name, f"C{index % 10}")
        style = "--" if name == "none" else "-"
        ax.plot(x, mean, style, color=colour, linewidth=1.8, label=(labels or {}).get(name, name))
        if low is not None and high is not None:
            ax.fill_between(x, low, high, color=colour, alpha=0.18, linewidth=0)
    ax.axhline(0.0, color="#999999", linewidth=0.6, zorder=0)
    ax.grid(True, alpha=0.3)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.set_xlim(1, max(2, max(np.asarray(c).shape[1] for c in curves.values())))
    n = min(seeds) if len(seeds) == 1 else f"{min(seeds)}-{max(seeds)}"
    legend_title = f"lines: {BANDS[band]} over {n} seed{'s' if n != 1 else ''}"
    # Below the axes, never over a curve; the caption closes the legend box.
    if caption:
        legend_title += "\n" + caption
    fig.legend(
        title=legend_title,
        loc="outside lower center",
        ncols=2 if len(curves) > 2 else 1,
        fontsize=8.5,
        title_fontsize=8,
        frameon=False,
    )
    _save(fig, path, dpi)


def plot_experiment(
    result: ExperimentResult,
    path: str | os.PathLike[str],
    *,
    band: str = "se",
    title: str | None = None,
    dpi: int = 100,
    helper: Helper | None = None,
) -> None:
    """The paper's figure for `result`: each condition's mean accumulated reward per episode,
    the band over seeds, and its violations in the legend, so the picture reads on its own.
    With a `helper` (`plot_helper()`), the picture is drawn there and this returns at once:
    `helper.result()` waits for it (and raises its error)."""
    curves: dict[str, np.ndarray] = {}
    labels: dict[str, str] = {}
    for cond in result.conditions:
        curves[cond.name] = result.accumulated(cond.name)
        violations = int(result.violations(cond.name).sum())
        labels[cond.name] = f"{cond.label}, {violations} violations"
    settings = result.settings
    seeds = len(result.seeds)
    heading = title or (
        f"Accumulated reward on {result.spec_name!r}: {settings.agent}, {seeds} seed{'s' * (seeds != 1)} x {settings.episodes} episodes"
    )
    caption = "violations: steps that crashed or broke a safety rule, all seeds together"
    if helper is None:
        plot_curves(curves, path, labels=labels, title=heading, band=band, caption=caption, dpi=dpi)
    else:
        helper.submit(_plot_curves, curves, os.fspath(path), labels, heading, band, caption, dpi)


def _plot_curves(
    curves: Mapping[str, np.ndarray], path: str, labels: Mapping[str, str], title: str, band: str, caption: str, dpi: int
) -> None:
    """`plot_curves` with positional arguments, for `Helper.submit`."""
    plot_curves(curves, path, labels=labels, title=title, band=band, caption=caption, dpi=dpi)


def _save(fig: Any, path: str | os.PathLike[str], dpi: int) -> None:
    target = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(target))
    if not os.path.isdir(folder):
        raise DataError("cannot write the plot: no such folder", hint=f"create {folder} first", where=target)
    try:
        fig.savefig(target, dpi=dpi)
    except OSError as error:
        raise DataError(f"cannot write the plot: {error.strerror or error}", where=target) from None
    except ValueError as error:
        raise DataError(f"cannot write the plot: {error}", hint="give a .png, .svg or .pdf path", where=target) from None


__all__: Sequence[str] = (
    "BANDS",
    "COLOURS",
    "band_of",
    "check_matplotlib",
    "plot_curves",
    "plot_experiment",
    "plot_helper",
    "require_matplotlib",
)
