"""The paper's four learning conditions, and the unshielded baseline, as presets.

    L1  shield, preferences on,  explanations off
    L2  shield, preferences off, explanations off
    L3  shield, preferences on,  explanations on
    L4  shield, preferences off, explanations on
    none  no shield at all (the paper's "traditional RL", the baseline of its reward plot)

The safety shield is on in all four L conditions; they differ only in the two switches of
`Shield`. Names are case-insensitive ("l3" is L3).
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import TYPE_CHECKING

from shieldlang.errors import DataError

if TYPE_CHECKING:
    from shieldlang.runtime.shield import Shield


@dataclass(frozen=True, slots=True)
class Condition:
    """One preset: whether the shield runs, and its two switches."""

    name: str
    shield: bool
    preferences: bool
    explanations: bool
    description: str

    def apply(self, shield: Shield | None) -> Shield | None:
        """The shield to use under this condition: None for `none`, else `shield` with the
        condition's switches (a new object; `shield` itself is not changed)."""
        if not self.shield or shield is None:
            return None
        return shield.with_options(preferences=self.preferences, explanations=self.explanations)


L1 = Condition("L1", True, True, False, "preferences, no explanations")
L2 = Condition("L2", True, False, False, "safety only: no preferences, no explanations")
L3 = Condition("L3", True, True, True, "preferences and explanations")
L4 = Condition("L4", True, False, True, "explanations, no preferences")
NONE = Condition("none", False, False, False, "no shield (traditional RL)")

CONDITIONS: dict[str, Condition] = {c.name: c for c in (L1, L2, L3, L4, NONE)}


def parse_condition(name: str | Condition) -> Condition:
    """The preset called `name` ("L1".."L4", "none"; any case). DataError with a hint otherwise."""
    if isinstance(name, Condition):
        return name
    text = str(name).strip()
    for key, condition in CONDITIONS.items():
        if text.lower() == key.lower():
            return condition
    names = list(CONDITIONS)
    close = difflib.get_close_matches(text.upper() if text[:1].lower() == "l" else text.lower(), names, n=1)
    hint = f"did you mean `{close[0]}`? " if close else ""
    raise DataError(
        f"unknown condition {text!r}",
        hint=hint + "conditions: " + ", ".join(f"{c.name} ({c.description})" for c in CONDITIONS.values()),
    )
