"""The runtime shield: the paper's decision algorithm over compiled tables.

`Shield` and its `Decision`s (`shield`), contrastive explanations (`explain`), answers to why
and why not (`why`, checked by `faithful`), when to explain (`policy`), the paper's conditions
L1-L4 (`conditions`), and `compile`, spec to `Shield` in one call (`build`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from shieldlang._lazy import lazy_exports

if TYPE_CHECKING:
    from shieldlang.runtime.build import compile
    from shieldlang.runtime.conditions import Condition, parse_condition
    from shieldlang.runtime.explain import Explainer
    from shieldlang.runtime.policy import ExplanationPolicy
    from shieldlang.runtime.shield import BatchDecision, Decision, Shield
    from shieldlang.runtime.why import Why

__all__ = [
    "BatchDecision",
    "Condition",
    "Decision",
    "ExplanationPolicy",
    "Explainer",
    "Shield",
    "Why",
    "compile",
    "parse_condition",
]

__getattr__ = lazy_exports(
    __name__,
    {
        "BatchDecision": "shield",
        "Condition": "conditions",
        "Decision": "shield",
        "ExplanationPolicy": "policy",
        "Explainer": "explain",
        "Why": "why",
        "Shield": "shield",
        "compile": "build",
        "parse_condition": "conditions",
    },
)
