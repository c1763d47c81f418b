"""The paper's bar charts: the mean per condition with its standard error, one group of bars
per factor, and a bracket with stars over every significant pair (* p < .05, ** p <= .001).
matplotlib is imported here only, with its file-only backend."""

from __future__ import annotations

from pathlib import Path

from shieldlang.errors import DataError
from shieldlang.studio.analysis import TRANSPARENCY, Analysis

#: The paper's figures: which factors share a chart.
GROUPS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("transparency-factors", ("Legibility", "Predictability", "Expectability")),
    ("transparency", (TRANSPARENCY,)),
    ("safety-comfort-reliability", ("Safety", "Comfort", "Reliability")),
    ("hries", ("Sociability", "Animacy", "Agency", "Disturbance")),
)
COLOURS = ("#4c72b0", "#dd8452", "#55a868", "#c44e52", "#8172b3", "#937860")


def chart_groups(result: Analysis) -> list[tuple[str, list[str]]]:
    """(file stem, factors) of each chart: the paper's groups, then one per other factor."""
    out, used = [], set()
    for stem, factors in GROUPS:
        present = [f for f in factors if f in result.factors]
        if present:
            out.append((stem, present))
            used.update(present)
    for factor in result.factors:
        if factor not in used:
            out.append((factor.lower().replace(" ", "-"), [factor]))
    return out


def save_charts(result: Analysis, directory: str | Path, scale: tuple[float, float] = (1, 7)) -> list[Path]:
    """One PNG per group of factors in `directory` (created); returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(directory)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise DataError(f"cannot create the folder: {error.strerror or error}", where=str(folder)) from None
    written = []
    conditions = result.conditions
    width = 0.8 / len(conditions)
    for stem, factors in chart_groups(result):
        figure, axes = plt.subplots(figsize=(1.9 + 1.6 * len(factors) * max(1, len(conditions) / 4), 3.8))
        top = scale[1]
        for fi, factor in enumerate(factors):
            for ci, condition in enumerate(conditions):
                d = result.descriptives[factor][condition]
                x = fi + (ci - (len(conditions) - 1) / 2) * width
                axes.bar(
                    x,
                    d.mean,
                    width * 0.92,
                    yerr=d.sem if d.n > 1 else None,
                    capsize=3,
                    color=COLOURS[ci % len(COLOURS)],
                    label=condition if fi == 0 else None,
                )
            # Brackets over the significant pairs, stacked upwards.
            level = scale[1] + 0.25
            for t in result.tests:
                if t.factor != factor or not t.stars:
                    continue
                x1 = fi + (conditions.index(t.first) - (len(conditions) - 1) / 2) * width
                x2 = fi + (conditions.index(t.second) - (len(conditions) - 1) / 2) * width
                axes.plot([x1, x1, x2, x2], [level - 0.1, level, level, level - 0.1], color="black", linewidth=0.8)
                axes.text((x1 + x2) / 2, level - 0.02, t.stars, ha="center", va="bottom", fontsize=10)
                level += 0.6
            top = max(top, level)
        axes.set_xticks(range(len(factors)), factors)
        axes.set_ylim(scale[0] - 1 if scale[0] > 0 else 0, top + 0.2)
        axes.set_yticks(range(int(scale[0]), int(scale[1]) + 1))
        axes.set_ylabel("mean rating (SE)")
        axes.spines[["top", "right"]].set_visible(False)
        axes.legend(ncol=len(conditions), fontsize=8, frameon=False, loc="upper center", bbox_to_anchor=(0.5, -0.1))
        axes.set_title(", ".join(factors) + "  (* p<.05, ** p<=.001)", fontsize=10)
        figure.tight_layout()
        path = folder / f"{stem}.png"
        figure.savefig(path, dpi=110)
        plt.close(figure)
        written.append(path)
    return written
