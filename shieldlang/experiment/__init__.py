"""The paper's experiment: accumulated reward of preference shields against plain learning.

`compare` plans and runs the conditions over seeds (in parallel) and writes the CSV;
`plots` draws the learning curves.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from shieldlang._lazy import lazy_exports

if TYPE_CHECKING:
    from shieldlang.experiment.compare import ExperimentResult, parse_conditions, run_experiment
    from shieldlang.experiment.plots import plot_experiment

__all__ = [
    "ExperimentResult",
    "parse_conditions",
    "plot_experiment",
    "run_experiment",
]

__getattr__ = lazy_exports(
    __name__,
    {
        "ExperimentResult": "compare",
        "parse_conditions": "compare",
        "plot_experiment": "plots",
        "run_experiment": "compare",
    },
)
