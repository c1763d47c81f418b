"""The runtime shield: the paper's decision algorithm over compiled tables.

`Shield` and its `Decision`s (`shield`), contrastive explanations (`explain`), the paper's
conditions L1-L4 (`conditions`), and `compile`, spec to `Shield` in one call (`build`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from shieldlang._lazy import lazy_exports

if TYPE_CHECKING:
    from shieldlang.runtime.build import compile
    from shieldlang.runtime.conditions import Condition, parse_condition
    from shieldlang.runtime.explain import Explainer
    from shieldlang.runtime.shield import BatchDecision, Decision, Shield

__all__ = [
    "BatchDecision",
    "Condition",
    "Decision",
    "Explainer",
    "Shield",
    "compile",
    "parse_condition",
]

__getattr__ = lazy_exports(
    __name__,
    {
        "BatchDecision": "shield",
        "Condition": "conditions",
        "Decision": "shield",
        "Explainer": "explain",
        "Shield": "shield",
        "compile": "build",
        "parse_condition": "conditions",
    },
)
